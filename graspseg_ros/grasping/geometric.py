"""Model-free grasp detection on instance masks (method ``mask_geometry``): hand-made grasp maps instead of the net.

`MaskGeometryMaps` is a map predictor of `detector.GraspDetector` (instance mode only): the jaws close across the
narrow side of the object, at its middle. Everything but the maps (crop, table fill, peaks, 3D, width cap, clearance
check) is the detector's. Crop pixels, depths in metres; the method, its top band and its rule for objects cut off by
the image border are described in docs/grasping.md.
"""
from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.crops import Crop
from graspseg_ros.grasping.grasp_maps import GraspMaps, peak_pixel, peak_quality
from graspseg_ros.grasping.rectangles import wrap_angle
from graspseg_ros.instances import mask_box

__all__ = ["MaskGeometryMaps", "chord_maps", "closing_axis_angle", "cut_lengthwise", "mask_grasp_maps", "rim_centre",
           "rim_grasp_maps", "top_height_mask", "top_surface_mask", "touches_unseen"]

TOP_PERCENTILE = 5.0  # the depth percentile of an instance taken as its nearest surface (robust to stray pixels)


def closing_axis_angle(mask: np.ndarray) -> float | None:
    """Angle (rad, [-pi/2, pi/2), from image +u towards +v) of the short side of the minimum-area rectangle around
    the largest outer contour of ``mask`` ([H, W] bool); None for an empty mask. For a square-ish outline either side
    may come out."""
    contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    largest = max(contours, key=lambda c: (cv2.contourArea(c), len(c)))
    corners = cv2.boxPoints(cv2.minAreaRect(largest)).astype(np.float64)
    side_a, side_b = corners[1] - corners[0], corners[2] - corners[1]
    short = side_a if np.hypot(*side_a) <= np.hypot(*side_b) else side_b
    return wrap_angle(math.atan2(float(short[1]), float(short[0])))


