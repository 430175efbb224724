"""Overlap and boundary P/R/F of unseen-object instance segmentation, as the UOIS evaluation defines them.

Label maps are ``[H, W]`` integer arrays, 0 = not an object, every other value one object (predicted d_j / ground
truth c_i). All measures are fractions in [0, 1] (the papers print them x 100); `evaluate` computes them all for one
image, `mean_metrics` averages them over a data set. Edge cases as in UOIS: no prediction and no GT -> all 1; no
prediction but GT -> P = 1, R = F = 0; prediction but no GT -> P = F = 0, R = 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

UOIS_BOUNDARY_FRACTION = 0.003
DETECTION_THRESHOLD = 0.75
METRIC_KEYS = ("overlap_P", "overlap_R", "overlap_F", "boundary_P", "boundary_R", "boundary_F", "pct_075")


@dataclass(frozen=True)
class Matching:
    """Object ids of both maps and the Hungarian matching on the overlap F.

    gt_ids / pred_ids: sorted object ids (0 excluded); intersections [G, P] pixel counts; gt_sizes / pred_sizes;
    pairs: (row into gt_ids, column into pred_ids) of the matched pairs; f_matrix [G, P].
    """

    gt_ids: np.ndarray
    pred_ids: np.ndarray
    intersections: np.ndarray
    gt_sizes: np.ndarray
    pred_sizes: np.ndarray
    f_matrix: np.ndarray
    pairs: tuple[tuple[int, int], ...]


def _check_pair(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    if pred.ndim != 2 or pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} must be label maps of the same [H, W] shape")
    for name, arr in (("pred", pred), ("gt", gt)):
        if not np.issubdtype(arr.dtype, np.integer) and arr.dtype != bool:
            raise ValueError(f"{name} must be an integer label map, got dtype {arr.dtype}")
    return pred.astype(np.int64), gt.astype(np.int64)


def match_objects(pred: np.ndarray, gt: np.ndarray) -> Matching:
    """Pairwise overlaps and the Hungarian matching of predicted to GT objects on F_ij: P_ij = |c_i & d_j| / |d_j|,
    R_ij = |c_i & d_j| / |c_i|, F_ij their harmonic mean, matched one-to-one maximising the summed F_ij
    (``scipy.optimize.linear_sum_assignment``; with unequal counts the surplus objects stay unmatched)."""
    pred, gt = _check_pair(pred, gt)
    gt_ids, gt_inv = np.unique(gt, return_inverse=True)
    pred_ids, pred_inv = np.unique(pred, return_inverse=True)
    table = np.bincount(gt_inv.ravel() * len(pred_ids) + pred_inv.ravel(),
                        minlength=len(gt_ids) * len(pred_ids)).reshape(len(gt_ids), len(pred_ids))
    gt_keep = gt_ids != 0
    pred_keep = pred_ids != 0
    inter = table[np.ix_(gt_keep, pred_keep)].astype(np.float64)
    gt_sizes = table[gt_keep].sum(axis=1).astype(np.float64)
    pred_sizes = table[:, pred_keep].sum(axis=0).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = inter / pred_sizes[None, :]
        r = inter / gt_sizes[:, None]
        f = np.where(inter > 0, 2 * p * r / (p + r), 0.0)
    pairs: tuple[tuple[int, int], ...] = ()
    if f.size:
        rows, cols = linear_sum_assignment(f, maximize=True)
        pairs = tuple((int(i), int(j)) for i, j in zip(rows, cols))
    return Matching(gt_ids[gt_keep], pred_ids[pred_keep], inter, gt_sizes, pred_sizes, f, pairs)


def _harmonic(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def _edge_case(num_pred: int, num_gt: int) -> dict[str, float] | None:
    if num_pred == 0 and num_gt == 0:
        return {"P": 1.0, "R": 1.0, "F": 1.0}
    if num_pred == 0:
        return {"P": 1.0, "R": 0.0, "F": 0.0}
    if num_gt == 0:
        return {"P": 0.0, "R": 1.0, "F": 0.0}
    return None


def _overlap_from(m: Matching) -> dict[str, float]:
    edge = _edge_case(len(m.pred_ids), len(m.gt_ids))
    if edge is not None:
        return edge
    tp = sum(m.intersections[i, j] for i, j in m.pairs)
    p = tp / m.pred_sizes.sum()
    r = tp / m.gt_sizes.sum()
    return {"P": float(p), "R": float(r), "F": float(_harmonic(p, r))}


def overlap_prf(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Overlap precision / recall / F-measure (``{'P', 'R', 'F'}``) of a predicted against a GT label map (Fast UOIS
    Sec. 4.2, UOIS-Net-3D): P = sum over matched pairs |c_i & d_j| / (all predicted object pixels), R = the same sum /
    (all GT object pixels), F = 2PR / (P + R) (0 when P = R = 0)."""
    return _overlap_from(match_objects(pred, gt))


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """``[H, W]`` bool boundary of a binary mask in the ``seg2bmap`` convention: a pixel differs from its right,
    lower or lower-right neighbour; outside the image counts as equal to the nearest image pixel."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be [H, W], got shape {m.shape}")
    padded = np.pad(m, ((0, 1), (0, 1)), mode="edge")
    return (m != padded[:-1, 1:]) | (m != padded[1:, :-1]) | (m != padded[1:, 1:])


def disk(radius: int) -> np.ndarray:
    """uint8 disk structuring element: offsets (dy, dx) with dy^2 + dx^2 <= radius^2."""
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    r = int(radius)
    yy, xx = np.mgrid[-r: r + 1, -r: r + 1]
    return (yy * yy + xx * xx <= r * r).astype(np.uint8)


def default_tolerance(shape: tuple[int, int]) -> int:
    """UOIS's boundary tolerance: ceil(0.003 * diagonal) pixels."""
    return int(math.ceil(UOIS_BOUNDARY_FRACTION * math.hypot(shape[0], shape[1])))


