"""Candidate grasps across every chord of an instance mask: the search a detector falls back on when none of its own
grasps of an instance clears the open gripper.

On a composite object (a bar with legs, a cross, a handle on a body) every grasp through the middle can put a finger
on the object's own protruding parts or on a neighbour, while a chord of the bar between two legs, or across one leg,
leaves room for both fingers. `chord_candidates` lists those chords, in the spirit of the three-stage paper's
candidate windows on rotated crops; the caller checks them against the depth (`clearance.grippers_fit`). Pixel
conventions as `geometric`: image pixel centres at integer coordinates, angles from image +u towards +v.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from graspseg_ros.instances import mask_box

__all__ = ["ChordCandidate", "SEARCH_ANGLES_DEG", "chord_candidate_arrays", "chord_candidates", "edge_closing_axes"]

SEARCH_ANGLES_DEG: tuple[float, ...] = tuple(float(a) for a in range(0, 180, 15))  # a closing axis every 15 degrees


def _outline_normals(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gradient (d/du, d/dv) of the mask smoothed by a Gaussian of 1.5 px: across the outline it points into the
    mask, square to the outline (its direction is what matters here)."""
    smooth = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 1.5)
    return cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)


def edge_closing_axes(mask: np.ndarray, count: int, bin_deg: float = 15.0, epsilon_px: float = 1.5) -> list[float]:
    """The closing axes (rad, [0, pi)) square to the ``count`` longest edge directions of ``mask``'s outline: the
    outer contours are simplified to polygons (``epsilon_px``), each side votes its length for its direction (mod
    180 degrees, in ``bin_deg`` bins) and the best bins give the axes, best first: jaws closing square to an edge
    meet a pair of faces flat on. Fewer when the outline has fewer directions; [] for an empty mask."""
    contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    bins = int(round(180.0 / bin_deg))
    votes = np.zeros(bins)
    for contour in contours:
        poly = cv2.approxPolyDP(contour, epsilon_px, True).reshape(-1, 2).astype(np.float64)
        if len(poly) < 2:
            continue
        sides = np.roll(poly, -1, axis=0) - poly
        lengths = np.hypot(sides[:, 0], sides[:, 1])
        directions = np.degrees(np.arctan2(sides[:, 1], sides[:, 0])) % 180.0
        # the bin centred on each multiple of bin_deg
        np.add.at(votes, np.rint(directions / bin_deg).astype(np.int64) % bins, lengths)
    best = [int(b) for b in np.argsort(-votes, kind="stable")[:max(int(count), 0)] if votes[b] > 0]
    return [math.radians((b * bin_deg + 90.0) % 180.0) for b in best]


@dataclass(frozen=True)
class ChordCandidate:
    """One chord of the mask: centre (u, v) in image pixels, closing-axis angle (rad), chord length (px), score."""

    u: float
    v: float
    angle: float
    chord_px: float
    score: float


def chord_candidates(mask: np.ndarray, angles: Sequence[float], spacing_px: float = 3.0, min_chord_px: float = 3.0,
                     max_chord_px: float = math.inf, mask_origin: tuple[int, int] = (0, 0),
                     min_score: float = 0.05, per_angle: int | Sequence[int] | None = None,
                     separation_px: float = 0.0, max_normal_deg: float | None = None) -> list[ChordCandidate]:
    """The chords of ``mask`` ([H, W] bool; a cut-out of the image whose pixel [0, 0] is image pixel ``mask_origin``
    (column, row)) along each closing axis of ``angles`` (rad), on rows ``spacing_px`` apart, whose length (px) lies in
    [``min_chord_px``, ``max_chord_px``]; of each angle the best-scored ``per_angle`` (one number for all, or one
    per angle; None: all), each at least ``separation_px`` from those of its angle with a better score; best score
    first.

    For each angle the mask is sampled on a grid turned by it (rows along the closing axis), and every run of mask
    samples along a row, a whole chord of the object with background at both ends, is a candidate centred on the
    run's middle, its width the run's length. Its score in (0, 1] prefers grasps near the centroid (less torque on
    the lift): ``1 - d / R`` with d its distance from the centroid and R the largest distance of a mask pixel from
    it, at least ``min_score``. ``max_normal_deg``: keep only chords whose ends meet the outline within this angle of
    square (the outline's normal there, from the smoothed mask's gradient, within this angle of the closing axis:
    an antipodal pair of contacts; a chord across a corner has its ends on faces at 45 degrees to it). Empty for an
    empty mask. ValueError for a mask that is not 2-D or a spacing that is not positive."""
    arrays = chord_candidate_arrays(mask, angles, spacing_px, min_chord_px, max_chord_px, mask_origin, min_score,
                                    per_angle, separation_px, max_normal_deg)
    return [ChordCandidate(*(float(x) for x in row)) for row in zip(*arrays)]


