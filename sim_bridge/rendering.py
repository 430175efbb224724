"""Camera rendering with pybullet: RGB, metric depth and instance labels for a pinhole camera.

Conventions (see graspseg_ros.camera_model): pixel (u, v) has its centre at continuous image coordinate (u, v), and
u = fx X / Z + cx, v = fy Y / Z + cy for a point (X, Y, Z) in the camera optical frame (REP-103: x right, y down,
z forward). Depth is the optical-frame Z in metres (not the ray length). The OpenGL matrices that make pybullet's
images obey that model exactly are derived in `projection_matrix_array`.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numpy as np
import pybullet as p

from graspseg_ros.camera_model import CameraIntrinsics, quaternion_to_matrix

# OpenGL eye frame expressed in the optical frame: flips y and z.
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0])

# (dcx, dcy) in pixels added to the principal point of the matrix given to ER_TINY_RENDERER: the tiny renderer samples
# each pixel at its window-space corner, so with the plain matrix its pixel (u, v) shows continuous coordinate
# (u - 0.5, v + 0.5) (checked against the analytic depth of the table plane at several image sizes).
TINY_RENDERER_PRINCIPAL_SHIFT = (-0.5, 0.5)


def projection_matrix_array(intr: CameraIntrinsics, near: float, far: float) -> np.ndarray:
    """The 4x4 OpenGL projection matrix (row-major numpy array) for the intrinsics; near / far planes in metres.

    The OpenGL eye frame is x right, y up, z backwards: x_gl = X, y_gl = -Y, z_gl = -Z. Row 0 of pybullet's image is
    the top of the picture (normalised device y = +1), and window x runs from 0 at the left edge of pixel column 0 to
    W at the right edge of the last column, so

        x_ndc = 2 (u + 0.5) / W - 1,   y_ndc = 1 - 2 (v + 0.5) / H.

    Substituting the pinhole model with clip w = -z_gl = Z gives

        [ 2 fx / W      0         1 - 2 (cx + 0.5) / W        0           ]
        [   0         2 fy / H    2 (cy + 0.5) / H - 1        0           ]
        [   0           0        -(f + n) / (f - n)     -2 f n / (f - n)  ]
        [   0           0               -1                    0           ]

    (an off-centre principal point included), and the depth buffer value d in [0, 1] linearises to
    Z = f n / (f - d (f - n)) (`linearize_depth`). That is exact for ER_BULLET_HARDWARE_OPENGL (the rendered depth
    of a plane matches the model to < 0.1 mm with no pixel shift); `render` moves the principal point of
    ER_TINY_RENDERER's matrix by `TINY_RENDERER_PRINCIPAL_SHIFT`, so both renderers obey the model.
    """
    if not (0.0 < near < far) or not np.isfinite(far):
        raise ValueError(f"need 0 < near < far (finite), got near={near}, far={far}")
    w, h = float(intr.width), float(intr.height)
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * intr.fx / w
    P[0, 2] = 1.0 - 2.0 * (intr.cx + 0.5) / w
    P[1, 1] = 2.0 * intr.fy / h
    P[1, 2] = 2.0 * (intr.cy + 0.5) / h - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def projection_matrix(intr: CameraIntrinsics, near: float, far: float) -> list[float]:
    """OpenGL projection matrix as 16 floats in column-major order (for ``p.getCameraImage``)."""
    return projection_matrix_array(intr, near, far).T.reshape(-1).tolist()


def view_matrix_array(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """4x4 world -> OpenGL-eye transform (row-major) for a camera whose OPTICAL frame has this world pose."""
    R_wc = quaternion_to_matrix(quaternion_xyzw)
    t_wc = np.asarray(position, dtype=np.float64).reshape(-1)
    if t_wc.shape != (3,) or not np.all(np.isfinite(t_wc)):
        raise ValueError(f"camera position must be 3 finite numbers, got {position}")
    V = np.eye(4)
    V[:3, :3] = _OPTICAL_TO_GL @ R_wc.T
    V[:3, 3] = -V[:3, :3] @ t_wc
    return V


def view_matrix(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> list[float]:
    """OpenGL view matrix (16 floats, column-major) of the camera optical frame pose (position m, quaternion xyzw)."""
    return view_matrix_array(position, quaternion_xyzw).T.reshape(-1).tolist()


def linearize_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth-buffer values in [0, 1] to metric optical-frame Z (float64, metres)."""
    d = np.asarray(buffer, dtype=np.float64)
    return far * near / (far - d * (far - near))