def _row_runs(samples: np.ndarray, stops: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every True pixel of a bool [R, C] image: the length (px) of the run of True along its row that holds it,
    a tent (0..1] that is 1 at the run's middle and 1 / length at its end pixels, and whether the run is **cut**:
    the pixel just before its start or just after its end is True in ``stops`` (bool [R, C]; None: no run is cut);
    0 / False on False pixels."""
    rows, cols = samples.shape
    padded = np.zeros((rows, cols + 2), bool)
    padded[:, 1:-1] = samples
    flat = padded.ravel()
    # each run's start (+1 step) and end (-1 step: the first False after it) alternate in raster order, as rows are
    # padded and runs never wrap
    changes = np.flatnonzero(np.diff(flat.view(np.int8))) + 1
    starts, ends = changes[0::2], changes[1::2]
    length = np.zeros(flat.size, np.float32)
    tent = np.zeros(flat.size, np.float32)
    cut = np.zeros(flat.size, bool)
    if starts.size:
        idx = np.flatnonzero(flat)  # the True pixels in raster order: the runs one after the other
        runs = ends - starts
        n = np.repeat(runs.astype(np.float32), runs)  # per True pixel: the length of its run
        pos = (np.arange(idx.size) - np.repeat(np.cumsum(runs) - runs, runs)).astype(np.float32)  # place in it
        length[idx] = n
        tent[idx] = 1.0 - np.abs(pos - (n - 1.0) / 2.0) / (n / 2.0)
        if stops is not None:
            stop = np.zeros((rows, cols + 2), bool)
            stop[:, 1:-1] = stops
            stop_flat = stop.ravel()
            cut[idx] = np.repeat(stop_flat[starts - 1] | stop_flat[ends], runs)
    shape = (rows, cols + 2)
    return length.reshape(shape)[:, 1:-1], tent.reshape(shape)[:, 1:-1], cut.reshape(shape)[:, 1:-1]


def chord_maps(mask: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Chords of ``mask`` ([H, W] bool) through each of its pixels, along the axis at ``angle`` (rad, image +u towards
    +v) and across it: (closing chord length px, closing tent, cross chord length px, cross tent), [H, W] float32
    each, 0 off the mask (tents as `_row_runs`: 1 at the chord's middle)."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be a 2-D [H, W] image, got shape {m.shape}")
    (vv, uu), values = _chord_values(m, angle)
    out = []
    for v in values[:4]:
        image = np.zeros(m.shape, np.float32)
        image[vv, uu] = v
        out.append(image)
    return out[0], out[1], out[2], out[3]


def _chord_values(m: np.ndarray, angle: float,
                  unseen: np.ndarray | None = None) -> tuple[tuple[np.ndarray, np.ndarray], list[np.ndarray]]:
    """`chord_maps` at the mask's pixels only: ((rows, cols) of the True pixels of ``m`` in raster order, [closing
    chord, closing tent, cross chord, cross tent, closing chord cut, cross chord cut] there, float32 each). A chord is
    cut (1) where the sample just beyond one of its ends is in ``unseen`` ([H, W] bool, pixels the camera does not see;
    None: none is cut): the object may go on there, and the chord's length is only a lower bound."""
    h, w = m.shape
    cu, cv_ = float((w - 1) // 2), float((h - 1) // 2)  # a pixel centre: an axis-aligned grid hits pixel centres
    box = mask_box(m)
    if box is None:
        empty = np.zeros(0, np.int64)
        return (empty, empty), [np.zeros(0, np.float32) for _ in range(5)]
    box_rows, box_cols = box
    vv, uu = np.nonzero(m[box])  # raster order, as np.nonzero(m): every True pixel lies in the box
    vv += box_rows.start
    uu += box_cols.start
    c, s = math.cos(angle), math.sin(angle)
    du, dv = uu - cu, vv - cv_
    # the turned grid: samples at whole steps a along the axis (columns) and b across it (rows) from the grid centre
    # (cu, cv_), the nearest sample of each mask pixel at (rint(along), rint(across)). It spans the mask's nearest
    # samples and 2 more on each side: a sample that lands on the mask lies within 1 step of a mask pixel's nearest
    # sample, so every run of on-mask samples, the off-mask sample past each of its ends (where `_row_runs` looks for
    # a cut) and the 3 x 3 samples around each mask pixel's nearest one lie inside; samples beyond would all be off
    # the mask, and the runs are those of an unbounded grid
    near_a = np.rint(du * c + dv * s).astype(np.int64)
    near_b = np.rint(-du * s + dv * c).astype(np.int64)
    a0, b0 = int(near_a.min()) - 2, int(near_b.min()) - 2
    steps_a = np.arange(a0, int(near_a.max()) + 3, dtype=np.float32)
    steps_b = np.arange(b0, int(near_b.max()) + 3, dtype=np.float32)
    a, b = steps_a[None, :], steps_b[:, None]
    map_u = (cu + a * c - b * s).astype(np.float32)
    map_v = (cv_ + a * s + b * c).astype(np.float32)
    samples = cv2.remap(m.view(np.uint8), map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0) > 0
    stops = None if unseen is None else cv2.remap(
        np.asarray(unseen, dtype=np.uint8), map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
        borderValue=0) > 0
    along_len, along_tent, along_cut = _row_runs(samples, stops)
    cross_len, cross_tent, cross_cut = (x.T for x in _row_runs(
        np.ascontiguousarray(samples.T), None if stops is None else np.ascontiguousarray(stops.T)))
    # back to image pixels: nearest turned sample; a mask pixel whose nearest sample fell off the mask (edge pixels
    # only) takes the largest value of the 3 x 3 samples around it
    cols, rows = near_a - a0, near_b - b0
    edge = np.flatnonzero(~samples[rows, cols])
    near_r = rows[edge, None] + np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1])
    near_c = cols[edge, None] + np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1])
    out = []
    for grid in (along_len, along_tent, cross_len, cross_tent, along_cut.astype(np.float32),
                 cross_cut.astype(np.float32)):
        values = grid[rows, cols]
        if edge.size:
            values[edge] = grid[near_r, near_c].max(axis=1)
        out.append(values)
    return (vv, uu), out


def _border_stops(unseen: np.ndarray) -> np.ndarray:
    """The pixels within 1 px of ``unseen``: a chord whose next sample lands there is cut (`_chord_values`)."""
    return cv2.dilate(np.asarray(unseen, np.uint8), np.ones((3, 3), np.uint8)) > 0


