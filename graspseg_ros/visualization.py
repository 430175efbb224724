"""Debug images shared by nodes and tools: depth colouring, instance colouring and overlays (RGB, uint8)."""
from __future__ import annotations

import cv2
import numpy as np


def label_palette(count: int, seed: int = 7) -> np.ndarray:
    """A stable RGB colour per label 0..count-1 (label 0 black)."""
    rng = np.random.default_rng(seed)
    palette = rng.integers(40, 256, size=(max(int(count), 1), 3), dtype=np.uint8)
    palette[0] = 0
    return palette


def colourise_labels(labels: np.ndarray) -> np.ndarray:
    """Instance labels [H, W] as an RGB image with a stable colour per label, 0 black."""
    return label_palette(int(labels.max()) + 1)[labels]


def colourise_depth(depth: np.ndarray) -> np.ndarray:
    """Depth (m, NaN invalid) as RGB: near = warm, far = cool, invalid = black (1st-99th percentile stretch)."""
    valid = np.isfinite(depth)
    out = np.zeros(depth.shape + (3,), np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        scaled = np.clip((np.nan_to_num(depth, nan=hi) - lo) / max(hi - lo, 1e-6), 0, 1)
        coloured = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
        out[valid] = coloured[valid]
    return out


def instance_overlay(background_rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Instances blended over an RGB image with white outlines; the background is resized to the labels if needed."""
    height, width = labels.shape
    base = background_rgb
    if base.shape[:2] != (height, width):
        base = cv2.resize(base, (width, height), interpolation=cv2.INTER_AREA)
    colours = colourise_labels(labels)
    mask = labels > 0
    out = base.copy()
    out[mask] = ((1 - alpha) * base[mask] + alpha * colours[mask]).astype(np.uint8)
    edges = cv2.morphologyEx(labels.astype(np.uint16), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    out[edges & mask] = 255
    return out