@dataclass
class Capture:
    """One rendered frame.

    rgb: (H, W, 3) uint8; depth: (H, W) float32 optical Z in metres, NaN where invalid; instances: (H, W) uint16,
    0 = not an object, else the object's label; intrinsics; position / quaternion_xyzw: world pose of the optical
    frame; body_ids: (H, W) int32 pybullet body under each pixel (-1 = none), kept for debugging.
    """

    rgb: np.ndarray
    depth: np.ndarray
    instances: np.ndarray
    intrinsics: CameraIntrinsics
    position: np.ndarray
    quaternion_xyzw: np.ndarray
    body_ids: np.ndarray | None = None


def _labels_from_bodies(body_ids: np.ndarray, body_to_label: Mapping[int, int]) -> np.ndarray:
    out = np.zeros(body_ids.shape, dtype=np.uint16)
    for body, label in body_to_label.items():
        if not 0 <= int(label) <= np.iinfo(np.uint16).max:
            raise ValueError(f"instance label {label} of body {body} does not fit uint16")
        out[body_ids == int(body)] = int(label)
    return out


def render(client: int, intr: CameraIntrinsics, position: Sequence[float], quaternion_xyzw: Sequence[float],
           body_to_label: Mapping[int, int], near: float = 0.02, far: float = 5.0, min_depth: float = 0.1,
           max_depth: float = 3.0, renderer: int | None = None, shadow: bool = False) -> Capture:
    """Render RGB, metric depth and instance labels from a camera with optical-frame pose (position, xyzw).

    ``renderer`` is ``p.ER_TINY_RENDERER`` (default, CPU) or ``p.ER_BULLET_HARDWARE_OPENGL`` (needs GUI / EGL).
    Depth outside [min_depth, max_depth] or at the far plane is NaN. Bodies not in ``body_to_label`` get label 0.
    """
    if not (near <= min_depth <= max_depth <= far):
        raise ValueError(f"need near <= min_depth <= max_depth <= far, got {near}, {min_depth}, {max_depth}, {far}")
    w, h = intr.width, intr.height
    renderer = p.ER_TINY_RENDERER if renderer is None else int(renderer)
    if renderer not in (p.ER_TINY_RENDERER, p.ER_BULLET_HARDWARE_OPENGL):
        raise ValueError(f"renderer must be p.ER_TINY_RENDERER or p.ER_BULLET_HARDWARE_OPENGL, got {renderer}")
    matrix_intr = intr
    if renderer == p.ER_TINY_RENDERER:
        dcx, dcy = TINY_RENDERER_PRINCIPAL_SHIFT
        matrix_intr = replace(intr, cx=intr.cx + dcx, cy=intr.cy + dcy)
    result = p.getCameraImage(
        w, h, viewMatrix=view_matrix(position, quaternion_xyzw),
        projectionMatrix=projection_matrix(matrix_intr, near, far), shadow=int(shadow), renderer=renderer,
        physicsClientId=client)
    rgba = np.asarray(result[2], dtype=np.uint8).reshape(h, w, 4)
    buffer = np.asarray(result[3], dtype=np.float64).reshape(h, w)
    seg = np.asarray(result[4], dtype=np.int64).reshape(h, w)
    depth = linearize_depth(buffer, near, far)
    invalid = (buffer >= 1.0) | ~np.isfinite(depth) | (depth < min_depth) | (depth > max_depth)
    depth[invalid] = np.nan
    body_ids = np.where(seg < 0, -1, seg & ((1 << 24) - 1)).astype(np.int32)  # strip link bits if any
    return Capture(rgb=np.ascontiguousarray(rgba[..., :3]), depth=depth.astype(np.float32),
                   instances=_labels_from_bodies(body_ids, body_to_label), intrinsics=intr,
                   position=np.asarray(position, dtype=float).copy(),
                   quaternion_xyzw=np.asarray(quaternion_xyzw, dtype=float).copy(), body_ids=body_ids)
