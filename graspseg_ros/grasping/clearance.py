"""Will the open gripper fit down to a grasp? A depth-image check of the fingers' and the palm's footprints.

The hand comes down along the camera's optical axis, so each part sweeps a prism parallel to that axis, tested on
the depth re-projected along that axis (`axial_depth.axial_depth_map`); the hand's sizes come from a
`graspseg_ros.gripper.GripperSpec`, the check's own settings from a `ClearanceConfig` (docs/grasping.md). Depth
``[H, W]`` in metres (NaN / <= 0 invalid; invalid pixels never block), grasp rectangles in that image's pixels
(`rectangles.GraspRectangle`), TCP depths as optical-frame Z (m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics

from graspseg_ros.grasping.axial_depth import axial_depth_map, from_axial_map, to_axial_map
from graspseg_ros.grasping.crops import TableModel
from graspseg_ros.grasping.footprints import FootprintDepth
from graspseg_ros.grasping.rectangles import GraspRectangle, wrap_angle
from graspseg_ros.gripper import PANDA_HAND, GripperSpec
from graspseg_ros.instances import mask_box
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class ClearanceConfig:
    """The check's own settings (the hand's sizes come from a `GripperSpec`)."""

    finger_segments: int = setting(4, "slices of a finger checked, each as thick as its thicker end (the finger "
                                      "flares from its tip to the palm; 1: one slice as thick as the base)")
    tolerance_m: float = setting(0.004, "surfaces this much above what a part must reach still pass (depth noise)")
    grip_depth_m: float = setting(0.01, "a finger that lands on something below the TCP stops the hand there: it "
                                        "passes while the tips, that much higher, still reach this far below the "
                                        "target's top between the pads")
    landing_grip_fraction: float = setting(0.5, "a finger below the TCP passes the depth-noise tolerance only up "
                                                "to this fraction of how deep the tips reach below the target's "
                                                "top (a thin object: a finger on it leaves nothing to grip)")
    unseen_blocks: bool = setting(True, "a finger coming down past the image border blocks (what the camera cannot "
                                        "see may be in the way)")

    def __post_init__(self) -> None:
        for name in ("tolerance_m", "grip_depth_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite value >= 0 m, got {value}")
        if not (math.isfinite(self.landing_grip_fraction) and self.landing_grip_fraction >= 0):
            raise ValueError(f"landing_grip_fraction must be a finite value >= 0, got {self.landing_grip_fraction}")
        if int(self.finger_segments) != self.finger_segments or self.finger_segments < 1:
            raise ValueError(f"finger_segments must be an integer >= 1, got {self.finger_segments}")


@dataclass(frozen=True)
class GripperClearance:
    """What the check tests: the hand's sizes (``hand``, a `GripperSpec`; default the Panda hand as pybullet_data's
    collision meshes have it, test/test_grasp_clearance_geometry.py measures them) and the check's settings
    (``config``)."""

    hand: GripperSpec = PANDA_HAND
    config: ClearanceConfig = ClearanceConfig()

    @property
    def open_margin_m(self) -> float:
        return self.hand.open_margin_m

    def finger_slices(self) -> list[tuple[float, float]]:
        """(thickness m, height m of its lower end above the TCP, negative below it) of each checked slice of a
        finger, from the tip (``tip_beyond_tcp_m`` below the TCP) up to the palm's underside: the thickness runs
        linearly from the tip's to the base's, and each slice takes the larger of its ends'."""
        n = int(self.config.finger_segments)
        tip, base = self.hand.finger_thickness_m, self.hand.finger_base_thickness_m
        low, span = -self.hand.tip_beyond_tcp_m, self.hand.finger_length_m + self.hand.tip_beyond_tcp_m
        return [(max(tip + (base - tip) * k / n, tip + (base - tip) * (k + 1) / n), low + span * k / n)
                for k in range(n)]


