"""Grasp candidate optimisation (GCO, MCIGP section IV-B2): jaw angles against the mask edges, rotated inputs.

`optimise_angle` turns a candidate about its centre to the angle whose jaws lie parallel to the mask edges they touch
(eq. 8, `jaw_edge_angles`, `gco_cost`). `rotate_about` / `unrotate_rectangle` rotate the input images and map
rectangles found there back (eq. 9).

Grasp rectangles are `graspseg_ros.grasping.rectangles.GraspRectangle` (angle of the closing axis from +u towards
+v). Image rotations by an angle theta are in that same sense: a pixel p moves to R(theta) (p - c) + c, i.e.
clockwise on the screen for theta > 0, as the paper rotates its images.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np

from graspseg_ros.grasping.rectangles import GraspRectangle, wrap_angle
from graspseg_ros.mcigp.checks import as_mask, vector

GCO_TIE_TOLERANCE_RAD = math.radians(1.0)  # eq. 8 costs this close count as equal; the smaller turn wins


def _bilinear(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D float image at (N, 2) continuous (u, v); outside the image counts as 0."""
    h, w = image.shape
    padded = np.zeros((h + 2, w + 2), dtype=np.float64)
    padded[1:-1, 1:-1] = image
    x = np.clip(pts[:, 0] + 1.0, 0.0, w + 1.0)
    y = np.clip(pts[:, 1] + 1.0, 0.0, h + 1.0)
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h)
    fx, fy = x - x0, y - y0
    return ((1 - fx) * (1 - fy) * padded[y0, x0] + fx * (1 - fy) * padded[y0, x0 + 1]
            + (1 - fx) * fy * padded[y0 + 1, x0] + fx * fy * padded[y0 + 1, x0 + 1])


def _march_length(mask: np.ndarray, centre: np.ndarray, height: float) -> float:
    """How far (px) a ray from near ``centre`` must go to be sure it has left every mask pixel."""
    vs, us = np.nonzero(mask)
    if len(us) == 0:
        return 1.0
    corners = np.array([[us.min(), vs.min()], [us.max(), vs.max()], [us.min(), vs.max()], [us.max(), vs.min()]])
    return float(np.linalg.norm(corners - centre, axis=1).max()) + height / 2.0 + 3.0


def _exit_points(mask_f: np.ndarray, starts: np.ndarray, directions: np.ndarray, length: float,
                 step: float = 0.5) -> np.ndarray:
    """(N, 2) points where the rays starts[i] + s * directions[i] (s >= 0, unit directions) first leave the mask
    (the bilinearly sampled mask value crossing 0.5, refined linearly between samples of ``step`` px); rows of NaN
    where a ray does not start inside the mask or does not leave it within ``length`` px."""
    s = np.arange(0.0, length + step, step)
    pts = starts[:, None, :] + s[None, :, None] * directions[:, None, :]
    values = _bilinear(mask_f, pts.reshape(-1, 2)).reshape(len(starts), len(s))
    below = values < 0.5
    k = np.argmax(below, axis=1)
    ok = ~below[:, 0] & below[np.arange(len(starts)), k]
    k = np.maximum(k, 1)
    rows = np.arange(len(starts))
    a, b = values[rows, k - 1], values[rows, k]
    t = np.where(a != b, (a - 0.5) / np.where(a != b, a - b, 1.0), 0.0)
    out = starts + ((s[k - 1] + t * step)[:, None]) * directions
    out[~ok] = np.nan
    return out


