"""Monozone view alignment geometry (MCIGP section IV-A): where the camera moves to look at one object.

The grasp model sees a 224 x 224 window (the *monozone*) at the image centre (`monozone_window`). D-MVA finds the
pixel of minimum depth over the workspace (`min_depth_pixel`, `workspace_mask`) and moves the camera parallel to the
image plane to bring it onto the optical axis (`alignment_translation`, `aligned_camera_pose`); Q-MVA aligns on the
monozone's best grasp-quality pixel instead (`q_mva_target`, `quality_target`). Camera poses are (position (3,) m,
quaternion (x, y, z, w)) of the optical frame (REP-103) in ``world`` (z up, table top at z = ``table_z``).
"""
from __future__ import annotations

import math
from typing import Protocol, Sequence

import cv2
import numpy as np
from scipy import ndimage

from graspseg_ros.camera_model import CameraIntrinsics, backproject, quaternion_to_matrix, transform_points
from graspseg_ros.mcigp.checks import (Window, as_depth, as_mask, check_window, finite_point, valid_depth, vector,
                                       window_mask)

MONOZONE_SIZE_PX = 224
_MIN_DEPTH_TIE_M = 1e-6


def fill_depth_holes(depth: np.ndarray) -> np.ndarray:
    """A copy of ``depth`` (m) with every invalid pixel (NaN, inf, <= 0) set to the depth of the nearest valid pixel
    (Euclidean distance in pixels; an exact nearest-valid fill via the distance transform). Returns float32 [H, W].

    ValueError for a non-2-D input or one without a single valid pixel.
    """
    d = as_depth(depth)
    valid = valid_depth(d)
    if not valid.any():
        raise ValueError("depth image has no valid pixel (all NaN / <= 0); there is nothing to fill holes from")
    if valid.all():
        return d.astype(np.float32)
    _, (rows, cols) = ndimage.distance_transform_edt(~valid, return_distances=True, return_indices=True)
    return d[rows, cols].astype(np.float32)


def workspace_mask(depth: np.ndarray, intr: CameraIntrinsics, camera_position_world: Sequence[float],
                   camera_quaternion_world_xyzw: Sequence[float], table_lower_xy: Sequence[float],
                   table_upper_xy: Sequence[float], table_z: float = 0.0, min_height: float = 0.005,
                   max_height: float = 0.4) -> np.ndarray:
    """Bool [H, W]: pixels whose back-projected point (world frame) lies over the table rectangle
    ``table_lower_xy``..``table_upper_xy`` (m, world x/y, inclusive) at a height above ``table_z`` in
    [min_height, max_height] (m): object surfaces, neither the table top itself nor the floor beyond it.

    The camera pose is that of the optical frame in ``world``. Invalid depth pixels are False.
    """
    d = as_depth(depth)
    if d.shape != (intr.height, intr.width):
        raise ValueError(f"depth shape {d.shape} does not match the intrinsics ({intr.height}, {intr.width})")
    lower, upper = vector(table_lower_xy, 2, "table_lower_xy"), vector(table_upper_xy, 2, "table_upper_xy")
    if np.any(lower >= upper):
        raise ValueError(f"table bounds must satisfy lower < upper, got {lower.tolist()} and {upper.tolist()}")
    if not (math.isfinite(table_z) and math.isfinite(min_height) and math.isfinite(max_height)
            and min_height < max_height):
        raise ValueError(f"need finite table_z and min_height < max_height, got {table_z}, {min_height}, {max_height}")
    pts = transform_points(backproject(d, intr), vector(camera_position_world, 3, "camera_position_world"),
                           vector(camera_quaternion_world_xyzw, 4, "camera_quaternion_world_xyzw"))
    x, y, h = pts[..., 0], pts[..., 1], pts[..., 2] - table_z
    with np.errstate(invalid="ignore"):
        inside = (x >= lower[0]) & (x <= upper[0]) & (y >= lower[1]) & (y <= upper[1])
        return inside & (h >= min_height) & (h <= max_height) & valid_depth(d)


