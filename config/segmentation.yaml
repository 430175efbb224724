# Parameters of the segmentation node (nodes/segmentation.py declares each with the same default).
/**:
  ros__parameters:
    weights: ""                  # '' = the shipped weights/fast_uois.pt (see weights/README.md)
    inference_width: 320         # the network runs at this size; labels are upsampled to the input size
    inference_height: 240
    kernel_size: 13              # k of the adaptive seeding's k x k max-pooling (pixels at the inference size)
    sigma: 0.02                  # m, Gaussian mean-shift bandwidth
    seeding: adaptive            # adaptive (Fast UOIS) | distance (UOIS-Net-3D, 300 seeds) | random
    seed_spacing: 0.02           # m: seeds closer than this in vote space are dropped before mean shift (they climb
                                 #   to the same mode); 0 = every seed, as in the paper (docs/segmentation.md)
    min_cluster_fraction: 0.0016276041666666667  # 500 px at 640x480, scaled with the resolution
    threads: 2                   # torch threads
    bf16: true                   # bfloat16 autocast for the network
    max_image_pixels: 12582912   # larger images are refused with a warning
    publish_overlay: true
