"""The parallel-jaw gripper's sizes, in one place: the detectors, the clearance check, the arm and the sim use them.

The defaults are the Franka Panda hand as pybullet_data's collision meshes have it (the sim's arm and its floating
hand; test/test_grasp_clearance_geometry.py measures them on the meshes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from graspseg_ros.settings import setting


@dataclass(frozen=True)
class GripperSpec:
    max_opening_m: float = setting(0.08, "largest distance between the finger pads")
    finger_length_m: float = setting(0.036, "from the TCP up to the palm's underside")
    tip_beyond_tcp_m: float = setting(0.0088, "the finger tips reach this far past the TCP along the approach (the "
                                              "TCP is the pads' middle, not their lower end)")
    finger_thickness_m: float = setting(0.020, "a finger along the closing axis at its tip, from the pad outwards")
    finger_base_thickness_m: float = setting(0.027, "the same where the finger meets the palm (it flares upwards)")
    finger_width_m: float = setting(0.024, "a finger across the closing axis")
    pad_width_m: float = setting(0.02, "the finger pads' contact width across the closing axis (a grasp "
                                       "rectangle's height)")
    palm_length_m: float = setting(0.20, "the palm's footprint along the closing axis")
    palm_width_m: float = setting(0.048, "the palm's footprint across the closing axis")
    open_margin_m: float = setting(0.02, "the hand opens this much wider than a grasp's width before it goes down "
                                         "(at most max_opening_m); the clearance check tests that opening")

    def opening_for(self, width_m: float) -> float:
        """The opening (m) the hand goes down with for a grasp of contact width ``width_m``."""
        return min(width_m + self.open_margin_m, self.max_opening_m)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            least = 0.0 if f.name in ("open_margin_m", "tip_beyond_tcp_m") else math.ulp(0.0)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= least):
                raise ValueError(f"gripper {f.name} must be a finite length {'>=' if least == 0 else '>'} 0 m, "
                                 f"got {value!r}")
        if self.finger_base_thickness_m < self.finger_thickness_m:
            raise ValueError("gripper finger_base_thickness_m must be at least finger_thickness_m")


PANDA_HAND = GripperSpec()
