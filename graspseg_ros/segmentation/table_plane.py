"""The supporting table plane, found by RANSAC among the points the net calls table, and the removal of object
labels that lie on it (our addition to Fast UOIS, after the RANSAC table-plane background removal of the SOGD paper,
../shared/seeds/sogd-object-grasp-alignment.txt).

At a working resolution below the input's the net's object masks spill over onto the table, and label upsampling
cannot take those pixels back; a point within ``margin_m`` of the plane is table, whatever the net says
(docs/segmentation.md). Pure numpy; points are ``[N, 3]`` metres in any one frame (here the camera optical frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . p + offset = 0`` (``normal`` a unit vector); ``inliers``: how many of the fitted points
    lay within the RANSAC threshold."""

    normal: np.ndarray
    offset: float
    inliers: int = 0

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance (m) of ``points [..., 3]`` to the plane (NaN for NaN points)."""
        return np.abs(np.asarray(points, dtype=np.float32) @ self.normal.astype(np.float32) + np.float32(self.offset))


@dataclass(frozen=True)
class TablePlaneConfig:
    """margin_m: object-labelled points closer than this to the table plane become background (0 = off).
    inlier_m: RANSAC inlier threshold. iterations: RANSAC hypotheses. max_points: the fit uses at most this many table
    points (a fixed-seed sample). min_points / min_inlier_fraction: fewer table points, or a best plane holding fewer
    of them, give no plane (and no removal). seed: of the sample and the hypotheses (the result is deterministic)."""

    margin_m: float = 0.005
    inlier_m: float = 0.004
    iterations: int = 64
    max_points: int = 2000
    min_points: int = 200
    min_inlier_fraction: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("margin_m", "inlier_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0 m, got {value!r}")
        if self.inlier_m == 0:
            raise ValueError("inlier_m must be > 0 m")
        for name in ("iterations", "max_points", "min_points"):
            value = getattr(self, name)
            if int(value) != value or value < (3 if name != "iterations" else 1):
                raise ValueError(f"{name} must be an int >= {3 if name != 'iterations' else 1}, got {value!r}")
        if not 0.0 <= self.min_inlier_fraction <= 1.0:
            raise ValueError(f"min_inlier_fraction must be in [0, 1], got {self.min_inlier_fraction!r}")


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2] / np.linalg.norm(vt[2])
    return normal, float(-normal @ centre)


def fit_table_plane(points: np.ndarray, config: TablePlaneConfig = TablePlaneConfig(),
                    mask: np.ndarray | None = None) -> Plane | None:
    """RANSAC plane through ``points [N, 3]`` (non-finite rows ignored), refined by least squares on its inliers.
    With ``mask``, ``points`` is an organised cloud ``[H, W, 3]`` and only the pixels of ``mask [H, W]`` count (they
    are sampled before they are gathered, so a large cloud costs little).

    The fit uses a fixed-seed sample of at most ``config.max_points`` points. None when fewer than
    ``config.min_points`` finite points are there or the best plane holds fewer than ``min_inlier_fraction`` of the
    sample (no dominant plane: better no removal than a wrong one)."""
    rng = np.random.default_rng(config.seed)
    flat = np.asarray(points).reshape(-1, 3)
    index = np.flatnonzero(mask) if mask is not None else np.arange(len(flat))
    if mask is not None and np.asarray(mask).size != len(flat):
        raise ValueError(f"mask has {np.asarray(mask).size} pixels, the cloud {len(flat)} points")
    if len(index) < config.min_points:
        return None
    if len(index) > config.max_points:
        index = rng.choice(index, config.max_points, replace=False)
    pts = flat[index].astype(np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < min(config.min_points, config.max_points):
        return None
    triples = pts[rng.integers(0, len(pts), size=(config.iterations, 3))]  # [I, 3 points, 3]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-12
    if not usable.any():
        return None
    normals = normals[usable] / lengths[usable, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[usable, 0])
    sample = pts.astype(np.float32)
    counts = (np.abs(sample @ normals.T.astype(np.float32) + offsets.astype(np.float32)) < config.inlier_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = pts[np.abs(pts @ normals[best] + offsets[best]) < config.inlier_m]
    if len(inliers) < max(3, config.min_inlier_fraction * len(pts)):
        return None
    normal, offset = _least_squares_plane(inliers)
    count = int((np.abs(pts @ normal + offset) < config.inlier_m).sum())
    return Plane(normal, offset, count)


def off_table(xyz: np.ndarray, mask: np.ndarray, plane: Plane | None, margin_m: float) -> np.ndarray:
    """``mask`` without the pixels whose point of ``xyz [H, W, 3]`` lies within ``margin_m`` of ``plane`` (a copy;
    unchanged when there is no plane or the margin is 0)."""
    out = np.array(mask, dtype=bool, copy=True)
    if plane is None or margin_m <= 0 or not out.any():
        return out
    cloud = np.asarray(xyz, dtype=np.float32)
    # the whole image in one matrix-vector product: cheaper than gathering the masked points first
    near = (plane.distance(cloud.reshape(-1, 3)) < margin_m).reshape(out.shape)  # NaN points compare False: kept
    out &= ~near
    return out