def mask_grasp_maps(mask: np.ndarray | None, depth_m: np.ndarray, metres_per_px_at_1m: float, max_width_m: float,
                    max_width_px: float, *, angle: float | None = None,
                    unseen: np.ndarray | None = None) -> GraspMaps:
    """The geometric maps of one crop (crop pixels):

    * closing axis θ (``angle``, else `closing_axis_angle` of the mask), one for the whole crop;
    * chords: the mask is sampled (nearest neighbour, 1 px spacing) on a grid turned by θ; the run of mask samples
      through a pixel along a row is its closing chord, along a column its cross chord;
    * width = closing chord (px) / ``max_width_px``;
    * quality in [0, 1] = tent(position along the closing chord) * tent(position along the cross chord): 1 at the
      middle of both, 0 off the mask, where the depth is invalid and where the chord's metric width
      ``chord * metres_per_px_at_1m * Z`` exceeds ``max_width_m``;
    * cos2 / sin2 = cos 2θ, sin 2θ everywhere.

    The quality is a geometric score, not a success probability: a round object of radius r px peaks at about 1
    after smoothing when r is much larger than the smoothing sigma.

    mask: [S, S] bool (None or empty: all-zero maps); depth_m: [S, S] metres (NaN invalid); metres_per_px_at_1m:
    metres one crop pixel spans at Z = 1 m (window scale / f); max_width_m: the largest metric chord still graspable;
    max_width_px: the width map's normaliser; angle: the closing axis (rad; None: `closing_axis_angle` of the mask);
    unseen: [S, S] bool, the crop pixels outside the camera image (None: none), where a closing chord that ends
    within 1 px of them gets quality 0 (cut by the image border, its length is only a lower bound)."""
    depth = np.asarray(depth_m, dtype=np.float32)
    zeros = np.zeros(depth.shape, np.float32)
    if angle is None and mask is not None:
        angle = closing_axis_angle(mask)
    if mask is None or angle is None:
        return GraspMaps(zeros, zeros.copy(), zeros.copy(), zeros.copy(), max_width_px)
    stops = None if unseen is None else _border_stops(unseen)
    # both maps are 0 off the mask: computed at the mask's pixels only
    (vv, uu), (chord, along, _, cross, cut, _) = _chord_values(np.asarray(mask, dtype=bool), angle, stops)
    z = depth[vv, uu]
    with np.errstate(invalid="ignore"):
        metric = chord * z * np.float32(metres_per_px_at_1m)
        fits = np.isfinite(z) & (z > 0) & (metric <= max_width_m) & (cut == 0)
    quality = zeros
    quality[vv, uu] = np.clip(np.where(fits, along * cross, 0.0).astype(np.float32), 0.0, 1.0)
    width = np.zeros(depth.shape, np.float32)
    width[vv, uu] = (chord / np.float32(max_width_px)).astype(np.float32)
    return GraspMaps(quality, np.full(depth.shape, math.cos(2.0 * angle), np.float32),
                     np.full(depth.shape, math.sin(2.0 * angle), np.float32), width, float(max_width_px))


def cut_lengthwise(quality: np.ndarray, mask: np.ndarray, unseen: np.ndarray | None, angle: float,
                   width_m: np.ndarray, max_width_m: float) -> np.ndarray:
    """``quality`` ([S, S]) with 0 where the cross chord (along the object, across the closing axis ``angle``) ends
    at ``unseen`` and the object is at most ``max_width_m`` wide there (``width_m``, its closing chord in m; NaN:
    not narrow): where its middle lies is not known, and a long light object (a fork, a spoon) held away from its
    middle slips out; another view may show it whole. A wide object keeps its grasps."""
    if unseen is None or not np.any(unseen):
        return quality
    (vv, uu), values = _chord_values(np.asarray(mask, dtype=bool), angle, _border_stops(unseen))
    out = np.array(quality, np.float32, copy=True)
    with np.errstate(invalid="ignore"):
        narrow = np.asarray(width_m, np.float32)[vv, uu] <= max_width_m
    drop = (values[5] > 0) & narrow
    out[vv[drop], uu[drop]] = 0.0
    return out


def touches_unseen(mask: np.ndarray, unseen: np.ndarray | None, margin_px: int = 3) -> bool:
    """True when a pixel of ``mask`` lies within ``margin_px`` px of ``unseen`` (both [S, S] bool; None: nothing
    unseen): the instance is cut off by the image border. With the default margin no closing chord of a mask that
    does not touch is cut (`mask_grasp_maps` cuts chords ending within 1 px of ``unseen``, a sample beyond the end
    lies within 1.5 px of it)."""
    if unseen is None or not np.any(unseen):
        return False
    size = 2 * int(margin_px) + 1
    near = cv2.dilate(np.asarray(unseen, np.uint8), np.ones((size, size), np.uint8)) > 0
    return bool(np.any(near & np.asarray(mask, bool)))


