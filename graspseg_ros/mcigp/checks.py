"""Input checks shared by the MCIGP modules: depth, masks, label images, pixel windows and vectors.

Depth images are [H, W] float optical-frame Z in metres, NaN or <= 0 invalid; windows are (x0, y0, x1, y1)
half-open pixel ranges.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

Window = tuple[int, int, int, int]


def as_depth(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth image must be a non-empty 2-D array [H, W] of metres, got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.number):
        raise ValueError(f"depth image must be numeric (metres), got dtype {d.dtype}")
    return d.astype(np.float64)


def valid_depth(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def as_mask(mask: np.ndarray, shape: tuple[int, ...] | None = None, name: str = "mask") -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D array [H, W], got shape {m.shape}")
    if shape is not None and m.shape != tuple(shape):
        raise ValueError(f"{name} shape {m.shape} does not match the image shape {tuple(shape)}")
    return m.astype(bool)


def as_labels(labels: np.ndarray) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.ndim != 2 or lab.size == 0:
        raise ValueError(f"labels must be a non-empty 2-D array [H, W], got shape {lab.shape}")
    if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
        raise ValueError(f"labels must be an integer image (0 = background, 1..K instances), got dtype {lab.dtype}")
    return lab.astype(np.int64)


def check_window(window: Sequence[int], width: int, height: int) -> Window:
    w = tuple(int(x) for x in window)
    if len(w) != 4:
        raise ValueError(f"window must be (x0, y0, x1, y1), got {window}")
    x0, y0, x1, y1 = w
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise ValueError(f"window {w} is empty or not inside the {width}x{height} image "
                         "(need 0 <= x0 < x1 <= W, 0 <= y0 < y1 <= H)")
    return w


def window_mask(window: Window, shape: tuple[int, int]) -> np.ndarray:
    x0, y0, x1, y1 = window
    m = np.zeros(shape, dtype=bool)
    m[y0:y1, x0:x1] = True
    return m


def finite_point(u: float, v: float, what: str = "pixel") -> tuple[float, float]:
    u, v = float(u), float(v)
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ValueError(f"{what} coordinates must be finite, got ({u}, {v})")
    return u, v


def vector(values: Sequence[float], n: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {values}")
    return arr
