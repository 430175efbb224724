# Parameters of the object_grasp_matching node and their defaults, written by scripts/config_files.py from the
# settings in the code (the matching stage, the selection stage, ImageInputConfig, InstanceFilterConfig;
# docs/architecture.md). To run with other values, pass a copy of this file or override one value (graspseg-launch
# GRAPH --set object_grasp_matching.NAME=VALUE).
/**:
  ros__parameters:
    matching:
      method: mask  # matching method: grasp candidates -> the object each one grasps (mask | keypoint | detector)
      contact_tolerance_px: 6  # a jaw contact this far off the instance's mask still counts as on it
      iou_threshold: 0.4  # least IoU of the grasp rectangle with the object's box (the keypoint paper's rule; the closest box centre wins)
    selection:
      method: isolated_first  # selection method: objects with their grasps -> the one grasp to execute (isolated_first | closest_to_camera | best_quality | largest_first)
      depth_tie_m: 0.005  # objects this much farther than the closest one still tie with it
      min_pixels: 0  # objects covering fewer pixels are never chosen
    max_image_pixels: 12582912  # larger images are refused with a warning
    instances:
      min_pixels: 10  # instances covering fewer pixels are not objects: matching and selection ignore them (with a warning)
