"""GG-CNN training maps from grasp rectangles, grasp detection from (predicted) maps, and the stored grasp labels.

Maps (Morrison et al., GG-CNN; the representation Fast UOIS and GR-ConvNet use) are (H, W) float32 on the image grid
(row = v, column = u; a pixel is "inside" a rectangle when its centre is): quality, cos2 / sin2 and width
(`encode_grasp_maps`); `detect_grasps` inverts them. :class:`GraspLabels` reads the per-view grasp arrays of the
shards that ``sim_bridge.datasets.grasp_labels`` writes (UOIS shards with extra members, docs/grasp_labels.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from graspseg_ros.grasping.rectangles import GraspRectangle, rectangles_from_array

DEFAULT_MAX_WIDTH_PX = 150.0
CENTRE_FRACTION = 1.0 / 3.0


@dataclass
class GraspMaps:
    """quality, cos2, sin2, width (normalised by ``max_width_px``): (H, W) float32 each."""

    quality: np.ndarray
    cos2: np.ndarray
    sin2: np.ndarray
    width: np.ndarray
    max_width_px: float = DEFAULT_MAX_WIDTH_PX

    def stack(self) -> np.ndarray:
        """(4, H, W) float32 in the order quality, cos2, sin2, width."""
        return np.stack([self.quality, self.cos2, self.sin2, self.width]).astype(np.float32)

    def angle(self) -> np.ndarray:
        """Angle map (rad, [-pi/2, pi/2]): 0.5 atan2(sin2, cos2)."""
        return 0.5 * np.arctan2(self.sin2, self.cos2)


def _check_shape(shape: Sequence[int]) -> tuple[int, int]:
    if len(shape) != 2 or min(int(shape[0]), int(shape[1])) < 1:
        raise ValueError(f"map shape must be (H, W) with H, W >= 1, got {tuple(shape)}")
    return int(shape[0]), int(shape[1])


def rectangle_mask(rect: GraspRectangle, shape: Sequence[int], width_scale: float = 1.0,
                   height_scale: float = 1.0) -> np.ndarray:
    """(H, W) bool: pixels whose centre lies inside the rectangle scaled about its centre (width along the closing
    axis by ``width_scale``, height by ``height_scale``). A rectangle that covers no pixel centre but whose centre
    lies on the image marks the pixel nearest its centre."""
    h, w = _check_shape(shape)
    mask = np.zeros((h, w), dtype=bool)
    half_w = rect.width * width_scale / 2.0
    half_h = rect.height * height_scale / 2.0
    reach = math.hypot(half_w, half_h) + 1.0
    u0, u1 = max(0, int(math.floor(rect.u - reach))), min(w - 1, int(math.ceil(rect.u + reach)))
    v0, v1 = max(0, int(math.floor(rect.v - reach))), min(h - 1, int(math.ceil(rect.v + reach)))
    if u0 <= u1 and v0 <= v1:
        uu, vv = np.meshgrid(np.arange(u0, u1 + 1, dtype=float) - rect.u, np.arange(v0, v1 + 1, dtype=float) - rect.v)
        c, s = math.cos(rect.angle), math.sin(rect.angle)
        along = uu * c + vv * s
        across = -uu * s + vv * c
        mask[v0:v1 + 1, u0:u1 + 1] = (np.abs(along) <= half_w + 1e-9) & (np.abs(across) <= half_h + 1e-9)
    if not mask.any():
        iu, iv = int(round(rect.u)), int(round(rect.v))
        if 0 <= iu < w and 0 <= iv < h:
            mask[iv, iu] = True
    return mask


def encode_grasp_maps(rectangles: Sequence[GraspRectangle], shape: Sequence[int],
                      max_width_px: float = DEFAULT_MAX_WIDTH_PX, centre_fraction: float = CENTRE_FRACTION
                      ) -> GraspMaps:
    """GG-CNN maps of the (successful) rectangles on an (H, W) grid:

    - quality: 1 inside the centre part of every rectangle (the rectangle shrunk to ``centre_fraction`` of its width
      along the closing axis, full jaw height, as GG-CNN draws it), 0 elsewhere;
    - cos2 / sin2: cos(2 theta) and sin(2 theta) of the rectangle's angle there (the factor 2 makes theta and
      theta + pi the same), 0 elsewhere;
    - width: the rectangle's width in pixels divided by ``max_width_px`` (clipped to 0..1) there, 0 elsewhere.

    Later rectangles overwrite earlier ones where they overlap (as in GG-CNN).
    """
    h, w = _check_shape(shape)
    if not (math.isfinite(max_width_px) and max_width_px > 0):
        raise ValueError(f"max_width_px must be > 0, got {max_width_px}")
    if not 0.0 < centre_fraction <= 1.0:
        raise ValueError(f"centre_fraction must be in (0, 1], got {centre_fraction}")
    quality = np.zeros((h, w), np.float32)
    cos2 = np.zeros((h, w), np.float32)
    sin2 = np.zeros((h, w), np.float32)
    width = np.zeros((h, w), np.float32)
    for rect in rectangles:
        m = rectangle_mask(rect, (h, w), width_scale=centre_fraction)
        quality[m] = 1.0
        cos2[m] = math.cos(2.0 * rect.angle)
        sin2[m] = math.sin(2.0 * rect.angle)
        width[m] = min(max(rect.width / max_width_px, 0.0), 1.0)
    return GraspMaps(quality, cos2, sin2, width, float(max_width_px))


def angle_bin_centres(bins: int) -> np.ndarray:
    """Centres (rad, float32) of ``bins`` equal angle classes covering [-pi/2, pi/2): -pi/2 + (i + 0.5) pi / bins."""
    if int(bins) != bins or bins < 1:
        raise ValueError(f"bins must be an int >= 1, got {bins}")
    return (-math.pi / 2 + (np.arange(int(bins), dtype=np.float64) + 0.5) * (math.pi / bins)).astype(np.float32)


def angle_bin_of(angle: np.ndarray | float, bins: int) -> np.ndarray:
    """Class index (int64) of angles (rad, any value, taken modulo pi) among ``bins`` classes (`angle_bin_centres`)."""
    a = (np.asarray(angle, dtype=np.float64) + math.pi / 2) % math.pi
    return np.minimum((a / (math.pi / bins)).astype(np.int64), int(bins) - 1)


def encode_angle_classes(rectangles: Sequence[GraspRectangle], shape: Sequence[int], bins: int,
                         centre_fraction: float = CENTRE_FRACTION) -> np.ndarray:
    """(bins, H, W) float32 training target of an angle-class net: channel k is 1 on the centre part of every
    successful rectangle whose angle falls in class k (the same region as `encode_grasp_maps`' quality), so a pixel
    that grasps succeeded at in several directions is positive in several classes."""
    h, w = _check_shape(shape)
    if int(bins) != bins or bins < 2:
        raise ValueError(f"bins must be an int >= 2, got {bins}")
    out = np.zeros((int(bins), h, w), np.float32)
    for rect in rectangles:
        out[int(angle_bin_of(rect.angle, bins)), rectangle_mask(rect, (h, w), width_scale=centre_fraction)] = 1.0
    return out


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    img = np.ascontiguousarray(image, dtype=np.float32)
    if sigma <= 0:
        return img.copy()
    return cv2.GaussianBlur(img, (0, 0), sigmaX=float(sigma), sigmaY=float(sigma), borderType=cv2.BORDER_REPLICATE)


def _finite(image: np.ndarray) -> np.ndarray:
    """``np.nan_to_num`` of the map as float32, without its copy and inf tests when every value is finite."""
    img = np.asarray(image, dtype=np.float32)
    return img if np.isfinite(img).all() else np.nan_to_num(img)


def smooth_maps(maps: GraspMaps, quality_sigma: float = 2.0, angle_sigma: float = 2.0, width_sigma: float = 1.0
                ) -> GraspMaps:
    """Smoothed maps: Gaussian quality / cos2 / sin2, and the width averaged over nearby pixels where it is > 0."""
    width = _finite(maps.width)
    support = _blur((width > 0).astype(np.float32), width_sigma)
    width_s = _blur(width, width_sigma) / np.maximum(support, 1e-6)
    width_s[support < 1e-6] = 0.0
    return GraspMaps(_blur(_finite(maps.quality), quality_sigma), _blur(_finite(maps.cos2), angle_sigma),
                     _blur(_finite(maps.sin2), angle_sigma), width_s.astype(np.float32), maps.max_width_px)


def peak_pixel(maps: GraspMaps, quality_sigma: float = 2.0,
               mask: np.ndarray | None = None) -> tuple[int, int, float] | None:
    """(row, column, value) of the highest value of the quality map smoothed as `detect_grasps` smooths it, among the
    pixels of ``mask`` ([H, W] bool) when given: `detect_grasps` finds a peak only when the value reaches its
    threshold. None for an empty mask."""
    q = _blur(_finite(maps.quality), quality_sigma)
    if mask is not None:
        q = np.where(np.asarray(mask, bool), q, -np.inf)
    index = int(np.argmax(q))
    row, col = divmod(index, q.shape[1])
    value = float(q.flat[index])
    return None if value == -np.inf else (row, col, value)


def peak_quality(maps: GraspMaps, quality_sigma: float = 2.0, mask: np.ndarray | None = None) -> float:
    """The value of `peak_pixel` (-inf for an empty mask)."""
    peak = peak_pixel(maps, quality_sigma, mask)
    return -np.inf if peak is None else peak[2]


def smoothing_reach_px(sigma: float) -> int:
    """How far (px) `smooth_maps`' Gaussian of ``sigma`` reaches: OpenCV's kernel for float images has the side
    round(8 sigma + 1) | 1."""
    return (int(round(8.0 * sigma + 1.0)) | 1) // 2 if sigma > 0 else 0


def find_peaks(quality: np.ndarray, num_peaks: int = 5, threshold: float = 0.2, min_distance: int = 10,
               mask: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Up to ``num_peaks`` (row, col) local maxima of a (smoothed) quality map that are >= ``threshold``, best
    first, each more than ``min_distance`` px (Euclidean) from every better one. ``mask`` (H, W bool) restricts
    the peaks to its pixels."""
    q = np.asarray(quality, dtype=np.float32)
    if q.ndim != 2:
        raise ValueError(f"quality map must be (H, W), got {q.shape}")
    if int(num_peaks) != num_peaks or num_peaks < 0 or int(min_distance) != min_distance or min_distance < 0:
        raise ValueError(f"num_peaks and min_distance must be integers >= 0, got {num_peaks}, {min_distance}")
    if num_peaks == 0:
        return []
    q = np.where(np.isfinite(q), q, -np.inf).astype(np.float32)
    size = 2 * int(min_distance) + 1 if min_distance > 0 else 3
    dilated = cv2.dilate(q, np.ones((size, size), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
    candidates = (q >= dilated) & (q >= threshold)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != q.shape:
            raise ValueError(f"mask shape {m.shape} differs from the quality map's {q.shape}")
        candidates &= m
    rows, cols = np.nonzero(candidates)
    order = np.lexsort((cols, rows, -q[rows, cols]))  # best first; ties in raster order (deterministic)
    kept: list[tuple[int, int]] = []
    for k in order:
        r, c = int(rows[k]), int(cols[k])
        if all((r - kr) ** 2 + (c - kc) ** 2 > min_distance ** 2 for kr, kc in kept):
            kept.append((r, c))
            if len(kept) == num_peaks:
                break
    return kept


def refine_peak(quality: np.ndarray, row: int, col: int, radius: int, plateau: float = 0.98) -> tuple[float, float]:
    """Sub-pixel (row, col) of a peak: the centroid of the connected pixels around it (within ``radius``) whose value
    is at least ``plateau`` times the peak's. A flat-topped peak (a smoothed ground-truth region is one) then sits
    at the middle of its top rather than at whichever top pixel came first."""
    h, w = quality.shape
    r0, r1 = max(0, row - radius), min(h, row + radius + 1)
    c0, c1 = max(0, col - radius), min(w, col + radius + 1)
    window = quality[r0:r1, c0:c1]
    top = (window >= plateau * quality[row, col]).astype(np.uint8)
    _, comp = cv2.connectedComponents(top, connectivity=8)
    rows, cols = np.nonzero(comp == comp[row - r0, col - c0])
    return float(rows.mean() + r0), float(cols.mean() + c0)


def detect_grasps(maps: GraspMaps, num_grasps: int = 5, threshold: float = 0.2, min_distance: int = 10,
                  height_px: float | None = None, mask: np.ndarray | None = None, quality_sigma: float = 2.0,
                  angle_sigma: float = 2.0, width_sigma: float = 1.0, refine: bool = True) -> list[GraspRectangle]:
    """Grasp rectangles from (predicted or encoded) maps, best first: the quality map is smoothed with a Gaussian
    (``quality_sigma`` px), cos2 / sin2 likewise, the width is averaged over the nearby pixels where it is positive
    (``width_sigma``); local maxima above ``threshold`` are kept greedily from the best down at least
    ``min_distance`` apart (non-maximum suppression), at most ``num_grasps``; each becomes a rectangle with angle
    0.5 atan2(sin2, cos2) and width = width map * max_width_px at the peak.

    ``height_px`` is the jaw size to give the rectangles (None: half the width, as GG-CNN draws them);
    ``quality`` of each rectangle is the smoothed quality at its peak. ``refine`` moves each centre to the middle of
    the peak's flat top (:func:`refine_peak`, radius 2 min_distance); angle and width are read at the pixel
    nearest to the centre.
    """
    s = smooth_maps(maps, quality_sigma, angle_sigma, width_sigma)
    out = []
    for r, c in find_peaks(s.quality, num_grasps, threshold, min_distance, mask):
        q = float(s.quality[r, c])
        v, u = refine_peak(s.quality, r, c, max(2, 2 * int(min_distance))) if refine else (float(r), float(c))
        ri, ci = int(round(v)), int(round(u))
        angle = 0.5 * math.atan2(float(s.sin2[ri, ci]), float(s.cos2[ri, ci]))
        width = float(s.width[ri, ci]) * maps.max_width_px
        height = width / 2.0 if height_px is None else float(height_px)
        out.append(GraspRectangle(u, v, angle, width, height, q).normalized())
    return out


# ------------------------------------------------------------------------------------------------- stored labels
# Kind of candidate a trial tested (grasp_kinds_i): from the antipodal sampler, an antipodal one turned / shifted,
# or a random one.
CANDIDATE_KINDS: tuple[str, ...] = ("antipodal", "perturbed", "random")


@dataclass
class GraspLabels:
    """The grasp trials that label one rendered view (G trials), as stored in a shard.

    rectangles (G, 5) float32 (u, v, angle rad, width px, height px); labels (G,) int32 scene label of the target
    object (its value in the instance image); success (G,) bool; poses (G, 7) float32 TCP pose in the camera optical
    frame (x, y, z m, qx, qy, qz, qw; grasp-frame convention); widths_m (G,) float32 pad opening (m) the trial used;
    outcomes (G,) uint8 index into sim_bridge.floating_gripper.OUTCOMES; kinds (G,) uint8 index into
    CANDIDATE_KINDS; visible (G,) bool: the pixel at the rectangle centre shows the target; trial_ids (G,) int32
    index of the trial within its scene (the same trial labels every view of a scene it projects into).
    """

    rectangles: np.ndarray
    labels: np.ndarray
    success: np.ndarray
    poses: np.ndarray
    widths_m: np.ndarray
    outcomes: np.ndarray
    kinds: np.ndarray
    visible: np.ndarray
    trial_ids: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.labels)
        if self.rectangles.shape != (n, 5) or self.poses.shape != (n, 7):
            raise ValueError(f"grasp label arrays disagree: rectangles {self.rectangles.shape}, poses "
                             f"{self.poses.shape}, {n} labels")
        for f in fields(self):
            if len(getattr(self, f.name)) != n:
                raise ValueError(f"grasp label array {f.name} has {len(getattr(self, f.name))} rows, expected {n}")

    def __len__(self) -> int:
        return int(len(self.labels))

    @classmethod
    def empty(cls) -> "GraspLabels":
        return cls(np.zeros((0, 5), np.float32), np.zeros(0, np.int32), np.zeros(0, bool), np.zeros((0, 7), np.float32),
                   np.zeros(0, np.float32), np.zeros(0, np.uint8), np.zeros(0, np.uint8), np.zeros(0, bool),
                   np.zeros(0, np.int32))

    def subset(self, keep: np.ndarray) -> "GraspLabels":
        """The trials selected by a boolean mask or index array."""
        return GraspLabels(**{f.name: getattr(self, f.name)[keep] for f in fields(self)})

    def for_object(self, label: int) -> "GraspLabels":
        return self.subset(self.labels == int(label))

    def successful_rectangles(self, label: int | None = None) -> list[GraspRectangle]:
        """Rectangles of the successful trials (of one object when ``label`` is given)."""
        keep = self.success & (True if label is None else self.labels == int(label))
        return rectangles_from_array(self.rectangles[keep])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The per-view shard arrays (``grasp_<field>``; a shard adds the ``_<view>`` suffix) in storage dtypes."""
        dtypes = {"rectangles": np.float32, "labels": np.int32, "success": bool, "poses": np.float32,
                  "widths_m": np.float32, "outcomes": np.uint8, "kinds": np.uint8, "visible": bool,
                  "trial_ids": np.int32}
        return {f"grasp_{name}": np.asarray(getattr(self, name), dtype=dt) for name, dt in dtypes.items()}

    @classmethod
    def from_npz(cls, npz: Mapping[str, np.ndarray], index: int) -> "GraspLabels":
        """The labels of view ``index`` of an opened shard (``np.load`` result)."""
        tag = f"{int(index):04d}"
        return cls(**{f.name: np.asarray(npz[f"grasp_{f.name}_{tag}"]) for f in fields(cls)})


@dataclass
class GraspView:
    """One stored view: ``view`` (graspseg_ros.segmentation.data.UOISView: depth, instances, semantic, intrinsics,
    camera pose, object keys, meta), its grasp ``labels`` and ``object_poses`` (K, 7) float64, the world pose
    (x, y, z, qx, qy, qz, qw) of each object when the view was rendered (label k is row k - 1)."""

    view: Any
    labels: GraspLabels
    object_poses: np.ndarray


def grasp_view_from_npz(npz: Mapping[str, np.ndarray], index: int) -> GraspView:
    """View ``index`` of an opened grasp shard (``np.load`` result)."""
    from graspseg_ros.segmentation.data import view_from_npz

    return GraspView(view_from_npz(npz, index), GraspLabels.from_npz(npz, index),
                     np.asarray(npz[f"object_poses_{int(index):04d}"], dtype=np.float64))


def load_grasp_view(shard_path: str | Path, index: int) -> GraspView:
    """Open a grasp shard and read view ``index``."""
    with np.load(shard_path, allow_pickle=False) as npz:
        return grasp_view_from_npz(npz, index)


def view_grasp_maps(labels: GraspLabels, shape: Sequence[int], max_width_px: float = DEFAULT_MAX_WIDTH_PX,
                    label: int | None = None, visible_only: bool = True) -> GraspMaps:
    """Training maps of one stored view from its successful trials (of one object when ``label`` is given; only
    those whose centre pixel shows the object when ``visible_only``)."""
    keep = labels.success.copy()
    if label is not None:
        keep &= labels.labels == int(label)
    if visible_only:
        keep &= labels.visible
    return encode_grasp_maps(rectangles_from_array(labels.rectangles[keep]), shape, max_width_px)
