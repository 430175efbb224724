"""Clean-up of instance label maps (``[H, W]`` int, 0 = none, 1..K instances), UOIS-Net-3D's "initial mask
processing" as Fast UOIS uses it: per-mask open/close morphology, keeping each mask's largest connected component,
dropping masks below a pixel count and renumbering 1..K.

Every operation works per label on the label's bounding box (padded by the kernel radius), so the cost grows with
the object area, not with K times the image. A closing only fills pixels that belong to no other instance.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class PostprocessConfig:
    """open_close: per-mask opening then closing with a ``morph_kernel`` x ``morph_kernel`` square (pixels of the
    processed image; a square keeps the corners of boxes); largest_component: keep only each mask's largest
    8-connected component."""

    open_close: bool = True
    morph_kernel: int = 3
    largest_component: bool = True

    def __post_init__(self) -> None:
        if int(self.morph_kernel) != self.morph_kernel or self.morph_kernel < 1:
            raise ValueError(f"morph_kernel must be a positive int, got {self.morph_kernel!r}")


def _check_labels(labels: np.ndarray) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"labels must be an [H, W] integer map, got shape {labels.shape} dtype {labels.dtype}")
    if labels.size and labels.min() < 0:
        raise ValueError("labels must be >= 0 (0 = no instance)")
    return labels


def _padded_boxes(labels: np.ndarray, pad: int) -> list[tuple[int, tuple[slice, slice]]]:
    """(label, box padded by ``pad`` and clipped to the image) for every label > 0 present."""
    height, width = labels.shape
    boxes = []
    for index, box in enumerate(ndimage.find_objects(labels.astype(np.int32, copy=False)), start=1):
        if box is None:
            continue
        rows, cols = box
        boxes.append((index, (slice(max(rows.start - pad, 0), min(rows.stop + pad, height)),
                              slice(max(cols.start - pad, 0), min(cols.stop + pad, width)))))
    return boxes


def relabel_sequential(labels: np.ndarray) -> np.ndarray:
    """Renumber the labels present to 1..K keeping their order (0 stays 0); int32."""
    labels = _check_labels(labels)
    if labels.size == 0:
        return labels.astype(np.int32)
    counts = np.bincount(labels.ravel())  # one pass, no sort (np.unique sorts the whole image)
    values = np.flatnonzero(counts[1:]) + 1
    lut = np.zeros(len(counts), dtype=np.int32)
    lut[values] = np.arange(1, len(values) + 1, dtype=np.int32)
    return lut[labels]


def remove_small(labels: np.ndarray, min_pixels: int) -> np.ndarray:
    """Set the labels with fewer than ``min_pixels`` pixels to 0 (no renumbering); returns a new int32 map."""
    labels = _check_labels(labels).astype(np.int32)
    if min_pixels <= 0 or labels.size == 0:
        return labels
    counts = np.bincount(labels.ravel())
    small = counts < min_pixels
    small[0] = False
    if small.any():
        labels[small[labels]] = 0
    return labels


def open_close(labels: np.ndarray, kernel_size: int = 3) -> np.ndarray:
    """Per-mask morphological opening then closing (``kernel_size`` square); closing never overwrites another
    instance. Returns a new int32 map."""
    labels = _check_labels(labels).astype(np.int32)
    if kernel_size <= 1:
        return labels
    kernel = np.ones((kernel_size, kernel_size), dtype=np.uint8)
    out = labels.copy()
    for label, box in _padded_boxes(labels, kernel_size):
        crop = out[box]
        mask = (crop == label).astype(np.uint8)
        opened = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        closed = cv2.morphologyEx(opened, cv2.MORPH_CLOSE, kernel)
        keep = closed.astype(bool) & ((crop == label) | (crop == 0))
        crop[(crop == label) & ~keep] = 0
        crop[keep] = label
    return out


def keep_largest_component(labels: np.ndarray) -> np.ndarray:
    """Keep only the largest 8-connected component of every label (the rest becomes 0). Returns a new int32 map."""
    labels = _check_labels(labels).astype(np.int32)
    out = labels.copy()
    for label, box in _padded_boxes(labels, 0):
        crop = out[box]
        mask = (crop == label).astype(np.uint8)
        count, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 2:  # background + one component
            continue
        largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        crop[(comp != largest) & (mask > 0)] = 0
    return out


def postprocess(labels: np.ndarray, config: PostprocessConfig = PostprocessConfig(),
                min_pixels: int = 0) -> np.ndarray:
    """open/close (optional) -> largest component (optional) -> remove masks < ``min_pixels`` -> renumber 1..K."""
    out = _check_labels(labels).astype(np.int32)
    if config.open_close:
        out = open_close(out, config.morph_kernel)
    if config.largest_component:
        out = keep_largest_component(out)
    return relabel_sequential(remove_small(out, min_pixels))


def resize_labels(labels: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a label map to ``size = (width, height)``; keeps the dtype (int32 or uint16 /
    uint8 recommended)."""
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"labels must be [H, W], got shape {labels.shape}")
    width, height = int(size[0]), int(size[1])
    if (labels.shape[1], labels.shape[0]) == (width, height):
        return labels
    if labels.dtype in (np.uint8, np.uint16, np.int16, np.int32, np.float32):
        return cv2.resize(labels, (width, height), interpolation=cv2.INTER_NEAREST)
    rows = (np.arange(height) * labels.shape[0] // height).clip(0, labels.shape[0] - 1)
    cols = (np.arange(width) * labels.shape[1] // width).clip(0, labels.shape[1] - 1)
    return labels[np.ix_(rows, cols)]


def upsample_labels_by_depth(labels: np.ndarray, xyz_small: np.ndarray, xyz: np.ndarray, radius: int = 1
                             ) -> np.ndarray:
    """Depth-guided upsampling of a working-resolution label map ``[h, w]`` to the input cloud ``xyz [H, W, 3]``
    (our addition; the paper segments at the input resolution).

    Nearest-neighbour upsampling (`resize_labels`), except where the label map changes within ``radius`` working
    pixels: there, each input pixel with a finite point takes the label of the working pixel, among the
    (2 radius + 1)^2 around its own, whose point of ``xyz_small [h, w, 3]`` (the cloud the labels were computed on)
    lies nearest to its own point in 3D. Object borders are depth edges in most scenes, so the label boundary moves
    onto the border the full-resolution depth shows instead of following the working grid. Keeps the dtype.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ValueError(f"labels must be [h, w], got shape {lab.shape}")
    small = np.asarray(xyz_small, dtype=np.float32)
    full = np.asarray(xyz, dtype=np.float32)
    if small.shape != lab.shape + (3,) or full.ndim != 3 or full.shape[2] != 3:
        raise ValueError(f"xyz_small must be [h, w, 3] = {lab.shape + (3,)} and xyz [H, W, 3], got {small.shape} "
                         f"and {full.shape}")
    if int(radius) != radius or radius < 1:
        raise ValueError(f"radius must be an int >= 1, got {radius!r}")
    h, w = lab.shape
    height, width = full.shape[:2]
    up = resize_labels(lab, (width, height)).copy()
    if (h, w) == (height, width) or lab.size == 0:
        return up
    as_float = lab.astype(np.float32)
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    mixed = cv2.dilate(as_float, kernel) != cv2.erode(as_float, kernel)
    pixels = np.flatnonzero(resize_labels(mixed.view(np.uint8), (width, height)))  # flat input-pixel indices
    # one 1-D take per coordinate from the interleaved cloud (much cheaper than gathering [N, 3] rows, and no copy
    # of a whole coordinate plane)
    interleaved = np.ascontiguousarray(full).reshape(-1)
    px, py, pz = (interleaved.take(pixels * 3 + c) for c in range(3))
    measured = np.isfinite(px) & np.isfinite(py) & np.isfinite(pz)
    if not measured.all():
        pixels, px, py, pz = pixels[measured], px[measured], py[measured], pz[measured]
    if pixels.size == 0:
        return up
    rows, cols = np.divmod(pixels, width)
    iy = (rows * h // height).clip(0, h - 1)
    ix = (cols * w // width).clip(0, w - 1)
    candidates = np.nan_to_num(small, nan=1e3, posinf=1e3, neginf=-1e3)
    # the pixel's own working pixel first, so it wins ties (argmin takes the first minimum)
    steps = [(0, 0)] + [(dy, dx) for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)
                        if (dy, dx) != (0, 0)]
    dy, dx = np.array(steps).T
    flat = (iy[:, None] + dy).clip(0, h - 1) * w + (ix[:, None] + dx).clip(0, w - 1)  # [N, neighbours]
    distance = np.square(candidates[..., 0].ravel().take(flat) - px[:, None])
    distance += np.square(candidates[..., 1].ravel().take(flat) - py[:, None])
    distance += np.square(candidates[..., 2].ravel().take(flat) - pz[:, None])
    best = np.take_along_axis(flat, distance.argmin(axis=1)[:, None], axis=1)[:, 0]
    up.ravel()[pixels] = lab.ravel().take(best)
    return up
