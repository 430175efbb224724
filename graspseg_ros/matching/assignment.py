"""Assign grasp candidates to object instances, and the per-object summary.

Two rules, each returning one instance id per grasp (-1 where none matched): `match_by_mask` (jaw contacts on the
instance's mask, jaws clear of the others) and `match_by_keypoint_rule` (the keypoint paper's box IoU). Pixel
convention as `graspseg_ros.camera_model`: pixel (u = column, v = row) has its centre at the continuous coordinate
(u, v); grasp rectangles are `rectangles.GraspRectangle`. `summarise_objects` builds the per-object list
(`ObjectSummary`, the content of ``ObjectGrasps``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics

from graspseg_ros.grasping.rectangles import GraspRectangle, rectangle_iou
from graspseg_ros.instances import DEFAULT_ISOLATION_PX, check_labels, instance_boxes, instance_stats

DEFAULT_IOU_THRESHOLD = 0.4
Box = tuple[int, int, int, int]


# ----------------------------------------------------------------------------------------------------------------
# Rectangle geometry (read from the rectangle's centre, angle, width, height)
# ----------------------------------------------------------------------------------------------------------------


def _rect(grasp: Any) -> GraspRectangle:
    """The `GraspRectangle` of a grasp (an object with ``.rectangle``) or the rectangle itself."""
    rect = getattr(grasp, "rectangle", grasp)
    if not isinstance(rect, GraspRectangle):
        raise ValueError(f"expected a GraspRectangle or an object with a .rectangle, got {type(grasp).__name__}")
    return rect


def jaw_contacts(grasp: Any) -> np.ndarray:
    """(2, 2) centres (u, v) of the two short sides: ``centre ± width / 2 * (cos θ, sin θ)``."""
    rect = _rect(grasp)
    half = 0.5 * rect.width * rect.axis()
    return np.stack([rect.center + half, rect.center - half])


def jaw_footprints(grasp: Any, jaw_thickness_px: float) -> list[np.ndarray]:
    """Two (4, 2) polygons: ``jaw_thickness_px`` x height rectangles just outside each short side."""
    rect = _rect(grasp)
    a = rect.axis()
    b = np.array([-a[1], a[0]]) * (0.5 * rect.height)
    polys = []
    for sign in (1.0, -1.0):
        inner = rect.center + sign * 0.5 * rect.width * a
        outer = inner + sign * jaw_thickness_px * a
        polys.append(np.array([inner + b, outer + b, outer - b, inner - b]))
    return polys


def box_rectangle(box: Box) -> GraspRectangle:
    """An axis-aligned pixel box (x, y, w, h) as an angle-0 rectangle covering [x - 0.5, x + w - 0.5] x
    [y - 0.5, y + h - 0.5]."""
    x, y, w, h = (float(t) for t in box)
    if w <= 0 or h <= 0:
        raise ValueError(f"box must have positive width and height, got {box}")
    return GraspRectangle(x + (w - 1) / 2.0, y + (h - 1) / 2.0, 0.0, w, h)


def box_iou(grasp: Any, box: Box) -> float:
    """IoU of a grasp's rotated rectangle with an axis-aligned pixel box (x, y, w, h). A box covers the pixel columns
    x .. x + w - 1 and rows y .. y + h - 1 (`box_rectangle`); its centre is (x + (w - 1) / 2, y + (h - 1) / 2)."""
    return rectangle_iou(_rect(grasp), box_rectangle(box))


def box_centre(box: Box) -> tuple[float, float]:
    """(u, v) centre of a pixel box (x, y, w, h)."""
    x, y, w, h = box
    return x + (w - 1) / 2.0, y + (h - 1) / 2.0


# ----------------------------------------------------------------------------------------------------------------
# Rules
# ----------------------------------------------------------------------------------------------------------------


def _pixel(point: np.ndarray, shape: tuple[int, int]) -> tuple[int, int] | None:
    col, row = int(round(float(point[0]))), int(round(float(point[1])))
    if 0 <= row < shape[0] and 0 <= col < shape[1]:
        return row, col
    return None


def _polygon_labels(labels: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Labels of the pixels whose centres fall in a convex polygon (clipped to the image)."""
    h, w = labels.shape
    lo = np.floor(poly.min(axis=0)).astype(int)
    hi = np.ceil(poly.max(axis=0)).astype(int)
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], w - 1), min(hi[1], h - 1)
    if c1 < c0 or r1 < r0:
        return np.zeros(0, dtype=labels.dtype)
    canvas = np.zeros((r1 - r0 + 1, c1 - c0 + 1), np.uint8)
    shift = 4  # sub-pixel vertices for fillConvexPoly
    pts = np.round((poly - [c0, r0]) * (1 << shift)).astype(np.int32)
    cv2.fillConvexPoly(canvas, pts, 1, lineType=cv2.LINE_8, shift=shift)
    return labels[r0:r1 + 1, c0:c1 + 1][canvas > 0]


