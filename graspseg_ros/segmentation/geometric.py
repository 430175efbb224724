"""The ``geometric`` segmentation method: objects are whatever stands on the table plane (no learning).

`GeometricSegmenter.segment(xyz)` takes an organised cloud ``[H, W, 3]`` (metres, camera optical frame, NaN invalid)
and runs:

1. the table plane: `table_plane.fit_table_plane` (RANSAC, then least squares on the inliers) on a fixed-seed
   sample of a regular subsample of all valid points, so the plane holding the most points wins; its normal is turned
   toward the camera, and every point gets its height above the plane;
2. object pixels: height above ``height_threshold_m`` and below ``max_height_m``;
3. depth edges: for every pair of 8-neighbouring object pixels whose points lie farther apart in 3D than
   ``edge_threshold_ratio`` times their depth (x sqrt 2 for diagonal pairs), the farther pixel of the pair is set
   aside, so objects that touch in the image but lie at different depths come apart;
4. 8-connected components (OpenCV) of the object pixels left; each pixel set aside joins the component of its
   nearest 8-neighbour in 3D that it is not cut from (none: it stays 0);
5. components smaller than ``min_cluster_fraction`` of the image are dropped, the rest numbered 1..K in raster order.

Semantics: 2 object (labelled), 1 table (within ``plane_inlier_m`` of the plane), 0 background. No plane (too few
valid points, or none holding ``plane_min_inlier_fraction`` of them): no objects, silently; the caller decides
whether to log. What it cannot do: anything lower than ``height_threshold_m`` is table, so a bowl's or a plate's inner
bottom a few millimetres above the table is not part of the object (the rim is one instance with a hole), and
objects that touch where their surfaces meet in 3D (a short box against a taller one's face: a crease, no depth
jump) or stand stacked are one instance. docs/segmentation.md.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from graspseg_ros.camera_model import check_cloud
from graspseg_ros.segmentation.model import OBJECT, TABLE
from graspseg_ros.segmentation.postprocess import relabel_sequential, remove_small
from graspseg_ros.segmentation.segmenter import SegmentationResult
from graspseg_ros.segmentation.table_plane import Plane, TablePlaneConfig, fit_table_plane
from graspseg_ros.settings import setting

PLANE_SAMPLE_POINTS = 20000  # the plane fit's subsample of the valid cloud (before its own 2000-point sample)
# every pair of 8-neighbours once: right, down, down-right, down-left (dy, dx)
LINKS = ((0, 1), (1, 0), (1, 1), (1, -1))


@dataclass(frozen=True)
class GeometricConfig:
    height_threshold_m: float = setting(0.008, "points higher than this above the table plane are object points")
    max_height_m: float = setting(0.4, "points higher than this above the table plane are not objects (an arm, "
                                       "a shelf)")
    edge_threshold_ratio: float = setting(0.01, "neighbouring object points farther apart in 3D than this times "
                                                "their depth are cut apart (0.01: 1 cm at 1 m; 0: no cuts)")
    min_cluster_fraction: float = setting(500.0 / (640 * 480), "clusters smaller than this share of the image "
                                                               "are dropped (500 px at 640x480)")
    plane_inlier_m: float = setting(0.004, "RANSAC inlier threshold of the table plane; points this close to it "
                                           "are table in the semantics")
    plane_ransac_iterations: int = setting(128, "RANSAC hypotheses of the table plane (over all valid points)")
    plane_min_inlier_fraction: float = setting(0.3, "no plane (and no objects) unless the best plane holds this "
                                                    "share of the sampled valid points")

    def __post_init__(self) -> None:
        for name in ("height_threshold_m", "max_height_m", "plane_inlier_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0 m, got {value!r}")
        if self.max_height_m <= self.height_threshold_m:
            raise ValueError(f"max_height_m ({self.max_height_m}) must exceed height_threshold_m "
                             f"({self.height_threshold_m})")
        if not (math.isfinite(self.edge_threshold_ratio) and self.edge_threshold_ratio >= 0):
            raise ValueError(f"edge_threshold_ratio must be >= 0, got {self.edge_threshold_ratio!r}")
        if not 0.0 <= self.min_cluster_fraction < 1.0:
            raise ValueError(f"min_cluster_fraction must be in [0, 1), got {self.min_cluster_fraction!r}")
        if self.plane_ransac_iterations < 1:
            raise ValueError(f"plane_ransac_iterations must be >= 1, got {self.plane_ransac_iterations!r}")
        if not 0.0 <= self.plane_min_inlier_fraction <= 1.0:
            raise ValueError(f"plane_min_inlier_fraction must be in [0, 1], got {self.plane_min_inlier_fraction!r}")


def _pair(a: np.ndarray, dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
    """Views of ``a [H, W, ...]``: the first and second pixel of every link (dy >= 0, dx in -1..1)."""
    h, w = a.shape[:2]
    if dx >= 0:
        return a[:h - dy, :w - dx], a[dy:, dx:]
    return a[:h - dy, -dx:], a[dy:, :w + dx]


def cut_far_ends(xyz: np.ndarray, mask: np.ndarray, ratio: float) -> np.ndarray:
    """``[H, W]`` bool: the pixels of ``mask`` that are the farther end (larger z) of a cut link, a pair of
    8-neighbouring ``mask`` pixels whose points lie farther apart than ``ratio`` times the nearer one's depth
    (diagonal pairs: x sqrt 2). With those pixels left out, no 8-connected path of ``mask`` crosses a cut link."""
    removed = np.zeros(mask.shape, bool)
    if ratio <= 0 or not mask.any():
        return removed
    x, y = (np.ascontiguousarray(xyz[..., k]) for k in range(2))
    z = np.where(mask, xyz[..., 2], np.float32(np.nan))  # off the mask NaN: its links compare False below
    limit = z * np.float32(ratio)
    limit *= limit  # squared allowed distance at each pixel's depth
    for dy, dx in LINKS:
        (xa, xb), (ya, yb), (za, zb), (la, lb) = (_pair(a, dy, dx) for a in (x, y, z, limit))
        if xa.size == 0:  # a crop one pixel wide or high
            continue
        squared = np.subtract(xa, xb)
        squared *= squared
        term = np.subtract(ya, yb)
        term *= term
        squared += term
        np.subtract(za, zb, out=term)
        term *= term
        squared += term
        allowed = np.minimum(la, lb, out=term)
        if dy and dx:
            allowed *= 2.0
        found = cv2.findNonZero(np.greater(squared, allowed).view(np.uint8))  # (col, row) of the first pixels
        if found is None:
            continue
        found = found.reshape(-1, 2)
        rows_a, cols_a = found[:, 1], found[:, 0] + max(-dx, 0)
        rows_b, cols_b = rows_a + dy, cols_a + dx
        a_farther = z[rows_a, cols_a] > z[rows_b, cols_b]
        removed[rows_a[a_farther], cols_a[a_farther]] = True
        removed[rows_b[~a_farther], cols_b[~a_farther]] = True
    return removed


def join_set_aside(components: np.ndarray, aside: np.ndarray, xyz: np.ndarray, ratio: float) -> None:
    """Give each ``aside`` pixel (label 0 in ``components``) the label of its nearest 8-neighbour in 3D that has a
    label and is not cut from it (the rule of `cut_far_ends`); in place. One pass: a pixel whose neighbours are all
    set aside or cut stays 0."""
    rows, cols = np.nonzero(aside)
    if rows.size == 0:
        return
    h, w = components.shape
    z = xyz[..., 2]
    own = xyz[rows, cols]
    own_limit = np.square(np.float32(ratio) * z[rows, cols])
    best = np.full(rows.size, np.inf, np.float32)
    label = np.zeros(rows.size, components.dtype)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            r, c = rows + dy, cols + dx
            inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            r, c = r.clip(0, h - 1), c.clip(0, w - 1)
            theirs = components[r, c]
            d2 = np.square(xyz[r, c] - own).sum(axis=1)
            allowed = np.minimum(own_limit, np.square(np.float32(ratio) * z[r, c])) * (2.0 if dy and dx else 1.0)
            ok = inside & (theirs > 0) & (d2 <= allowed) & (d2 < best)
            best[ok] = d2[ok]
            label[ok] = theirs[ok]
    components[rows, cols] = label


def _empty(shape: tuple[int, int], t0: float, t1: float) -> SegmentationResult:
    total = (time.perf_counter() - t0) * 1e3
    timings = {"preprocess": (t1 - t0) * 1e3, "network": 0.0, "clustering": 0.0, "postprocess": 0.0, "total": total}
    return SegmentationResult(np.zeros(shape, np.uint16), np.zeros(shape, np.uint8), timings, 0,
                              {"plane_inliers": 0, "num_components": 0})


class GeometricSegmenter:
    """Segmentation by the table plane, heights and depth edges (module docstring); ``config``: a `GeometricConfig`.
    `fit_plane` exposes step 1; ``last_plane`` is the plane of the last `segment` (None: no plane). A result's info
    holds 'plane_inliers' (of the plane fit's sample) and 'num_components' (before the size filter)."""

    def __init__(self, config: GeometricConfig = GeometricConfig()) -> None:
        if not isinstance(config, GeometricConfig):
            raise ValueError(f"config must be a GeometricConfig, got {type(config).__name__}")
        self.config = config
        self.plane_config = TablePlaneConfig(inlier_m=config.plane_inlier_m,
                                             iterations=config.plane_ransac_iterations,
                                             min_inlier_fraction=config.plane_min_inlier_fraction)
        self.last_plane: Plane | None = None

    def fit_plane(self, xyz: np.ndarray) -> Plane | None:
        """The dominant plane of the valid points of ``xyz [H, W, 3]``, its normal toward the camera (the optical
        frame's origin is on its positive side); None when there is none."""
        xyz = check_cloud(xyz)
        step = max(1, int(math.sqrt(xyz.shape[0] * xyz.shape[1] / PLANE_SAMPLE_POINTS)))
        sample = xyz[::step, ::step]
        plane = fit_table_plane(sample, self.plane_config, mask=np.isfinite(sample).all(axis=2))
        if plane is None or plane.offset >= 0:
            return plane
        return Plane(-plane.normal, -plane.offset, plane.inliers)

    def segment(self, xyz: np.ndarray) -> SegmentationResult:
        """Segment one organised cloud ``[H, W, 3]`` (metres, camera optical frame, NaN invalid)."""
        t0 = time.perf_counter()
        cfg = self.config
        xyz = check_cloud(xyz)
        shape = xyz.shape[:2]
        plane = self.last_plane = self.fit_plane(xyz)
        if plane is None:
            return _empty(shape, t0, time.perf_counter())
        height = (xyz.reshape(-1, 3) @ plane.normal.astype(np.float32) + np.float32(plane.offset)).reshape(shape)
        objects = (height > cfg.height_threshold_m) & (height < cfg.max_height_m)  # NaN: neither
        t1 = time.perf_counter()
        labels = np.zeros(shape, np.uint16)
        rows, cols = np.flatnonzero(objects.any(axis=1)), np.flatnonzero(objects.any(axis=0))
        count = 0
        t2 = t1
        if rows.size:
            box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))  # every link lies inside it
            crop, mask = xyz[box], objects[box]
            aside = cut_far_ends(crop, mask, cfg.edge_threshold_ratio)
            count, components = cv2.connectedComponents((mask & ~aside).view(np.uint8), connectivity=8,
                                                        ltype=cv2.CV_32S)
            join_set_aside(components, aside, crop, cfg.edge_threshold_ratio)
            t2 = time.perf_counter()
            min_pixels = int(round(cfg.min_cluster_fraction * shape[0] * shape[1]))
            labels[box] = relabel_sequential(remove_small(components, min_pixels))
            count -= 1
        num = int(labels.max()) if labels.size else 0
        semantic = np.zeros(shape, np.uint8)
        semantic[np.abs(height) < cfg.plane_inlier_m] = TABLE
        semantic[labels > 0] = OBJECT
        t3 = time.perf_counter()
        timings = {"preprocess": (t1 - t0) * 1e3, "network": 0.0, "clustering": (t2 - t1) * 1e3,
                   "postprocess": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
        return SegmentationResult(labels, semantic, timings, num,
                                  {"plane_inliers": int(plane.inliers), "num_components": int(count)})

    @property
    def summary(self) -> str:
        return "table plane, heights and depth edges; no network"

    def segment_frame(self, frame: Any) -> SegmentationResult:
        """Segment a `graspseg_ros.perception.frame.Frame` (its depth back-projected with its intrinsics)."""
        return self.segment(frame.cloud())
