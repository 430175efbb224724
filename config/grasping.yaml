# Parameters of grasp_detection and object_grasp_matching (each node reads its own keys).
grasp_detection:
  ros__parameters:
    weights: ""                  # '' = the shipped weights/grasp_net.pt (see weights/README.md)
    mode: instances              # instances (each segmented instance cut out) | scene (whole image)
    instance_order: isolated_first  # isolated_first | closest_to_camera
    max_instances: 8
    crop_size: 224               # px fed to the net
    quality_threshold: 0.3
    top_k: 5                     # grasps per instance
    nms_distance_px: 10
    grasp_depth_offset: 0.015    # m below the visible surface for the TCP
    threads: 2
    bf16: true
    max_image_pixels: 12582912
    publish_overlay: true
object_grasp_matching:
  ros__parameters:
    strategy: mask               # mask | keypoint (IoU > 0.4 with the object box, closest centre) | detector
    policy: isolated_first       # isolated_first | closest_to_camera | best_quality
    keypoint_iou_threshold: 0.4
    contact_tolerance_px: 6
    max_image_pixels: 12582912