class _DilatedMasks:
    """Each instance's mask dilated by a disc of radius r, computed on demand in its padded bounding box."""

    def __init__(self, labels: np.ndarray, radius_px: int, boxes: dict[int, tuple[slice, slice]] | None = None) -> None:
        self.labels = labels
        self.r = int(radius_px)
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.r + 1, 2 * self.r + 1))
        self._cache: dict[int, tuple[int, int, np.ndarray]] = {}
        self.boxes = instance_boxes(labels) if boxes is None else boxes
        self.ids = sorted(self.boxes)

    def mask(self, instance_id: int) -> tuple[int, int, np.ndarray]:
        if instance_id not in self._cache:
            rows, cols = self.boxes[instance_id]
            h, w = self.labels.shape
            r0, r1 = max(rows.start - self.r, 0), min(rows.stop + self.r, h)
            c0, c1 = max(cols.start - self.r, 0), min(cols.stop + self.r, w)
            local = (self.labels[r0:r1, c0:c1] == instance_id).astype(np.uint8)
            grown = cv2.dilate(local, self.kernel) > 0 if self.r > 0 else local > 0
            self._cache[instance_id] = (r0, c0, grown)
        return self._cache[instance_id]

    def contains(self, instance_id: int, pixel: tuple[int, int] | None) -> bool:
        if pixel is None:
            return False
        r0, c0, grown = self.mask(instance_id)
        r, c = pixel[0] - r0, pixel[1] - c0
        return 0 <= r < grown.shape[0] and 0 <= c < grown.shape[1] and bool(grown[r, c])


def _centre_candidates(labels: np.ndarray, masks: _DilatedMasks, centre: np.ndarray) -> list[int]:
    """Instances whose dilated mask holds the centre pixel: its own label first, then by distance to the mask."""
    pixel = _pixel(centre, labels.shape)
    if pixel is None:
        return []
    own = int(labels[pixel])
    others = [i for i in masks.ids if i != own and masks.contains(i, pixel)]
    if len(others) > 1:
        def distance(i: int) -> float:
            box_rows, box_cols = masks.boxes[i]
            rows, cols = np.nonzero(labels[box_rows, box_cols] == i)
            return float(np.min((rows + box_rows.start - pixel[0]) ** 2 + (cols + box_cols.start - pixel[1]) ** 2))
        others.sort(key=distance)
    return ([own] if own > 0 else []) + others


def match_by_mask(grasps: Sequence[Any], labels: np.ndarray, contact_tolerance_px: int = 6,
                  jaw_thickness_px: float = 4.0, boxes: dict[int, tuple[slice, slice]] | None = None) -> list[int]:
    """Instance id per grasp by the mask rule, -1 where no instance qualifies.

    A grasp belongs to instance i when its centre and both jaw contact points (`jaw_contacts`) lie on i's mask
    dilated by ``contact_tolerance_px`` (an opening a little wider than the object puts the contacts just off the
    mask), and both jaw footprints (`jaw_footprints`: ``jaw_thickness_px`` x height just outside a short side, where
    the finger sits when the gripper is open) are clear of every *other* instance. The centre decides between
    instances whose dilated masks overlap (its own label first, else the nearest mask).

    ``grasps``: grasp rectangles or objects with a ``.rectangle``, in the pixels of ``labels`` [H, W]. ``boxes``:
    `instances.instance_boxes` of ``labels`` when the caller has them already.
    """
    lab = check_labels(labels)
    if contact_tolerance_px < 0 or jaw_thickness_px < 0:
        raise ValueError("contact_tolerance_px and jaw_thickness_px must be >= 0")
    masks = _DilatedMasks(lab, contact_tolerance_px, boxes)
    result = []
    for grasp in grasps:
        u, v = _rect(grasp).center
        contacts = [_pixel(p, lab.shape) for p in jaw_contacts(grasp)]
        footprints = [_polygon_labels(lab, poly) for poly in jaw_footprints(grasp, jaw_thickness_px)]
        chosen = -1
        for candidate in _centre_candidates(lab, masks, np.array([u, v])):
            if not all(masks.contains(candidate, p) for p in contacts):
                continue
            if any(((f > 0) & (f != candidate)).any() for f in footprints):
                continue
            chosen = candidate
            break
        result.append(chosen)
    return result


