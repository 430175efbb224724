"""Choosing the grasp detection method by name (for the node and the scripts).

* ``'net'``: `detector.GraspDetector` with the grasp net from a checkpoint (scene and instance mode);
* ``'mask_geometry'``: `geometric.MaskGeometryDetector`, model-free, instance mode only.

Both take the same settings, so a caller can pass one set of keywords: the keywords only the other method knows
(`NET_ONLY_KEYWORDS`, `GEOMETRY_ONLY_KEYWORDS`) are left out for the method that does not take them; any other
unknown keyword is a TypeError as usual.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from graspseg_ros.paths import resolve_weights

from graspseg_ros.grasping.clearance import gripper_clearance_from
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.geometric import MaskGeometryDetector

DETECTION_METHODS: tuple[str, ...] = ("net", "mask_geometry")
DEFAULT_WEIGHTS = "grasp_net_lite_context.pt"  # weights/README.md
NET_ONLY_KEYWORDS = frozenset({"threads", "bf16", "warmup_runs", "max_width_px", "scene_mode",
                               "test_time_flips", "network_graph", "refine_width"})
GEOMETRY_ONLY_KEYWORDS = frozenset({"width_margin_m", "top_band_m"})


def make_instance_detector(method: str, weights: str | Path | None = None, **kwargs: Any) -> GraspDetector:
    """The detector of ``method`` (one of `DETECTION_METHODS`). ``weights``: the net's checkpoint for ``'net'``
    (None or '': the shipped ``grasp_net_lite_context.pt``; a bare file name: that shipped file; see
    `graspseg_ros.paths.resolve_weights`); ignored by ``'mask_geometry'``.
    ``kwargs``: detector settings (see the module docstring). ValueError for an unknown method."""
    if method not in DETECTION_METHODS:
        raise ValueError(f"unknown grasp detection method {method!r}; expected one of {DETECTION_METHODS}")
    if method == "net":
        path = resolve_weights(weights or "", DEFAULT_WEIGHTS)
        return GraspDetector(path, **{k: v for k, v in kwargs.items() if k not in GEOMETRY_ONLY_KEYWORDS})
    return MaskGeometryDetector(**{k: v for k, v in kwargs.items() if k not in NET_ONLY_KEYWORDS})


def detector_settings(params: Mapping[str, Any]) -> dict[str, Any]:
    """`make_instance_detector` keywords from the ``grasp_detection`` node's parameters (the names of
    config/grasping.yaml: crop_size, threads, precision, quality_threshold, top_k, nms_distance_px,
    grasp_depth_offset, max_width, width_margin, top_band, collision_check, search_when_blocked, test_time_flips,
    network_graph, refine_width and the gripper's sizes of `clearance.GRIPPER_PARAMETERS`), so that the node and the
    benchmark build the same detector. KeyError names a missing parameter."""
    return dict(crop_size=int(params["crop_size"]), threads=int(params["threads"]), bf16=str(params["precision"]),
                quality_threshold=float(params["quality_threshold"]), top_k=int(params["top_k"]),
                nms_distance_px=int(params["nms_distance_px"]),
                grasp_depth_offset_m=float(params["grasp_depth_offset"]), max_width_m=float(params["max_width"]),
                width_margin_m=float(params["width_margin"]), top_band_m=float(params["top_band"]),
                search_when_blocked=bool(params["search_when_blocked"]),
                test_time_flips=int(params["test_time_flips"]), network_graph=str(params["network_graph"]),
                refine_width=bool(params["refine_width"]),
                clearance=gripper_clearance_from(params)
                if params["collision_check"] else None)