def _angles_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise angles (rad, [0, pi]) between (N, 2) vectors; NaN where one is (nearly) zero or NaN."""
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (a * b).sum(axis=1) / (na * nb)
        angles = np.arccos(np.clip(cos, -1.0, 1.0))
    angles[~((na > 1e-9) & (nb > 1e-9))] = np.nan
    return angles


def _jaw_edge_angles_for(rect: GraspRectangle, mask: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(K, 2) (theta', theta'') of ``rect`` turned to each of ``angles`` (rad); NaN rows where undefined."""
    m = mask.astype(np.float64)
    axis = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    across = np.stack([-np.sin(angles), np.cos(angles)], axis=1)
    centre = rect.center
    offset = across * rect.height / 2.0
    # rays per angle: (top, left), (bottom, left), (top, right), (bottom, right)
    starts = np.concatenate([centre + offset, centre - offset, centre + offset, centre - offset])
    directions = np.concatenate([-axis, -axis, axis, axis])
    exits = _exit_points(m, starts, directions, _march_length(mask, centre, rect.height))
    p_tl, p_bl, p_tr, p_br = np.split(exits, 4)
    return np.stack([_angles_between(p_tl - p_bl, axis), _angles_between(p_tr - p_br, axis)], axis=1)


def jaw_edge_angles(rect: GraspRectangle, mask: np.ndarray) -> tuple[float, float] | None:
    """(theta_left, theta_right) rad in [0, pi] of eq. 8: the angles between the closing axis and the mask edge
    where each jaw meets it.

    The two long sides of the rectangle (lines parallel to the closing axis at +-height/2 across it) are marched from
    the rectangle's centre line outwards, towards -width/2 ("left", the jaw of corners 0 and 3) and +width/2
    ("right", corners 1 and 2), to where they leave the mask (sub-pixel, on the bilinearly sampled mask; the march is
    not limited to the rectangle's width). This gives p_tl, p_bl and p_tr, p_br (t = +height/2 side, b = -height/2);
    theta' is the angle between p_tl - p_bl and the closing axis, theta'' that of p_tr - p_br. None when a long side
    does not start inside the mask, never leaves it, or the height is zero.
    """
    m = as_mask(mask)
    left, right = _jaw_edge_angles_for(rect, m, np.array([rect.angle]))[0]
    if not (math.isfinite(left) and math.isfinite(right)):
        return None
    return float(left), float(right)


def _costs(angle_pairs: np.ndarray) -> np.ndarray:
    cost = np.abs(angle_pairs[:, 0] - math.pi / 2.0) + np.abs(angle_pairs[:, 1] - math.pi / 2.0)
    return np.where(np.isfinite(cost), cost, np.inf)


def gco_cost(rect: GraspRectangle, mask: np.ndarray) -> float:
    """|theta' - pi/2| + |theta'' - pi/2| (rad, eq. 8): 0 when both jaws lie parallel to the mask edges they touch;
    inf when :func:`jaw_edge_angles` is undefined."""
    m = as_mask(mask)
    return float(_costs(_jaw_edge_angles_for(rect, m, np.array([rect.angle])))[0])


def optimise_angle(rect: GraspRectangle, mask: np.ndarray, step_deg: float = 2.0) -> GraspRectangle:
    """The first part of GCO (eq. 8): ``rect`` turned about its centre by k * ``step_deg`` (0 <= turn < 180 degrees)
    to the angle of smallest :func:`gco_cost`; centre, width, height and quality are kept, the angle is normalised
    to [-pi/2, pi/2). A parallel-jaw grasp turned by 180 degrees is the same grasp (the two jaws swap), so half a
    turn covers what the paper's 0..360 search does. Costs within 1 degree of the best count as equal and the one
    needing the smallest turn from the input angle wins: a rectangle has zero cost both across and along it, and the
    candidate the grasp model proposed decides which. Returns ``rect`` unchanged (normalised) when no turn has a
    finite cost."""
    m = as_mask(mask)
    if not (math.isfinite(step_deg) and 0 < step_deg <= 180):
        raise ValueError(f"step_deg must be in (0, 180] degrees, got {step_deg}")
    count = max(int(math.ceil(180.0 / step_deg - 1e-9)), 1)
    turns = np.radians(np.arange(count) * step_deg)
    costs = _costs(_jaw_edge_angles_for(rect, m, rect.angle + turns))
    if not np.isfinite(costs).any():
        return rect.normalized()
    best = float(costs.min())
    near = np.nonzero(costs <= best + GCO_TIE_TOLERANCE_RAD)[0]
    signed = np.array([wrap_angle(t) for t in turns[near]])
    k = near[int(np.argmin(np.abs(signed)))]
    return replace(rect, angle=wrap_angle(rect.angle + float(turns[k])))


