"""The parameters of a grasp label set (`graspseg-gen-grasps`): scene ranges, grasp candidates, the trial and hand.

All of them determine the content of a set; they are stored in its manifest and checked when a set is resumed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from graspseg_ros.grasping.rectangles import DEFAULT_JAW_SIZE_M
from sim_bridge.datasets import sharded
from sim_bridge.datasets.sharded import ShardedParams
from sim_bridge.datasets.tabletop import SceneRanges
from sim_bridge.floating_gripper import GripperConfig, TrialConfig

SCENE_SALT = 0x6A5B
# CandidateParams fields that some data sets were made without, with the value that behaves as their absence does
LATER_CANDIDATE_PARAMS = {"min_trials_per_object": 0}


def scene_rng(seed: int, scene_index: int) -> np.random.Generator:
    """The random stream of scene ``scene_index`` of a grasp label set made with ``seed``."""
    return sharded.scene_rng(seed, scene_index, SCENE_SALT)


@dataclass(frozen=True)
class GraspSceneRandomization(SceneRanges):
    """The scene and camera ranges of grasp label sets: `SceneRanges` with its defaults."""


@dataclass(frozen=True)
class CandidateParams:
    """How many candidates of each kind per object, and the geometry of the antipodal sampler (m, degrees).

    proposals_per_object: surface points / directions drawn per object (antipodal ones are picked from them);
    max_trials_per_scene: objects (in random order) stop getting candidates beyond this many trials;
    depth_range: TCP depth below the surface point along the approach; fingertip_clearance: least height of the
    pad tips above the table; side_clearance: free space each side between an open jaw and a contact;
    open_margin: opening = contact width + this (capped at the gripper's maximum); perturb_angle_deg: turn of a
    perturbed candidate; perturb_shift: its largest sideways shift; min_pixels: an object needs this many visible
    pixels in some view to get candidates (0 = max(20, 5e-4 W H)); min_trials_per_object: random candidates are
    added beyond ``random_per_object`` until the object has this many candidates in all (as far as its proposals
    that hit it allow; 0 = no top-up).
    """

    antipodal_per_object: int = 6
    perturbed_per_object: int = 2
    random_per_object: int = 2
    proposals_per_object: int = 96
    max_trials_per_scene: int = 120
    max_approach_tilt_deg: float = 20.0
    friction_cone_deg: float = 20.0
    depth_range: tuple[float, float] = (0.008, 0.035)
    fingertip_clearance: float = 0.002
    side_clearance: float = 0.003
    open_margin: float = 0.02
    perturb_angle_deg: tuple[float, float] = (25.0, 90.0)
    perturb_shift: float = 0.015
    min_pixels: int = 0
    min_trials_per_object: int = 0

    def __post_init__(self) -> None:
        for name in ("antipodal_per_object", "perturbed_per_object", "random_per_object", "min_pixels",
                     "min_trials_per_object"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v}")
        for name in ("proposals_per_object", "max_trials_per_scene"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v}")
        if not 0.0 <= self.max_approach_tilt_deg < 90.0 or not 0.0 < self.friction_cone_deg < 90.0:
            raise ValueError("need 0 <= max_approach_tilt_deg < 90 and 0 < friction_cone_deg < 90")
        lo, hi = self.depth_range
        if not 0.0 <= lo <= hi:
            raise ValueError(f"depth_range must satisfy 0 <= low <= high, got {self.depth_range}")
        a, b = self.perturb_angle_deg
        if not 0.0 <= a <= b <= 90.0:
            raise ValueError(f"perturb_angle_deg must satisfy 0 <= low <= high <= 90, got {self.perturb_angle_deg}")
        if min(self.fingertip_clearance, self.side_clearance, self.open_margin, self.perturb_shift) < 0:
            raise ValueError("clearances, open_margin and perturb_shift must be >= 0")


@dataclass(frozen=True)
class GenerationParams(ShardedParams):
    """Everything that determines the content of a grasp label set (stored in the manifest, checked on resume)."""

    scene_salt: ClassVar[int] = SCENE_SALT

    views_per_scene: int = 4
    width: int = 640
    height: int = 480
    shard_size: int = 16
    jaw_size_m: float = DEFAULT_JAW_SIZE_M
    randomization: GraspSceneRandomization = field(default_factory=GraspSceneRandomization)
    candidates: CandidateParams = field(default_factory=CandidateParams)
    trial: TrialConfig = field(default_factory=TrialConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.jaw_size_m) and self.jaw_size_m > 0):
            raise ValueError(f"jaw_size_m must be > 0, got {self.jaw_size_m}")

    @classmethod
    def identity_of(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        """All but num_scenes; the `LATER_CANDIDATE_PARAMS` are left out while at their neutral value, so that sets
        made without them still resume."""
        d = super().identity_of(params)
        d["candidates"] = {k: v for k, v in dict(d.get("candidates", {})).items()
                           if not (k in LATER_CANDIDATE_PARAMS and v == LATER_CANDIDATE_PARAMS[k])}
        return d
