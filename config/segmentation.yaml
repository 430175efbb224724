# Parameters of the segmentation node and their defaults, written by scripts/config_files.py from the settings in the
# code (the segmentation stage, ImageNodeConfig; docs/architecture.md). To run with other values, pass a copy of this
# file or override one value (graspseg-launch GRAPH --set segmentation.NAME=VALUE).
/**:
  ros__parameters:
    segmentation:
      method: fast_uois  # segmentation method: depth (and colour) image -> instance labels of unseen objects (fast_uois | geometric | fast_uois_refined)
      weights: ""  # checkpoint: '' = the shipped fast_uois_household.pt (run at 192x144), a shipped file name (fast_uois_lowres.pt, fast_uois.pt, fast_uois_lite.pt) or a path
      inference_width_px: 0  # the net runs at this width and the labels are upsampled (0 x 0: the checkpoint's own size)
      inference_height_px: 0  # the net's working height (0 x 0: the checkpoint's own size)
      kernel_size_px: 13  # k of the adaptive seeding's k x k max-pooling, at the working size
      seeding: adaptive  # seeds of the mean shift: adaptive (Fast UOIS), distance (UOIS-Net-3D's 300 farthest points) or random (adaptive | distance | random)
      sigma_m: 0.015  # Gaussian mean-shift bandwidth (the paper: 0.02)
      merge_radius_m: 0.04  # modes closer than this are one instance (the paper: 0.05)
      seed_spacing_m: 0.015  # seeds closer than this in vote space are dropped before the mean shift (the paper: 0)
      density_spread_m: 0.005  # a vote farther than this from a 4-neighbour's vote is unsteady and leaves the density (the paper: 0)
      unsteady_weight: 0.0  # weight of the unsteady votes in the density (0: left out, 1: as steady ones)
      min_cluster_fraction: 0.0016276041666666667  # clusters smaller than this share of the image are dropped (500 px at 640x480)
      label_upsampling: depth  # labels to the input size: depth (near borders the nearest working pixel in 3D) or nearest (depth | nearest)
      table_margin_m: 0.005  # object pixels this close to the table plane (RANSAC on the net's table pixels) become background unless their instance encloses them (table_keep_enclosed); 0: off, as the paper
      table_inlier_m: 0.004  # RANSAC inlier threshold of the table plane
      table_ransac_iterations: 64  # RANSAC hypotheses of the table plane
      table_keep_enclosed: true  # object pixels near the table plane that their own instance's pixels off it enclose (a bowl's inner bottom) stay object; false: every near pixel becomes background
      fill_invalid: true  # invalid depth pixels (a stereo camera's holes and shadows) take their nearest valid pixel's point before the net, which never saw holes
      threads: 2  # torch threads
      precision: auto  # auto: bf16 only where the CPU has native bf16 (AVX512-BF16 / AMX), else float32 (auto | bf16 | fp32)
      network_graph: auto  # auto: a oneDNN-fused graph of the net in float32, eager in bf16 (auto | fused | eager)
      height_threshold_m: 0.008  # points higher than this above the table plane are object points
      max_height_m: 0.4  # points higher than this above the table plane are not objects (an arm, a shelf)
      edge_threshold_ratio: 0.01  # neighbouring object points farther apart in 3D than this times their depth are cut apart (0.01: 1 cm at 1 m; 0: no cuts)
      plane_inlier_m: 0.004  # RANSAC inlier threshold of the table plane; points this close to it are table in the semantics
      plane_ransac_iterations: 128  # RANSAC hypotheses of the table plane (over all valid points)
      plane_min_inlier_fraction: 0.3  # no plane (and no objects) unless the best plane holds this share of the sampled valid points
      refiner_weights: ""  # region refiner checkpoint: '' = the shipped region_refiner.pt, a shipped file name or a path
      refine_min_iou: 0.3  # a refined mask whose IoU with its Fast UOIS mask is below this keeps the Fast UOIS mask
      refine_min_kept: 0.5  # so does a refined mask that keeps less than this share of its Fast UOIS mask
      refine_merge_overlap: 0.0  # two refined masks sharing more than this share of the smaller one become one instance (0: never)
      refine_depth_only: true  # without colour, refine from depth alone where the checkpoint can (else the Fast UOIS result as it is)
    max_image_pixels: 12582912  # larger images are refused with a warning
    publish_overlay: true  # draw the result over the image when someone subscribes to the overlay
