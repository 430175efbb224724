"""Pinhole camera model, depth-image encodings and rigid transforms (numpy only, no ROS).

Pixel convention (OpenCV / ROS ``sensor_msgs/CameraInfo``): the pixel with index (u = column, v = row) has its centre
at the continuous image coordinate (u, v); the image covers [-0.5, W - 0.5] x [-0.5, H - 0.5]. A point (X, Y, Z) in
the camera optical frame (REP-103: x right, y down, z forward, metres) projects to

    u = fx * X / Z + cx,    v = fy * Y / Z + cy.

Depth images hold the optical-frame Z (not the ray length) in metres; invalid pixels are NaN (``32FC1``) or 0
(``16UC1`` / ``mono16``, millimetres). Quaternions are (x, y, z, w) everywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# RealSense D435 colour stream at 640x480: the factory calibration of typical units has fx ~ fy ~ 615 px and a
# principal point within a few pixels of the image centre. We use fx = fy = 615 and an exactly centred principal point
# ((W - 1) / 2, (H - 1) / 2) in the pixel-centre convention above, i.e. 319.5, 239.5.
D435_WIDTH = 640
D435_HEIGHT = 480
D435_FOCAL_PX = 615.0

DEPTH_ENCODINGS = ("32FC1", "16UC1", "mono16")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics without distortion: image size (px), focal lengths (px) and principal point (px)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height or self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive integers, got {self.width}x{self.height}")
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number of pixels, got {value}")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")

    @classmethod
    def realsense_d435(cls, width: int = D435_WIDTH, height: int = D435_HEIGHT) -> "CameraIntrinsics":
        """D435-colour-like intrinsics (fx = fy = 615 px at 640x480, centred principal point), scaled to the size."""
        base = cls(D435_WIDTH, D435_HEIGHT, D435_FOCAL_PX, D435_FOCAL_PX,
                   (D435_WIDTH - 1) / 2.0, (D435_HEIGHT - 1) / 2.0)
        return base if (width, height) == (D435_WIDTH, D435_HEIGHT) else base.scaled(width, height)

    def scaled(self, width: int, height: int) -> "CameraIntrinsics":
        """The same camera resampled to ``width`` x ``height`` pixels (same field of view).

        Pixel edges scale with the image, so a continuous coordinate c maps to (c + 0.5) * s - 0.5.
        """
        if int(width) != width or int(height) != height or width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive integers, got {width}x{height}")
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(int(width), int(height), self.fx * sx, self.fy * sy,
                                (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)

    @property
    def focal_px(self) -> float:
        """One focal length (px) for sizes that do not depend on direction: sqrt(fx fy), the geometric mean (a
        metric size s at depth Z spans about s * focal_px / Z px)."""
        return math.sqrt(self.fx * self.fy)

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> "CameraIntrinsics":
        """Intrinsics from a 3x3 K (or the 9 numbers of ``CameraInfo.k``, row-major); skew must be zero."""
        K = np.asarray(K, dtype=float)
        if K.size != 9:
            raise ValueError(f"K must have 9 elements (3x3), got shape {K.shape}")
        K = K.reshape(3, 3)
        if not np.allclose(K[2], (0.0, 0.0, 1.0)) or abs(K[1, 0]) > 1e-9:
            raise ValueError(f"K is not a camera matrix (last row must be 0 0 1, K[1,0] = 0): {K.tolist()}")
        if abs(K[0, 1]) > 1e-9:
            raise ValueError(f"K has skew {K[0, 1]}; skewed cameras are not supported")
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))


def _check_depth_image(depth: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth image shape {depth.shape} does not match the intrinsics "
                         f"(height, width) = ({intr.height}, {intr.width})")
    return depth


def pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) float64 ray directions in the optical frame with unit Z: ((u - cx) / fx, (v - cy) / fy, 1)."""
    u = (np.arange(intr.width, dtype=np.float64) - intr.cx) / intr.fx
    v = (np.arange(intr.height, dtype=np.float64) - intr.cy) / intr.fy
    rays = np.empty((intr.height, intr.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays


def check_cloud(xyz: np.ndarray) -> np.ndarray:
    """An organised cloud ``[H, W, 3]`` of floating-point metres (NaN = invalid) as float32 (no copy when it is
    already); ValueError for another shape or an integer dtype."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"expected an organised cloud [H, W, 3], got shape {xyz.shape}")
    if not np.issubdtype(xyz.dtype, np.floating):
        raise ValueError(f"the cloud must be floating point metres (NaN = invalid), got dtype {xyz.dtype}")
    return xyz.astype(np.float32, copy=False)


def backproject(depth: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Back-project a depth image (H, W) of optical Z in metres to (H, W, 3) float32 XYZ in the optical frame.

    Pixels whose depth is NaN, infinite or <= 0 are invalid and give NaN in all three channels.
    """
    depth = _check_depth_image(depth, intr)
    z = depth.astype(np.float64)  # the arithmetic of pixel_rays(intr) * Z in float64, rounded to float32 once
    with np.errstate(invalid="ignore"):
        z[~(np.isfinite(z) & (z > 0))] = np.nan
    u = (np.arange(intr.width, dtype=np.float64) - intr.cx) / intr.fx
    v = (np.arange(intr.height, dtype=np.float64) - intr.cy) / intr.fy
    xyz = np.empty(depth.shape + (3,), np.float32)  # channel by channel: no [H, W, 3] float64 temporaries
    np.multiply(u[None, :], z, out=xyz[..., 0], casting="same_kind")
    np.multiply(v[:, None], z, out=xyz[..., 1], casting="same_kind")
    xyz[..., 2] = z
    return xyz


def project(points: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Project (N, 3) optical-frame points (m) to (N, 2) continuous pixel coordinates (u, v).

    Points with Z <= 0 (behind or on the camera plane) or non-finite coordinates give NaN.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    z = pts[:, 2]
    ok = np.isfinite(pts).all(axis=1) & (z > 0)
    safe_z = np.where(ok, z, 1.0)
    uv = np.stack([intr.fx * pts[:, 0] / safe_z + intr.cx, intr.fy * pts[:, 1] / safe_z + intr.cy], axis=1)
    uv[~ok] = np.nan
    return uv


def depth_to_metres(array: np.ndarray, encoding: str) -> np.ndarray:
    """Convert a depth image to float32 metres with NaN where invalid (0, NaN or inf).

    ``32FC1``: metres (floating point input); ``16UC1`` / ``mono16``: millimetres (integer input).
    Raises ValueError for other encodings, non-2-D arrays or a dtype that does not fit the encoding.
    """
    arr = np.asarray(array)
    if arr.ndim != 2:
        raise ValueError(f"depth image must be 2-D (H, W), got shape {arr.shape}")
    if encoding == "32FC1":
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"32FC1 depth must be floating point, got dtype {arr.dtype}")
        metres = arr.astype(np.float32)
    elif encoding in ("16UC1", "mono16"):
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{encoding} depth must be an integer array (millimetres), got dtype {arr.dtype}")
        metres = arr.astype(np.float32) / np.float32(1000.0)
    else:
        raise ValueError(f"unsupported depth encoding {encoding!r}; expected one of {DEPTH_ENCODINGS}")
    metres[~(np.isfinite(metres) & (metres > 0))] = np.nan
    return metres


def metres_to_16uc1(depth: np.ndarray) -> np.ndarray:
    """Convert depth in metres to uint16 millimetres (16UC1): rounded, clipped to 0..65535, NaN / inf / <= 0 -> 0."""
    d = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    mm = np.where(valid, np.rint(d * 1000.0), 0.0)
    return np.clip(mm, 0, np.iinfo(np.uint16).max).astype(np.uint16)


def quaternion_to_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (x, y, z, w); it is normalised first (ValueError if ~zero)."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(-1)
    if q.shape != (4,):
        raise ValueError(f"quaternion must have 4 elements (x, y, z, w), got {q.shape}")
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q.tolist()} has no usable norm")
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"rotation matrix must be 3x3, got {R.shape}")
    # plain floats: this runs once per grasp, where numpy's per-call overhead would dominate
    rows = R.tolist()
    trace = rows[0][0] + rows[1][1] + rows[2][2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(rows[2][1] - rows[1][2]) / s, (rows[0][2] - rows[2][0]) / s, (rows[1][0] - rows[0][1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + rows[i][i] - rows[j][j] - rows[k][k], 1e-12))
        q = [0.0] * 4
        q[i] = 0.25 * s
        q[j] = (rows[j][i] + rows[i][j]) / s
        q[k] = (rows[k][i] + rows[i][k]) / s
        q[3] = (rows[k][j] - rows[j][k]) / s
    q = np.array(q) / math.sqrt(sum(x * x for x in q))
    return q if q[3] >= 0 else -q


def transform_points(points: np.ndarray, position: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Apply the pose (position, quaternion xyzw) of frame B in frame A to points given in B: p_A = R p_B + t.

    ``points`` has shape (..., 3); the result is float64 with the same shape (NaN stays NaN).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
    t = np.asarray(position, dtype=np.float64).reshape(-1)
    if t.shape != (3,):
        raise ValueError(f"position must have 3 elements, got {t.shape}")
    R = quaternion_to_matrix(quaternion_xyzw)
    return pts @ R.T + t


def invert_pose(position: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of a pose: if (t, q) is B in A, returns A in B as (position, quaternion xyzw)."""
    R = quaternion_to_matrix(quaternion_xyzw)
    t = np.asarray(position, dtype=np.float64).reshape(3)
    return -R.T @ t, matrix_to_quaternion(R.T)