class ClearanceDepth:
    """A depth image prepared for the clearance check: the image (for the image-border test) and its re-projection
    along the optical axis (`axial_depth.axial_depth_map`), made when first needed and again only when a query's
    finger tips reach deeper than every surface it holds: it holds the surfaces nearer than the deepest finger tip
    of the query that made it (nothing deeper can be in the way), re-projected to 5 cm below that tip.
    ``depth``: [H, W] metres, read once. Figures depend on the re-projection only by its rounding to whole pixels
    (half a pixel, 0.5 mm at 0.6 m)."""

    _REFERENCE_MARGIN_M = 0.05

    def __init__(self, depth: np.ndarray) -> None:
        d = np.asarray(depth)
        if d.ndim != 2:
            raise ValueError(f"depth must be a 2-D [H, W] image, got shape {d.shape}")
        self.depth = np.array(d, np.float32)
        self.shape: tuple[int, int] = (int(d.shape[0]), int(d.shape[1]))
        self._axial: tuple[CameraIntrinsics, float, float, FootprintDepth] | None = None

    def axial(self, intrinsics: CameraIntrinsics, deepest_m: float) -> tuple[float, FootprintDepth]:
        """(reference depth m, the re-projected depth prepared for footprint queries) holding every surface nearer
        than ``deepest_m``."""
        if self._axial is not None:
            intr, cutoff, reference, image = self._axial
            if intr == intrinsics and cutoff >= deepest_m:
                return reference, image
        cutoff = float(deepest_m)
        reference = cutoff + self._REFERENCE_MARGIN_M
        image = FootprintDepth(axial_depth_map(self.depth, intrinsics, reference, max_depth_m=cutoff))
        self._axial = (intrinsics, cutoff, reference, image)
        return reference, image


DepthLike = Union[np.ndarray, ClearanceDepth]


def prepare_depth(depth: DepthLike) -> ClearanceDepth:
    """``depth`` ([H, W] metres) prepared for the clearance check, or ``depth`` itself when it already is: prepare
    once per image when checking many grasps on it."""
    return depth if isinstance(depth, ClearanceDepth) else ClearanceDepth(depth)


def _footprints(intrinsics: CameraIntrinsics, reference_m: float, rects: Sequence[GraspRectangle],
                tcp_depths: np.ndarray, widths: np.ndarray,
                clearance: GripperClearance) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The prisms of each grasp on the axial map at ``reference_m``: the slices of both open fingers
    (`GripperClearance.finger_slices`, each on both sides), then the palm (the last). Returns centres (N, K, 2), axes
    (N, 2), half sizes along / across the closing axis (N, K) map px and the depth each part must reach (N, K); a last
    box (K + 1-th) is the space between the pads, whose nearest surface is the target's top there."""
    f = intrinsics.focal_px
    n = len(rects)
    centre_image = np.array([[r.u, r.v] for r in rects], np.float64).reshape(n, 2)
    centre = to_axial_map(centre_image, tcp_depths, intrinsics, reference_m)  # the TCP's lateral position
    angle = np.array([r.angle for r in rects], np.float64)
    axis = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    opening = np.minimum(widths + clearance.hand.open_margin_m, clearance.hand.max_opening_m)
    px_per_m = f / reference_m
    slices = clearance.finger_slices()
    k = 2 * len(slices) + 2
    centres = np.empty((n, k, 2))
    half_along = np.empty((n, k))
    half_across = np.empty((n, k))
    must_reach = np.empty((n, k))
    j = 0
    for thickness, height in slices:
        offset_px = (opening / 2.0 + thickness / 2.0) * px_per_m
        for sign in (-1.0, 1.0):
            centres[:, j] = centre + sign * offset_px[:, None] * axis
            half_along[:, j] = thickness / 2.0 * px_per_m
            half_across[:, j] = clearance.hand.finger_width_m / 2.0 * px_per_m
            must_reach[:, j] = tcp_depths - height
            j += 1
    centres[:, j] = centre
    half_along[:, j] = clearance.hand.palm_length_m / 2.0 * px_per_m
    half_across[:, j] = clearance.hand.palm_width_m / 2.0 * px_per_m
    must_reach[:, j] = tcp_depths - clearance.hand.finger_length_m
    centres[:, j + 1] = centre
    half_along[:, j + 1] = widths / 2.0 * px_per_m
    half_across[:, j + 1] = clearance.hand.pad_width_m / 2.0 * px_per_m
    must_reach[:, j + 1] = np.inf  # never blocks: only read for the target's top
    return centres, axis, half_along, half_across, must_reach


