"""Grasp detection with the grasp net: whole scene or one instance at a time, each peak turned into a 3D grasp.

Frames and units: the depth image ``[H, W]`` holds the optical-frame Z in metres (NaN / inf / <= 0 invalid); the
intrinsics are those of that image; grasp rectangles are in its pixels (pixel centres at integer coordinates, see
`graspseg_ros.camera_model`); 3D grasps are in the camera optical frame (REP-103), grasp frame +z = approach,
+y = closing axis (`rectangles.Grasp3D`).

Pipeline of one call:

1. preprocess: square crop windows of the full image, resampled to ``crop_size`` x ``crop_size``
   (NaN-aware area averaging; a window is never smaller than ``crop_size``, so objects are never enlarged), then the
   net input normalisation (`model.prepare_depth_input`: minus the crop's valid median, invalid -> 0).

   * scene (`detect_scene`): ``scene_mode='centre'``: one ``crop_size`` window around the image centre at the native
     resolution (the 224 x 224 "monozone" of MCIGP / GR-ConvNet); ``'tiles'``: overlapping ``crop_size`` windows
     covering the whole image, one batch.
   * instance (`detect_instance(s)`), as the Fast UOIS robot experiment: only the instance's depth is kept; every
     other pixel (other objects, the table, the parts of the window outside the image) is replaced by the **table
     surface fitted under the instance**: a plane ``1/Z = a u + b v + c`` (exact for a planar table under a pinhole
     camera) fitted to the valid non-object pixels (label 0) of the window, with one round of outlier rejection
     (``background='plane'``); with too few such pixels (fewer than 30) or ``background='median'`` their median
     depth; with none the instance's largest depth + ``background_margin_m``. Invalid pixels inside the instance get
     the instance's median depth. The window is centred on the instance's bounding box and has the side
     ``max(crop_size, (1 + 2 instance_margin) * longest box side)``. A net with context channels
     (``GraspNetConfig.context_channels``) also gets the other instances' depth in the window and the window's pixels
     outside the image, as two more channels (`context`); in scene mode both are empty.
2. network: `predict_maps`, by default `run_network` (BatchNorm folded, channels-last, bf16 weights where the CPU has
   native bf16, `graspseg_ros.runtime.precision`; see `model.inference_copy`), quality = sigmoid of the quality logits. With
   ``test_time_flips`` 2 or 4 the net also sees each crop mirrored, and the maps are averaged back
   (`flip_average`; 2x / 4x the net's cost).
   `geometric.MaskGeometryDetector` replaces it by maps computed from the instance masks.
3. postprocess: `grasp_maps.detect_grasps` on each crop's maps (Gaussian smoothing ``smoothing_sigma`` of quality and
   angle, peaks over ``quality_threshold`` at least ``nms_distance_px`` apart, ``top_k``; instance mode: peaks only
   on the instance's mask); rectangles mapped back to full-image pixels (centre and width scaled by the window's
   resampling factor); tiles merged by the same distance suppression. Each rectangle becomes a 3D grasp:

   * surface depth: median of the valid depths in a ``depth_window_px`` square around the centre pixel (instance
     mode: only the instance's pixels), else the crop's resampled depth there; grasps without a depth are dropped;
   * TCP depth = surface depth + ``grasp_depth_offset_m`` (the pads close below the top of the object); in instance
     mode at most the table depth under the centre - ``table_clearance_m`` (and never above the surface);
   * the TCP is the back-projection of the centre pixel at the TCP depth, approach = camera +z, closing axis = the
     rectangle's angle in the image plane, width (m) = width (px) * Z_tcp / f (`rectangles.rectangle_to_grasp`, the
     inverse of the `rectangles.grasp_to_rectangle` the labels come from), capped at ``max_width_m``;
   * the rectangle's height (jaw size, px) = ``jaw_size_m`` * sqrt(fx fy) / Z_tcp, as in `grasp_to_rectangle`;
   * with ``refine_width`` (instance mode, the ``net`` method of the node), a grasp wider than its instance mask's
     chord along the closing axis through its centre gets that chord as its width (`_refined_widths`; MCIGP's width
     refinement without its re-centring): the net's width is an estimate, the chord is what lies between the jaws
     (the arm still opens by its own margin beyond it), and the matching's contact rule (`matching.match_by_mask`)
     then finds the jaws on the instance;
   * with ``clearance`` (a `clearance.GripperClearance`), a grasp whose open fingers or palm would meet a surface on the
     way down (the full depth image under their footprints, `clearance.gripper_fits`) is turned about its centre
     (instance mode, `clearance.fit_by_rotation`: 15..90 degrees, the opening re-measured on the instance mask) until
     it fits, or dropped;
   * with ``clearance`` and ``search_when_blocked`` (instance mode), an instance left without a grasp by the steps
     above (none of its grasps fit, or it had none) gets the best of its mask's chords that the gripper fits down to
     (`chord_search`: a closing axis every 15 degrees, a few chords of each near the centroid, more along the axes
     square to the outline's longest edges, spread over the object; all instances' candidates checked in one batch
     per frame), at most ``top_k``, quality = half the chord's centroid score.

Timings (ms) of the last call: `GraspDetector.last_timings` ('preprocess', 'network', 'postprocess', 'total').

Threads: start processes on a shared machine with ``OMP_WAIT_POLICY=PASSIVE`` (see the segmenter's docstring).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch import nn

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.runtime.fused_graph import check_network_graph, choose_network_graph
from graspseg_ros.runtime.precision import use_bf16

from graspseg_ros.grasping.chord_search import SEARCH_ANGLES_DEG, chord_candidate_arrays, edge_closing_axes
from graspseg_ros.grasping.clearance import ClearanceDepth, GripperClearance, grippers_fit, mask_chord_px, prepare_depth, turned_grasps
from graspseg_ros.grasping.context import context_tensor
from graspseg_ros.grasping.flip_average import check_flips, flipped_batch, merge_flipped
from graspseg_ros.grasping.grasp_maps import GraspMaps, detect_grasps, smoothing_reach_px
from graspseg_ros.grasping.model import GraspNet, inference_copy, load_model, prepare_depth_input, valid_median
from graspseg_ros.grasping.net_graph import PerCropFusedNet
from graspseg_ros.grasping.rectangles import DEFAULT_JAW_SIZE_M, Grasp3D, GraspRectangle, rectangle_to_grasp
from graspseg_ros.instances import (DEFAULT_ISOLATION_PX, check_labels, instance_boxes, instance_stats, mask_box,
                                    order_instances)

SCENE_MODES = ("centre", "tiles")
BACKGROUND_MODES = ("plane", "median")
MIN_TABLE_PIXELS = 30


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


@dataclass
class _Crop:
    window: CropWindow
    depth: np.ndarray  # crop_size x crop_size, metres (NaN invalid)
    rgb: np.ndarray | None
    mask: np.ndarray | None  # instance mask at crop resolution
    instance_id: int = -1
    table: "_TableModel | None" = None
    unseen: np.ndarray | None = None  # crop pixels outside the camera image (None: the window lies inside it)
    neighbours: np.ndarray | None = None  # other instances' depth at crop resolution (NaN elsewhere; context nets)


@dataclass(frozen=True)
class InstanceInput:
    """The pieces of one instance's net input at crop resolution: the masked depth (m, the fitted table outside the
    instance), its window, the other instances' depth (m, NaN elsewhere; None when not asked for) and the crop
    pixels outside the image (bool; None when the window lies inside it)."""

    depth: np.ndarray
    window: CropWindow
    neighbours: np.ndarray | None
    unseen: np.ndarray | None


@dataclass(frozen=True)
class _TableModel:
    """Depth of the table under an instance: a plane 1/Z = a u + b v + c, or a constant (a = b = 0, c = 1 / Z)."""

    a: float
    b: float
    c: float

    @classmethod
    def constant(cls, depth: float) -> "_TableModel":
        return cls(0.0, 0.0, 1.0 / depth)

    def depth(self, u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray:
        inv = self.a * np.asarray(u, dtype=np.float64) + self.b * np.asarray(v, dtype=np.float64) + self.c
        return np.where(inv > 1e-6, 1.0 / np.maximum(inv, 1e-6), np.nan)


# ----------------------------------------------------------------------------------------------------------------
# Image helpers
# ----------------------------------------------------------------------------------------------------------------


def _valid(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def _window_slice(img: np.ndarray, window: CropWindow, fill: float) -> np.ndarray:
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
    valid = _valid(depth)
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


def _unseen_pixels(window: CropWindow, shape: tuple[int, int], size: int) -> np.ndarray | None:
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
              rejection_m: float = 0.01) -> _TableModel | None:
    """Table model from the window's valid ``table_mask`` pixels (window-sized arrays); None without any."""
    flat = np.asarray(depth).reshape(-1)
    idx = np.flatnonzero(np.asarray(table_mask).reshape(-1))
    z = flat[idx]
    ok = np.isfinite(z) & (z > 0)
    if not ok.any():
        return None
    idx, z = idx[ok], z[ok].astype(np.float64)
    if mode == "median" or z.size < MIN_TABLE_PIXELS:
        return _TableModel.constant(float(np.median(z)))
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
    return _TableModel(*coef)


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