def monozone_window(width: int, height: int, size: int = MONOZONE_SIZE_PX) -> Window:
    """The monozone: a ``size`` x ``size`` px window centred on the image centre, as the half-open pixel range
    (x0, y0, x1, y1) = columns x0..x1-1, rows y0..y1-1, clipped to the image. For 640 x 480 and 224 it is
    (208, 128, 432, 352), centred on (319.5, 239.5)."""
    if int(width) != width or int(height) != height or width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive integers, got {width}x{height}")
    if int(size) != size or size <= 0:
        raise ValueError(f"monozone size must be a positive integer of pixels, got {size}")
    width, height, size = int(width), int(height), int(size)
    x0, y0 = max((width - size) // 2, 0), max((height - size) // 2, 0)
    return x0, y0, min(x0 + size, width), min(y0 + size, height)


def _median_smooth(depth: np.ndarray, valid: np.ndarray, smooth_px: int) -> np.ndarray:
    """Median filter where invalid pixels count as very far (they can only raise a neighbourhood's median)."""
    far = np.float32(1e6)
    d = np.where(valid, depth, far).astype(np.float32)
    if smooth_px <= 1:
        return d
    if smooth_px <= 5:
        return cv2.medianBlur(d, smooth_px)
    return ndimage.median_filter(d, size=smooth_px, mode="nearest")


def min_depth_pixel(depth: np.ndarray, mask: np.ndarray | None = None, window: Sequence[int] | None = None,
                    smooth_px: int = 5) -> tuple[int, int, float] | None:
    """The nearest point: (u, v, z) of the minimum of the median-filtered depth (``smooth_px`` x ``smooth_px``, odd;
    0 or 1 = no filter) over the valid pixels inside ``mask`` (bool [H, W], optional) and ``window`` (x0, y0, x1, y1)
    half-open, optional). z (m) is the filtered depth. Invalid pixels (NaN / <= 0, also those whose filtered value
    is pulled up by invalid neighbours) never win. Equal minima (within 1e-6 m, e.g. a flat top seen straight on)
    go to the pixel nearest the window centre (image centre without a window), which keeps the choice stable from
    one alignment to the next. None when no pixel is valid.
    """
    d = as_depth(depth)
    h, w = d.shape
    if int(smooth_px) != smooth_px or smooth_px < 0 or (smooth_px > 1 and smooth_px % 2 == 0):
        raise ValueError(f"smooth_px must be 0, 1 or an odd number of pixels, got {smooth_px}")
    valid = valid_depth(d)
    filtered = _median_smooth(d, valid, int(smooth_px))
    valid &= filtered < 1e5
    if mask is not None:
        valid &= as_mask(mask, d.shape)
    win = check_window(window, w, h) if window is not None else (0, 0, w, h)
    valid &= window_mask(win, d.shape)
    if not valid.any():
        return None
    values = np.where(valid, filtered, np.inf)
    zmin = float(values.min())
    vs, us = np.nonzero(values <= zmin + _MIN_DEPTH_TIE_M)
    cu, cv = (win[0] + win[2] - 1) / 2.0, (win[1] + win[3] - 1) / 2.0
    k = int(np.argmin((us - cu) ** 2 + (vs - cv) ** 2))
    return int(us[k]), int(vs[k]), float(filtered[vs[k], us[k]])


def alignment_translation(u: float, v: float, z: float, intr: CameraIntrinsics) -> np.ndarray:
    """Camera-frame translation (x, y, 0) m, parallel to the image plane, that brings the point seen at pixel (u, v)
    with optical depth z (m) onto the optical axis: the point's lateral offset ((u - cx) z / fx, (v - cy) z / fy).
    Moving the camera (optical frame) by it, orientation unchanged, puts the point at the principal point at the
    same depth (eq. 4; express it in world with the camera rotation only, see :func:`aligned_camera_pose`)."""
    u, v = finite_point(u, v)
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"depth z must be a finite positive number of metres, got {z}")
    return np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, 0.0])


