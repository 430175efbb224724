"""Targets of the alignment in the world frame: where the arm was sent before (`TargetMemory`), the pixels near such
places, and a target's world centroid and horizontal extent."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics, backproject, transform_points


def pixels_near(depth: np.ndarray, intr: CameraIntrinsics, position: Sequence[float], quaternion: Sequence[float],
                places: Sequence[np.ndarray]) -> np.ndarray:
    """Bool [H, W]: pixels whose world point lies within a place's radius, horizontally, of any of ``places`` (each
    (x, y, z, radius) m: a target's centroid and horizontal extent). The camera pose is that of ``depth``."""
    out = np.zeros(depth.shape, bool)
    if not places:
        return out
    world = transform_points(backproject(depth, intr), position, quaternion)
    for p in places:
        with np.errstate(invalid="ignore"):
            out |= np.hypot(world[..., 0] - p[0], world[..., 1] - p[1]) <= p[3]
    return out


def world_extent(depth: np.ndarray, intr: CameraIntrinsics, position: Sequence[float], quaternion: Sequence[float],
                 mask: np.ndarray, min_radius_m: float) -> np.ndarray | None:
    """(x, y, z, radius) m: the world centroid of the valid points of ``mask`` and their largest horizontal distance
    from it + 1 cm (at least ``min_radius_m``); None without valid points."""
    world = transform_points(backproject(depth, intr), position, quaternion)[mask]
    world = world[np.all(np.isfinite(world), axis=1)]
    if not len(world):
        return None
    centre = world.mean(axis=0)
    extent = float(np.hypot(world[:, 0] - centre[0], world[:, 1] - centre[1]).max())
    return np.array([*centre, max(extent + 0.01, float(min_radius_m))])


@dataclass
class TargetMemory:
    """Where the alignment has sent the arm before, in the world frame, so a target whose grasp keeps failing is
    given up. A target handed out more than ``max_retries`` times before (within ``radius_m``, horizontally) is
    avoided; one reported unreachable (the arm found no way to its grasp) is avoided at once. Until :meth:`reset`,
    i.e. the next scene."""

    radius_m: float = 0.03
    max_retries: int = 1
    entries: list[list[Any]] = field(default_factory=list)  # [(x, y, z, r), times handed out]
    last: np.ndarray | None = None

    def _entry(self, centroid: np.ndarray) -> list[Any] | None:
        return next((e for e in self.entries if np.hypot(*(e[0][:2] - centroid[:2])) <= self.radius_m), None)

    def hand_out(self, centroid: Sequence[float]) -> int:
        """Count a target handed out; returns how often it was handed out before at this place."""
        point = np.asarray(centroid, float)
        self.last = point
        entry = self._entry(point)
        if entry is None:
            self.entries.append([point, 1])
            return 0
        entry[1] += 1
        return entry[1] - 1

    def given_up(self, times_before: int) -> bool:
        """Whether a target handed out ``times_before`` times already is to be avoided."""
        return times_before > self.max_retries

    def avoid_last(self) -> bool:
        """The last target handed out is to be avoided from now on; False when there is none."""
        if self.last is None:
            return False
        entry = self._entry(self.last)
        if entry is None:
            self.entries.append([self.last, self.max_retries + 1])
        else:
            entry[1] = max(entry[1], self.max_retries + 1)
        return True

    def avoided(self) -> list[np.ndarray]:
        """The (x, y, z, r) of every place to keep away from."""
        return [e[0] for e in self.entries if e[1] > self.max_retries]

    def reset(self) -> int:
        """Forget everything; returns how many places were remembered."""
        count = len(self.entries)
        self.entries, self.last = [], None
        return count
