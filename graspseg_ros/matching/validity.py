"""Inputs matching and selection refuse: grasp candidates that cannot be executed, instances too small to be objects.

`grasp_problem` says why one candidate's numbers are unusable (None: usable); `drop_small_instances` removes the
instances below `InstanceFilterConfig.min_pixels` from a label image. Both are pure; the caller logs what they drop.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from graspseg_ros.settings import setting

# A unit quaternion that went through float32 is off by ~1e-7; anything farther off was not made as a rotation.
QUATERNION_NORM_TOLERANCE = 1e-3


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def grasp_problem(position: Sequence[float], quaternion_xyzw: Sequence[float], width_m: float, quality: float,
                  rectangle: Sequence[float]) -> str | None:
    """Why a grasp candidate cannot be matched or executed, or None when it can.

    ``position`` (3,) m and ``quaternion_xyzw`` (4,) are its pose, ``width_m`` its opening, ``rectangle`` its image
    rectangle (u, v, angle, width, height) in pixels (`graspseg_ros.grasping.rectangles.GraspRectangle`)."""
    if len(position) != 3 or not _finite(position):
        return "position not finite"
    if len(quaternion_xyzw) != 4 or not _finite(quaternion_xyzw):
        return "orientation not finite"
    if abs(math.sqrt(sum(float(q) ** 2 for q in quaternion_xyzw)) - 1.0) > QUATERNION_NORM_TOLERANCE:
        return "orientation not a unit quaternion"
    if not math.isfinite(float(width_m)) or width_m < 0:
        return "width not finite and >= 0"
    if not math.isfinite(float(quality)):
        return "quality not finite"
    if len(rectangle) != 5 or not _finite(rectangle):
        return "image rectangle not finite"
    if rectangle[3] < 0 or rectangle[4] < 0:
        return "image rectangle of negative size"
    return None


def describe_problems(problems: Sequence[str], total: int) -> str:
    """One line for the candidates dropped for ``problems`` (one reason each) out of ``total``."""
    counts = ", ".join(f"{reason}: {n}" for reason, n in sorted(Counter(problems).items()))
    return f"{len(problems)} of {total} grasp candidates dropped as invalid ({counts})"


@dataclass(frozen=True)
class InstanceFilterConfig:
    # Below the smallest mask the segmenters keep (min_cluster_fraction of the working image, scaled to the input
    # size, less what the table-plane step trims) at every camera size the project runs.
    min_pixels: int = setting(10, "instances covering fewer pixels are not objects: matching and selection ignore "
                                  "them (with a warning)")

    def __post_init__(self) -> None:
        if self.min_pixels < 0:
            raise ValueError(f"min_pixels must be >= 0, got {self.min_pixels}")


def drop_small_instances(labels: np.ndarray, min_pixels: int) -> tuple[np.ndarray, int]:
    """``labels`` (int, 0 = none) with every instance of fewer than ``min_pixels`` pixels set to 0 (the other ids are
    kept as they are) and the number of instances removed. ``labels`` itself is returned when none is removed."""
    if min_pixels <= 1 or labels.size == 0:
        return labels, 0
    counts = np.bincount(labels.ravel(), minlength=1)
    small = (counts > 0) & (counts < min_pixels)
    small[0] = False
    removed = int(small.sum())
    if not removed:
        return labels, 0
    return np.where(small[labels], 0, labels).astype(labels.dtype, copy=False), removed
