"""Per-instance statistics of a label image: boxes, isolation, closeness to the camera, and the order to try them.

From a label image ``[H, W]`` (0 = no object, 1..K instances) and the depth image (metres, optical-frame Z, NaN
invalid): `instance_stats` (`InstanceStats`) and `order_instances` ('isolated_first': isolated ones, then the rest,
each closest first; or 'closest_to_camera').
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

INSTANCE_ORDERS = ("isolated_first", "closest_to_camera")
DEFAULT_ISOLATION_PX = 5
DEFAULT_NEAR_PERCENTILE = 10.0


@dataclass(frozen=True)
class InstanceStats:
    """Per-instance numbers used by the policies.

    isolated: no pixel of another instance within ``isolation_px`` pixels of the instance's mask (the mask dilated by
    a square of half-size ``isolation_px`` touches no other label); isolated objects can be grasped without
    disturbing their neighbours (the Fast UOIS robot experiment grasps them first). near_depth_m: "how close to the
    camera" = the ``near_percentile`` (default 10 %) percentile of the instance's valid depths: the top of the object
    for a camera looking down, robust to a few noisy pixels; NaN without valid depth.
    """

    instance_id: int
    pixel_count: int
    isolated: bool
    near_depth_m: float
    bbox: tuple[int, int, int, int]  # x (column of the left-most pixel), y (top row), w, h in px


def check_labels(labels: np.ndarray) -> np.ndarray:
    """A 2-D integer label image (0 = none), as int32. ValueError otherwise."""
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ValueError(f"labels must be a 2-D [H, W] image, got shape {lab.shape}")
    if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
        raise ValueError(f"labels must be integers (0 = no object), got dtype {lab.dtype}")
    if lab.size and int(lab.min()) < 0:
        raise ValueError("labels must be >= 0 (0 = no object)")
    return lab.astype(np.int32, copy=False)



def instance_ids(labels: np.ndarray) -> list[int]:
    """Sorted ids > 0 present in ``labels``."""
    ids = np.unique(check_labels(labels))
    return [int(i) for i in ids if i > 0]


def mask_box(mask: np.ndarray) -> tuple[slice, slice] | None:
    """The tight (rows, columns) slices of the True pixels of a 2-D ``mask`` (as `instance_boxes` gives them); None
    when it has none."""
    m = np.asarray(mask, dtype=bool)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        return None
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows, cols = mask_box(mask)  # type: ignore[misc]  # callers check that the mask has a pixel
    return cols.start, rows.start, cols.stop - cols.start, rows.stop - rows.start


def instance_boxes(labels: np.ndarray) -> dict[int, tuple[slice, slice]]:
    """The tight (rows, columns) slices of every instance id > 0 present in ``labels``, keyed by id in increasing
    order (what `scipy.ndimage.find_objects` gives, in a third of its time): one comparison pass over the image
    finds the runs of equal labels along the rows; each instance's box spans its runs' rows and columns."""
    lab = check_labels(labels)
    if not lab.size:
        return {}
    h, w = lab.shape
    flat = np.ascontiguousarray(lab).reshape(-1)
    change = np.empty(flat.size, bool)
    change[0] = True
    np.not_equal(flat[1:], flat[:-1], out=change[1:])
    change[::w] = True  # every row starts a run
    starts = np.flatnonzero(change)
    ends = np.empty_like(starts)  # last pixel of each run
    ends[:-1] = starts[1:] - 1
    ends[-1] = flat.size - 1
    run_labels = flat[starts]
    on = run_labels > 0
    if not on.any():
        return {}
    starts, ends, run_labels = starts[on], ends[on], run_labels[on]
    order = np.argsort(run_labels, kind="stable")  # by id; within an id, in raster order
    ids = run_labels[order]
    rows, col0, col1 = starts[order] // w, starts[order] % w, ends[order] % w
    first = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    last = np.r_[first[1:], len(ids)] - 1
    c_lo, c_hi = np.minimum.reduceat(col0, first), np.maximum.reduceat(col1, first)
    return {int(ids[f]): (slice(int(rows[f]), int(rows[e]) + 1), slice(int(a), int(b) + 1))
            for f, e, a, b in zip(first, last, c_lo, c_hi)}


def _isolated_in_box(lab: np.ndarray, instance_id: int, box: tuple[slice, slice], isolation_px: int) -> bool:
    """`is_isolated` for an instance whose tight box is ``box`` (only the box grown by ``isolation_px`` is read)."""
    r = int(isolation_px)
    rows, cols = box
    y0, y1 = max(rows.start - r, 0), min(rows.stop + r, lab.shape[0])
    x0, x1 = max(cols.start - r, 0), min(cols.stop + r, lab.shape[1])
    local = lab[y0:y1, x0:x1]
    others = (local > 0) & (local != instance_id)
    if not others.any():
        return True
    grown = cv2.dilate((local == instance_id).astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    return not bool((grown & others).any())


def is_isolated(labels: np.ndarray, instance_id: int, isolation_px: int = DEFAULT_ISOLATION_PX) -> bool:
    """True when no other instance lies within ``isolation_px`` px (Chebyshev distance) of the instance's mask."""
    lab = check_labels(labels)
    if isolation_px < 0:
        raise ValueError(f"isolation_px must be >= 0, got {isolation_px}")
    mask = lab == instance_id
    if not mask.any():
        raise ValueError(f"instance {instance_id} is not in the label image")
    x, y, w, h = _bbox(mask)
    return _isolated_in_box(lab, instance_id, (slice(y, y + h), slice(x, x + w)), isolation_px)


