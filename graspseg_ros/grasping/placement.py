"""From a crop's grasp maps to 3D grasps: the peaks, their surface depth, the TCP, the rectangle in the image.

`PeakSearch` finds the peaks of a crop's maps (crop pixels), `GraspPlacement` turns them into full-image rectangles
and 3D grasps in the camera optical frame (and cuts widths to the instance mask's chord, MCIGP's width refinement
without its re-centring), `suppress` keeps the best ones apart.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import mask_chord_px
from graspseg_ros.grasping.crops import Boxes, Crop, TableModel, local_mask
from graspseg_ros.grasping.grasp_maps import GraspMaps, detect_grasps, smoothing_reach_px
from graspseg_ros.grasping.rectangles import Grasp3D, GraspRectangle, rectangle_to_grasp
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.instances import mask_box


@dataclass(frozen=True)
class Grasp2D3D:
    """One detected grasp: the rectangle in full-image pixels (its ``quality`` = ``quality``), the quality (0..1),
    the 3D grasp in the camera optical frame, the surface depth (m) it was placed under, and the instance it was
    detected on (-1 = scene detection / unassigned)."""

    rectangle: GraspRectangle
    quality: float
    grasp: Grasp3D
    surface_depth_m: float
    instance_id: int = -1

    @property
    def position(self) -> np.ndarray:
        """TCP (3,) in the camera optical frame (m)."""
        return self.grasp.position

    @property
    def quaternion(self) -> np.ndarray:
        """Grasp frame orientation (x, y, z, w) in the camera optical frame."""
        return self.grasp.quaternion

    @property
    def width_m(self) -> float:
        """Pad opening (m)."""
        return float(self.grasp.width)


@dataclass(frozen=True)
class PeakSearch:
    """Peak detection on a crop's maps (crop pixels): Gaussian smoothing of quality and angle, peaks over
    ``quality_threshold`` at least ``nms_distance_px`` apart, ``top_k`` (instance mode: peaks only on the instance's
    mask). ``angle_smoothing_sigma``: of the cos 2θ / sin 2θ maps (0 for maps that are constant per crop)."""

    quality_threshold: float
    top_k: int
    nms_distance_px: int
    smoothing_sigma: float
    angle_smoothing_sigma: float

    def margin_px(self) -> int:
        """Margin around the instance mask that `find` keeps: a peak lies on the mask, its suppression window
        (``nms_distance_px``) and its refinement window (2 ``nms_distance_px``, at least 2) must see smoothed values
        that are exact, i.e. whose smoothing kernels lie inside the kept part, and 2 px for rounding."""
        reach = max(smoothing_reach_px(self.smoothing_sigma), smoothing_reach_px(self.angle_smoothing_sigma),
                    smoothing_reach_px(1.0))  # 1.0: the width's smoothing (detect_grasps' width_sigma)
        return max(2, 2 * self.nms_distance_px) + reach + 2

    def find(self, maps: GraspMaps, mask: np.ndarray | None) -> list[GraspRectangle]:
        """`grasp_maps.detect_grasps` on one crop's maps (crop pixels). With an instance mask only the part of the
        maps around it is searched, with a margin (`margin_px`) that makes every value the search reads the same as
        on the whole crop: the result is that of the whole crop. A quality map below the threshold everywhere has no
        peaks (smoothing never raises the maximum): skipped."""
        if not float(np.max(maps.quality, initial=-np.inf)) >= self.quality_threshold:
            return []
        offset = (0, 0)
        if mask is not None:
            box = mask_box(mask)
            if box is None:
                return []
            pad = self.margin_px()
            h, w = mask.shape
            # even corners: centres half-way between pixels round (to even) onto the same pixels as on the whole crop
            r0, r1 = max(box[0].start - pad, 0) // 2 * 2, min(box[0].stop + pad, h)
            c0, c1 = max(box[1].start - pad, 0) // 2 * 2, min(box[1].stop + pad, w)
            if (r1 - r0) * (c1 - c0) < h * w:
                window = (slice(r0, r1), slice(c0, c1))
                maps = GraspMaps(maps.quality[window], maps.cos2[window], maps.sin2[window], maps.width[window],
                                 maps.max_width_px)
                mask, offset = mask[window], (c0, r0)
        rects = detect_grasps(maps, self.top_k, self.quality_threshold, self.nms_distance_px, height_px=1.0,
                              mask=mask, quality_sigma=self.smoothing_sigma, angle_sigma=self.angle_smoothing_sigma)
        if offset != (0, 0):
            rects = [dataclasses.replace(r, u=r.u + offset[0], v=r.v + offset[1]) for r in rects]
        return rects


def suppress(grasps: Sequence[Grasp2D3D], nms_distance_px: float, top_k: int) -> list[Grasp2D3D]:
    """Best first, each more than ``nms_distance_px`` (full-image px) from every better one, at most ``top_k``."""
    kept: list[Grasp2D3D] = []
    for g in sorted(grasps, key=lambda g: -g.quality):
        if all(math.hypot(g.rectangle.u - k.rectangle.u, g.rectangle.v - k.rectangle.v) > nms_distance_px
               for k in kept):
            kept.append(g)
            if len(kept) == top_k:
                break
    return kept


def table_normal(table: TableModel, intrinsics: CameraIntrinsics) -> np.ndarray:
    """n (camera frame, not unit) of the table plane 1/Z = a u + b v + c written as n . P = 1; it points from the
    camera into the table."""
    return np.array([table.a * intrinsics.fx, table.b * intrinsics.fy,
                     table.a * intrinsics.cx + table.b * intrinsics.cy + table.c])


def tip_depth_limits(table: TableModel, u: np.ndarray, v: np.ndarray, angle: np.ndarray, opening_m: np.ndarray,
                     intrinsics: CameraIntrinsics, hand: GripperSpec, clearance_m: float) -> np.ndarray:
    """The deepest TCP depth (m, optical Z; NaN where the table plane is not in front of the ray) of grasps at image
    pixels (u, v), approach along the optical axis, closing axis at ``angle`` (rad, image +u towards +v), the jaws
    open ``opening_m``, at which every corner of both finger tips (``hand.tip_beyond_tcp_m`` past the TCP,
    ``finger_thickness_m`` outwards from the pads, ``finger_width_m`` across) stays ``clearance_m`` above
    ``table``. The TCP moves along its viewing ray. Seen from straight above that is the table's depth less the
    clearance and the tips' reach; from a tilted view the finger on the side that slopes down towards the table
    reaches it first, by up to (opening / 2 + thickness) * sin(tilt)."""
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    n = table_normal(table, intrinsics)  # the camera (P = 0) lies on the plane's n . P < 1 side
    norm = float(np.linalg.norm(n))
    u, v, angle, opening = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (u, v, angle, opening_m)))
    n_ray = n[0] * (u - cx) / fx + n[1] * (v - cy) / fy + n[2]  # = 1 / the table's depth along the ray
    closing = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)
    across = np.stack([np.sin(angle), -np.cos(angle), np.zeros_like(angle)], axis=-1)
    closing_n, across_n = closing @ n, across @ n
    # the corner that reaches deepest towards the table: the largest n . offset over both fingers' tip corners
    reach = (np.abs(closing_n) * (opening / 2.0 + hand.finger_thickness_m) + np.abs(across_n) * hand.finger_width_m
             / 2.0 + n[2] * hand.tip_beyond_tcp_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = (1.0 - clearance_m * norm - reach) / n_ray
    return np.where(n_ray > 1e-9, limit, np.nan)


@dataclass(frozen=True)
class GraspPlacement:
    """How a crop rectangle becomes a 3D grasp. ``label_open_margin_m``: how much wider than the contact width the
    predicted widths are (a net trained on jaw openings); subtracted at the TCP depth.

    The rectangle is mapped back to full-image pixels (centre and width scaled by the window's resampling factor);
    surface depth = median of the valid depths in a ``depth_window_px`` square around the centre (instance mode: only
    the instance's pixels), else the crop's resampled depth there (grasps without a depth are dropped); TCP depth =
    surface + ``grasp_depth_offset_m`` (the pads close below the top of the object), in instance mode `tcp_depths`:
    the finger tips stay ``table_clearance_m`` above the table under the centre. The TCP is the
    back-projection of the centre at the TCP depth, approach = camera +z (`at_table` turns a grasp the table holds up
    to the table's normal once the clearance check has passed it), closing axis = the rectangle's angle,
    width (m) = width (px) * Z_tcp / f less ``label_open_margin_m`` (`rectangles.rectangle_to_grasp`) capped at
    ``max_width_m``; the rectangle's height (jaw size, px) = ``jaw_size_m`` * f / Z_tcp.
    """

    grasp_depth_offset_m: float
    table_clearance_m: float
    hand: GripperSpec  # where the finger tips lie around the TCP
    depth_window_px: int
    jaw_size_m: float
    max_width_m: float
    label_open_margin_m: float
    hollow_depth_m: float = 0.0  # > 0: `grasp_surfaces` places a grasp over a hollow under the rim

    def tcp_depths(self, surface: np.ndarray, table: TableModel | None, u: np.ndarray, v: np.ndarray,
                   angle: np.ndarray, width_px: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        """The TCP depth (m) of grasps at image pixels (u, v) with closing-axis angle ``angle`` (rad) and width
        ``width_px`` whose surface depth is ``surface`` (arrays or floats): surface + ``grasp_depth_offset_m``, raised
        until every finger tip of the open hand is ``table_clearance_m`` above ``table`` (`tip_depth_limits`; None:
        no table known), but never so far that the tips stay above the surface (a wrong table nearer than the
        object). On an object thinner than about 1 cm the TCP lies above its top and the pads close on its sides
        from the tips up."""
        surface = np.asarray(surface, np.float64)
        tcp = surface + self.grasp_depth_offset_m
        if table is None:
            return tcp
        opening = np.minimum(np.asarray(width_px, np.float64) * tcp / intrinsics.focal_px + self.hand.open_margin_m,
                             self.hand.max_opening_m)
        limit = tip_depth_limits(table, u, v, angle, opening, intrinsics, self.hand, self.table_clearance_m)
        with np.errstate(invalid="ignore"):
            raised = np.maximum(np.minimum(tcp, limit), surface - self.hand.tip_beyond_tcp_m)
        return np.where(np.isfinite(limit), raised, tcp)

    def at_table(self, g: Grasp2D3D, table: TableModel | None, intrinsics: CameraIntrinsics) -> Grasp2D3D:
        """``g`` as it is, or, where the table holds its TCP up (surface + ``grasp_depth_offset_m`` would put a finger
        tip below the clearance: a low object), approaching along the table's normal instead of the optical axis,
        the TCP on the same viewing ray with every tip ``table_clearance_m`` above the table: from a tilted view
        both fingers then reach the table together, where along the optical axis the upper one stays above a thin
        object. The clearance check has tested the optical-axis approach, which differs by the view's tilt."""
        if table is None or not math.isfinite(g.surface_depth_m):
            return g
        rect = g.rectangle
        nominal = g.surface_depth_m + self.grasp_depth_offset_m
        opening = min(g.grasp.width + self.hand.open_margin_m, self.hand.max_opening_m)
        limit = float(tip_depth_limits(table, rect.u, rect.v, rect.angle, opening, intrinsics, self.hand,
                                       self.table_clearance_m))
        if not (math.isfinite(limit) and nominal > limit):
            return g
        n = table_normal(table, intrinsics)
        ray = np.array([(rect.u - intrinsics.cx) / intrinsics.fx, (rect.v - intrinsics.cy) / intrinsics.fy, 1.0])
        norm = float(np.linalg.norm(n))
        tcp = (1.0 - (self.table_clearance_m + self.hand.tip_beyond_tcp_m) * norm) / float(n @ ray)
        tcp = max(tcp, g.surface_depth_m - self.hand.tip_beyond_tcp_m)
        try:
            grasp = rectangle_to_grasp(rect, tcp, intrinsics, approach=tuple(float(x) for x in n / norm))
        except ValueError:
            return g
        return dataclasses.replace(g, grasp=dataclasses.replace(grasp, width=g.grasp.width, quality=g.grasp.quality))

    def surface_depths(self, depth: np.ndarray, us: np.ndarray, vs: np.ndarray, labels: np.ndarray | None,
                       instance_id: int) -> np.ndarray:
        """The surface depth at each pixel (us[i], vs[i]): (N,) metres, the median valid depth in the
        ``depth_window_px`` square around it (in the depth's own precision, as `numpy.median` of the valid values);
        with ``labels``, of the pixels of ``instance_id`` only; NaN where none is valid."""
        n = len(us)
        if n == 0:
            return np.zeros(0)
        r = self.depth_window_px // 2
        h, w = depth.shape
        offsets = np.arange(-r, r + 1)
        rows = np.rint(np.asarray(vs, np.float64)).astype(np.int64)[:, None, None] + offsets[None, :, None]
        cols = np.rint(np.asarray(us, np.float64)).astype(np.int64)[:, None, None] + offsets[None, None, :]
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rows, cols = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
        patch = depth[rows, cols]
        ok = inside & np.isfinite(patch) & (patch > 0)
        if labels is not None:
            ok &= labels[rows, cols] == instance_id
        ok = ok.reshape(n, -1)
        ordered = np.sort(np.where(ok, patch.reshape(n, -1), np.inf), axis=1)  # the valid ones first, ascending
        count = ok.sum(axis=1)
        low = ordered[np.arange(n), np.maximum(count - 1, 0) // 2]
        high = ordered[np.arange(n), np.maximum(count, 1) // 2]
        middle = np.where(count % 2 == 1, low, (low + high) / np.asarray(2, ordered.dtype))
        return np.where(count > 0, middle.astype(np.float64), np.nan)

    def grasp_surfaces(self, depth: np.ndarray, us: np.ndarray, vs: np.ndarray, angles: np.ndarray,
                       widths_px: np.ndarray, labels: np.ndarray | None, instance_id: int) -> np.ndarray:
        """`surface_depths` of grasps centred at (us[i], vs[i]) closing along ``angles`` over ``widths_px`` (image
        px), but where that surface lies more than ``hollow_depth_m`` deeper than the nearest surface on both sides
        of the centre along the closing line (each side's nearest valid depth, the deeper side's;
        with ``labels``, the instance's only), as over the inside of a cup, that: the jaws close below the rim, not
        below the cup's bottom. A grasp on a bowl's rim, with the rim on one side only, keeps its own surface."""
        surface = self.surface_depths(depth, us, vs, labels, instance_id)
        if self.hollow_depth_m <= 0 or len(surface) == 0:
            return surface
        h, w = depth.shape
        t = np.linspace(-0.5, 0.5, 33)[None, :]
        widths = np.asarray(widths_px, np.float64)[:, None]
        cols = np.rint(np.asarray(us, np.float64)[:, None] + t * widths * np.cos(angles)[:, None]).astype(np.int64)
        rows = np.rint(np.asarray(vs, np.float64)[:, None] + t * widths * np.sin(angles)[:, None]).astype(np.int64)
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rows, cols = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
        line = depth[rows, cols].astype(np.float64)
        ok = inside & np.isfinite(line) & (line > 0)
        if labels is not None:
            ok &= labels[rows, cols] == instance_id
        values = np.where(ok, line, np.nan)
        half = t.shape[1] // 2
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a half with no valid depth: NaN
            # a wall on each side: the deeper of the two sides' nearest surfaces
            nearest = np.maximum(np.nanmin(values[:, :half], axis=1), np.nanmin(values[:, half + 1:], axis=1))
        hollow = np.isfinite(nearest) & (surface - nearest > self.hollow_depth_m)
        return np.where(hollow, nearest, surface)

    def grasp(self, rect_crop: GraspRectangle, crop: Crop, intrinsics: CameraIntrinsics,
              surface: float) -> Grasp2D3D | None:
        """The grasp of a crop rectangle whose centre's surface depth (`surface_depths`) is ``surface``."""
        window = crop.window
        size = window.crop_size
        u, v = window.to_full(rect_crop.u, rect_crop.v)
        width_px = rect_crop.width * window.scale
        if not math.isfinite(surface):
            cu, cv_ = int(round(rect_crop.u)), int(round(rect_crop.v))
            fallback = float(crop.depth[min(max(cv_, 0), size - 1), min(max(cu, 0), size - 1)])
            if not (math.isfinite(fallback) and fallback > 0):
                return None
            surface = fallback
        tcp_depth = float(self.tcp_depths(surface, crop.table, u, v, rect_crop.angle, width_px, intrinsics))
        quality = float(rect_crop.quality)
        focal = intrinsics.focal_px
        if self.label_open_margin_m > 0:  # the net predicts the jaw opening of its labels: report the contact width
            width_px = max(width_px - self.label_open_margin_m * focal / tcp_depth, 1.0)
        height_px = self.jaw_size_m * focal / tcp_depth
        rect = GraspRectangle(u, v, rect_crop.angle, width_px, height_px, quality).normalized()
        grasp = rectangle_to_grasp(rect, tcp_depth, intrinsics)
        if grasp.width > self.max_width_m:
            grasp = dataclasses.replace(grasp, width=self.max_width_m)
        return Grasp2D3D(rect, quality, grasp, surface, crop.instance_id)

    def crop_grasps(self, rects: Sequence[GraspRectangle], crop: Crop, depth: np.ndarray, labels: np.ndarray | None,
                    intrinsics: CameraIntrinsics) -> list[Grasp2D3D]:
        """`grasp` of each of a crop's rectangles (the surface depths of all of them in one call)."""
        if not rects:
            return []
        centres = np.array([crop.window.to_full(r.u, r.v) for r in rects], np.float64)  # (N, 2) image u, v
        surfaces = self.grasp_surfaces(depth, centres[:, 0], centres[:, 1], np.array([r.angle for r in rects]),
                                       np.array([r.width for r in rects]) * crop.window.scale, labels,
                                       crop.instance_id)
        return [g for g in (self.grasp(r, crop, intrinsics, float(z)) for r, z in zip(rects, surfaces))
                if g is not None]

    def refined_widths(self, grasps: Sequence[Grasp2D3D], labels: np.ndarray, intrinsics: CameraIntrinsics,
                       boxes: Boxes | None = None) -> list[Grasp2D3D]:
        """Each instance grasp whose width is wider than its instance mask's chord along the closing axis through
        its centre (`clearance.mask_chord_px`) gets that chord as its width (the rectangle's and the 3D grasp's, at
        the same TCP depth); the others, and grasps without an instance, are kept as they are."""
        out: list[Grasp2D3D] = []
        masks: dict[int, tuple[np.ndarray, tuple[int, int]]] = {}
        for g in grasps:
            if g.instance_id < 0:
                out.append(g)
                continue
            if g.instance_id not in masks:
                masks[g.instance_id] = local_mask(labels, g.instance_id, boxes)
            mask, origin = masks[g.instance_id]
            rect = g.rectangle
            chord = mask_chord_px(mask, rect.u - origin[0], rect.v - origin[1], rect.axis())
            if not 0.0 < chord < rect.width:
                out.append(g)
                continue
            narrower = dataclasses.replace(rect, width=chord)
            grasp = rectangle_to_grasp(narrower, float(g.grasp.position[2]), intrinsics)
            if grasp.width > self.max_width_m:
                grasp = dataclasses.replace(grasp, width=self.max_width_m)
            out.append(Grasp2D3D(narrower, g.quality, grasp, g.surface_depth_m, g.instance_id))
        return out
