"""Keep the grasps the open gripper fits down to: as they are, turned about their centre, or (chord search) a chord
of a blocked instance's mask.

`GripperFit.apply` runs on a frame's grasps, one list per crop. Every candidate of a frame is checked in one
footprint batch (`clearance.grippers_fit`), all turns of the blocked ones in a second, the chords of the instances
left without a grasp in a third (docs/grasping.md).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.chord_search import SEARCH_ANGLES_DEG, chord_candidate_arrays, edge_closing_axes
from graspseg_ros.grasping.clearance import (ClearanceDepth, GripperClearance, grippers_fit, prepare_depth,
                                             turned_grasps)
from graspseg_ros.grasping.crops import Boxes, Crop, local_mask
from graspseg_ros.grasping.placement import Grasp2D3D, GraspPlacement, suppress
from graspseg_ros.grasping.rectangles import GraspRectangle, rectangle_to_grasp

# the chord search (`chord_search.chord_candidate_arrays`): rows this far apart (image px), chords at least this long
# (px); per instance, of each closing axis of `chord_search.SEARCH_ANGLES_DEG` the best-scored SEARCH_PER_AXIS, of
# the SEARCH_EDGE_AXES axes square to the outline's longest edges (`chord_search.edge_closing_axes`)
# SEARCH_PER_EDGE_AXIS, each SEARCH_SEPARATION_PX from the others of its axis
SEARCH_SPACING_PX = 3.0
SEARCH_MIN_CHORD_PX = 3.0
SEARCH_PER_AXIS = 3
SEARCH_EDGE_AXES = 3
SEARCH_PER_EDGE_AXIS = 8
SEARCH_SEPARATION_PX = 16.0
SEARCH_MAX_NORMAL_DEG = 20.0  # both ends of a chord meet the outline within this of square (antipodal contacts)
SEARCH_ANGLES_RAD = tuple(math.radians(a) for a in SEARCH_ANGLES_DEG)

PerCrop = list[list[Grasp2D3D]]


@dataclass(frozen=True)
class GripperFit:
    """The clearance step of a detector (`apply`): the hand and check (``clearance``), the widest object
    a grasp may close on (``max_fitting_width_m``, for the turns and the chords), the chord search switch, how
    chords become 3D grasps (``placement``) and the suppression of their grasps (``nms_distance_px``, ``top_k``)."""

    clearance: GripperClearance
    max_fitting_width_m: float
    search_when_blocked: bool
    placement: GraspPlacement
    nms_distance_px: int
    top_k: int

    def apply(self, per_crop: PerCrop, crops: Sequence[Crop], depth: np.ndarray, labels: np.ndarray | None,
              intrinsics: CameraIntrinsics, boxes: Boxes | None = None) -> PerCrop:
        """Every grasp that the open gripper fits down to as it is (its open fingers and palm meet no surface on the
        way down, on the full depth image), else (instance mode) its first turned version that fits (the turns of
        `clearance.turned_grasps`: 15..90 degrees, the opening re-measured on the instance mask); the rest are
        dropped. With ``search_when_blocked``, chords for the instances of ``crops`` left without one
        (`_search_blocked`)."""
        flat = [g for gs in per_crop for g in gs]
        if not flat:
            return self._search_blocked(per_crop, crops, None, depth, labels, intrinsics, boxes)
        image = prepare_depth(depth)
        table_of = {c.instance_id: c.table for c in crops if c.instance_id >= 0}
        fits = grippers_fit(image, intrinsics, [g.rectangle for g in flat], [float(g.grasp.position[2]) for g in flat],
                            [g.width_m for g in flat], self.clearance, [table_of.get(g.instance_id) for g in flat])
        focal = intrinsics.focal_px
        masks: dict[int, tuple[np.ndarray, tuple[int, int]]] = {}
        turns: dict[int, list[tuple[GraspRectangle, float]]] = {}  # index in flat -> its turns, in order
        for k, g in enumerate(flat):
            if fits[k] or labels is None or g.instance_id < 0:
                continue
            if g.instance_id not in masks:
                masks[g.instance_id] = local_mask(labels, g.instance_id, boxes)
            mask, origin = masks[g.instance_id]
            turns[k] = turned_grasps(g.rectangle, float(g.grasp.position[2]), mask, focal, self.max_fitting_width_m,
                                     mask_origin=origin)
        tried = [(k, rect, width) for k, options in turns.items() for rect, width in options]
        turned_fits = grippers_fit(image, intrinsics, [t[1] for t in tried],
                                   [float(flat[t[0]].grasp.position[2]) for t in tried], [t[2] for t in tried],
                                   self.clearance, [table_of.get(flat[t[0]].instance_id) for t in tried]
                                   ) if tried else np.zeros(0, bool)
        first_fit: dict[int, tuple[GraspRectangle, float]] = {}
        for (k, rect, width), ok in zip(tried, turned_fits):
            if ok and k not in first_fit:
                first_fit[k] = (rect, width)
        out, k = [], 0
        for gs in per_crop:
            kept = []
            for g in gs:
                if fits[k]:
                    kept.append(g)
                elif k in first_fit:
                    rect, width_m = first_fit[k]
                    tcp_depth = float(g.grasp.position[2])
                    grasp = dataclasses.replace(rectangle_to_grasp(rect, tcp_depth, intrinsics), width=width_m)
                    kept.append(Grasp2D3D(rect, float(rect.quality), grasp, g.surface_depth_m, g.instance_id))
                k += 1
            out.append(kept)
        return self._search_blocked(out, crops, image, depth, labels, intrinsics, boxes)

    def _search_blocked(self, per_crop: PerCrop, crops: Sequence[Crop], image: ClearanceDepth | None,
                        depth: np.ndarray, labels: np.ndarray | None, intrinsics: CameraIntrinsics,
                        boxes: Boxes | None) -> PerCrop:
        """With ``search_when_blocked`` (instance mode): the instances of ``crops`` whose ``per_crop`` entry is empty
        get the best-scored chords of their masks that the gripper fits down to (`chord_search`: a closing axis
        every 15 degrees, a few chords of each near the centroid, more along the axes square to the outline's longest
        edges, spread over the object; at most ``top_k``, quality = half the chord's centroid score), one footprint
        batch for the frame (on ``image``, the depth prepared for the check; None: prepared here when needed); the
        other entries are returned as they are."""
        if not self.search_when_blocked or labels is None or len(crops) != len(per_crop):
            return per_crop
        empty = [j for j, (crop, gs) in enumerate(zip(crops, per_crop)) if not gs and crop.instance_id >= 0]
        if not empty:
            return per_crop
        place = self.placement
        focal = intrinsics.focal_px
        widest = self.max_fitting_width_m
        tried: list[tuple[int, GraspRectangle, float, float]] = []  # (crop index, rectangle, TCP depth, surface)
        for j in empty:
            crop = crops[j]
            mask, origin = local_mask(labels, crop.instance_id, boxes)
            z = depth[origin[1]:origin[1] + mask.shape[0], origin[0]:origin[0] + mask.shape[1]][mask]
            z = z[np.isfinite(z) & (z > 0)]
            if not z.size:
                continue
            # the loosest chord bound (the nearest surface); each candidate is held to its own TCP depth below
            edges = {round(math.degrees(a)) % 180 for a in edge_closing_axes(mask, SEARCH_EDGE_AXES)}
            budget = [SEARCH_PER_EDGE_AXIS if round(a) % 180 in edges else SEARCH_PER_AXIS for a in SEARCH_ANGLES_DEG]
            u, v, angle, chord, score = chord_candidate_arrays(
                mask, SEARCH_ANGLES_RAD, SEARCH_SPACING_PX, SEARCH_MIN_CHORD_PX, widest * focal / float(z.min()),
                mask_origin=origin, per_angle=budget, separation_px=SEARCH_SEPARATION_PX,
                max_normal_deg=SEARCH_MAX_NORMAL_DEG)
            surface = place.grasp_surfaces(depth, u, v, angle, chord, labels, crop.instance_id)
            tcp = place.tcp_depths(surface, crop.table, u, v, angle, chord, intrinsics)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(surface) & (chord * tcp / focal <= widest)
            for i in np.flatnonzero(ok):
                rect = GraspRectangle(float(u[i]), float(v[i]), float(angle[i]), float(chord[i]),
                                      place.jaw_size_m * focal / float(tcp[i]), 0.5 * float(score[i])).normalized()
                tried.append((j, rect, float(tcp[i]), float(surface[i])))
        if not tried:
            return per_crop
        fits = grippers_fit(prepare_depth(depth) if image is None else image, intrinsics, [t[1] for t in tried],
                            [t[2] for t in tried], [t[1].width * t[2] / focal for t in tried], self.clearance,
                            [crops[t[0]].table for t in tried])
        found: dict[int, list[Grasp2D3D]] = {}
        for (j, rect, tcp_depth, surface), ok in zip(tried, fits):
            if ok:
                grasp = rectangle_to_grasp(rect, tcp_depth, intrinsics)
                found.setdefault(j, []).append(Grasp2D3D(rect, float(rect.quality), grasp, surface,
                                                         crops[j].instance_id))
        out = list(per_crop)
        for j, grasps in found.items():
            out[j] = suppress(grasps, self.nms_distance_px, self.top_k)
        return out
