"""Grasp detection (the ``grasp_detection`` stage, `methods`): the shared instance-grasp pipeline (`detector`) with
its map predictors (`net_maps`, `geometric`), the clearance check, the grasp net and its training. Re-exported here:
image-space grasp rectangles and their metric (`rectangles`), GG-CNN maps and the stored grasp labels (`grasp_maps`).
"""
from graspseg_ros.grasping.grasp_maps import (CANDIDATE_KINDS, GraspLabels, GraspMaps, GraspView, angle_bin_centres,
                                              angle_bin_of, detect_grasps, encode_angle_classes, encode_grasp_maps,
                                              find_peaks, grasp_view_from_npz, load_grasp_view,
                                              rectangle_mask, refine_peak, smooth_maps, view_grasp_maps)
from graspseg_ros.grasping.rectangles import (Grasp3D, GraspRectangle, angle_difference, best_match,
                                              grasp_to_rectangle, rectangle_iou, rectangle_match,
                                              rectangle_to_grasp, rectangles_from_array, rectangles_to_array,
                                              transform_grasp, wrap_angle)

__all__ = [
    "CANDIDATE_KINDS", "Grasp3D", "GraspLabels", "GraspMaps", "GraspRectangle", "GraspView", "angle_bin_centres",
    "angle_bin_of", "angle_difference", "best_match", "detect_grasps", "encode_angle_classes", "encode_grasp_maps",
    "find_peaks", "grasp_to_rectangle", "grasp_view_from_npz",
    "load_grasp_view", "rectangle_iou", "rectangle_mask", "rectangle_match", "rectangle_to_grasp",
    "rectangles_from_array", "rectangles_to_array", "refine_peak", "smooth_maps", "transform_grasp", "view_grasp_maps",
    "wrap_angle",
]
