"""Grasp candidate sampling and refinement (MCIGP section IV-B2): the jaw-side depth filter (eq. 10), the
shallowest candidate (eq. 11) and the optimal grasp refinement of the opening."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

import numpy as np

from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.mcigp.checks import as_depth, as_mask, finite_point, valid_depth

DEFAULT_DEPTH_THRESHOLD_M = 0.009  # Td of eq. 10
CENTRE_PATCH_PX = 5


def centre_depth(depth: np.ndarray, u: float, v: float, patch_px: int = CENTRE_PATCH_PX) -> float:
    """Median (m) of the valid depth in the ``patch_px`` x ``patch_px`` patch around pixel (u, v) (clipped to the
    image); NaN when it holds no valid pixel."""
    d = as_depth(depth)
    u, v = finite_point(u, v)
    if int(patch_px) != patch_px or patch_px < 1:
        raise ValueError(f"patch_px must be a positive integer, got {patch_px}")
    r = int(patch_px) // 2
    iu, iv = int(round(u)), int(round(v))
    patch = d[max(iv - r, 0):max(iv + r + 1, 0), max(iu - r, 0):max(iu + r + 1, 0)]
    values = patch[valid_depth(patch)]
    return float(np.median(values)) if values.size else math.nan


def _segment_pixels(a: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the pixels sampled every ~0.5 px along segment a-b that lie inside the image."""
    n = max(int(math.ceil(2.0 * float(np.linalg.norm(b - a)))) + 1, 2)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.rint(a[None, :] + t * (b - a)[None, :]).astype(np.int64)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < shape[1]) & (pts[:, 1] >= 0) & (pts[:, 1] < shape[0])
    return pts[inside, 1], pts[inside, 0]


def jaw_side_depth_ok(depth: np.ndarray, rect: GraspRectangle, threshold_m: float = DEFAULT_DEPTH_THRESHOLD_M,
                      two_sided: bool = False) -> bool:
    """Eq. 10: whether the jaws can go down. The pixels along the rectangle's two short sides (the jaw lines,
    corners 0-3 and 1-2) are compared with the centre depth (:func:`centre_depth`): the candidate is rejected when a
    valid jaw pixel is nearer the camera than the centre by more than ``threshold_m`` (m; a taller neighbour or a
    higher part under a jaw) and, with ``two_sided``, also when one is farther by more than that (the paper's
    |d(p) - d(c)| <= Td).

    One-sided is the default because the candidates reach this filter with their full predicted width: their jaw
    lines lie at or just beyond the object's edge, where the table (far below) shows through, and the two-sided test
    would reject nearly every good grasp; the paper applies the test to grasps whose width its refinement has fitted
    to the object. Invalid jaw pixels and those outside the image are ignored; an invalid centre depth rejects.
    """
    d = as_depth(depth)
    if not (math.isfinite(threshold_m) and threshold_m >= 0):
        raise ValueError(f"threshold_m must be a finite depth difference >= 0 m, got {threshold_m}")
    dc = centre_depth(d, rect.u, rect.v)
    if not math.isfinite(dc):
        return False
    corners = rect.corners()
    for a, b in ((corners[0], corners[3]), (corners[1], corners[2])):
        rows, cols = _segment_pixels(a, b, d.shape)
        values = d[rows, cols]
        values = values[valid_depth(values)]
        if np.any(values < dc - threshold_m):
            return False
        if two_sided and np.any(values > dc + threshold_m):
            return False
    return True


def shallowest(rects: Sequence[GraspRectangle], depth: np.ndarray) -> int:
    """Eq. 11: index of the rectangle whose centre depth (:func:`centre_depth`, 5 x 5 median) is smallest (nearest
    the camera, the top of the pile); -1 for an empty list or when no centre has valid depth. Ties: the first."""
    d = as_depth(depth)
    if len(rects) == 0:
        return -1
    values = np.array([centre_depth(d, r.u, r.v) for r in rects])
    if not np.isfinite(values).any():
        return -1
    return int(np.argmin(np.where(np.isfinite(values), values, np.inf)))


def refine_width(rect: GraspRectangle, mask: np.ndarray, margin_px: float) -> GraspRectangle:
    """Optimal grasp refinement: the mask pixels whose centres lie inside the rectangle (the minimum rectangle where
    the grasp meets the mask) span [s_min, s_max] along the closing axis; the grasp is re-centred on that span (moved
    along the axis only) and its width set to the span's pixel extent (s_max - s_min + 1 px) plus 2 * ``margin_px``
    (the paper's allowance for hand-eye calibration error). Angle, height and quality are kept. Returned unchanged
    when no mask pixel lies inside the rectangle. The extent is measured inside the rectangle, so an object wider
    than the grasp gives its width plus the margins."""
    m = as_mask(mask)
    if not (math.isfinite(margin_px) and margin_px >= 0):
        raise ValueError(f"margin_px must be >= 0 px, got {margin_px}")
    corners = rect.corners()
    x0, y0 = np.floor(corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int)
    h, w = m.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x0 > x1 or y0 > y1:
        return rect
    vs, us = np.nonzero(m[y0:y1 + 1, x0:x1 + 1])
    pts = np.stack([us + x0, vs + y0], axis=1).astype(np.float64)
    half_h = max(rect.height / 2.0, 0.5)
    rel = pts - rect.center
    along = rel @ rect.axis()
    across = rel @ np.array([-math.sin(rect.angle), math.cos(rect.angle)])
    inside = (np.abs(along) <= rect.width / 2.0 + 1e-9) & (np.abs(across) <= half_h + 1e-9)
    if not inside.any():
        return rect
    s_min, s_max = float(along[inside].min()), float(along[inside].max())
    centre = rect.center + rect.axis() * (s_min + s_max) / 2.0
    return replace(rect, u=float(centre[0]), v=float(centre[1]), width=s_max - s_min + 1.0 + 2.0 * margin_px)
