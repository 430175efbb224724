"""The crops a grasp detector works on: square windows of the image, resampled to ``crop_size``, and for one instance
its masked depth, with the table fitted under it in place of everything else (`CropMaker`).

Frames and units: depth ``[H, W]`` optical-frame Z in metres (NaN / inf / <= 0 invalid), labels ``[H, W]`` ints
(0 = table, -1 outside the image in a window), pixel centres at integer coordinates (`graspseg_ros.camera_model`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from graspseg_ros.instances import mask_box

SCENE_MODES = ("centre", "tiles")
BACKGROUND_MODES = ("plane", "median")
MIN_TABLE_PIXELS = 30

Boxes = dict[int, tuple[slice, slice]]


@dataclass(frozen=True)
class CropWindow:
    """A square window of the full image: top-left pixel (x0 = column, y0 = row), side (px, may reach outside the
    image) and the resampling factor ``scale`` = side / crop_size (full-image px per crop px)."""

    x0: int
    y0: int
    side: int
    crop_size: int

    @property
    def scale(self) -> float:
        return self.side / self.crop_size

    def to_full(self, u: float, v: float) -> tuple[float, float]:
        """Crop pixel coordinates -> full-image pixel coordinates (pixel-centre convention)."""
        s = self.scale
        return self.x0 - 0.5 + (u + 0.5) * s, self.y0 - 0.5 + (v + 0.5) * s

    def pixel_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Full-image u of the window's columns ([1, side]) and v of its rows ([side, 1]), float64: they broadcast
        to every window pixel."""
        cols = np.arange(self.x0, self.x0 + self.side, dtype=np.float64)
        rows = np.arange(self.y0, self.y0 + self.side, dtype=np.float64)
        return cols[None, :], rows[:, None]

    def pixel_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Full-image (u, v) of every window pixel (side x side, float64)."""
        us, vs = self.pixel_axes()
        return np.broadcast_arrays(us, vs)


@dataclass(frozen=True)
class TableModel:
    """Depth of the table under an instance: a plane 1/Z = a u + b v + c, or a constant (a = b = 0, c = 1 / Z)."""

    a: float
    b: float
    c: float

    @classmethod
    def constant(cls, depth: float) -> "TableModel":
        return cls(0.0, 0.0, 1.0 / depth)

    def depth(self, u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray:
        inv = self.a * np.asarray(u, dtype=np.float64) + self.b * np.asarray(v, dtype=np.float64) + self.c
        return np.where(inv > 1e-6, 1.0 / np.maximum(inv, 1e-6), np.nan)


@dataclass
class Crop:
    """One crop at crop resolution: its window, depth (m, NaN invalid; an instance crop's is filled with the table),
    colour, instance mask (None in scene mode), instance id (-1: scene), the table under it, the crop pixels outside
    the image (None: the window lies inside it) and the other instances' depth (NaN elsewhere; context nets)."""

    window: CropWindow
    depth: np.ndarray
    rgb: np.ndarray | None
    mask: np.ndarray | None
    instance_id: int = -1
    table: TableModel | None = None
    unseen: np.ndarray | None = None
    neighbours: np.ndarray | None = None


@dataclass(frozen=True)
class InstanceInput:
    """The pieces of one instance's net input at crop resolution: the masked depth (m, the fitted table outside the
    instance), its window, the other instances' depth (m, NaN elsewhere; None when not asked for) and the crop
    pixels outside the image (bool; None when the window lies inside it)."""

    depth: np.ndarray
    window: CropWindow
    neighbours: np.ndarray | None
    unseen: np.ndarray | None


def valid_depth(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def window_slice(img: np.ndarray, window: CropWindow, fill: float) -> np.ndarray:
    """The window's pixels of ``img`` ([H, W] or [H, W, C]); outside the image: ``fill``."""
    side = window.side
    out = np.full((side, side) + img.shape[2:], fill, dtype=img.dtype)
    h, w = img.shape[:2]
    r0, c0 = max(window.y0, 0), max(window.x0, 0)
    r1, c1 = min(window.y0 + side, h), min(window.x0 + side, w)
    if r1 > r0 and c1 > c0:
        out[r0 - window.y0:r1 - window.y0, c0 - window.x0:c1 - window.x0] = img[r0:r1, c0:c1]
    return out


def resize_depth(depth: np.ndarray, size: int) -> np.ndarray:
    """Square depth ``[S, S]`` (m, NaN invalid) -> ``[size, size]`` by averaging the valid pixels of each area
    (NaN where an area has none)."""
    if depth.shape[0] == size and depth.shape[1] == size:
        return depth.astype(np.float32, copy=True)
    valid = valid_depth(depth)
    filled = np.where(valid, depth, 0.0).astype(np.float32)
    total = cv2.resize(filled, (size, size), interpolation=cv2.INTER_AREA)
    weight = cv2.resize(valid.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    out = np.full((size, size), np.nan, np.float32)
    ok = weight > 1e-3
    out[ok] = total[ok] / weight[ok]
    return out


def _resize_mask(mask: np.ndarray, size: int) -> np.ndarray:
    if mask.shape[0] == size:
        return mask.copy()
    return cv2.resize(mask.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA) >= 0.5


def unseen_pixels(window: CropWindow, shape: tuple[int, int], size: int) -> np.ndarray | None:
    """[size, size] bool: the crop pixels (of ``window`` resampled to ``size``) any part of which lies outside an
    image of ``shape`` (H, W); None when the window lies inside the image."""
    h, w = shape
    if window.x0 >= 0 and window.y0 >= 0 and window.x0 + window.side <= w and window.y0 + window.side <= h:
        return None
    cols, rows = window.pixel_axes()
    outside = (cols < 0) | (cols >= w) | (rows < 0) | (rows >= h)
    if window.side == size:
        return outside
    return cv2.resize(outside.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA) > 0


def _resize_rgb(rgb: np.ndarray, size: int) -> np.ndarray:
    if rgb.shape[0] == size:
        return rgb
    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)


def fit_table(depth: np.ndarray, table_mask: np.ndarray, window: CropWindow, mode: str = "plane",
              rejection_m: float = 0.01) -> TableModel | None:
    """Table model from the window's valid ``table_mask`` pixels (window-sized arrays); None without any."""
    flat = np.asarray(depth).reshape(-1)
    idx = np.flatnonzero(np.asarray(table_mask).reshape(-1))
    z = flat[idx]
    ok = np.isfinite(z) & (z > 0)
    if not ok.any():
        return None
    idx, z = idx[ok], z[ok].astype(np.float64)
    if mode == "median" or z.size < MIN_TABLE_PIXELS:
        return TableModel.constant(float(np.median(z)))
    if z.size > 4000:  # a regular subsample is plenty for three parameters
        step = int(math.ceil(z.size / 4000))
        idx, z = idx[::step], z[::step]
    rows, cols = np.divmod(idx, window.side)
    u = (cols + window.x0).astype(np.float64)
    v = (rows + window.y0).astype(np.float64)
    inv_z = 1.0 / z
    keep = np.ones(z.size, bool)
    coef = (0.0, 0.0, 0.0)
    for _ in range(2):
        coef = _fit_plane(u[keep], v[keep], inv_z[keep])
        pred = 1.0 / np.maximum(coef[0] * u + coef[1] * v + coef[2], 1e-6)
        new_keep = np.abs(pred - z) < rejection_m
        if new_keep.sum() < MIN_TABLE_PIXELS or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return TableModel(*coef)


def _fit_plane(u: np.ndarray, v: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (a, b, c) of y = a u + b v + c: the normal equations of the centred coordinates (well
    conditioned for pixel coordinates), `numpy.linalg.lstsq`'s minimum-norm answer when the points are collinear."""
    um, vm, ym = u.mean(), v.mean(), y.mean()
    du, dv, dy = u - um, v - vm, y - ym
    suu, svv, suv = float(du @ du), float(dv @ dv), float(du @ dv)
    det = suu * svv - suv * suv
    if det <= 1e-9 * max(suu * svv, 1e-300):
        coef, *_ = np.linalg.lstsq(np.column_stack([u, v, np.ones_like(u)]), y, rcond=None)
        return float(coef[0]), float(coef[1]), float(coef[2])
    suy, svy = float(du @ dy), float(dv @ dy)
    a = (svv * suy - suv * svy) / det
    b = (suu * svy - suv * suy) / det
    return float(a), float(b), float(ym - a * um - b * vm)


def instance_box(labels: np.ndarray, instance_id: int, boxes: Boxes | None = None) -> tuple[int, int, int, int]:
    """(x, y, w, h) of the instance's pixels, from ``boxes`` (`instances.instance_boxes`) when given. ValueError
    when the instance is not in the label image."""
    if boxes is not None:
        if instance_id not in boxes:
            raise ValueError(f"instance {instance_id} is not in the label image")
        rows, cols = boxes[instance_id]
        return cols.start, rows.start, cols.stop - cols.start, rows.stop - rows.start
    box = mask_box(np.asarray(labels) == instance_id)
    if box is None:
        raise ValueError(f"instance {instance_id} is not in the label image")
    rows, cols = box
    return cols.start, rows.start, cols.stop - cols.start, rows.stop - rows.start


def local_mask(labels: np.ndarray, instance_id: int, boxes: Boxes | None = None,
               pad: int = 8) -> tuple[np.ndarray, tuple[int, int]]:
    """The instance's mask cut out of the label image around its box (``pad`` px more on each side, the cut-out
    starting at even pixel coordinates, see `clearance.turned_grasps`) and the image pixel of its corner."""
    x, y, w, h = instance_box(labels, instance_id, boxes)
    x0, y0 = max(x - pad, 0) // 2 * 2, max(y - pad, 0) // 2 * 2
    return labels[y0:y + h + pad, x0:x + w + pad] == instance_id, (x0, y0)


@dataclass(frozen=True)
class CropMaker:
    """Builds the crops: ``crop_size`` px, the instance window's ``instance_margin`` (share of the longest box side on
    each side), the fill's ``background`` model (one of `BACKGROUND_MODES`) and ``background_margin_m``;
    `configs.InstanceGraspConfig.crop_maker` makes it of a detector's settings."""

    crop_size: int
    instance_margin: float
    background: str
    background_margin_m: float

    def scene_windows(self, width: int, height: int, mode: str = "centre") -> list[CropWindow]:
        """Crop windows of a ``width`` x ``height`` image for scene detection (``mode``: one of `SCENE_MODES`):
        ``'centre'``, one ``crop_size`` window around the image centre at the native resolution (the 224 x 224
        "monozone" of MCIGP / GR-ConvNet); ``'tiles'``, overlapping ``crop_size`` windows covering the image."""
        s = self.crop_size
        if mode == "centre":
            return [CropWindow((width - s) // 2, (height - s) // 2, s, s)]

        def starts(length: int) -> list[int]:
            if length <= s:
                return [(length - s) // 2]
            n = int(math.ceil((length - s) / (0.9 * s))) + 1
            return [int(round(k * (length - s) / (n - 1))) for k in range(n)]
        return [CropWindow(x, y, s, s) for y in starts(height) for x in starts(width)]

    def scene_crop(self, depth: np.ndarray, rgb: np.ndarray | None, window: CropWindow) -> Crop:
        d = window_slice(depth, window, np.nan)
        colour = None if rgb is None else _resize_rgb(window_slice(rgb, window, 0), self.crop_size)
        return Crop(window, resize_depth(d, self.crop_size), colour, None)

    def window_around(self, box: tuple[int, int, int, int]) -> CropWindow:
        """The instance window of a box (x, y, w, h): centred on it, side max(crop_size, (1 + 2 margin) * longest
        box side)."""
        x, y, w, h = box
        side = max(self.crop_size, int(math.ceil((1.0 + 2.0 * self.instance_margin) * max(w, h))))
        cx, cy = x + (w - 1) / 2.0, y + (h - 1) / 2.0
        return CropWindow(int(round(cx - (side - 1) / 2.0)), int(round(cy - (side - 1) / 2.0)), side, self.crop_size)

    def instance_crop(self, depth: np.ndarray, labels: np.ndarray, rgb: np.ndarray | None, instance_id: int,
                      boxes: Boxes | None = None, neighbours: bool = False) -> Crop | None:
        """The masked crop of one instance; None when the instance has no valid depth (nothing to grasp).
        ``boxes``: `instances.instance_boxes` of ``labels``, when the caller has them. ``neighbours``: also resample
        the other instances' depth.

        As the Fast UOIS robot experiment, only the instance's depth is kept; every other pixel (other objects, the
        table, the parts of the window outside the image) is replaced by the **table surface fitted under the
        instance**: a plane ``1/Z = a u + b v + c`` (exact for a planar table under a pinhole camera) fitted to the
        valid non-object pixels (label 0) of the window, with one round of outlier rejection
        (``background='plane'``); with fewer than `MIN_TABLE_PIXELS` such pixels or ``background='median'`` their
        median depth; with none the instance's largest depth + ``background_margin_m``. Invalid pixels inside the
        instance get the instance's median depth. The window is centred on the instance's bounding box with the
        side ``max(crop_size, (1 + 2 instance_margin) * longest box side)`` and resampled by NaN-aware area
        averaging (a window is never smaller than ``crop_size``, so objects are never enlarged). For a net with
        context channels the crop also holds the other instances' depth and a window's unseen pixels."""
        window = self.window_around(instance_box(labels, instance_id, boxes))
        d = window_slice(depth, window, np.nan)
        lab = window_slice(labels, window, -1)
        mask = lab == instance_id
        inst_depth = d[mask & valid_depth(d)]
        if inst_depth.size == 0:
            return None
        table = fit_table(d, lab == 0, window, self.background)
        if table is None:
            table = TableModel.constant(float(inst_depth.max()) + self.background_margin_m)
        filled = table.depth(*window.pixel_axes()).astype(np.float32)
        filled[mask] = np.where(valid_depth(d[mask]), d[mask], np.float32(np.median(inst_depth)))
        colour = None
        if rgb is not None:
            c = window_slice(rgb, window, 0).astype(np.float32)
            c[~mask] = 127.5 if np.issubdtype(rgb.dtype, np.integer) else 0.5
            colour = _resize_rgb(c, self.crop_size)
            if np.issubdtype(rgb.dtype, np.integer):
                colour = colour / 255.0
        others = None
        if neighbours:  # the other instances' pixels only
            others = resize_depth(np.where((lab > 0) & ~mask, d, np.float32(np.nan)), self.crop_size)
        return Crop(window, resize_depth(filled, self.crop_size), colour, _resize_mask(mask, self.crop_size),
                    instance_id, table, unseen_pixels(window, depth.shape, self.crop_size), others)
