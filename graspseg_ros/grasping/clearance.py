"""Will the open gripper fit down to a grasp? A depth-image check of the fingers' and the palm's footprints.

A top-down parallel-jaw grasp fails before it starts when, on the way down, an open finger lands on a taller
neighbour (or on the target itself when the opening is too small) or the palm hits something tall. With the approach
along the camera's optical axis, that is visible in the depth image: inside the footprint of each open finger every
surface must lie deeper than the TCP, and inside the palm's footprint deeper than the palm's underside
(``finger_length_m`` above the TCP). This is the jaw-side depth test of the MCIGP paper (its equation 10 compares
the jaw-side depth with the centre; here the comparison is with the depth the fingers must reach) with the palm
added.

Frames and units: depth ``[H, W]`` in metres (NaN / <= 0 invalid; invalid pixels never block), the grasp rectangle in
that image's pixels (`rectangles.GraspRectangle`), the TCP depth (optical-frame Z, m) of the grasp; sizes in metres
are turned into pixels at the shallowest depth a part can meet (the nearer, the larger: conservative).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics

from .rectangles import GraspRectangle


@dataclass(frozen=True)
class GripperClearance:
    """Gripper dimensions for the check (defaults: the Panda hand). open_margin_m: how much wider than the grasp the
    arm opens (arm.yaml pick.open_margin); max_opening_m: the hand's limit; finger_thickness_m: finger extent along
    the closing axis; finger_width_m: across it; finger_length_m: TCP to the palm's underside; palm_length_m /
    palm_width_m: the palm's footprint along / across the closing axis; tolerance_m: surfaces this much above the
    limit still pass (depth noise); unseen_blocks: a finger footprint reaching past the image border blocks (what
    the camera cannot see may be in the way: the object may go on beyond the border)."""

    open_margin_m: float = 0.02
    max_opening_m: float = 0.08
    finger_thickness_m: float = 0.012
    finger_width_m: float = 0.022
    finger_length_m: float = 0.045
    palm_length_m: float = 0.20
    palm_width_m: float = 0.065
    tolerance_m: float = 0.004
    unseen_blocks: bool = True

    def __post_init__(self) -> None:
        for name in ("open_margin_m", "max_opening_m", "finger_thickness_m", "finger_width_m", "finger_length_m",
                     "palm_length_m", "palm_width_m", "tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite value >= 0 m, got {value}")


def _box_pixels(shape: tuple[int, int], centre: np.ndarray, axis: np.ndarray, half_along: float,
                half_across: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the pixels inside a rotated box (centre px, unit axis, half sizes px)."""
    h, w = shape
    reach = math.hypot(half_along, half_across) + 1.0
    c0, c1 = max(int(math.floor(centre[0] - reach)), 0), min(int(math.ceil(centre[0] + reach)) + 1, w)
    r0, r1 = max(int(math.floor(centre[1] - reach)), 0), min(int(math.ceil(centre[1] + reach)) + 1, h)
    if c1 <= c0 or r1 <= r0:
        return np.zeros(0, int), np.zeros(0, int)
    rows, cols = np.mgrid[r0:r1, c0:c1]
    du, dv = cols - centre[0], rows - centre[1]
    along = du * axis[0] + dv * axis[1]
    across = -du * axis[1] + dv * axis[0]
    inside = (np.abs(along) <= half_along) & (np.abs(across) <= half_across)
    return rows[inside], cols[inside]


def _inside_image(shape: tuple[int, int], centre: np.ndarray, axis: np.ndarray, half_along: float,
                  half_across: float) -> bool:
    """True when the rotated box lies inside the image."""
    h, w = shape
    a, b = axis * half_along, np.array([-axis[1], axis[0]]) * half_across
    corners = np.array([centre - a - b, centre + a - b, centre + a + b, centre - a + b])
    return bool(np.all(corners[:, 0] >= -0.5) and np.all(corners[:, 0] <= w - 0.5)
                and np.all(corners[:, 1] >= -0.5) and np.all(corners[:, 1] <= h - 0.5))


