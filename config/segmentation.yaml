# Parameters of the segmentation node (nodes/segmentation.py declares each with the same default).
/**:
  ros__parameters:
    weights: ""                  # '' = the shipped weights/fast_uois_lowres.pt (run at 192x144); a bare shipped name
                                 #   (fast_uois.pt: 320x240, ~2x slower; fast_uois_lite.pt) or a path (weights/README.md)
    inference_width: 0           # px: the network runs at this size, labels are upsampled to the input size;
    inference_height: 0          #   0 x 0 = the weights' own size (metadata inference_size, else input_size)
    kernel_size: 13              # k of the adaptive seeding's k x k max-pooling (pixels at the inference size)
    sigma: 0.015                 # m, Gaussian mean-shift bandwidth (the paper: 0.02; tuned on validation views,
                                 #   docs/segmentation.md)
    merge_radius: 0.04           # m: modes closer than this are one instance (the paper: 0.05)
    seeding: adaptive            # adaptive (Fast UOIS) | distance (UOIS-Net-3D, 300 seeds) | random
    seed_spacing: 0.015          # m: seeds closer than this in vote space are dropped before mean shift (they climb
                                 #   to the same mode); 0 = every seed, as in the paper (docs/segmentation.md)
    density_spread: 0.005        # m: a vote farther than this from a 4-neighbour's vote is unsteady (object borders,
                                 #   thin parts) and leaves the mean-shift density; 0 = every vote, as in the paper
    unsteady_weight: 0.0         # weight of unsteady votes in the density (0 = left out, 1 = as steady ones)
    min_cluster_fraction: 0.0016276041666666667  # 500 px at 640x480, scaled with the resolution
    label_upsampling: depth      # labels to the input size: depth (near label borders each pixel takes the label of
                                 #   the nearest working pixel in 3D; our addition) | nearest
    table_margin_m: 0.005        # m: object pixels this close to the table plane (RANSAC on the net's table pixels)
                                 #   become background (our addition, docs/segmentation.md); 0 = off, as the paper
    table_inlier_m: 0.004        # m, RANSAC inlier threshold of the plane fit
    table_ransac_iterations: 64  # RANSAC hypotheses
    threads: 2                   # torch threads
    precision: auto              # auto (bf16 where the CPU has native bf16: AVX512-BF16 / AMX; else fp32) | bf16 | fp32
    network_graph: auto          # auto: in float32 a oneDNN-fused graph of the net for the working size (25 % faster,
                                 #   same output; graspseg_ros/fused_graph.py), in bf16 eager | fused | eager
    max_image_pixels: 12582912   # larger images are refused with a warning
    publish_overlay: true