def _dilate(boundary: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    return cv2.dilate(boundary.astype(np.uint8), kernel).astype(bool)


def _boundary_from(pred: np.ndarray, gt: np.ndarray, m: Matching, tolerance_px: int | None) -> dict[str, float]:
    edge = _edge_case(len(m.pred_ids), len(m.gt_ids))
    if edge is not None:
        return edge
    tol = default_tolerance(gt.shape) if tolerance_px is None else int(tolerance_px)
    if tol < 0:
        raise ValueError(f"tolerance_px must be >= 0, got {tolerance_px}")
    kernel = disk(tol)
    pred_bounds = {int(j): boundary_map(pred == j) for j in m.pred_ids}
    gt_bounds = {int(i): boundary_map(gt == i) for i in m.gt_ids}
    pred_total = sum(int(b.sum()) for b in pred_bounds.values())
    gt_total = sum(int(b.sum()) for b in gt_bounds.values())
    tp_p = tp_r = 0
    for row, col in m.pairs:
        pb = pred_bounds[int(m.pred_ids[col])]
        gb = gt_bounds[int(m.gt_ids[row])]
        tp_p += int((pb & _dilate(gb, kernel)).sum())
        tp_r += int((gb & _dilate(pb, kernel)).sum())
    p = tp_p / pred_total if pred_total else 0.0
    r = tp_r / gt_total if gt_total else 0.0
    return {"P": float(p), "R": float(r), "F": float(_harmonic(p, r))}


def boundary_prf(pred: np.ndarray, gt: np.ndarray, tolerance_px: int | None = None) -> dict[str, float]:
    """Boundary precision / recall / F-measure with a pixel tolerance (default `default_tolerance`: 3 px at 640x480,
    2 px at 320x240).

    The matching is the overlap's. For a matched pair, the precision true positives are the boundary pixels
    (`boundary_map`) of d_j within ``tolerance_px`` of c_i's boundary (inside it dilated by a disk of that radius),
    the recall true positives those of c_i within the dilated boundary of d_j. P = sum of precision TPs / (boundary
    pixels of all predicted objects), R = sum of recall TPs / (boundary pixels of all GT objects), F harmonic.
    """
    pred, gt = _check_pair(pred, gt)
    return _boundary_from(pred, gt, match_objects(pred, gt), tolerance_px)


def evaluate(pred: np.ndarray, gt: np.ndarray, tolerance_px: int | None = None,
             detection_threshold: float = DETECTION_THRESHOLD) -> dict[str, float]:
    """All measures of one image: `METRIC_KEYS` plus 'num_gt', 'num_pred', 'num_detected'. ``pct_075`` ("%75", as
    UOIS-Net-3D reports it) is the fraction of GT objects whose matched F_ij is >= ``detection_threshold`` (1 when
    there are no GT objects and no predictions, else 0 without GT objects)."""
    pred, gt = _check_pair(pred, gt)
    m = match_objects(pred, gt)
    overlap = _overlap_from(m)
    boundary = _boundary_from(pred, gt, m, tolerance_px)
    detected = sum(1 for i, j in m.pairs if m.f_matrix[i, j] >= detection_threshold)
    if len(m.gt_ids):
        pct = detected / len(m.gt_ids)
    else:
        pct = 1.0 if len(m.pred_ids) == 0 else 0.0
    result = {f"overlap_{k}": v for k, v in overlap.items()}
    result.update({f"boundary_{k}": v for k, v in boundary.items()})
    result.update({"pct_075": float(pct), "num_gt": float(len(m.gt_ids)), "num_pred": float(len(m.pred_ids)),
                   "num_detected": float(detected)})
    return result


def mean_metrics(results: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Per-key mean over images (how UOIS reports a data set), plus 'num_images'."""
    rows = list(results)
    if not rows:
        raise ValueError("no results to average")
    keys = rows[0].keys()
    out = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    out["num_images"] = float(len(rows))
    return out