def _box_corners(centres: np.ndarray, axis: np.ndarray, half_along: np.ndarray,
                 half_across: np.ndarray) -> tuple[np.ndarray, ...]:
    """The four corners (each (N, K, 2)) of rotated boxes: centres (N, K, 2), axes (N, 2), half sizes (N, K)."""
    a = axis[:, None, :] * half_along[..., None]
    b = np.stack([-axis[:, 1], axis[:, 0]], axis=1)[:, None, :] * half_across[..., None]
    return centres - a - b, centres + a - b, centres + a + b, centres - a + b


def _outside_image(shape: tuple[int, int], centres: np.ndarray, axis: np.ndarray, half_along: np.ndarray,
                   half_across: np.ndarray) -> np.ndarray:
    """(N, K) True where a rotated box (centres (N, K, 2), axes (N, 2), half sizes (N, K)) reaches past the image."""
    h, w = shape
    out = np.zeros(half_along.shape, bool)
    for corner in _box_corners(centres, axis, half_along, half_across):
        out |= ((corner[..., 0] < -0.5) | (corner[..., 0] > w - 0.5) | (corner[..., 1] < -0.5)
                | (corner[..., 1] > h - 0.5))
    return out


def _fingers_unseen(intrinsics: CameraIntrinsics, reference_m: float, centres: np.ndarray, axis: np.ndarray,
                    half_along: np.ndarray, half_across: np.ndarray, tcp_depths: np.ndarray,
                    clearance: GripperClearance) -> np.ndarray:
    """(N,) True where a finger's prism leaves the image between the palm's depth and the finger tips': the camera
    cannot see all of the way down (the finger prisms ``centres`` (N, K, 2) etc. on the axial map at
    ``reference_m``). A prism shows furthest out at its near end, nearest the centre at the tips."""
    n, k = centres.shape[:2]
    out = np.zeros(n, bool)
    for z in (np.maximum(tcp_depths - clearance.hand.finger_length_m, 0.05),
              tcp_depths + clearance.hand.tip_beyond_tcp_m):
        scale = (reference_m / z)[:, None]
        image_centres = from_axial_map(centres.reshape(-1, 2), np.repeat(z, k), intrinsics,
                                       reference_m).reshape(n, k, 2)
        out |= _outside_image((intrinsics.height, intrinsics.width), image_centres, axis, half_along * scale,
                              half_across * scale).any(axis=1)
    return out


def _table_near_depths(tables: Sequence[TableModel | None], intrinsics: CameraIntrinsics, reference_m: float,
                       centres: np.ndarray, axis: np.ndarray, half_along: np.ndarray,
                       half_across: np.ndarray) -> np.ndarray:
    """(N, K) the nearest depth of each grasp's table (``tables[i]``, a plane 1/Z = a u + b v + c; None: +inf) along
    the optical axis inside each box on the axial map at ``reference_m``: on a line parallel to the axis the plane's
    depth is linear in the line's map position, so the nearest lies at a corner."""
    known = [t is not None for t in tables]
    a, b, c = (np.array([getattr(t, name) if t is not None else 0.0 for t in tables])[:, None]
               for name in ("a", "b", "c"))
    denom = a * intrinsics.cx + b * intrinsics.cy + c
    nearest = np.full(half_along.shape, np.inf)
    for corner in _box_corners(centres, axis, half_along, half_across):
        # Z = (1 - a fx X - b fy Y) / denom, with X = (mu - cx) R / fx and Y = (mv - cy) R / fy
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (1.0 - a * (corner[..., 0] - intrinsics.cx) * reference_m
                 - b * (corner[..., 1] - intrinsics.cy) * reference_m) / denom
        nearest = np.minimum(nearest, z)
    return np.where((np.array(known) & (denom[:, 0] > 1e-9))[:, None], nearest, np.inf)


def landing_allowance(grip_m: np.ndarray, config: ClearanceConfig, tip_beyond_tcp_m: float) -> np.ndarray:
    """How far (m) above the depth it must reach a finger part below the TCP may land and still pass, for grasps
    whose tips reach ``grip_m`` below the target's top: what a grip deeper than ``grip_depth_m`` can spare (at most
    the tips' reach past the TCP) plus the depth-noise tolerance, capped at ``landing_grip_fraction`` of the grip (on
    a thin object a finger landing within the tolerance would leave the tips above the part they are to close on)."""
    grip = np.asarray(grip_m, np.float64)
    spare = np.clip(grip - config.grip_depth_m, 0.0, tip_beyond_tcp_m)
    return spare + np.minimum(config.tolerance_m, config.landing_grip_fraction * np.maximum(grip, 0.0))