def _valid_depth(depth_m: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != shape:
        raise ValueError(f"depth image shape {depth.shape} does not match the labels {shape}")
    return depth


def near_depth(depth_m: np.ndarray, mask: np.ndarray, percentile: float = DEFAULT_NEAR_PERCENTILE) -> float:
    """The ``percentile`` percentile (m) of the valid depths (finite, > 0) under ``mask``; NaN if there are none."""
    values = np.asarray(depth_m)[mask]
    values = values[np.isfinite(values) & (values > 0)]
    return percentile_linear(values, percentile) if values.size else math.nan


def percentile_linear(values: np.ndarray, percentile: float) -> float:
    """``np.percentile(values, percentile)`` (its default linear interpolation) of a non-empty 1-D array, in float64,
    with one partition and none of the general function's overhead (which is most of its time on a few thousand
    values)."""
    n = values.size
    k = (n - 1) * (float(percentile) / 100.0)
    lo = min(max(int(math.floor(k)), 0), n - 1)
    hi = min(lo + 1, n - 1)
    part = np.partition(values, [lo, hi] if hi > lo else lo)
    a, b, t = float(part[lo]), float(part[hi]), k - lo
    return a + (b - a) * t if t < 0.5 else b - (b - a) * (1.0 - t)


def instance_stats(labels: np.ndarray, depth_m: np.ndarray, isolation_px: int = DEFAULT_ISOLATION_PX,
                   near_percentile: float = DEFAULT_NEAR_PERCENTILE,
                   boxes: dict[int, tuple[slice, slice]] | None = None) -> dict[int, InstanceStats]:
    """`InstanceStats` of every instance in ``labels``, keyed by id. ``boxes``: `instance_boxes` of ``labels`` when
    the caller has them already."""
    lab = check_labels(labels)
    depth = _valid_depth(depth_m, lab.shape)
    if isolation_px < 0:
        raise ValueError(f"isolation_px must be >= 0, got {isolation_px}")
    stats = {}
    for i, box in (instance_boxes(lab) if boxes is None else boxes).items():
        mask = lab[box] == i
        rows, cols = box
        stats[i] = InstanceStats(i, int(mask.sum()), _isolated_in_box(lab, i, box, isolation_px),
                                 near_depth(depth[box], mask, near_percentile),
                                 (cols.start, rows.start, cols.stop - cols.start, rows.stop - rows.start))
    return stats


def depth_sort_key(value: float) -> float:
    return math.inf if not math.isfinite(value) else value


def order_instances(stats: Sequence[InstanceStats] | dict[int, InstanceStats],
                    policy: str = "isolated_first") -> list[int]:
    """Instance ids in the order they should be tried: 'isolated_first' (isolated ones, then the rest, each closest
    first) or 'closest_to_camera' (closest first). 'best_quality' needs grasps: use `select_grasp`."""
    if policy not in INSTANCE_ORDERS:
        raise ValueError(f"unknown instance order {policy!r}; expected one of {INSTANCE_ORDERS}"
                         + (" ('best_quality' orders grasps, not instances: use select_grasp)"
                            if policy == "best_quality" else ""))
    items = list(stats.values()) if isinstance(stats, dict) else list(stats)
    if policy == "isolated_first":
        items.sort(key=lambda s: (not s.isolated, depth_sort_key(s.near_depth_m), s.instance_id))
    else:
        items.sort(key=lambda s: (depth_sort_key(s.near_depth_m), s.instance_id))
    return [s.instance_id for s in items]
