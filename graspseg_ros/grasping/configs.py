"""Settings of the ``grasp_detection`` stage: the shared instance-grasp pipeline's (`InstanceGraspConfig`) and each
method's on top of them (`NetGraspConfig`, `MaskGeometryConfig`). The defaults are the grasp_detection node's
(config/grasp_detection.yaml); the hand's sizes come from a `graspseg_ros.gripper.GripperSpec`, not from here.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from graspseg_ros.grasping.clearance import ClearanceConfig
from graspseg_ros.grasping.crops import BACKGROUND_MODES, SCENE_MODES, CropMaker
from graspseg_ros.grasping.flip_average import FLIP_COUNTS
from graspseg_ros.instances import DEFAULT_ISOLATION_PX, INSTANCE_ORDERS
from graspseg_ros.runtime.fused_graph import NETWORK_GRAPHS
from graspseg_ros.runtime.precision import PRECISIONS
from graspseg_ros.settings import setting

DETECTION_MODES = ("instances", "scene")


@dataclass(frozen=True)
class InstanceGraspConfig:
    """The pipeline both methods share: crops, peaks, 3D grasps, the clearance check (`detector`)."""

    instance_order: str = setting("isolated_first", "order of a frame's instances: isolated ones first (Fast UOIS), "
                                                    "each closest to the camera first", choices=INSTANCE_ORDERS)
    max_instances: int = setting(12, "at most this many instances of a frame, in instance_order")
    crop_size_px: int = setting(224, "side of the square crops the maps are made on")
    quality_threshold: float = setting(0.3, "least smoothed quality of a grasp")
    top_k: int = setting(5, "grasps per instance (scene mode: per frame)")
    nms_distance_px: int = setting(10, "grasps at least this far apart (crop px; full-image px between crops)")
    smoothing_sigma_px: float = setting(2.0, "Gaussian smoothing of the quality and angle maps before the peaks")
    grasp_depth_offset_m: float = setting(0.015, "the TCP goes this far below the visible surface")
    table_clearance_m: float = setting(0.002, "the finger tips stay at least this far above the table fitted under the "
                                              "instance")
    depth_window_px: int = setting(5, "the surface depth is the median of a square this wide around the centre")
    hollow_depth_m: float = setting(0.02, "where that surface lies this much deeper than the instance's nearest along "
                                          "the closing line (a cup's inside), the grasp goes under the nearest "
                                          "(the rim) instead; 0: off")
    instance_margin: float = setting(0.25, "an instance's crop window reaches this share of its longest box side "
                                           "beyond the box on each side (at least crop_size_px wide)")
    background: str = setting("plane", "what replaces everything but the instance: the table plane fitted in the "
                                       "window or the table pixels' median depth", choices=BACKGROUND_MODES)
    background_margin_m: float = setting(0.02, "without table pixels in the window, the fill lies this far below "
                                               "the instance's deepest pixel")
    isolation_px: int = setting(DEFAULT_ISOLATION_PX, "an instance with no other one within this is isolated")
    collision_check: bool = setting(True, "drop grasps whose open fingers or palm would meet a surface on the way "
                                          "down (turned about their centre first, instance mode)")
    search_when_blocked: bool = setting(True, "with collision_check, an instance left without a grasp gets the "
                                              "best of its mask's chords (every 15 degrees) that the hand fits")
    clearance: ClearanceConfig = ClearanceConfig()

    def __post_init__(self) -> None:
        if self.crop_size_px < 8:
            raise ValueError(f"crop_size_px must be >= 8 px, got {self.crop_size_px}")
        if not 0.0 <= self.quality_threshold <= 1.0:
            raise ValueError(f"quality_threshold must be in [0, 1], got {self.quality_threshold}")
        for name, least in (("top_k", 1), ("max_instances", 0), ("nms_distance_px", 0), ("depth_window_px", 1),
                            ("isolation_px", 0)):
            if getattr(self, name) < least:
                raise ValueError(f"{name} must be >= {least}, got {getattr(self, name)}")
        for name in ("smoothing_sigma_px", "grasp_depth_offset_m", "table_clearance_m", "instance_margin",
                     "background_margin_m", "hollow_depth_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite value >= 0, got {value}")

    def crop_maker(self) -> CropMaker:
        """The crops of these settings (`crops.CropMaker`)."""
        return CropMaker(self.crop_size_px, self.instance_margin, self.background, self.background_margin_m)


@dataclass(frozen=True)
class NetGraspConfig(InstanceGraspConfig):
    """Method ``net``: the grasp net's maps (`net_maps.GraspNetMaps`)."""

    weights: str = setting("", "net: the checkpoint, '' = the shipped grasp_net_lite_context.pt, a shipped file name "
                               "(grasp_net_context.pt, grasp_net_dense.pt, ...; weights/README.md) or a path")
    mode: str = setting("instances", "net: instances: each segmented instance cut out; scene: the whole image",
                        choices=DETECTION_MODES)
    scene_mode: str = setting("centre", "net: scene mode's windows: one crop at the image centre, or tiles over the "
                                        "whole image", choices=SCENE_MODES)
    refine_width: bool = setting(True, "net, instance mode: a grasp wider than its instance mask's chord along its "
                                       "closing axis gets the chord as its width")
    test_time_flips: int = setting(1, "net: the net also sees each crop mirrored (2: left-right, 4: and "
                                      "top-bottom), the maps averaged back", choices=FLIP_COUNTS)
    threads: int = setting(2, "net: torch threads")
    precision: str = setting("auto", "net: auto = bf16 only where the CPU has native bf16 (AVX512-BF16 / AMX), else "
                                     "float32", choices=PRECISIONS)
    network_graph: str = setting("auto", "net: auto = in float32 the crops one by one, the encoder a oneDNN-fused "
                                         "graph (the same maps); eager: the batch at once", choices=NETWORK_GRAPHS)
    warmup_runs: int = setting(1, "net: runs of the net on a blank crop at start-up")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")


@dataclass(frozen=True)
class MaskGeometryConfig(InstanceGraspConfig):
    """Method ``mask_geometry``: maps made from the instance masks (`geometric.MaskGeometryMaps`)."""

    width_margin_m: float = setting(0.015, "mask_geometry: objects wider than the hand's opening less this get no "
                                           "grasp, and no turn or chord closes on more")
    top_band_m: float = setting(0.03, "mask_geometry: an instance whose mask fits nowhere is tried again on its part "
                                      "within this depth of its top (0: off)")
    rim_band_m: float = setting(0.008, "mask_geometry: then on its part within this depth of its top (a band around "
                                       "a lower inside, as a bowl's or a plate's rim, is closed on across its wall; "
                                       "0: off)")
    cut_lengthwise_width_m: float = setting(0.03, "mask_geometry: an object at most this wide that runs into the "
                                                  "image border along its length gets no grasp there (its middle "
                                                  "is not seen; 0: off)")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("width_margin_m", "top_band_m", "rim_band_m", "cut_lengthwise_width_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite value >= 0 m, got {value}")


def stage_alone(config: InstanceGraspConfig) -> InstanceGraspConfig:
    """``config`` without what the node adds to the grasp stage: no clearance check, no chord search, no width
    refinement (``net``) and no width margin (``mask_geometry``); what the rectangle metric scores as the method
    alone."""
    changes: dict = {"collision_check": False, "search_when_blocked": False}
    if isinstance(config, NetGraspConfig):
        changes["refine_width"] = False
    if isinstance(config, MaskGeometryConfig):
        changes["width_margin_m"] = 0.0
    return dataclasses.replace(config, **changes)