def blocking_depths(depth: DepthLike, intrinsics: CameraIntrinsics, rects: Sequence[GraspRectangle],
                    tcp_depths_m: Sequence[float], widths_m: Sequence[float],
                    clearance: GripperClearance = GripperClearance(),
                    tables: Sequence[TableModel | None] | None = None) -> tuple[np.ndarray, list[str]]:
    """`blocking_depth` of many grasps on one image in one batch: ((N,) metres, N part names). ``tables``: each
    grasp's table under its object (`crops.TableModel`, None: unknown) or None: the table itself never blocks a
    part (the placement keeps the tips above it, `placement.tip_depth_limits`), so a part need not reach deeper
    than the table's nearest point under it (from a tilted view the table rises across a finger's footprint)."""
    n = len(rects)
    tcp = np.asarray(tcp_depths_m, np.float64).reshape(n)
    widths = np.asarray(widths_m, np.float64).reshape(n)
    if n == 0:
        return np.zeros(0), []
    if not (np.isfinite(tcp).all() and (tcp > 0).all()):
        raise ValueError("TCP depths must be positive and finite")  # never "nothing in the way"
    prepared = prepare_depth(depth)
    if prepared.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth of shape {prepared.shape} does not match the {intrinsics.width}x"
                         f"{intrinsics.height} intrinsics")
    # the finger tips reach past the TCP: surfaces down to the deepest tip can be in the way
    reference, image = prepared.axial(intrinsics, float(tcp.max()) + clearance.hand.tip_beyond_tcp_m)
    centres, axis, half_along, half_across, must_reach = _footprints(intrinsics, reference, rects, tcp, widths,
                                                                     clearance)
    k = centres.shape[1]
    nearest = image.nearest(centres.reshape(-1, 2), np.repeat(axis, k, axis=0), half_along.reshape(-1),
                            half_across.reshape(-1)).reshape(n, k)
    target_top, nearest, must_reach = nearest[:, -1], nearest[:, :-1], must_reach[:, :-1]
    k -= 1
    tolerance = clearance.config.tolerance_m
    if tables is not None:
        if len(tables) != n:
            raise ValueError(f"{len(tables)} tables for {n} grasps")
        table_near = _table_near_depths(tables, intrinsics, reference, centres[:, :-1], axis, half_along[:, :-1],
                                        half_across[:, :-1])
        must_reach = np.minimum(must_reach, table_near)
    with np.errstate(invalid="ignore"):
        stick_up = np.where(np.isfinite(nearest), must_reach - nearest, -np.inf)  # > 0: nearer than the part may go
        # the finger slices below the TCP may land early by h: the tips then grip the target h less deep, and the
        # hand stops at most as high as the TCP's depth
        grip = np.where(np.isfinite(target_top), tcp + clearance.hand.tip_beyond_tcp_m - target_top, 0.0)
    below_tcp = np.array([low < 0.0 for _, low in clearance.finger_slices() for _ in (0, 1)] + [False])  # + palm
    landing = landing_allowance(grip, clearance.config, clearance.hand.tip_beyond_tcp_m)
    allowance = np.where(below_tcp[None, :], landing[:, None], tolerance)
    stick_up = stick_up - allowance
    worst = stick_up.max(axis=1)
    part_index = stick_up.argmax(axis=1)  # the first part with the worst value
    result = np.where(np.isfinite(worst), worst, -np.inf)
    parts = [("palm" if j == k - 1 else "finger") if math.isfinite(worst[i]) else ""
             for i, j in enumerate(part_index)]
    if clearance.config.unseen_blocks:
        unseen = _fingers_unseen(intrinsics, reference, centres[:, :-2], axis, half_along[:, :-2],
                                 half_across[:, :-2], tcp, clearance)
        for i in np.flatnonzero(unseen):  # a finger would come down where the camera cannot see
            result[i], parts[i] = math.inf, "outside"
    return result, parts