def blocking_depth(depth: np.ndarray, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                   width_m: float, gripper: GripperClearance = GripperClearance()) -> tuple[float, str]:
    """How far (m) the worst surface in a footprint sticks up above what that part must reach (<= 0: clear), and
    which part ('finger', 'palm', 'outside' (inf: a finger past the image border, with ``unseen_blocks``) or ''
    when nothing valid is under the footprints)."""
    d = np.asarray(depth, dtype=np.float64)
    f = math.sqrt(intrinsics.fx * intrinsics.fy)
    opening = min(width_m + gripper.open_margin_m, gripper.max_opening_m)
    centre, axis = np.array([rect.u, rect.v]), rect.axis()
    palm_depth = tcp_depth_m - gripper.finger_length_m
    worst, part = -math.inf, ""
    checks = []
    near = max(palm_depth, 0.05)
    for z in (near, max(tcp_depth_m, near)):  # the fingers span from the palm down to the TCP: both ends
        offset_px = (opening / 2.0 + gripper.finger_thickness_m / 2.0) * f / z
        for sign in (-1.0, 1.0):
            checks.append(("finger", centre + sign * offset_px * axis, gripper.finger_thickness_m / 2.0 * f / z,
                           gripper.finger_width_m / 2.0 * f / z, tcp_depth_m))
    checks.append(("palm", centre, gripper.palm_length_m / 2.0 * f / near, gripper.palm_width_m / 2.0 * f / near,
                   palm_depth))
    for name, c, half_along, half_across, must_reach in checks:
        if name == "finger" and gripper.unseen_blocks and not _inside_image(d.shape, c, axis, half_along,
                                                                            half_across):
            return math.inf, "outside"  # a finger would come down where the camera cannot see
        rows, cols = _box_pixels(d.shape, c, axis, half_along, half_across)
        values = d[rows, cols]
        values = values[np.isfinite(values) & (values > 0)]
        if values.size == 0:
            continue
        stick_up = float(must_reach - values.min())  # > 0: a surface nearer to the camera than the part must go
        if stick_up > worst:
            worst, part = stick_up, name
    if not part:
        return -math.inf, ""
    return worst - gripper.tolerance_m, part


def gripper_fits(depth: np.ndarray, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                 width_m: float, gripper: GripperClearance = GripperClearance()) -> bool:
    """True when neither open finger nor the palm meets a surface on the way down to the grasp (module docstring)."""
    return blocking_depth(depth, intrinsics, rect, tcp_depth_m, width_m, gripper)[0] <= 0.0


def mask_chord_px(mask: np.ndarray, u: float, v: float, axis: np.ndarray, max_gap_px: float = 2.0) -> float:
    """Length (px) of the instance mask along ``axis`` through (u, v): from the centre out both ways to where the mask
    ends (gaps up to ``max_gap_px`` are bridged). 0 when (u, v) is not on the mask."""
    h, w = mask.shape
    ts = np.arange(0.0, float(math.hypot(h, w)), 0.5)
    total = 0.0
    for sign in (-1.0, 1.0):
        cols = np.rint(u + sign * ts * axis[0]).astype(np.int64)
        rows = np.rint(v + sign * ts * axis[1]).astype(np.int64)
        inside_image = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        stop = int(np.argmin(inside_image)) if not inside_image.all() else len(ts)
        on = np.zeros(len(ts), bool)
        on[:stop] = mask[rows[:stop], cols[:stop]]
        hits = np.flatnonzero(on)
        if hits.size == 0:
            return 0.0
        gaps = np.flatnonzero(np.diff(ts[hits]) > max_gap_px)  # the first gap too wide to bridge ends the chord
        if hits[0] * 0.5 > max_gap_px:  # the centre itself is off the mask
            return 0.0
        last = hits[gaps[0]] if gaps.size else hits[-1]
        total += ts[last] + 0.5
    return total


ROTATION_OFFSETS_DEG: tuple[float, ...] = (15.0, -15.0, 30.0, -30.0, 45.0, -45.0, 60.0, -60.0, 90.0)


def fit_by_rotation(depth: np.ndarray, intrinsics: CameraIntrinsics, rect: GraspRectangle, tcp_depth_m: float,
                    mask: np.ndarray, max_width_m: float, gripper: GripperClearance = GripperClearance(),
                    offsets_deg: tuple[float, ...] = ROTATION_OFFSETS_DEG) -> tuple[GraspRectangle, float] | None:
    """A blocked grasp turned about its centre until the gripper fits: for each angle offset (deg, in order), the
    opening is the instance mask's chord along the new closing axis (``mask`` [H, W] bool, the target instance) and
    must stay within ``max_width_m``; the first turn with clear footprints wins. Returns (rectangle, width m; the
    rectangle's quality scaled by 1 - |offset| / 180 degrees) or None."""
    f = math.sqrt(intrinsics.fx * intrinsics.fy)
    for offset in offsets_deg:
        angle = rect.angle + math.radians(offset)
        axis = np.array([math.cos(angle), math.sin(angle)])
        chord_px = mask_chord_px(mask, rect.u, rect.v, axis)
        width_m = chord_px * tcp_depth_m / f
        if chord_px <= 0 or width_m > max_width_m:
            continue
        turned = GraspRectangle(rect.u, rect.v, angle, chord_px, rect.height,
                                rect.quality * (1.0 - abs(offset) / 180.0)).normalized()
        if gripper_fits(depth, intrinsics, turned, tcp_depth_m, width_m, gripper):
            return turned, width_m
    return None