# ----------------------------------------------------------------------------------------------------------------
# the chord search of `search_when_blocked` (`chord_search.chord_candidate_arrays`): rows this far apart (image px),
# chords at least this long (px); per instance, of each closing axis of `chord_search.SEARCH_ANGLES_DEG` the
# best-scored SEARCH_PER_AXIS, of the SEARCH_EDGE_AXES axes square to the outline's longest edges
# (`chord_search.edge_closing_axes`) SEARCH_PER_EDGE_AXIS, each SEARCH_SEPARATION_PX from the others of its axis
SEARCH_SPACING_PX = 3.0
SEARCH_MIN_CHORD_PX = 3.0
SEARCH_PER_AXIS = 3
SEARCH_EDGE_AXES = 3
SEARCH_PER_EDGE_AXIS = 8
SEARCH_SEPARATION_PX = 16.0
SEARCH_MAX_NORMAL_DEG = 20.0  # both ends of a chord meet the outline within this of square (antipodal contacts)
SEARCH_ANGLES_RAD = tuple(math.radians(a) for a in SEARCH_ANGLES_DEG)

# Detector
# ----------------------------------------------------------------------------------------------------------------


class GraspDetector:
    """Grasp net inference (module docstring).

    model_or_path: a `GraspNet`, a checkpoint path (`model.load_model`) or any module returning the four maps
    (quality logits, cos 2θ, sin 2θ, width / max_width_px; then ``max_width_px`` must be given). crop_size: net input
    side (px). threads: torch intra-op threads to set (None: leave). bf16: bf16 inference: True / 'bf16', False /
    'fp32', or 'auto' / None = only where the CPU has native bf16 (`graspseg_ros.runtime.precision`). quality_threshold,
    top_k, nms_distance_px, smoothing_sigma: peak detection on the smoothed quality map (crop pixels).
    max_width_m: cap on the 3D opening. label_open_margin_m: how much wider than the contact width the jaw openings
    of the net's labels were (None: the checkpoint metadata's ``label_open_margin_m``, else 0); subtracted, at the
    TCP depth, from the predicted width so that ``Grasp.width`` is the contact width, as `mask_geometry` gives it
    and the pick planner (which adds its own open margin) and the mask matching expect. test_time_flips: 1 (the
    crops alone), 2 or 4 (also mirrored, maps averaged back; `flip_average`). network_graph: 'auto' (default),
    'fused' or 'eager', how the net runs (`_use_network_graph`, `net_graph`; the maps are the same).
    ``network_graph_used`` says which one runs. Further keywords: see the module docstring.
    """

    def __init__(self, model_or_path: str | Path | nn.Module, crop_size: int = 224, threads: int | None = 2,
                 bf16: bool | str | None = "auto", quality_threshold: float = 0.3, top_k: int = 5,
                 nms_distance_px: int = 10,
                 smoothing_sigma: float = 2.0, max_width_m: float = 0.08, *, grasp_depth_offset_m: float = 0.015,
                 jaw_size_m: float = DEFAULT_JAW_SIZE_M, depth_window_px: int = 5, scene_mode: str = "centre",
                 instance_margin: float = 0.25, background: str = "plane", background_margin_m: float = 0.02,
                 table_clearance_m: float = 0.005, isolation_px: int = DEFAULT_ISOLATION_PX,
                 max_width_px: float | None = None, warmup_runs: int = 1,
                 clearance: GripperClearance | None = None, label_open_margin_m: float | None = None,
                 search_when_blocked: bool = False, test_time_flips: int = 1, network_graph: str = "auto",
                 refine_width: bool = False) -> None:
        self.metadata: dict = {}
        self.test_time_flips = check_flips(test_time_flips)
        from_checkpoint = isinstance(model_or_path, (str, Path))
        self.clearance = clearance
        self.search_when_blocked = bool(search_when_blocked)
        self.refine_width = bool(refine_width)
        if isinstance(model_or_path, (str, Path)):
            model_or_path, self.metadata = load_model(model_or_path)
        if not isinstance(model_or_path, nn.Module):
            raise ValueError(f"model_or_path must be a GraspNet, a module or a checkpoint path, got "
                             f"{type(model_or_path).__name__}")
        self._check_params(crop_size, quality_threshold, top_k, nms_distance_px, smoothing_sigma, max_width_m,
                           grasp_depth_offset_m, depth_window_px, scene_mode, instance_margin, background)
        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be >= 1, got {threads}")
            torch.set_num_threads(int(threads))
        self.model = model_or_path.eval()
        self.bf16 = use_bf16(bf16)
        config = getattr(self.model, "config", None)
        self.rgb_input = int(getattr(config, "in_channels", 1)) == 4
        self.context_channels = int(getattr(config, "context_channels", 0))
        if isinstance(self.model, GraspNet):
            self.in_channels = self.model.config.input_channels
            self.max_width_px = float(self.model.config.max_width_px if max_width_px is None else max_width_px)
            self._net: nn.Module = inference_copy(self.model, torch.bfloat16 if self.bf16 else torch.float32)
            self._cast = torch.bfloat16 if self.bf16 else torch.float32
            self._autocast = False
        else:
            if max_width_px is None:
                raise ValueError("max_width_px must be given for a model that is not a GraspNet")
            self.in_channels = int(getattr(config, "in_channels", 1)) + self.context_channels
            self.max_width_px = float(max_width_px)
            self._net, self._cast, self._autocast = self.model, torch.float32, self.bf16
        self.crop_size = int(crop_size)
        self._use_network_graph(network_graph, from_checkpoint)
        self.quality_threshold = float(quality_threshold)
        self.top_k = int(top_k)
        self.nms_distance_px = int(nms_distance_px)
        self.smoothing_sigma = float(smoothing_sigma)
        self.angle_smoothing_sigma = self.smoothing_sigma  # of the cos 2θ / sin 2θ maps
        self.max_width_m = float(max_width_m)
        self.grasp_depth_offset_m = float(grasp_depth_offset_m)
        self.jaw_size_m = float(jaw_size_m)
        self.depth_window_px = int(depth_window_px)
        self.scene_mode = scene_mode
        self.instance_margin = float(instance_margin)
        self.background = background
        self.background_margin_m = float(background_margin_m)
        self.table_clearance_m = float(table_clearance_m)
        self.isolation_px = int(isolation_px)
        if label_open_margin_m is None:  # a property of the weights: what their labels' widths meant
            label_open_margin_m = float(self.metadata.get("label_open_margin_m", 0.0))
        if not (math.isfinite(label_open_margin_m) and label_open_margin_m >= 0):
            raise ValueError(f"label_open_margin_m must be >= 0 m, got {label_open_margin_m}")
        self.label_open_margin_m = float(label_open_margin_m)
        self.last_timings: dict[str, float] = {}
        for _ in range(max(int(warmup_runs), 0)):
            self.run_network(torch.zeros(1, self.in_channels, self.crop_size, self.crop_size))

    def _use_network_graph(self, network_graph: str, from_checkpoint: bool) -> None:
        """'fused': the net crop by crop with a fused encoder (`net_graph.PerCropFusedNet`; ValueError where it cannot
        be); 'auto': that for weights loaded from a checkpoint in float32, else (or where it cannot be built) the
        batch at once; 'eager': the batch at once (`fused_graph.choose_network_graph`). Sets ``network_graph_used``
        and ``network_graph_note`` (why 'auto' runs eagerly for a checkpoint, if it does)."""
        check_network_graph(network_graph, self.bf16)
        graph, self.network_graph_note = choose_network_graph(
            network_graph, from_checkpoint and not self.bf16,
            lambda: PerCropFusedNet(self._net, self.crop_size))  # type: ignore[arg-type]
        if network_graph == "auto" and from_checkpoint and self.bf16:
            self.network_graph_note = "bf16 inference: the fused graph runs float32 only; running the batch eagerly"
        if graph is not None:
            self._net = graph
        self.network_graph_used = "eager" if graph is None else "fused"

    @staticmethod
    def _check_params(crop_size: int, quality_threshold: float, top_k: int, nms_distance_px: int,
                      smoothing_sigma: float, max_width_m: float, grasp_depth_offset_m: float, depth_window_px: int,
                      scene_mode: str, instance_margin: float, background: str) -> None:
        if int(crop_size) != crop_size or crop_size < 8:
            raise ValueError(f"crop_size must be an int >= 8 px, got {crop_size}")
        if not 0.0 <= quality_threshold <= 1.0:
            raise ValueError(f"quality_threshold must be in [0, 1], got {quality_threshold}")
        if int(top_k) != top_k or top_k < 1:
            raise ValueError(f"top_k must be an int >= 1, got {top_k}")
        if int(nms_distance_px) != nms_distance_px or nms_distance_px < 0:
            raise ValueError(f"nms_distance_px must be an int >= 0, got {nms_distance_px}")
        if not (math.isfinite(smoothing_sigma) and smoothing_sigma >= 0):
            raise ValueError(f"smoothing_sigma must be >= 0 px, got {smoothing_sigma}")
        if not (math.isfinite(max_width_m) and max_width_m > 0):
            raise ValueError(f"max_width_m must be > 0 m, got {max_width_m}")
        if not (math.isfinite(grasp_depth_offset_m) and grasp_depth_offset_m >= 0):
            raise ValueError(f"grasp_depth_offset_m must be >= 0 m, got {grasp_depth_offset_m}")
        if int(depth_window_px) != depth_window_px or depth_window_px < 1:
            raise ValueError(f"depth_window_px must be an int >= 1, got {depth_window_px}")
        if scene_mode not in SCENE_MODES:
            raise ValueError(f"scene_mode must be one of {SCENE_MODES}, got {scene_mode!r}")
        if not (math.isfinite(instance_margin) and instance_margin >= 0):
            raise ValueError(f"instance_margin must be >= 0, got {instance_margin}")
        if background not in BACKGROUND_MODES:
            raise ValueError(f"background must be one of {BACKGROUND_MODES}, got {background!r}")

    # ------------------------------------------------------------------------------------------------ input checks
    @staticmethod
    def _check_depth(depth_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        depth = np.asarray(depth_m)
        if depth.ndim != 2:
            raise ValueError(f"depth must be a 2-D [H, W] image in metres, got shape {depth.shape}")
        if not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"depth must be floating point metres (NaN = invalid), got dtype {depth.dtype}")
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth shape {depth.shape} does not match the intrinsics "
                             f"({intrinsics.height}, {intrinsics.width})")
        return depth.astype(np.float32, copy=False)

    def _check_rgb(self, rgb: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
        if not self.rgb_input:
            return None
        if rgb is None:
            raise ValueError("this grasp net takes RGB-D input: pass rgb [H, W, 3]")
        colour = np.asarray(rgb)
        if colour.shape != (*shape, 3):
            raise ValueError(f"rgb must be [H, W, 3] matching the depth {shape}, got {colour.shape}")
        return colour

    # ------------------------------------------------------------------------------------------------ network
    def run_network(self, batch: torch.Tensor) -> list[GraspMaps]:
        """Net on a normalised batch ``[B, C, S, S]``: one `grasp_maps.GraspMaps` per crop (quality in [0, 1],
        width / ``max_width_px``)."""
        flips = self.test_time_flips
        x = (flipped_batch(batch, flips) if flips > 1 else batch).to(self._cast)
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self._autocast):
            out = self._net(x)
        if flips > 1:
            maps = merge_flipped(*out[:4], flips, angle_logits=getattr(out, "angle_logits", None))
        else:
            maps = (torch.sigmoid(out[0].float())[:, 0], *(t.float()[:, 0] for t in out[1:4]))
        quality, cos2, sin2, width = (t.numpy() for t in maps)
        return [GraspMaps(quality[i], cos2[i], sin2[i], width[i], self.max_width_px) for i in range(len(quality))]

    def predict_maps(self, crops: Sequence[_Crop], batch: torch.Tensor,
                     intrinsics: CameraIntrinsics) -> list[GraspMaps]:
        """One `grasp_maps.GraspMaps` per crop (crop pixels; quality in [0, 1], width / ``max_width_px``) from the
        crops and their normalised batch ``[B, C, S, S]``. Here: `run_network` on the batch; a subclass may compute
        the maps another way (`graspseg_ros.grasping.geometric.MaskGeometryDetector` uses the crops' masks)."""
        return self.run_network(batch)

    def _batch(self, crops: Sequence[_Crop]) -> torch.Tensor:
        if not self.context_channels:
            return torch.cat([prepare_depth_input(c.depth, c.rgb) for c in crops], dim=0)
        inputs = []
        for c in crops:
            median = valid_median(c.depth)  # once for both the depth and the neighbours channel
            inputs.append(torch.cat([prepare_depth_input(c.depth, c.rgb, median),
                                     context_tensor(c.depth, c.neighbours, c.unseen, median)], dim=1))
        return torch.cat(inputs, dim=0)

    # ------------------------------------------------------------------------------------------------ crops
    def scene_windows(self, width: int, height: int) -> list[CropWindow]:
        """Crop windows of a ``width`` x ``height`` image for `detect_scene` (``scene_mode``)."""
        s = self.crop_size
        if self.scene_mode == "centre":
            return [CropWindow((width - s) // 2, (height - s) // 2, s, s)]

        def starts(length: int) -> list[int]:
            if length <= s:
                return [(length - s) // 2]
            n = int(math.ceil((length - s) / (0.9 * s))) + 1
            return [int(round(k * (length - s) / (n - 1))) for k in range(n)]
        return [CropWindow(x, y, s, s) for y in starts(height) for x in starts(width)]

    def _scene_crop(self, depth: np.ndarray, rgb: np.ndarray | None, window: CropWindow) -> _Crop:
        d = _window_slice(depth, window, np.nan)
        colour = None if rgb is None else _resize_rgb(_window_slice(rgb, window, 0), self.crop_size)
        return _Crop(window, resize_depth(d, self.crop_size), colour, None)

    def instance_window(self, labels: np.ndarray, instance_id: int) -> CropWindow:
        """The window of `detect_instance`: centred on the instance's box, side max(crop_size, (1 + 2 margin) *
        longest box side)."""
        return self._window_around(self._instance_box(labels, instance_id, None))

    @staticmethod
    def _instance_box(labels: np.ndarray, instance_id: int,
                      boxes: dict[int, tuple[slice, slice]] | None) -> tuple[int, int, int, int]:
        """(x, y, w, h) of the instance's pixels, from ``boxes`` (`instances.instance_boxes`) when given."""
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

    def _window_around(self, box: tuple[int, int, int, int]) -> CropWindow:
        x, y, w, h = box
        side = max(self.crop_size, int(math.ceil((1.0 + 2.0 * self.instance_margin) * max(w, h))))
        cx, cy = x + (w - 1) / 2.0, y + (h - 1) / 2.0
        return CropWindow(int(round(cx - (side - 1) / 2.0)), int(round(cy - (side - 1) / 2.0)), side, self.crop_size)

    def _instance_crop(self, depth: np.ndarray, labels: np.ndarray, rgb: np.ndarray | None,
                       instance_id: int, boxes: dict[int, tuple[slice, slice]] | None = None,
                       neighbours: bool | None = None) -> _Crop | None:
        """The masked crop of one instance; None when the instance has no valid depth (nothing to grasp).
        ``boxes``: `instances.instance_boxes` of ``labels``, when the caller has them. ``neighbours``: also resample
        the other instances' depth (default: when the net takes context channels)."""
        window = self._window_around(self._instance_box(labels, instance_id, boxes))
        d = _window_slice(depth, window, np.nan)
        lab = _window_slice(labels, window, -1)
        mask = lab == instance_id
        inst_depth = d[mask & _valid(d)]
        if inst_depth.size == 0:
            return None
        table = fit_table(d, lab == 0, window, self.background)
        if table is None:
            table = _TableModel.constant(float(inst_depth.max()) + self.background_margin_m)
        filled = table.depth(*window.pixel_axes()).astype(np.float32)
        filled[mask] = np.where(_valid(d[mask]), d[mask], np.float32(np.median(inst_depth)))
        colour = None
        if rgb is not None:
            c = _window_slice(rgb, window, 0).astype(np.float32)
            c[~mask] = 127.5 if np.issubdtype(rgb.dtype, np.integer) else 0.5
            colour = _resize_rgb(c, self.crop_size)
            if np.issubdtype(rgb.dtype, np.integer):
                colour = colour / 255.0
        others = None
        if (bool(self.context_channels) if neighbours is None else neighbours):  # the other instances' pixels only
            others = resize_depth(np.where((lab > 0) & ~mask, d, np.float32(np.nan)), self.crop_size)
        return _Crop(window, resize_depth(filled, self.crop_size), colour, _resize_mask(mask, self.crop_size),
                     instance_id, table, _unseen_pixels(window, depth.shape, self.crop_size), others)

    def masked_instance_depth(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                              intrinsics: CameraIntrinsics) -> tuple[np.ndarray, CropWindow]:
        """The crop the net sees for one instance (``crop_size`` squared, metres, before normalisation) and its
        window: the instance's depth, everything else the fitted table."""
        crop = self.instance_net_input(depth_m, labels, instance_id, intrinsics, neighbours=False)
        return crop.depth, crop.window

    def instance_net_input(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                           intrinsics: CameraIntrinsics, neighbours: bool = True) -> InstanceInput:
        """What the net's channels are made of for one instance (`InstanceInput`; ``neighbours=False``: without the
        other instances' depth). ValueError when the instance is not in ``labels`` or has no valid depth."""
        depth = self._check_depth(depth_m, intrinsics)
        lab = self._check_labels(labels, depth.shape)
        crop = self._instance_crop(depth, lab, None, int(instance_id), neighbours=neighbours)
        if crop is None:
            raise ValueError(f"instance {instance_id} has no valid depth")
        return InstanceInput(crop.depth, crop.window, crop.neighbours, crop.unseen)

    @staticmethod
    def _check_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        lab = check_labels(labels)
        if lab.shape != shape:
            raise ValueError(f"labels shape {lab.shape} does not match the depth {shape}")
        return lab

    # ------------------------------------------------------------------------------------------------ postprocess
    def _surface_depths(self, depth: np.ndarray, us: np.ndarray, vs: np.ndarray, labels: np.ndarray | None,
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

    def _to_grasp(self, rect_crop: GraspRectangle, crop: _Crop, depth: np.ndarray, intrinsics: CameraIntrinsics,
                  surface: float) -> Grasp2D3D | None:
        """The grasp of a crop rectangle whose centre's surface depth (`_surface_depths`) is ``surface``."""
        window = crop.window
        u, v = window.to_full(rect_crop.u, rect_crop.v)
        width_px = rect_crop.width * window.scale
        if not math.isfinite(surface):
            cu, cv_ = int(round(rect_crop.u)), int(round(rect_crop.v))
            fallback = float(crop.depth[min(max(cv_, 0), self.crop_size - 1), min(max(cu, 0), self.crop_size - 1)])
            if not (math.isfinite(fallback) and fallback > 0):
                return None
            surface = fallback
        tcp_depth = surface + self.grasp_depth_offset_m
        if crop.table is not None:
            table_depth = float(crop.table.depth(u, v))
            if math.isfinite(table_depth):
                tcp_depth = max(min(tcp_depth, table_depth - self.table_clearance_m), surface)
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

    def _postprocess(self, crops: Sequence[_Crop], maps: Sequence[GraspMaps], depth: np.ndarray,
                     labels: np.ndarray | None, intrinsics: CameraIntrinsics,
                     boxes: dict[int, tuple[slice, slice]] | None = None) -> list[list[Grasp2D3D]]:
        results = []
        for crop, m in zip(crops, maps):
            rects = self._peaks(m, crop.mask)
            if not rects:
                results.append([])
                continue
            centres = np.array([crop.window.to_full(r.u, r.v) for r in rects], np.float64)  # (N, 2) image u, v
            surfaces = self._surface_depths(depth, centres[:, 0], centres[:, 1], labels, crop.instance_id)
            results.append([g for g in (self._to_grasp(r, crop, depth, intrinsics, float(z))
                                        for r, z in zip(rects, surfaces)) if g is not None])
        if self.refine_width and labels is not None:
            results = [self._refined_widths(gs, labels, intrinsics, boxes) for gs in results]
        if self.clearance is not None:
            results = self._fit_all(results, depth, labels, intrinsics, boxes, crops)
        return results

    def _refined_widths(self, grasps: Sequence[Grasp2D3D], labels: np.ndarray, intrinsics: CameraIntrinsics,
                        boxes: dict[int, tuple[slice, slice]] | None = None) -> list[Grasp2D3D]:
        """``refine_width``: each instance grasp whose width is wider than its instance mask's chord along the closing
        axis through its centre (`clearance.mask_chord_px`) gets that chord as its width (the rectangle's and the 3D
        grasp's, at the same TCP depth); the others, and grasps without an instance, are kept as they are."""
        out: list[Grasp2D3D] = []
        masks: dict[int, tuple[np.ndarray, tuple[int, int]]] = {}
        for g in grasps:
            if g.instance_id < 0:
                out.append(g)
                continue
            if g.instance_id not in masks:
                masks[g.instance_id] = self._local_mask(labels, g.instance_id, boxes)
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

    def _peaks(self, maps: GraspMaps, mask: np.ndarray | None) -> list[GraspRectangle]:
        """`grasp_maps.detect_grasps` on one crop's maps (crop pixels). With an instance mask only the part of the
        maps around it is searched, with a margin (the smoothing's reach plus the suppression and peak-refinement
        radii, `_peak_margin_px`) that makes every value the search reads the same as on the whole crop: the result
        is that of the whole crop. A quality map below the threshold everywhere has no peaks (smoothing never raises
        the maximum): skipped."""
        if not float(np.max(maps.quality, initial=-np.inf)) >= self.quality_threshold:
            return []
        offset = (0, 0)
        if mask is not None:
            box = mask_box(mask)
            if box is None:
                return []
            pad = self._peak_margin_px()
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

    def _peak_margin_px(self) -> int:
        """Margin around the instance mask that `_peaks` keeps: a peak lies on the mask, its suppression window
        (``nms_distance_px``) and its refinement window (2 ``nms_distance_px``, at least 2) must see smoothed values
        that are exact, i.e. whose smoothing kernels lie inside the kept part, and 2 px for rounding."""
        reach = max(smoothing_reach_px(self.smoothing_sigma), smoothing_reach_px(self.angle_smoothing_sigma),
                    smoothing_reach_px(1.0))  # 1.0: the width's smoothing (detect_grasps' width_sigma)
        return max(2, 2 * self.nms_distance_px) + reach + 2

    def _fit_all(self, per_crop: list[list[Grasp2D3D]], depth: np.ndarray, labels: np.ndarray | None,
                 intrinsics: CameraIntrinsics, boxes: dict[int, tuple[slice, slice]] | None = None,
                 crops: Sequence[_Crop] = ()) -> list[list[Grasp2D3D]]:
        """Every grasp that the open gripper fits down to as it is, else (instance mode) its first turned version that
        fits (the turns of `clearance.fit_by_rotation`, the opening re-measured on the instance mask); the rest are
        dropped. Two footprint batches for the whole frame: the grasps as they are, then every turn of the blocked
        ones. With ``search_when_blocked``, a third for the chords of the instances (``crops``) left without one."""
        assert self.clearance is not None
        flat = [g for gs in per_crop for g in gs]
        if not flat:
            return self._search_blocked(per_crop, crops, None, depth, labels, intrinsics, boxes)
        image = prepare_depth(depth)
        fits = grippers_fit(image, intrinsics, [g.rectangle for g in flat], [float(g.grasp.position[2]) for g in flat],
                            [g.width_m for g in flat], self.clearance)
        focal = intrinsics.focal_px
        masks: dict[int, tuple[np.ndarray, tuple[int, int]]] = {}
        turns: dict[int, list[tuple[GraspRectangle, float]]] = {}  # index in flat -> its turns, in order
        for k, g in enumerate(flat):
            if fits[k] or labels is None or g.instance_id < 0:
                continue
            if g.instance_id not in masks:
                masks[g.instance_id] = self._local_mask(labels, g.instance_id, boxes)
            mask, origin = masks[g.instance_id]
            turns[k] = turned_grasps(g.rectangle, float(g.grasp.position[2]), mask, focal, self.max_fitting_width_m(),
                                     mask_origin=origin)
        tried = [(k, rect, width) for k, options in turns.items() for rect, width in options]
        turned_fits = grippers_fit(image, intrinsics, [t[1] for t in tried],
                                   [float(flat[t[0]].grasp.position[2]) for t in tried], [t[2] for t in tried],
                                   self.clearance) if tried else np.zeros(0, bool)
        first_fit: dict[int, tuple[GraspRectangle, float]] = {}
        for (k, rect, width), ok in zip(tried, turned_fits):
            if ok and k not in first_fit:
                first_fit[k] = (rect, width)
        out, k = [], 0
        for gs in per_crop:
            kept = []
            for g in gs:
                if fits[k]:
                    kept.append(g)
                elif k in first_fit:
                    rect, width_m = first_fit[k]
                    tcp_depth = float(g.grasp.position[2])
                    grasp = dataclasses.replace(rectangle_to_grasp(rect, tcp_depth, intrinsics), width=width_m)
                    kept.append(Grasp2D3D(rect, float(rect.quality), grasp, g.surface_depth_m, g.instance_id))
                k += 1
            out.append(kept)
        return self._search_blocked(out, crops, image, depth, labels, intrinsics, boxes)

    def _search_blocked(self, per_crop: list[list[Grasp2D3D]], crops: Sequence[_Crop], image: ClearanceDepth | None,
                        depth: np.ndarray, labels: np.ndarray | None, intrinsics: CameraIntrinsics,
                        boxes: dict[int, tuple[slice, slice]] | None) -> list[list[Grasp2D3D]]:
        """With ``search_when_blocked`` (instance mode): the instances of ``crops`` whose ``per_crop`` entry is empty
        get the best-scored chords of their masks that the gripper fits down to (module docstring), one footprint
        batch for the frame (on ``image``, the depth prepared for the check; None: prepared here when needed); the
        other entries are returned as they are."""
        if not self.search_when_blocked or labels is None or len(crops) != len(per_crop):
            return per_crop
        empty = [j for j, (crop, gs) in enumerate(zip(crops, per_crop)) if not gs and crop.instance_id >= 0]
        if not empty:
            return per_crop
        assert self.clearance is not None
        focal = intrinsics.focal_px
        widest = self.max_fitting_width_m()
        tried: list[tuple[int, GraspRectangle, float, float]] = []  # (crop index, rectangle, TCP depth, surface)
        for j in empty:
            crop = crops[j]
            mask, origin = self._local_mask(labels, crop.instance_id, boxes)
            z = depth[origin[1]:origin[1] + mask.shape[0], origin[0]:origin[0] + mask.shape[1]][mask]
            z = z[np.isfinite(z) & (z > 0)]
            if not z.size:
                continue
            # the loosest chord bound (the nearest surface); each candidate is held to its own TCP depth below
            edges = {round(math.degrees(a)) % 180 for a in edge_closing_axes(mask, SEARCH_EDGE_AXES)}
            budget = [SEARCH_PER_EDGE_AXIS if round(a) % 180 in edges else SEARCH_PER_AXIS for a in SEARCH_ANGLES_DEG]
            u, v, angle, chord, score = chord_candidate_arrays(
                mask, SEARCH_ANGLES_RAD, SEARCH_SPACING_PX, SEARCH_MIN_CHORD_PX, widest * focal / float(z.min()),
                mask_origin=origin, per_angle=budget, separation_px=SEARCH_SEPARATION_PX,
                max_normal_deg=SEARCH_MAX_NORMAL_DEG)
            surface = self._surface_depths(depth, u, v, labels, crop.instance_id)
            tcp = surface + self.grasp_depth_offset_m
            if crop.table is not None:
                table_depth = crop.table.depth(u, v)
                capped = np.maximum(np.minimum(tcp, table_depth - self.table_clearance_m), surface)
                tcp = np.where(np.isfinite(table_depth), capped, tcp)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(surface) & (chord * tcp / focal <= widest)
            for i in np.flatnonzero(ok):
                rect = GraspRectangle(float(u[i]), float(v[i]), float(angle[i]), float(chord[i]),
                                      self.jaw_size_m * focal / float(tcp[i]), 0.5 * float(score[i])).normalized()
                tried.append((j, rect, float(tcp[i]), float(surface[i])))
        if not tried:
            return per_crop
        fits = grippers_fit(prepare_depth(depth) if image is None else image, intrinsics, [t[1] for t in tried],
                            [t[2] for t in tried], [t[1].width * t[2] / focal for t in tried], self.clearance)
        found: dict[int, list[Grasp2D3D]] = {}
        for (j, rect, tcp_depth, surface), ok in zip(tried, fits):
            if ok:
                grasp = rectangle_to_grasp(rect, tcp_depth, intrinsics)
                found.setdefault(j, []).append(Grasp2D3D(rect, float(rect.quality), grasp, surface,
                                                         crops[j].instance_id))
        out = list(per_crop)
        for j, grasps in found.items():
            out[j] = self._suppress(grasps)
        return out

    @staticmethod
    def _local_mask(labels: np.ndarray, instance_id: int, boxes: dict[int, tuple[slice, slice]] | None = None,
                    pad: int = 8) -> tuple[np.ndarray, tuple[int, int]]:
        """The instance's mask cut out of the label image around its box (``pad`` px more on each side, the cut-out
        starting at even pixel coordinates, see `clearance.turned_grasps`) and the image pixel of its corner."""
        x, y, w, h = GraspDetector._instance_box(labels, instance_id, boxes)
        x0, y0 = max(x - pad, 0) // 2 * 2, max(y - pad, 0) // 2 * 2
        return labels[y0:y + h + pad, x0:x + w + pad] == instance_id, (x0, y0)

    def max_fitting_width_m(self) -> float:
        """The widest object (m) a grasp may close on: the hand's opening less the arm's open margin."""
        margin = self.clearance.open_margin_m if self.clearance is not None else 0.0
        return max(self.max_width_m - margin, 0.0)

    def _suppress(self, grasps: Sequence[Grasp2D3D]) -> list[Grasp2D3D]:
        """Best first, each more than nms_distance_px (full-image px) from every better one, top_k."""
        kept: list[Grasp2D3D] = []
        for g in sorted(grasps, key=lambda g: -g.quality):
            if all(math.hypot(g.rectangle.u - k.rectangle.u, g.rectangle.v - k.rectangle.v) > self.nms_distance_px
                   for k in kept):
                kept.append(g)
                if len(kept) == self.top_k:
                    break
        return kept

    # ------------------------------------------------------------------------------------------------ public
    def quality_map(self, depth_crop_m: np.ndarray) -> np.ndarray:
        """The net's quality map ``[S, S]`` (0..1) of one depth crop already at ``crop_size`` (m; NaN / <= 0
        invalid), built as in scene mode: a context net's two context channels are 0. For callers that want the
        map itself (MCIGP's Q-MVA in the monozone node). ValueError for a crop of another size, or for an RGB-D net
        (it needs the colour crop)."""
        d = np.asarray(depth_crop_m, np.float32)
        if d.shape != (self.crop_size, self.crop_size):
            raise ValueError(f"the depth crop must be {self.crop_size} x {self.crop_size}, got shape {d.shape}")
        if self.rgb_input:
            raise ValueError("an RGB-D grasp net needs the colour crop; quality_map takes depth only")
        crop = _Crop(CropWindow(0, 0, self.crop_size, self.crop_size), d, None, None)
        return self.run_network(self._batch([crop]))[0].quality

    def detect_scene(self, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                     rgb: np.ndarray | None = None) -> list[Grasp2D3D]:
        """Grasps in the whole scene (``scene_mode`` windows), best first, at most ``top_k``."""
        t0 = time.perf_counter()
        depth = self._check_depth(depth_m, intrinsics)
        colour = self._check_rgb(rgb, depth.shape)
        crops = [self._scene_crop(depth, colour, w) for w in self.scene_windows(intrinsics.width, intrinsics.height)]
        batch = self._batch(crops)
        t1 = time.perf_counter()
        maps = self.predict_maps(crops, batch, intrinsics)
        t2 = time.perf_counter()
        per_crop = self._postprocess(crops, maps, depth, None, intrinsics)
        grasps = self._suppress([g for gs in per_crop for g in gs])
        self._record(t0, t1, t2, time.perf_counter())
        return grasps

    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                        intrinsics: CameraIntrinsics, rgb: np.ndarray | None = None) -> list[Grasp2D3D]:
        """Grasps of one instance on its masked depth (module docstring), best first, at most ``top_k``, all
        with ``instance_id`` set. ValueError when the instance is not in ``labels``."""
        return self.detect_instances(depth_m, labels, intrinsics, [int(instance_id)], rgb)[int(instance_id)]

    def detect_instances(self, depth_m: np.ndarray, labels: np.ndarray, intrinsics: CameraIntrinsics,
                         instance_ids: Sequence[int] | None = None, rgb: np.ndarray | None = None, *,
                         boxes: dict[int, tuple[slice, slice]] | None = None) -> dict[int, list[Grasp2D3D]]:
        """`detect_instance` for several instances in one network batch: {id: grasps}. ``instance_ids`` None: all
        instances, in `choose_instances` order. ``boxes``: `instances.instance_boxes` of ``labels`` when the caller
        has them already (one pass over the image less)."""
        t0 = time.perf_counter()
        depth = self._check_depth(depth_m, intrinsics)
        lab = self._check_labels(labels, depth.shape)
        colour = self._check_rgb(rgb, depth.shape)
        if boxes is None:
            boxes = instance_boxes(lab)
        ids = self.choose_instances(lab, depth, boxes=boxes) if instance_ids is None else [int(i) for i in instance_ids]
        result: dict[int, list[Grasp2D3D]] = {i: [] for i in ids}
        crops = [c for c in (self._instance_crop(depth, lab, colour, i, boxes) for i in ids) if c is not None]
        if not crops:
            now = time.perf_counter()
            self._record(t0, now, now, now)
            return result
        batch = self._batch(crops)
        t1 = time.perf_counter()
        maps = self.predict_maps(crops, batch, intrinsics)
        t2 = time.perf_counter()
        for crop, grasps in zip(crops, self._postprocess(crops, maps, depth, lab, intrinsics, boxes)):
            result[crop.instance_id] = grasps
        self._record(t0, t1, t2, time.perf_counter())
        return result

    def choose_instances(self, labels: np.ndarray, depth_m: np.ndarray, policy: str = "isolated_first", *,
                         boxes: dict[int, tuple[slice, slice]] | None = None) -> list[int]:
        """Instance ids in the order to try them: 'isolated_first' (isolated instances, then the others, each
        closest to the camera first; Fast UOIS) or 'closest_to_camera' (`instances.order_instances`). ``boxes``:
        `instances.instance_boxes` of ``labels`` when the caller has them already."""
        lab = check_labels(labels)
        return order_instances(instance_stats(lab, depth_m, self.isolation_px, boxes=boxes), policy)

    def _record(self, t0: float, t1: float, t2: float, t3: float) -> None:
        self.last_timings = {"preprocess": (t1 - t0) * 1e3, "network": (t2 - t1) * 1e3,
                             "postprocess": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