def aligned_camera_pose(camera_position_world: Sequence[float], camera_quaternion_world_xyzw: Sequence[float],
                        translation_camera: Sequence[float], xy_lower: Sequence[float] | None = None,
                        xy_upper: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The camera (optical frame) pose in world after moving by ``translation_camera`` (m, camera frame) with the
    orientation kept: position + R t. The new position's world x and y are clamped to ``xy_lower`` / ``xy_upper``
    (m, each optional). Returns (position (3,), unit quaternion (4,) x, y, z, w)."""
    pos = vector(camera_position_world, 3, "camera_position_world")
    quat = vector(camera_quaternion_world_xyzw, 4, "camera_quaternion_world_xyzw")
    t = vector(translation_camera, 3, "translation_camera")
    R = quaternion_to_matrix(quat)
    new = pos + R @ t
    lower = vector(xy_lower, 2, "xy_lower") if xy_lower is not None else np.full(2, -np.inf)
    upper = vector(xy_upper, 2, "xy_upper") if xy_upper is not None else np.full(2, np.inf)
    if np.any(lower > upper):
        raise ValueError(f"xy bounds must satisfy lower <= upper, got {lower.tolist()} and {upper.tolist()}")
    new[:2] = np.clip(new[:2], lower, upper)
    return new, quat / np.linalg.norm(quat)


def q_mva_target(quality: np.ndarray, window: Sequence[int]) -> tuple[int, int]:
    """(u, v) full-image pixel of the highest grasp quality inside ``window`` (x0, y0, x1, y1, half-open; eq. 5).
    NaN quality is ignored; ValueError when the window holds no finite value."""
    q = np.asarray(quality, dtype=np.float64)
    if q.ndim != 2 or q.size == 0:
        raise ValueError(f"quality map must be a non-empty 2-D array [H, W], got shape {q.shape}")
    x0, y0, x1, y1 = check_window(window, q.shape[1], q.shape[0])
    sub = q[y0:y1, x0:x1]
    if not np.isfinite(sub).any():
        raise ValueError(f"quality map has no finite value inside the window {(x0, y0, x1, y1)}")
    r, c = np.unravel_index(int(np.argmax(np.where(np.isfinite(sub), sub, -np.inf))), sub.shape)
    return int(x0 + c), int(y0 + r)


def camera_target(u: float, v: float, z: float, intr: CameraIntrinsics, position: Sequence[float],
                  quaternion: Sequence[float], xy_lower: Sequence[float], xy_upper: Sequence[float], table_z: float,
                  min_height: float, max_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The camera pose that looks at the point seen at (u, v) with depth z (m) along the optical axis
    (`alignment_translation`, `aligned_camera_pose`), its x, y kept inside ``xy_lower``..``xy_upper`` (m, world) and
    its height above ``table_z`` inside [min_height, max_height] (m). Returns (position (3,), quaternion (4,))."""
    shift = alignment_translation(u, v, z, intr)
    new_position, new_quaternion = aligned_camera_pose(position, quaternion, shift, xy_lower, xy_upper)
    height = float(np.clip(new_position[2] - float(table_z), float(min_height), float(max_height)))
    new_position[2] = float(table_z) + height
    return new_position, new_quaternion


class QualityMapper(Protocol):
    """What Q-MVA needs of a grasp net: its square input size and its quality map of one depth crop of that size."""

    crop_size: int

    def quality_map(self, depth_crop_m: np.ndarray) -> np.ndarray:
        ...


def quality_target(depth: np.ndarray, window: Sequence[int], net: QualityMapper) -> tuple[int, int] | None:
    """Eq. 5 on a grasp net: the monozone ``window`` of ``depth`` (m) resampled to the net's ``crop_size`` (area
    averaging; invalid pixels stay invalid), its quality map resized back to the window and the best pixel
    (`q_mva_target`) as full-image (u, v). None when the window holds no finite depth."""
    x0, y0, x1, y1 = check_window(window, depth.shape[1], depth.shape[0])
    crop = np.asarray(depth[y0:y1, x0:x1], np.float32)
    if not np.isfinite(crop).any():
        return None
    size = net.crop_size
    resized = cv2.resize(np.nan_to_num(crop, nan=0.0), (size, size), interpolation=cv2.INTER_AREA)
    resized[resized <= 0] = np.nan
    quality = net.quality_map(resized)  # a context net gets empty context channels, as in scene mode
    full = np.zeros(depth.shape, np.float32)
    full[y0:y1, x0:x1] = cv2.resize(quality, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    return q_mva_target(full, (x0, y0, x1, y1))
