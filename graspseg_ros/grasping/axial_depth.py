"""A depth image re-projected along the camera's optical axis: what a gripper moving along that axis will meet.

A top-down grasp moves the hand along the optical axis, so a finger sweeps a line of constant lateral position (X, Y)
in the camera frame, which on the image shows further from the principal point the nearer the surface is. In the
map of `axial_depth_map` a lateral position has one pixel whatever the depth, so a footprint drawn there holds exactly
the surfaces on the lines a part sweeps. Units: metres and pixels, pixel centres at integer coordinates
(`graspseg_ros.camera_model`).
"""
from __future__ import annotations

import functools

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics

__all__ = ["axial_depth_map", "to_axial_map", "from_axial_map"]


def axial_depth_map(depth: np.ndarray, intrinsics: CameraIntrinsics, reference_depth_m: float,
                    max_depth_m: float | None = None) -> np.ndarray:
    """[H, W] float32: the smallest depth (m) that lands on each pixel when every valid pixel of ``depth`` ([H, W]
    metres, NaN / inf / <= 0 invalid) less than ``max_depth_m`` deep (default and at most: ``reference_depth_m``)
    is moved to where it would show at ``reference_depth_m``; +inf where nothing lands. A smaller ``max_depth_m``
    (the deepest surface that matters, e.g. the deepest TCP) leaves the rest out sooner.

    A surface point at depth Z on the line of lateral position (X, Y) shows at u = cx + fx X / Z, v = cy + fy Y / Z;
    it moves to

        u' = cx + (u - cx) Z / Z_ref,    v' = cy + (v - cy) Z / Z_ref,

    and each map pixel keeps the smallest depth landing on it (1 m lateral = fx / Z_ref px). A footprint on the image
    at the TCP's depth would miss what stands beside the finger higher up: at 20 cm off-centre (r = 200 px at
    0.55 m with fx = 615) a surface 4 cm above the TCP shows 15 px (1.3 cm) further out, more than the 1 cm the open
    jaws leave beside an object. Nothing deeper than Z_ref can be in a gripper's way. With Z <= Z_ref a surface is
    squeezed towards the principal point, so neighbouring pixels of one depth land at most 1 px apart; gaps open
    only where the depth jumps or climbs steeply away from the centre (on the ground the camera cannot see behind a
    step)."""
    d = np.asarray(depth, np.float32)
    if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth must be [{intrinsics.height}, {intrinsics.width}] for these intrinsics, got "
                         f"shape {d.shape}")
    if not (np.isfinite(reference_depth_m) and reference_depth_m > 0):
        raise ValueError(f"reference_depth_m must be a positive finite depth, got {reference_depth_m}")
    limit = float(reference_depth_m) if max_depth_m is None else min(float(max_depth_m), float(reference_depth_m))
    h, w = d.shape
    with np.errstate(invalid="ignore"):
        keep = (d > 0) & ((d < limit) if max_depth_m is not None else (d <= limit))
    # only the kept pixels move (left out, they would land as +inf and never lower a minimum): with the deepest TCP
    # as the limit that is the objects, a small part of a table-top image
    z = d[keep]
    du, dv = _offsets(intrinsics)
    scale = z * np.float32(1.0 / float(reference_depth_m))
    u = np.rint(np.float32(intrinsics.cx) + du[keep] * scale)
    v = np.rint(np.float32(intrinsics.cy) + dv[keep] * scale)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)  # always, unless the principal point is off the image
    index = v.astype(np.int64) * w + u.astype(np.int64)
    out = np.full(h * w, np.inf, np.float32)
    if inside.all():
        np.minimum.at(out, index, z)
    else:
        np.minimum.at(out, index[inside], z[inside])
    return out.reshape(h, w)


@functools.lru_cache(maxsize=8)
def _offsets(intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """float32 [H, W] pixel offsets from the principal point, (u - cx, v - cy), of an image of these intrinsics
    (read-only: shared between calls)."""
    v, u = np.mgrid[0:intrinsics.height, 0:intrinsics.width].astype(np.float32)
    du, dv = u - np.float32(intrinsics.cx), v - np.float32(intrinsics.cy)
    du.flags.writeable = False
    dv.flags.writeable = False
    return du, dv


def to_axial_map(uv: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                 reference_depth_m: float) -> np.ndarray:
    """(N, 2) map pixels of the image pixels ``uv`` (N, 2) of points at depths ``depth_m`` (N,)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    scale = (np.asarray(depth_m, np.float64).reshape(-1) / reference_depth_m)[:, None]
    c = np.array([intrinsics.cx, intrinsics.cy])
    return c + (uv - c) * scale


def from_axial_map(uv_map: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                   reference_depth_m: float) -> np.ndarray:
    """(N, 2) image pixels where points at the map pixels ``uv_map`` (N, 2) show when they are ``depth_m`` (N,)
    deep (the inverse of `to_axial_map`)."""
    uv_map = np.asarray(uv_map, np.float64).reshape(-1, 2)
    scale = (reference_depth_m / np.asarray(depth_m, np.float64).reshape(-1))[:, None]
    c = np.array([intrinsics.cx, intrinsics.cy])
    return c + (uv_map - c) * scale