def blocking_depth(depth: DepthLike, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                   width_m: float, clearance: GripperClearance = GripperClearance()) -> tuple[float, str]:
    """How far (m) the worst surface in a footprint sticks up above what that part must reach (<= 0: clear), and
    which part ('finger', 'palm', 'outside' (inf: a finger past the image border, with ``unseen_blocks``) or ''
    when nothing valid is under the footprints). ``depth``: [H, W] metres or a `prepare_depth` of it."""
    values, parts = blocking_depths(depth, intrinsics, [rect], [tcp_depth_m], [width_m], clearance)
    return float(values[0]), parts[0]


def grippers_fit(depth: DepthLike, intrinsics: CameraIntrinsics, rects: Sequence[GraspRectangle],
                 tcp_depths_m: Sequence[float], widths_m: Sequence[float],
                 clearance: GripperClearance = GripperClearance(),
                 tables: Sequence[TableModel | None] | None = None) -> np.ndarray:
    """`gripper_fits` of many grasps on one image: (N,) bool (``tables`` as `blocking_depths`)."""
    return blocking_depths(depth, intrinsics, rects, tcp_depths_m, widths_m, clearance, tables)[0] <= 0.0


def gripper_fits(depth: DepthLike, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                 width_m: float, clearance: GripperClearance = GripperClearance()) -> bool:
    """True when neither open finger nor the palm meets a surface on the way down to the grasp: inside the prism of
    each open finger every surface must lie deeper than the finger tips (``tip_beyond_tcp_m`` past the TCP), and
    inside the palm's deeper than the palm's underside (``finger_length_m`` above the TCP), less the allowances of
    `blocking_depths` (depth noise; a finger below the TCP landing early while the grasp stays deep enough). This is
    the jaw-side depth test of the MCIGP paper (its equation 10 compares the jaw-side depth with the centre; here the
    comparison is with the depth the fingers must reach) with the palm added. The fingers are checked in slices
    (`GripperClearance.finger_slices`): a Panda finger is thicker near the palm than at its tip. The TCP depth fixes
    the grasp's lateral position (the rectangle's centre back-projected to that depth)."""
    return bool(grippers_fit(depth, intrinsics, [rect], [tcp_depth_m], [width_m], clearance)[0])


def mask_chords_px(mask: np.ndarray, u: float, v: float, axes: np.ndarray, max_gap_px: float = 2.0) -> np.ndarray:
    """`mask_chord_px` along each of the unit vectors ``axes`` (K, 2) through (u, v): (K,) px."""
    m = np.asarray(mask, bool)
    dirs = np.asarray(axes, np.float64).reshape(-1, 2)
    k = len(dirs)
    if k == 0:
        return np.zeros(0)
    if m.ndim != 2:
        raise ValueError(f"mask must be a 2-D [H, W] image, got shape {m.shape}")
    box = mask_box(m)
    if box is None:
        return np.zeros(k)
    # only the mask's box matters (a ray that leaves it has left the mask for good): cut it out with a margin wider
    # than the gap a chord may start with, so that a centre just off the mask still sees it; the cut starts at an
    # even pixel, so that rounding half-way samples to even (np.rint) picks the same pixels as in the full image
    pad = int(math.ceil(max_gap_px)) + 2
    r0, c0 = max(box[0].start - pad, 0) // 2 * 2, max(box[1].start - pad, 0) // 2 * 2
    m = m[r0:box[0].stop + pad, c0:box[1].stop + pad]
    u, v = u - c0, v - r0
    h, w = m.shape
    ts = np.arange(0.0, float(math.hypot(h, w)), 0.5)
    # one ray per (axis, sign): rows 0..k-1 go along +axis, k..2k-1 along -axis
    rays = np.concatenate([dirs, -dirs])
    cols = np.rint(u + ts[None, :] * rays[:, :1]).astype(np.int64)
    rows = np.rint(v + ts[None, :] * rays[:, 1:]).astype(np.int64)
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    inside = np.logical_and.accumulate(inside, axis=1)  # a ray stops at the image border
    on = np.zeros(inside.shape, bool)
    on[inside] = m[rows[inside], cols[inside]]
    gap = int(math.floor(max_gap_px / 0.5))  # consecutive samples off the mask that still count as one chord
    has = on.any(axis=1)
    first = np.argmax(on, axis=1)
    # the chord ends at the last sample on the mask before the first run of more than ``gap`` samples off it
    # (samples past the end count as off)
    off = np.concatenate([~on, np.ones((len(on), gap + 1), bool)], axis=1)
    n_pos = on.shape[1] + 1  # a run may start just past the last sample
    run = np.ones((len(on), n_pos), bool)
    for s in range(max(gap, 1)):
        run &= off[:, s:s + n_pos]
    run &= np.arange(n_pos)[None, :] > first[:, None]
    last = np.argmax(run, axis=1) - 1
    length = ts[np.clip(last, 0, len(ts) - 1)] + 0.5
    ok = has & (first * 0.5 <= max_gap_px)  # the centre itself must be on the mask
    per_ray = np.where(ok, length, 0.0)
    total = per_ray[:k] + per_ray[k:]
    return np.where(ok[:k] & ok[k:], total, 0.0)


