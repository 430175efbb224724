"""Debug images shared by nodes and tools: depth and instance colouring, overlays, grasp rectangles (RGB uint8)."""
from __future__ import annotations

from typing import Any, Sequence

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


def draw_grasp(rgb: np.ndarray, rect: Any, colour: tuple[int, int, int] = (0, 255, 0), *,
               jaw_colour: tuple[int, int, int] | None = None, jaw_thickness: int = 3,
               side_thickness: int = 1) -> np.ndarray:
    """A copy of the RGB uint8 ``[H, W, 3]`` image with the grasp rectangle ``rect`` (a
    `graspseg_ros.grasping.rectangles.GraspRectangle`: centre, closing-axis angle, width along it, height = jaw
    size, px) drawn: the two jaw sides (across the closing axis) ``jaw_thickness`` px in ``jaw_colour`` (default
    ``colour``), the other two ``side_thickness`` px in ``colour``."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"draw_grasp needs an RGB uint8 (H, W, 3) image, got {arr.dtype} {arr.shape}")
    if jaw_thickness < 1 or side_thickness < 1:
        raise ValueError(f"line thicknesses must be >= 1 px, got {jaw_thickness}, {side_thickness}")
    corners = [tuple(int(round(c)) for c in p) for p in rect.corners()]
    side = tuple(int(c) for c in colour)
    jaw = side if jaw_colour is None else tuple(int(c) for c in jaw_colour)
    out = arr.copy()
    for i, j, col, thickness in ((0, 1, side, side_thickness), (3, 2, side, side_thickness),
                                 (0, 3, jaw, jaw_thickness), (1, 2, jaw, jaw_thickness)):
        cv2.line(out, corners[i], corners[j], col, int(thickness), cv2.LINE_8)
    return out


def grasp_overlay(depth_m: np.ndarray, labels: np.ndarray | None, rects: Sequence[Any]) -> np.ndarray:
    """Grasp rectangles (jaws red, the opening's sides green; the first, the best, drawn thicker) over the coloured
    depth and, when given, the instances."""
    image = colourise_depth(depth_m)
    if labels is not None:
        image = instance_overlay(image, labels, alpha=0.35)
    for rank, rect in enumerate(rects):
        thickness = 2 if rank == 0 else 1
        image = draw_grasp(image, rect, (0, 255, 0), jaw_colour=(255, 0, 0), jaw_thickness=thickness,
                           side_thickness=thickness)
    return image