def _rotation_affine(angle_rad: float, centre_uv: Sequence[float]) -> np.ndarray:
    """2x3 affine map p -> R(angle) (p - c) + c in (u, v) (angle from +u towards +v)."""
    c = vector(centre_uv, 2, "centre_uv")
    if not math.isfinite(angle_rad):
        raise ValueError(f"rotation angle must be finite, got {angle_rad}")
    co, si = math.cos(angle_rad), math.sin(angle_rad)
    R = np.array([[co, -si], [si, co]])
    return np.hstack([R, (c - R @ c)[:, None]])


def rotate_about(image: np.ndarray, angle_rad: float, centre_uv: Sequence[float]) -> np.ndarray:
    """The image rotated by ``angle_rad`` about ``centre_uv`` (px): the content at pixel p appears at
    R(angle) (p - c) + c (clockwise on the screen for a positive angle, the sense of the rectangles' angles); same
    size and dtype. Boolean and integer images (masks, labels) are resampled nearest-neighbour with 0 outside; float
    images are taken as depth: linear interpolation of the valid pixels only (NaN / <= 0 invalid), NaN where less than
    half of the interpolation weight is valid or outside the source. ``image`` is [H, W] or [H, W, C]."""
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.size == 0:
        raise ValueError(f"image must be [H, W] or [H, W, C], got shape {img.shape}")
    M = _rotation_affine(angle_rad, centre_uv)
    size = (img.shape[1], img.shape[0])
    if img.dtype == bool or np.issubdtype(img.dtype, np.integer):
        src = img.astype(np.float64)
        out = cv2.warpAffine(src, M, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return np.rint(out).astype(img.dtype) if img.dtype != bool else out > 0.5
    if not np.issubdtype(img.dtype, np.floating):
        raise ValueError(f"unsupported image dtype {img.dtype}")
    valid = np.isfinite(img) & (img > 0)
    values = np.where(valid, img, 0.0).astype(np.float64)
    weight = valid.astype(np.float64)
    warp = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    wv = cv2.warpAffine(values, M, size, **warp)
    ww = cv2.warpAffine(weight, M, size, **warp)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(ww >= 0.5, wv / np.maximum(ww, 1e-12), np.nan)
    return out.astype(img.dtype)


def rotate_rectangle(rect: GraspRectangle, angle_rad: float, centre_uv: Sequence[float]) -> GraspRectangle:
    """Where ``rect`` lies in the image rotated by :func:`rotate_about` with the same angle and centre (centre moved
    by R(angle), angle + angle normalised; width, height, quality kept). The inverse of :func:`unrotate_rectangle`."""
    M = _rotation_affine(angle_rad, centre_uv)
    c = M[:, :2] @ rect.center + M[:, 2]
    return replace(rect, u=float(c[0]), v=float(c[1]), angle=wrap_angle(rect.angle + angle_rad))


def unrotate_rectangle(rect: GraspRectangle, angle_rad: float, centre_uv: Sequence[float]) -> GraspRectangle:
    """Eq. 9: a rectangle detected in the image rotated by ``angle_rad`` about ``centre_uv`` (px; see
    :func:`rotate_about`) mapped back to the original image: its centre rotated back about the same centre, its
    angle minus ``angle_rad`` normalised to [-pi/2, pi/2); width, height and quality kept."""
    return rotate_rectangle(rect, -angle_rad, centre_uv)
