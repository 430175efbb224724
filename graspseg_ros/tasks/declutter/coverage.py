"""Which parts of the table no view has shown yet, and where to look from to see them.

The camera's footprint is the box its image covers on the table, as offsets (m) from the camera's world (x, y); every
view of an attempt keeps the observation pose's height and orientation, so one footprint holds for all of them. The
coverage views are the regular grid of footprints, shrunk by ``fill`` (image borders show objects cut off), that
covers the table with the fewest; those that show the most table no view has shown yet go first.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics, transform_points
from graspseg_ros.tasks.declutter.rules import WorldBox

COVERAGE_CELL_M = 0.02  # the table is checked on a grid this fine
MIN_NEW_FRACTION = 0.05  # a view must show at least this fraction of its (filled) footprint anew


def _pair(values: np.ndarray) -> tuple[float, float]:
    return float(values[0]), float(values[1])


@dataclass(frozen=True)
class Footprint:
    """The table area a view shows: world (x, y) offsets (m) from the camera's position, lower and upper corner."""

    lower: tuple[float, float]
    upper: tuple[float, float]

    def scaled(self, fill: float) -> "Footprint":
        """Shrunk (``fill`` < 1) about its own centre."""
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0 * float(fill)
        return Footprint(_pair(mid - half), _pair(mid + half))

    @property
    def area(self) -> float:
        return float(np.prod(np.asarray(self.upper) - np.asarray(self.lower)))


def camera_footprint(camera_pose: tuple[np.ndarray, np.ndarray], intrinsics: CameraIntrinsics,
                     plane_z: float) -> Footprint | None:
    """The footprint on the plane z = ``plane_z`` of a camera at ``camera_pose`` (world position, quaternion xyzw;
    optical frame): the bounding box of where the image's corner rays meet the plane. None when a corner's ray does
    not reach the plane in front of the camera (the camera looks at or above the horizon)."""
    w, h = float(intrinsics.width), float(intrinsics.height)
    corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    rays = np.column_stack([(corners[:, 0] - intrinsics.cx) / intrinsics.fx,
                            (corners[:, 1] - intrinsics.cy) / intrinsics.fy, np.ones(4)])
    position, quaternion = (np.asarray(a, float) for a in camera_pose)
    if not (np.isfinite(position).all() and np.isfinite(rays).all()):
        return None
    directions = transform_points(rays, np.zeros(3), quaternion)
    down = directions[:, 2]
    if np.any(down >= -1e-6):
        return None
    scale = (float(plane_z) - position[2]) / down
    if np.any(scale <= 0):
        return None
    offsets = directions[:, :2] * scale[:, None]
    return Footprint(_pair(offsets.min(axis=0)), _pair(offsets.max(axis=0)))


def _table_cells(region: WorldBox, cell_m: float) -> np.ndarray:
    nx = max(1, int(math.ceil((region.upper[0] - region.lower[0]) / cell_m)))
    ny = max(1, int(math.ceil((region.upper[1] - region.lower[1]) / cell_m)))
    xs = np.linspace(region.lower[0], region.upper[0], nx + 1)
    ys = np.linspace(region.lower[1], region.upper[1], ny + 1)
    gx, gy = np.meshgrid((xs[:-1] + xs[1:]) / 2.0, (ys[:-1] + ys[1:]) / 2.0, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()])


def _inside(cells: np.ndarray, centres: np.ndarray, footprint: Footprint) -> np.ndarray:
    """[len(centres), len(cells)] bool: cell inside the footprint of a camera at each centre."""
    dx = cells[None, :, 0] - centres[:, None, 0]
    dy = cells[None, :, 1] - centres[:, None, 1]
    return ((dx >= footprint.lower[0]) & (dx <= footprint.upper[0])
            & (dy >= footprint.lower[1]) & (dy <= footprint.upper[1]))


def _tiles(region: WorldBox, shown: Footprint) -> np.ndarray:
    """Camera (x, y) of the fewest views of ``shown`` footprints in a regular grid that together show all of
    ``region``, the outer ones flush with its edges (one view centred where the footprint is the wider)."""
    lo, hi = np.asarray(shown.lower), np.asarray(shown.upper)
    size, mid = hi - lo, (lo + hi) / 2.0
    r_lo, r_hi = np.asarray(region.lower[:2], float), np.asarray(region.upper[:2], float)
    axes = []
    for k in range(2):
        extent = r_hi[k] - r_lo[k]
        n = max(1, int(math.ceil(extent / size[k] - 1e-9)))
        axes.append(np.array([(r_lo[k] + r_hi[k]) / 2.0]) if n == 1 else
                    np.linspace(r_lo[k] + size[k] / 2.0, r_hi[k] - size[k] / 2.0, n))
    gx, gy = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()]) - mid


def coverage_view_targets(looked_at: Sequence[Sequence[float]], footprint: Footprint, region: WorldBox,
                          limit: int, fill: float = 0.8, cell_m: float = COVERAGE_CELL_M) -> list[tuple[float, float]]:
    """Up to ``limit`` camera (x, y) (world, m) that show the parts of ``region`` no camera at ``looked_at`` showed:
    of the regular grid of views that shows all of it (``_tiles``), those that show the most of what is not shown
    yet, first; each shows at least `MIN_NEW_FRACTION` of its footprint anew. ``fill`` shrinks the footprint (the
    border of an image shows objects cut off)."""
    if limit <= 0:
        return []
    shown = footprint.scaled(fill)
    if shown.area <= 0:
        return []
    cells = _table_cells(region, cell_m)
    seen = np.array([p[:2] for p in looked_at if np.isfinite(np.asarray(p[:2], float)).all()], float).reshape(-1, 2)
    uncovered = ~_inside(cells, seen, shown).any(axis=0) if len(seen) else np.ones(len(cells), bool)
    tiles = _tiles(region, shown)
    inside = _inside(cells, tiles, shown)
    min_cells = MIN_NEW_FRACTION * shown.area / cell_m ** 2
    targets: list[tuple[float, float]] = []
    while len(targets) < limit:
        gains = (inside & uncovered[None, :]).sum(axis=1)
        best = int(np.argmax(gains))
        if gains[best] < min_cells:
            break
        targets.append((float(tiles[best, 0]), float(tiles[best, 1])))
        uncovered &= ~inside[best]
    return targets
