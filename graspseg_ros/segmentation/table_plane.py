"""The supporting table plane, found by RANSAC among the points the net calls table, and the removal of object
labels that lie on it (our addition to Fast UOIS, after the RANSAC table-plane background removal of the SOGD paper,
../shared/seeds/sogd-object-grasp-alignment.txt).

At a working resolution below the input's the net's object masks spill over onto the table, and label upsampling
cannot take those pixels back; a point within ``margin_m`` of the plane is table, whatever the net says, unless its
own instance encloses it (``keep_enclosed``: the inner bottom of a bowl, plate or tray lies within a few millimetres
of the table, inside the object's outline; the spill lies outside it). docs/segmentation.md. numpy and OpenCV;
points are ``[N, 3]`` metres in any one frame (here the camera optical frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage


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
    """margin_m: object-labelled points closer than this to the table plane become background (0 = off), except,
    with keep_enclosed, those their own instance's off-plane pixels surround (`enclosed_by_instance`).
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
    keep_enclosed: bool = True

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


def fill_holes(region: np.ndarray) -> np.ndarray:
    """``region [H, W]`` bool with its holes filled: the pixels no 4-connected path of non-region pixels joins to
    the image border (the complement's connectivity for an 8-connected region, so a wall with diagonal steps
    still closes)."""
    padded = np.zeros((region.shape[0] + 2, region.shape[1] + 2), np.uint8)
    padded[1:-1, 1:-1] = region
    cv2.floodFill(padded, None, (0, 0), 2, flags=4)  # the outside, reached from the padding
    return padded[1:-1, 1:-1] != 2


def enclosed_by_instance(labels: np.ndarray, near: np.ndarray) -> np.ndarray:
    """``[H, W]`` bool: the pixels of ``near`` inside the outline of their own instance's other pixels, i.e. of
    ``labels [H, W]`` (0 = none) where the instance's pixels off ``near`` enclose them (`fill_holes` of that region
    on the instance's bounding box). A bowl's inner bottom is enclosed by its rim; a mask spilling onto the table
    lies outside its object's outline; an instance with no pixel off ``near`` encloses nothing."""
    labels = np.asarray(labels)
    if not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"labels must be an integer label map, got dtype {labels.dtype}")
    near = np.asarray(near, dtype=bool)
    out = np.zeros(labels.shape, bool)
    candidates = near & (labels > 0)
    if not candidates.any():
        return out
    which = np.flatnonzero(np.bincount(labels[candidates].ravel()))  # the instances with near pixels
    boxes = ndimage.find_objects(labels, max_label=int(which[-1]))
    for label in which:
        box = boxes[label - 1]
        if box is None:
            continue
        own = labels[box] == label
        near_own = own & near[box]
        rest = own & ~near_own
        if not rest.any():
            continue
        out[box] |= near_own & fill_holes(rest)
    return out


def off_table(xyz: np.ndarray, mask: np.ndarray, plane: Plane | None, margin_m: float,
              labels: np.ndarray | None = None) -> np.ndarray:
    """``mask`` without the pixels whose point of ``xyz [H, W, 3]`` lies within ``margin_m`` of ``plane`` (a copy;
    unchanged when there is no plane or the margin is 0). With ``labels [H, W]`` (the instances, > 0 where ``mask``
    is), the near pixels an instance encloses stay (`enclosed_by_instance`)."""
    out = np.array(mask, dtype=bool, copy=True)
    if plane is None or margin_m <= 0 or not out.any():
        return out
    cloud = np.asarray(xyz, dtype=np.float32)
    # the whole image in one matrix-vector product: cheaper than gathering the masked points first
    near = (plane.distance(cloud.reshape(-1, 3)) < margin_m).reshape(out.shape)  # NaN points compare False: kept
    near &= out
    if labels is not None:
        if np.shape(labels) != out.shape:
            raise ValueError(f"labels {np.shape(labels)} and mask {out.shape} must have the same [H, W] shape")
        near &= ~enclosed_by_instance(labels, near)
    out &= ~near
    return out
