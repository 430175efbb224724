"""Where the camera looks from within one attempt: the observation pose, the extra views, then object views.

A view is ``0`` (the observation pose), ``i`` >= 1 (extra view i: the observation camera shifted by its (dx, dy) in
the world, same height and orientation) or a world ``(x, y)`` (an object view: straight above that point at the
observation pose's height). When the views so far show no grasp, up to ``object_views`` views are added above the
objects they showed without one (`rules.object_view_targets`), then up to ``coverage_views`` above the parts of the
table no view showed (`coverage.coverage_view_targets`), each where the arm cannot reach it pulled back towards the
base (`rules.pulled_back`). The view that showed the last attempt's grasp may go first: late in an
episode the objects left lie away from the observation pose's view, and looking there first saves the moves.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence, Union

import numpy as np

from graspseg_ros.camera_model import transform_points
from graspseg_ros.tasks.declutter.coverage import Footprint, coverage_view_targets
from graspseg_ros.tasks.declutter.io import CameraPose, Observation
from graspseg_ros.tasks.declutter.rules import WorldBox, object_view_targets, pulled_back

View = Union[int, tuple[float, float]]


def view_name(view: View) -> str:
    if isinstance(view, tuple):
        return f"above ({view[0]:+.2f}, {view[1]:+.2f}) m"
    return "the observation pose" if view == 0 else f"view {view}"


def extra_view_pose(home: CameraPose, offset: tuple[float, float]) -> CameraPose:
    """The camera pose of an extra view: the observation camera ``home`` shifted by ``offset`` (dx, dy) in the
    world."""
    position, quaternion = home
    return position + np.array([offset[0], offset[1], 0.0]), quaternion


def object_view_poses(home: CameraPose, xy: tuple[float, float],
                      pullbacks_m: Sequence[float]) -> list[tuple[CameraPose, str]]:
    """The camera poses to try in turn for the object view above ``xy``, with what each is (for the log): straight
    above, then pulled back towards the base by each of ``pullbacks_m``."""
    position, quaternion = home
    out = []
    for k, (x, y) in enumerate(pulled_back(xy, [float(d) for d in pullbacks_m])):
        what = f"the view above ({xy[0]:+.2f}, {xy[1]:+.2f}) m" + (
            f", {math.hypot(xy[0] - x, xy[1] - y):.2f} m back towards the base" if k else "")
        out.append(((np.array([x, y, position[2]]), quaternion), what))
    return out


def seen_from(observation: Observation,
              pose: CameraPose | None) -> tuple[tuple[float, float] | None, list[tuple[float, float]]]:
    """The world (x, y) of the camera of ``observation`` and of the objects it showed without grasps (from their
    centroids); (None, []) when the capture's camera ``pose`` is not known."""
    if pose is None:
        return None, []
    centroids = [o.centroid_m for o in observation.objects if not len(o.grasps)]
    world = transform_points(np.array(centroids, float).reshape(-1, 3), *pose)
    return (float(pose[0][0]), float(pose[0][1])), [(float(x), float(y)) for x, y, _ in world]


def on_the_table(observation: Observation, pose: CameraPose | None, table: WorldBox) -> tuple[Observation, int]:
    """``observation`` without what lies outside the table region (world): objects whose centroid does (a view near
    the table's edge shows the robot's own links, the floor), and grasps that do; the selected grasp is the best one
    left. Returns it and how many grasps were left out. Unchanged when the camera ``pose`` is not known."""
    if pose is None:
        return observation, 0

    def inside(point: Sequence[float]) -> bool:
        p = np.asarray(point, float)
        return not np.isfinite(p).all() or bool(table.contains(transform_points(p[None, :], *pose))[0])

    kept, dropped = [], 0
    for o in observation.objects:
        grasps = tuple(g for g in o.grasps if inside(g.position_m)) if inside(o.centroid_m) else None
        dropped += len(o.grasps) - (0 if grasps is None else len(grasps))
        if grasps is not None:
            kept.append(replace(o, grasps=grasps))
    if len(kept) == len(observation.objects) and not dropped:
        return observation, 0
    selected = observation.selected
    if selected is not None and not (inside(selected.position_m) and any(
            o.instance_id == selected.instance_id for o in kept)):
        selected = max((g for o in kept for g in o.grasps), key=lambda g: g.quality, default=None)
    return replace(observation, objects=tuple(kept), selected=selected), dropped


class ViewSequence:
    """The views of one attempt in the order to look from them (module docstring). Iterate it; after a view that
    showed no grasp, tell it what that view saw (`showed_no_grasp`) so that object views can follow the fixed
    ones. ``object_views_allowed`` False (no observation camera pose, or view alignment): the fixed views only.
    ``first``: a view to look from before the others (where the last grasp was found)."""

    def __init__(self, extra_views: int, object_views: int, spacing_m: float, table: WorldBox,
                 object_views_allowed: bool, first: View | None = None, coverage_views: int = 0,
                 footprint: Footprint | None = None) -> None:
        self.views: list[View] = list(range(extra_views + 1))
        if first is not None and first != 0:  # the view that showed the last grasp goes first (an object view too)
            self.views = [first] + [v for v in self.views if v != first]
        self.object_views, self.spacing_m, self.table = int(object_views), float(spacing_m), table
        self.coverage_views, self.footprint = (int(coverage_views), footprint) if footprint else (0, None)
        self.allowed = object_views_allowed
        self.unresolved: list[tuple[float, float]] = []  # world (x, y) of objects seen without a grasp to try
        self.looked_at: list[tuple[float, float]] = []  # world (x, y) of the camera at each view
        self.added_object_views = self.added_coverage_views = 0
        self.k = 0  # views handed out

    def __iter__(self) -> "ViewSequence":
        return self

    def __next__(self) -> View:
        if self.k >= len(self.views):
            raise StopIteration
        self.k += 1
        return self.views[self.k - 1]

    @property
    def index(self) -> int:
        """0-based number of the view handed out last."""
        return self.k - 1

    def showed_no_grasp(self, camera_xy: tuple[float, float] | None, objects_xy: list[tuple[float, float]]) -> None:
        """The last view showed no grasp: the camera was at ``camera_xy`` (world; None unknown) and saw the objects
        at ``objects_xy`` without one. Once the views so far are used up, object views above those objects follow,
        then coverage views of the table no view showed."""
        if camera_xy is not None:
            self.looked_at.append(camera_xy)
        self.unresolved.extend(objects_xy)
        self._extend()

    def unreachable(self) -> None:
        """The last view could not be looked from (the camera could not be moved there)."""
        self._extend()

    def _extend(self) -> None:
        if self.k < len(self.views) or not self.allowed:
            return
        objects = object_view_targets(self.unresolved, self.looked_at, self.spacing_m,
                                      self.object_views - self.added_object_views, self.table)
        if objects:
            self.added_object_views += len(objects)
            self.views.extend(objects)
            return
        if self.footprint is not None:
            # a view looked from where it was planned, or pulled back, or not at all: its target is not planned again
            planned = [v for v in self.views if isinstance(v, tuple)]
            tiles = coverage_view_targets(self.looked_at + planned, self.footprint, self.table,
                                          self.coverage_views - self.added_coverage_views)
            self.added_coverage_views += len(tiles)
            self.views.extend(tiles)