def match_by_keypoint_rule(grasps: Sequence[Any], boxes: Mapping[int, Box],
                           iou_threshold: float = DEFAULT_IOU_THRESHOLD) -> list[int]:
    """Instance id per grasp by the keypoint paper's rule (sec. 3.5, eq. 14): among the boxes ``{id: (x, y, w, h)}``
    whose IoU with the grasp's rotated rectangle (`box_iou`) exceeds ``iou_threshold``, the one whose centre is
    closest to the grasp centre; -1 if none."""
    if not (0.0 <= iou_threshold < 1.0):
        raise ValueError(f"iou_threshold must be in [0, 1), got {iou_threshold}")
    items = [(int(i), tuple(int(t) for t in b)) for i, b in boxes.items()]
    result = []
    for grasp in grasps:
        u, v = _rect(grasp).center
        best, best_d = -1, math.inf
        for instance_id, box in items:
            if box_iou(grasp, box) <= iou_threshold:  # type: ignore[arg-type]
                continue
            cu, cv = box_centre(box)  # type: ignore[arg-type]
            d = math.hypot(u - cu, v - cv)
            if d < best_d:
                best, best_d = instance_id, d
        result.append(best)
    return result


def boxes_from_labels(labels: np.ndarray) -> dict[int, Box]:
    """{id: (x, y, w, h)} pixel bounding boxes of every instance."""
    return {i: (int(cols.start), int(rows.start), int(cols.stop - cols.start), int(rows.stop - rows.start))
            for i, (rows, cols) in instance_boxes(labels).items()}


# ----------------------------------------------------------------------------------------------------------------
# Per-object summary
# ----------------------------------------------------------------------------------------------------------------


@dataclass
class ObjectSummary:
    """One instance and its grasps.

    bbox: (x, y, w, h) px. centroid_px: mean (u, v) of the mask pixels. centroid_m: mean of the valid back-projected
    points (camera optical frame, m), NaN where the mask has no valid depth. isolated / near_depth_m: see
    `instances.instance_stats`. grasps: assigned candidates, highest quality first, with ``instance_id`` set.
    """

    instance_id: int
    bbox: Box
    centroid_px: tuple[float, float]
    centroid_m: np.ndarray
    pixel_count: int
    isolated: bool
    near_depth_m: float
    grasps: list[Any] = field(default_factory=list)


def _with_instance(grasp: Any, instance_id: int) -> Any:
    if dataclasses.is_dataclass(grasp) and hasattr(grasp, "instance_id"):
        return dataclasses.replace(grasp, instance_id=int(instance_id))
    return grasp


def summarise_objects(labels: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                      grasps: Sequence[Any] = (), assignment: Sequence[int] | None = None,
                      isolation_px: int = DEFAULT_ISOLATION_PX,
                      boxes: dict[int, tuple[slice, slice]] | None = None) -> list[ObjectSummary]:
    """Per-object summaries of every instance in ``labels`` (sorted by id), with ``grasps[k]`` attached to instance
    ``assignment[k]`` (-1 / unknown ids: dropped). Grasps are sorted by ``quality``, best first. ``boxes``:
    `instances.instance_boxes` of ``labels`` when the caller has them already."""
    lab = check_labels(labels)
    depth = np.asarray(depth_m, dtype=np.float32)
    if lab.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"labels shape {lab.shape} does not match the intrinsics "
                         f"({intrinsics.height}, {intrinsics.width})")
    if assignment is None:
        assignment = [int(getattr(g, "instance_id", -1)) for g in grasps]
    if len(assignment) != len(grasps):
        raise ValueError(f"{len(grasps)} grasps but {len(assignment)} assignments")
    stats = instance_stats(lab, depth, isolation_px, boxes=boxes)
    per_id: dict[int, list[Any]] = {i: [] for i in stats}
    for grasp, instance_id in zip(grasps, assignment):
        if int(instance_id) in per_id:
            per_id[int(instance_id)].append(_with_instance(grasp, int(instance_id)))
    summaries = []
    for i, s in stats.items():
        x, y, w, h = s.bbox
        rows, cols = np.nonzero(lab[y:y + h, x:x + w] == i)
        rows, cols = rows + y, cols + x
        z = depth[rows, cols].astype(np.float64)
        ok = np.isfinite(z) & (z > 0)
        if ok.any():  # the mean of the back-projected points ((u - cx) / fx z, (v - cy) / fy z, z)
            zk = z[ok]
            centroid_m = np.array([(((cols[ok] - intrinsics.cx) / intrinsics.fx) * zk).mean(),
                                   (((rows[ok] - intrinsics.cy) / intrinsics.fy) * zk).mean(), zk.mean()])
        else:
            centroid_m = np.full(3, np.nan)
        ordered = sorted(per_id[i], key=lambda g: -float(g.quality))
        summaries.append(ObjectSummary(i, s.bbox, (float(cols.mean()), float(rows.mean())), centroid_m,
                                       s.pixel_count, s.isolated, s.near_depth_m, ordered))
    return summaries