def mask_chord_px(mask: np.ndarray, u: float, v: float, axis: np.ndarray, max_gap_px: float = 2.0) -> float:
    """Length (px) of the instance mask along ``axis`` through (u, v): from the centre out both ways to where the mask
    ends (gaps up to ``max_gap_px`` are bridged). 0 when (u, v) is not on the mask."""
    return float(mask_chords_px(mask, u, v, np.asarray(axis, np.float64).reshape(1, 2), max_gap_px)[0])


ROTATION_OFFSETS_DEG: tuple[float, ...] = (15.0, -15.0, 30.0, -30.0, 45.0, -45.0, 60.0, -60.0, 90.0)


def turned_grasps(rect: GraspRectangle, tcp_depth_m: float, mask: np.ndarray, focal_px: float, max_width_m: float,
                  offsets_deg: tuple[float, ...] = ROTATION_OFFSETS_DEG,
                  mask_origin: tuple[int, int] = (0, 0)) -> list[tuple[GraspRectangle, float]]:
    """The turns `fit_by_rotation` tries, in order: (rectangle, width m) for each offset whose chord of ``mask`` along
    the new closing axis is on the mask and at most ``max_width_m`` wide (the rectangle's quality scaled by
    1 - |offset| / 180 degrees). ``mask_origin`` (column, row): the image pixel of ``mask[0, 0]`` when ``mask`` is a
    cut-out of the image (even numbers keep the chords exactly those of the whole image: see `mask_chords_px`)."""
    angles = rect.angle + np.radians(np.asarray(offsets_deg, np.float64))
    chords = mask_chords_px(mask, rect.u - mask_origin[0], rect.v - mask_origin[1],
                            np.stack([np.cos(angles), np.sin(angles)], axis=1))
    widths = chords * tcp_depth_m / focal_px
    # plain floats: numpy scalars cost more than the rest of a turn here
    return [(GraspRectangle(rect.u, rect.v, wrap_angle(angle), chord, rect.height,
                            rect.quality * (1.0 - abs(offset) / 180.0)), width)
            for offset, angle, chord, width in zip(offsets_deg, angles.tolist(), chords.tolist(), widths.tolist())
            if chord > 0 and width <= max_width_m]


def fit_by_rotation(depth: DepthLike, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                    mask: np.ndarray, max_width_m: float, clearance: GripperClearance = GripperClearance(),
                    offsets_deg: tuple[float, ...] = ROTATION_OFFSETS_DEG) -> tuple[GraspRectangle, float] | None:
    """A blocked grasp turned about its centre until the gripper fits: for each angle offset (deg, in order), the
    opening is the instance mask's chord along the new closing axis (``mask`` [H, W] bool, the target instance) and
    must stay within ``max_width_m``; the first turn with clear footprints wins. Returns (rectangle, width m; the
    rectangle's quality scaled by 1 - |offset| / 180 degrees) or None. All turns are checked in one batch
    (`turned_grasps`, `grippers_fit`)."""
    f = intrinsics.focal_px
    turned = turned_grasps(rect, tcp_depth_m, mask, f, max_width_m, offsets_deg)
    if not turned:
        return None
    fits = grippers_fit(depth, intrinsics, [t[0] for t in turned], [tcp_depth_m] * len(turned),
                        [t[1] for t in turned], clearance)
    hits = np.flatnonzero(fits)
    return turned[int(hits[0])] if hits.size else None