def _top_band(mask: np.ndarray, values: np.ndarray, valid: np.ndarray, band_m: float,
              top_is_low: bool) -> np.ndarray | None:
    """The pixels of ``mask`` (with ``valid`` ``values``) within ``band_m`` of its top: the `TOP_PERCENTILE`-th
    percentile of the values from the top's side (the lowest depths when ``top_is_low``, else the highest heights);
    None when that leaves out nothing or keeps nothing (or no value is valid)."""
    with np.errstate(invalid="ignore"):
        if not valid.any():
            return None
        if top_is_low:
            top = valid & (values <= np.percentile(values[valid], TOP_PERCENTILE) + band_m)
        else:
            top = valid & (values >= np.percentile(values[valid], 100.0 - TOP_PERCENTILE) - band_m)
    kept = int(top.sum())
    return top if 0 < kept < int(mask.sum()) else None


def top_surface_mask(mask: np.ndarray, depth_m: np.ndarray, band_m: float) -> np.ndarray | None:
    """The pixels of ``mask`` whose depth lies within ``band_m`` of its nearest surface (the `TOP_PERCENTILE`-th
    percentile of its valid depths); None when that leaves out nothing or keeps nothing (or no depth is valid)."""
    mask = np.asarray(mask, dtype=bool)
    depth = np.asarray(depth_m, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = mask & np.isfinite(depth) & (depth > 0)
    return _top_band(mask, depth, valid, band_m, top_is_low=True)


def top_height_mask(mask: np.ndarray, height_m: np.ndarray, band_m: float) -> np.ndarray | None:
    """`top_surface_mask` by height above the table (``height_m`` [S, S], m, NaN invalid) instead of depth: the
    pixels of ``mask`` within ``band_m`` below its highest surface (the (100 - `TOP_PERCENTILE`)-th percentile of its
    heights); from a tilted view a plate's rim lies at one height, not at one depth."""
    mask = np.asarray(mask, dtype=bool)
    height = np.asarray(height_m, dtype=np.float32)
    return _top_band(mask, height, mask & np.isfinite(height), band_m, top_is_low=False)


def rim_centre(mask: np.ndarray, band: np.ndarray, min_fraction: float = 0.05) -> tuple[float, float] | None:
    """Where ``band`` (the top band of ``mask``, both [S, S] bool) encloses pixels of ``mask`` outside it that make up
    at least ``min_fraction`` of the band's area, the band is a rim around a lower inside (a bowl, a plate): the
    (column, row) centroid of that inside; None for the top of a solid object."""
    band_u8 = np.asarray(band, np.uint8)
    contours, _ = cv2.findContours(band_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    filled = np.zeros_like(band_u8)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    rows, cols = np.nonzero((filled > 0) & ~np.asarray(band, bool) & np.asarray(mask, bool))
    if rows.size == 0 or rows.size < min_fraction * int(band_u8.sum()):
        return None
    return float(cols.mean()), float(rows.mean())


RIM_SECTORS = 12  # closing axes of a rim's maps, one per 15 degrees


def rim_grasp_maps(rim: np.ndarray, centre: tuple[float, float], depth_m: np.ndarray, metres_per_px_at_1m: float,
                   max_width_m: float, max_width_px: float, unseen: np.ndarray | None = None) -> GraspMaps:
    """`mask_grasp_maps` of a rim (``rim`` [S, S] bool) with the closing axis across its wall at every pixel: the
    direction from ``centre`` (column, row) to the pixel, to the nearest of `RIM_SECTORS` axes; each sector's
    pixels take that axis's maps."""
    rim = np.asarray(rim, bool)
    zeros = np.zeros(rim.shape, np.float32)
    quality, width, cos2, sin2 = zeros, zeros.copy(), zeros.copy(), zeros.copy()
    rows, cols = np.nonzero(rim)
    radial = np.arctan2(rows - centre[1], cols - centre[0])
    sector = np.rint(np.mod(radial, math.pi) / (math.pi / RIM_SECTORS)).astype(np.int64) % RIM_SECTORS
    for k in np.unique(sector):
        angle = wrap_angle(k * math.pi / RIM_SECTORS)
        maps = mask_grasp_maps(rim, depth_m, metres_per_px_at_1m, max_width_m, max_width_px, angle=angle,
                               unseen=unseen)
        r, c = rows[sector == k], cols[sector == k]
        quality[r, c], width[r, c] = maps.quality[r, c], maps.width[r, c]
        cos2[r, c], sin2[r, c] = math.cos(2.0 * angle), math.sin(2.0 * angle)
    return GraspMaps(quality, cos2, sin2, width, float(max_width_px))


class MaskGeometryMaps:
    """The geometric maps of instance crops (`mask_grasp_maps`, `_crop_maps`), a map predictor of
    `detector.GraspDetector`; instance mode only (a detector with these maps raises ValueError for scene detection).

    ``max_fitting_width_m`` (m): the widest metric chord still graspable (the hand's opening less the method's
    width margin); ``crop_size``: the crops' side (px; the width maps' normaliser ``max_width_px`` is sqrt(2) times
    it, the longest chord a crop can hold); ``quality_threshold`` and ``smoothing_sigma`` (crop px): the detector's
    peak search, which the cut-off rule anticipates; ``top_band_m`` and ``rim_band_m`` (m, >= 0; 0 = off): the
    bands of the top-band retries, in that order.
    """

    name = "mask_geometry"
    constant_angle = True  # one closing axis per crop (a rim's per sector): the peak search does not smooth them
    scene = False  # the maps need an instance mask
    neighbours = False
    rgb_input = False
    label_open_margin_m = 0.0  # the widths are the mask's chords: contact widths already
    summary = "model-free, from the instance masks"

    def __init__(self, max_fitting_width_m: float, crop_size: int, quality_threshold: float, smoothing_sigma: float,
                 top_band_m: float, rim_band_m: float = 0.0, cut_lengthwise_width_m: float = 0.0) -> None:
        if not (math.isfinite(max_fitting_width_m) and max_fitting_width_m > 0):
            raise ValueError(f"max_fitting_width_m must be > 0 m, got {max_fitting_width_m}")
        for name, band in (("top_band_m", top_band_m), ("rim_band_m", rim_band_m),
                           ("cut_lengthwise_width_m", cut_lengthwise_width_m)):
            if not (math.isfinite(band) and band >= 0):
                raise ValueError(f"{name} must be >= 0 m, got {band}")
        self.max_fitting_width_m = float(max_fitting_width_m)
        self.crop_size = int(crop_size)
        self.max_width_px = math.sqrt(2.0) * crop_size
        self.quality_threshold = float(quality_threshold)
        self.smoothing_sigma = float(smoothing_sigma)
        self.top_band_m = float(top_band_m)
        self.rim_band_m = float(rim_band_m)
        self.cut_lengthwise_width_m = float(cut_lengthwise_width_m)
        self.notes: list[str] = []

    def prepare(self, crops: Sequence[Crop]) -> None:
        """Nothing to prepare: the maps come from the crops themselves."""
        return None

    def predict(self, crops: Sequence[Crop], prepared: None, intrinsics: CameraIntrinsics) -> list[GraspMaps]:
        """The geometric maps of each crop from its mask and depth (`_crop_maps`)."""
        focal = intrinsics.focal_px
        return [self._whole_lengths(c, self._crop_maps(c, c.window.scale / focal), c.window.scale / focal)
                for c in crops]

    def _whole_lengths(self, crop: Crop, maps: GraspMaps, metres_per_px_at_1m: float) -> GraspMaps:
        """``maps`` with quality 0 where a narrow object (closing chord at most ``cut_lengthwise_width_m``) runs into
        the image border along its length (`cut_lengthwise`); as they are with the rule off, for a whole instance and
        for a rim's maps (their axis turns per sector)."""
        if self.cut_lengthwise_width_m <= 0 or crop.mask is None or not touches_unseen(crop.mask, crop.unseen):
            return maps
        if np.ptp(maps.cos2) > 1e-6 or np.ptp(maps.sin2) > 1e-6:
            return maps
        angle = 0.5 * math.atan2(float(maps.sin2.flat[0]), float(maps.cos2.flat[0]))
        width_m = maps.width * np.float32(maps.max_width_px * metres_per_px_at_1m) * crop.depth
        quality = cut_lengthwise(maps.quality, crop.mask, crop.unseen, angle, width_m, self.cut_lengthwise_width_m)
        return GraspMaps(quality, maps.cos2, maps.sin2, maps.width, maps.max_width_px)

    def _crop_maps(self, crop: Crop, metres_per_px_at_1m: float) -> GraspMaps:
        """The maps of one crop: for the whole mask, then its top band, then its rim band, the maps along the
        turned axis (or a rim's, across its wall) where `_turn_at_border` takes them, else those of its own axis
        when their quality reaches the threshold somewhere; else the last maps made.

        Top band: from a tilted view the mask of a box holds its side faces too, which the jaws never close on, so a
        mask that fits nowhere is tried again on its part within ``top_band_m`` of its nearest surface
        (`top_surface_mask`), then on its part within ``rim_band_m`` of its highest point above the table
        (`top_height_mask`). A band that encloses a lower inside (`rim_centre`: a bowl or a plate too wide to grasp
        whole) is a rim, closed on across its wall (`rim_grasp_maps`). Cut-off instances (`touches_unseen`): a chord
        that ends at the image border is only a lower bound of the object's width (`_turn_at_border`)."""
        limit = self.max_fitting_width_m
        cut_off = crop.mask is not None and touches_unseen(crop.mask, crop.unseen)

        def chosen(mask: np.ndarray, own: GraspMaps) -> GraspMaps | None:
            """The turned maps of ``mask`` where `_turn_at_border` takes them, else ``own`` (its maps on its own
            axis) when some pixel reaches the threshold (as the peak search tests first: no smoothing), else None."""
            if cut_off:
                turned = self._turn_at_border(crop, mask, own, metres_per_px_at_1m, limit)
                if turned is not None:
                    return turned
            return own if float(own.quality.max()) >= self.quality_threshold else None

        maps = mask_grasp_maps(crop.mask, crop.depth, metres_per_px_at_1m, limit, self.max_width_px)
        if crop.mask is None:
            return maps
        found = chosen(crop.mask, maps)
        if found is not None:
            return found
        for band, rim_only in ((self.top_band_m, False), (self.rim_band_m, True)):
            if band <= 0:
                continue
            if rim_only and crop.table is not None:
                n = crop.depth.shape[0]
                us, vs = crop.window.to_full(np.arange(n, dtype=np.float64)[None, :],
                                             np.arange(n, dtype=np.float64)[:, None])
                top = top_height_mask(crop.mask, crop.table.depth(us, vs) - crop.depth, band)
            else:
                top = top_surface_mask(crop.mask, crop.depth, band)
            if top is None:
                continue
            centre = rim_centre(crop.mask, top)
            if centre is None and rim_only:
                continue
            if centre is None:
                maps = mask_grasp_maps(top, crop.depth, metres_per_px_at_1m, limit, self.max_width_px)
                found = chosen(top, maps)
            else:
                maps = rim_grasp_maps(top, centre, crop.depth, metres_per_px_at_1m, limit, self.max_width_px,
                                      crop.unseen)
                found = maps if float(maps.quality.max()) >= self.quality_threshold else None
            if found is not None:
                return found
        return maps

    def _turn_at_border(self, crop: Crop, mask: np.ndarray, own: GraspMaps, metres_per_px_at_1m: float,
                        limit: float) -> GraspMaps | None:
        """For an instance cut off by the image border (``mask``: its whole mask or its top band, ``own``: the maps
        on that mask's own axis): the maps along the axis turned by 90 degrees, when the best pixel of ``own`` (its
        smoothed quality's maximum; any pixel when none reaches the threshold) lies on a cut closing chord, and the
        turned maps (quality 0 on their own cut chords) reach the threshold and every chord of ``mask`` along the
        turned axis fits; else None."""
        peak = peak_pixel(own, self.smoothing_sigma, crop.mask)
        angle = closing_axis_angle(mask)
        if peak is None or angle is None:
            return None
        if peak[2] >= self.quality_threshold:
            whole = mask_grasp_maps(mask, crop.depth, metres_per_px_at_1m, limit, self.max_width_px,
                                    angle=angle, unseen=crop.unseen)
            row, col = peak[0], peak[1]
            if not (mask[row, col] and whole.quality[row, col] == 0 and own.quality[row, col] > 0):
                return None  # the best grasp's chord is whole (or not on this mask): nothing to turn away from
        turned = mask_grasp_maps(mask, crop.depth, metres_per_px_at_1m, limit, self.max_width_px,
                                 angle=wrap_angle(angle + math.pi / 2.0), unseen=crop.unseen)
        if peak_quality(turned, self.smoothing_sigma, crop.mask) < self.quality_threshold:
            return None
        chord_m = turned.width[mask] * np.float32(self.max_width_px * metres_per_px_at_1m) * crop.depth[mask]
        with np.errstate(invalid="ignore"):
            fits = not bool(np.any(chord_m > limit))  # NaN depth never rules it out
        return turned if fits else None