def chord_candidate_arrays(mask: np.ndarray, angles: Sequence[float], spacing_px: float = 3.0,
                           min_chord_px: float = 3.0, max_chord_px: float = math.inf,
                           mask_origin: tuple[int, int] = (0, 0), min_score: float = 0.05,
                           per_angle: int | Sequence[int] | None = None, separation_px: float = 0.0,
                           max_normal_deg: float | None = None) -> tuple[np.ndarray, ...]:
    """`chord_candidates` as arrays (u, v, angle, chord_px, score), (N,) float64 each, in the same order."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be a 2-D [H, W] image, got shape {m.shape}")
    if not (math.isfinite(spacing_px) and spacing_px > 0):
        raise ValueError(f"spacing_px must be > 0, got {spacing_px}")
    empty = tuple(np.zeros(0) for _ in range(5))
    if mask_box(m) is None:
        return empty
    vv, uu = np.nonzero(m)
    cu, cv_ = float(uu.mean()), float(vv.mean())  # the centroid: the turned grids' centre and the score's reference
    reach = float(np.sqrt(((uu - cu) ** 2 + (vv - cv_) ** 2).max()))
    half = int(math.ceil(reach)) + 2  # every mask pixel lies within the grid, with background around it
    steps_along = np.arange(-half, half + 1, dtype=np.float32)
    steps_across = np.arange(-half, half + 1e-6, spacing_px, dtype=np.float32)
    angle_list = np.asarray(list(angles), np.float64).reshape(-1)
    if angle_list.size == 0:
        return empty
    # all closing axes in one turned grid: rows [k R, (k + 1) R) sample the mask along axis k
    n_rows = steps_across.size
    c = np.cos(angle_list)[:, None, None]
    s = np.sin(angle_list)[:, None, None]
    a, b = steps_along[None, None, :].astype(np.float64), steps_across[None, :, None].astype(np.float64)
    map_u = (cu + a * c - b * s).astype(np.float32).reshape(-1, steps_along.size)
    map_v = (cv_ + a * s + b * c).astype(np.float32).reshape(-1, steps_along.size)
    samples = cv2.remap(m.view(np.uint8), map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0)
    padded = np.zeros((samples.shape[0], samples.shape[1] + 2), np.int8)
    padded[:, 1:-1] = samples > 0
    width = padded.shape[1] - 1
    # run starts (+1) and ends (-1, one past the run's last sample) alternate in raster order: rows are padded, so
    # runs never wrap and every start is followed by its own end
    changes = np.flatnonzero(np.diff(padded, axis=1))
    rows, starts = np.divmod(changes[0::2], width)  # the first sample of each run, row by row
    ends = changes[1::2] % width
    length = (ends - starts).astype(np.float64)
    keep = (length >= min_chord_px) & (length <= max_chord_px)
    if not keep.any():
        return empty
    rows, starts, length = rows[keep], starts[keep], length[keep]
    k = rows // n_rows  # the closing axis of each chord
    along = float(steps_along[0]) + starts + (length - 1.0) / 2.0
    across = steps_across[rows % n_rows].astype(np.float64)
    ca, sa = np.cos(angle_list)[k], np.sin(angle_list)[k]
    du, dv = along * ca - across * sa, along * sa + across * ca
    if max_normal_deg is not None:  # both ends must meet the outline square enough for the jaws to squeeze it
        half_len = (length - 1.0) / 2.0
        ok = np.ones(length.size, bool)
        normals = _outline_normals(m)
        for sign in (-1.0, 1.0):
            eu = np.clip(np.rint(cu + du + sign * half_len * ca), 0, m.shape[1] - 1).astype(np.int64)
            ev = np.clip(np.rint(cv_ + dv + sign * half_len * sa), 0, m.shape[0] - 1).astype(np.int64)
            gu, gv = normals[0][ev, eu], normals[1][ev, eu]
            norm = np.hypot(gu, gv)
            with np.errstate(invalid="ignore", divide="ignore"):
                ok &= (norm > 0) & (np.abs(gu * ca + gv * sa) >= math.cos(math.radians(max_normal_deg)) * norm)
        if not ok.any():
            return empty
        k, du, dv, length = k[ok], du[ok], dv[ok], length[ok]
        ca, sa = ca[ok], sa[ok]
    score = np.maximum(1.0 - np.hypot(du, dv) / max(reach, 1.0), min_score)
    # best score first (ties: axis, then row order); then at most per_angle of each axis, each at least
    # separation_px from the ones of its axis chosen before it
    order = np.lexsort((np.arange(score.size), -score))
    if per_angle is not None or separation_px > 0:
        budgets = None if per_angle is None else np.broadcast_to(np.asarray(per_angle, np.int64), angle_list.shape)
        chosen: list[int] = []
        for axis in np.unique(k):
            picks: list[int] = []
            for i in order[k[order] == axis]:
                if budgets is not None and len(picks) >= budgets[axis]:
                    break
                if separation_px > 0 and any(math.hypot(du[i] - du[j], dv[i] - dv[j]) < separation_px for j in picks):
                    continue
                picks.append(int(i))
            chosen.extend(picks)
        order = np.asarray(sorted(chosen, key=lambda i: (-score[i], i)), np.int64)
    return (cu + du[order] + mask_origin[0], cv_ + dv[order] + mask_origin[1], angle_list[k[order]], length[order],
            score[order])
