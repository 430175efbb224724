"""Registered ``grasp_detection`` methods: ``mask_geometry`` (the default) and ``net``, each a `detector.GraspDetector`
around its map predictor, built from its config and the hand (`graspseg_ros.gripper.GripperSpec`).

    detector = registry.choice("grasp_detection", {"grasp_detection.method": "net"}).build(gripper=PANDA_HAND)
    grasps = detector.detect(frame, labels)          # labels None: scene mode (net only)
"""
from __future__ import annotations

from graspseg_ros.grasping.configs import MaskGeometryConfig, NetGraspConfig
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.gripper import PANDA_HAND, GripperSpec
from graspseg_ros.registry import register

DEFAULT_WEIGHTS = "grasp_net_lite_context.pt"  # weights/README.md


@register("grasp_detection", "mask_geometry", MaskGeometryConfig, default=True,
          summary="model-free: jaws across the narrow side of each instance mask, at its middle (instances only)")
def mask_geometry(config: MaskGeometryConfig, *, gripper: GripperSpec = PANDA_HAND) -> GraspDetector:
    """The detector of ``config`` with the geometric maps; ValueError for a width margin not below the hand's
    opening."""
    from graspseg_ros.grasping.geometric import MaskGeometryMaps

    if not config.width_margin_m < gripper.max_opening_m:
        raise ValueError(f"width_margin_m must be below the hand's opening ({gripper.max_opening_m} m), got "
                         f"{config.width_margin_m}")
    widest = gripper.max_opening_m - config.width_margin_m
    maps = MaskGeometryMaps(widest, config.crop_size_px, config.quality_threshold, config.smoothing_sigma_px,
                            config.top_band_m, config.rim_band_m, config.cut_lengthwise_width_m)
    return GraspDetector(maps, config, gripper=gripper, max_fitting_width_m=widest)


@register("grasp_detection", "net", NetGraspConfig,
          summary="the grasp net (GR-ConvNet-like, angle classes) on each instance's masked depth, or the scene")
def net(config: NetGraspConfig, *, gripper: GripperSpec = PANDA_HAND) -> GraspDetector:
    """The detector of ``config`` with the grasp net of ``config.weights`` (`graspseg_ros.paths.resolve_weights`:
    '' = the shipped `DEFAULT_WEIGHTS`)."""
    from graspseg_ros.grasping.net_maps import GraspNetMaps
    from graspseg_ros.paths import resolve_weights

    maps = GraspNetMaps(resolve_weights(config.weights, DEFAULT_WEIGHTS), config.crop_size_px, config.threads,
                        config.precision, warmup_runs=config.warmup_runs, test_time_flips=config.test_time_flips,
                        network_graph=config.network_graph)
    return GraspDetector(maps, config, gripper=gripper, mode=config.mode, scene_mode=config.scene_mode,
                         refine_width=config.refine_width)
