"""Image-space grasp rectangles, the rectangle metric, and conversion to and from 3D grasps (numpy only).

A :class:`GraspRectangle` is the 5D grasp of the Cornell / Jacquard data sets as docs/interfaces.md defines it for
``graspseg_interfaces/Grasp``: centre (u, v) in pixels (u = column to the right, v = row down, pixel centres at
integer coordinates), ``angle`` (rad) of the jaw-closing axis from image +u towards +v, ``width`` (px) along the
closing axis (the jaw opening), ``height`` (px) the jaw size. A parallel-jaw grasp is the same grasp when turned by
180 degrees, so angles are compared modulo pi. 3D grasps (:class:`Grasp3D`) are in the camera optical frame
(REP-103: x right, y down, z forward, m), origin at the TCP (midway between the finger pads), +z the approach
direction, +y the closing axis, x = y cross z; ``width`` is the pad opening (m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics, matrix_to_quaternion, quaternion_to_matrix
from graspseg_ros.gripper import PANDA_HAND

IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD_DEG = 30.0
DEFAULT_JAW_SIZE_M = PANDA_HAND.pad_width_m  # a rectangle's height: the jaw size


def wrap_angle(angle: float) -> float:
    """An angle (rad) of an undirected axis brought into [-pi/2, pi/2)."""
    return float((angle + math.pi / 2.0) % math.pi - math.pi / 2.0)


def angle_difference(a: float, b: float) -> float:
    """Difference of two axis angles (rad) modulo pi, in [0, pi/2]: 170 and -5 degrees are 5 degrees apart."""
    d = abs(wrap_angle(float(a) - float(b)))
    return float(min(d, math.pi - d))


@dataclass(frozen=True)
class GraspRectangle:
    """Centre (u, v) px, angle (rad, closing axis from +u towards +v), width (px, along the closing axis), height
    (px, the jaw size) and a quality score (0..1; 1 for ground truth)."""

    u: float
    v: float
    angle: float
    width: float
    height: float
    quality: float = 1.0

    def __post_init__(self) -> None:
        values = (self.u, self.v, self.angle, self.width, self.height, self.quality)
        if not all(math.isfinite(float(x)) for x in values):
            raise ValueError(f"grasp rectangle values must be finite, got {values}")
        if self.width < 0 or self.height < 0:
            raise ValueError(f"grasp rectangle width and height must be >= 0 px, got {self.width}, {self.height}")

    @property
    def center(self) -> np.ndarray:
        return np.array([self.u, self.v], dtype=float)

    def axis(self) -> np.ndarray:
        """Unit vector (du, dv) of the closing axis."""
        return np.array([math.cos(self.angle), math.sin(self.angle)])

    def normalized(self) -> "GraspRectangle":
        """The same rectangle with the angle in [-pi/2, pi/2)."""
        return GraspRectangle(self.u, self.v, wrap_angle(self.angle), self.width, self.height, self.quality)

    def corners(self) -> np.ndarray:
        """(4, 2) corners (u, v) in order around the outline (positive shoelace area in (u, v)): corners 0 and 3 are
        the ends of the jaw at -width/2 along the closing axis, corners 1 and 2 those of the jaw at +width/2."""
        a = self.axis() * (self.width / 2.0)
        b = np.array([-math.sin(self.angle), math.cos(self.angle)]) * (self.height / 2.0)
        c = self.center
        return np.array([c - a - b, c + a - b, c + a + b, c - a + b])

    def area(self) -> float:
        return float(self.width * self.height)

    def contains(self, points_uv: np.ndarray) -> np.ndarray:
        """Boolean mask of the (N, 2) points (u, v) that lie inside the rectangle (edges included)."""
        pts = np.asarray(points_uv, dtype=float).reshape(-1, 2) - self.center
        along = pts @ self.axis()
        across = pts @ np.array([-math.sin(self.angle), math.cos(self.angle)])
        return (np.abs(along) <= self.width / 2.0 + 1e-9) & (np.abs(across) <= self.height / 2.0 + 1e-9)

    def as_array(self) -> np.ndarray:
        """(u, v, angle, width, height) float64."""
        return np.array([self.u, self.v, self.angle, self.width, self.height], dtype=float)

    @classmethod
    def from_array(cls, values: Sequence[float], quality: float = 1.0) -> "GraspRectangle":
        """From (u, v, angle, width, height)."""
        arr = np.asarray(values, dtype=float).reshape(-1)
        if arr.shape != (5,):
            raise ValueError(f"a grasp rectangle needs 5 numbers (u, v, angle, width, height), got {arr.shape}")
        return cls(float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]), float(arr[4]), float(quality))


def rectangles_from_array(array: np.ndarray) -> list[GraspRectangle]:
    """Rectangles from an (N, 5) array of (u, v, angle, width, height) rows."""
    arr = np.asarray(array, dtype=float)
    if arr.size == 0:
        return []
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"rectangle array must have shape (N, 5), got {arr.shape}")
    return [GraspRectangle.from_array(row) for row in arr]


def rectangles_to_array(rectangles: Iterable[GraspRectangle]) -> np.ndarray:
    """(N, 5) float32 array of (u, v, angle, width, height)."""
    rows = [r.as_array() for r in rectangles]
    return np.asarray(rows, dtype=np.float32).reshape(-1, 5)


# ------------------------------------------------------------------------------------------------- IoU
def _polygon_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (shoelace); positive for counter-clockwise vertices in a right-handed plane."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _clip(subject: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: keep the part of ``subject`` on the left of the directed edge a -> b."""
    if len(subject) == 0:
        return subject
    edge = b - a
    side = edge[0] * (subject[:, 1] - a[1]) - edge[1] * (subject[:, 0] - a[0])
    out: list[np.ndarray] = []
    n = len(subject)
    for i in range(n):
        j = (i + 1) % n
        pi, pj, si, sj = subject[i], subject[j], side[i], side[j]
        if si >= 0:
            out.append(pi)
        if (si >= 0) != (sj >= 0):
            t = si / (si - sj)
            out.append(pi + t * (pj - pi))
    return np.asarray(out).reshape(-1, 2)


def convex_intersection_area(poly_a: np.ndarray, poly_b: np.ndarray) -> float:
    """Area of the intersection of two convex polygons ((N, 2) vertices, either orientation)."""
    a = np.asarray(poly_a, dtype=float)
    b = np.asarray(poly_b, dtype=float)
    if _polygon_area(a) < 0:
        a = a[::-1]
    if _polygon_area(b) < 0:
        b = b[::-1]
    out = a
    for i in range(len(b)):
        out = _clip(out, b[i], b[(i + 1) % len(b)])
        if len(out) == 0:
            return 0.0
    return abs(_polygon_area(out))


def rectangle_iou(a: GraspRectangle, b: GraspRectangle) -> float:
    """Intersection over union (0..1) of two rotated rectangles; 0 when both are degenerate."""
    inter = convex_intersection_area(a.corners(), b.corners())
    union = a.area() + b.area() - inter
    return float(inter / union) if union > 1e-12 else 0.0


def rectangle_match(pred: GraspRectangle, truths: Sequence[GraspRectangle], iou_threshold: float = IOU_THRESHOLD,
                    angle_threshold_deg: float = ANGLE_THRESHOLD_DEG) -> bool:
    """The rectangle metric (Jiang et al. 2011; used by GG-CNN, GR-ConvNet and the MCIGP paper): True when some
    ground-truth rectangle has IoU > ``iou_threshold`` with ``pred`` and an angle within ``angle_threshold_deg``
    (strictly less, modulo 180 degrees). False for no ground truth."""
    return best_match(pred, truths, iou_threshold, angle_threshold_deg) >= 0


def best_match(pred: GraspRectangle, truths: Sequence[GraspRectangle], iou_threshold: float = IOU_THRESHOLD,
               angle_threshold_deg: float = ANGLE_THRESHOLD_DEG) -> int:
    """Index of the matching ground-truth rectangle with the highest IoU, or -1 if none matches."""
    if not 0.0 <= iou_threshold < 1.0 or not 0.0 < angle_threshold_deg <= 90.0:
        raise ValueError(f"need 0 <= iou_threshold < 1 and 0 < angle_threshold_deg <= 90, got {iou_threshold}, "
                         f"{angle_threshold_deg}")
    limit = math.radians(angle_threshold_deg)
    best, best_iou = -1, -1.0
    for i, truth in enumerate(truths):
        if angle_difference(pred.angle, truth.angle) >= limit:
            continue
        iou = rectangle_iou(pred, truth)
        if iou > iou_threshold and iou > best_iou:
            best, best_iou = i, iou
    return best


# ------------------------------------------------------------------------------------------------- 2D <-> 3D
@dataclass(frozen=True)
class Grasp3D:
    """A grasp in the camera optical frame: TCP position (3,) m, orientation quaternion (4,) xyzw of the grasp frame
    (+z approach, +y closing axis), pad opening ``width`` (m), quality (0..1)."""

    position: np.ndarray
    quaternion: np.ndarray
    width: float
    quality: float = 1.0

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=float).reshape(-1)
        quat = np.asarray(self.quaternion, dtype=float).reshape(-1)
        if pos.shape != (3,) or quat.shape != (4,) or not (np.isfinite(pos).all() and np.isfinite(quat).all()):
            raise ValueError(f"Grasp3D needs a finite 3-vector and quaternion, got {self.position}, {self.quaternion}")
        if not (math.isfinite(self.width) and self.width >= 0):
            raise ValueError(f"grasp width must be finite and >= 0 m, got {self.width}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "quaternion", quat / math.sqrt(quat.dot(quat)))  # as np.linalg.norm computes it

    def rotation(self) -> np.ndarray:
        """3x3 rotation of the grasp frame (columns x, y = closing axis, z = approach) in the camera frame."""
        return quaternion_to_matrix(self.quaternion)

    def as_array(self) -> np.ndarray:
        """(x, y, z, qx, qy, qz, qw) float64."""
        return np.concatenate([self.position, self.quaternion])


def _project_point(intr: CameraIntrinsics, point: np.ndarray) -> np.ndarray:
    if point[2] <= 1e-9:
        raise ValueError(f"point {point.tolist()} is not in front of the camera (Z <= 0)")
    return np.array([intr.fx * point[0] / point[2] + intr.cx, intr.fy * point[1] / point[2] + intr.cy])


def grasp_to_rectangle(grasp: Grasp3D, intr: CameraIntrinsics, jaw_size_m: float = DEFAULT_JAW_SIZE_M
                       ) -> GraspRectangle:
    """The image rectangle of a 3D grasp (camera frame): centre = projection of the TCP; angle and width from the
    projections of the two pad centres (TCP -/+ width/2 along the closing axis); height = the jaw size at the TCP's
    depth (jaw_size_m * sqrt(fx fy) / Z). The angle is normalised to [-pi/2, pi/2); quality is carried over.

    ValueError when the TCP or a pad centre is not in front of the camera.
    """
    if not (math.isfinite(jaw_size_m) and jaw_size_m >= 0):
        raise ValueError(f"jaw_size_m must be >= 0, got {jaw_size_m}")
    centre = grasp.position
    closing = grasp.rotation()[:, 1]
    uv = _project_point(intr, centre)
    e1 = _project_point(intr, centre - closing * grasp.width / 2.0)
    e2 = _project_point(intr, centre + closing * grasp.width / 2.0)
    d = e2 - e1
    width_px = float(np.linalg.norm(d))
    angle = math.atan2(d[1], d[0]) if width_px > 1e-9 else _closing_angle_fallback(intr, centre, closing)
    height_px = jaw_size_m * intr.focal_px / float(centre[2])
    return GraspRectangle(float(uv[0]), float(uv[1]), wrap_angle(angle), width_px, float(height_px),
                          float(grasp.quality))


def _closing_angle_fallback(intr: CameraIntrinsics, centre: np.ndarray, closing: np.ndarray) -> float:
    """Angle of an image-space closing direction for a zero-width grasp (tiny step along the axis)."""
    step = 1e-3 * max(float(centre[2]), 1e-3)
    d = _project_point(intr, centre + closing * step) - _project_point(intr, centre - closing * step)
    return math.atan2(d[1], d[0])


def rectangle_to_grasp(rect: GraspRectangle, depth: float, intr: CameraIntrinsics,
                       approach: Sequence[float] = (0.0, 0.0, 1.0)) -> Grasp3D:
    """The 3D grasp (camera frame) of an image rectangle whose TCP lies at optical depth ``depth`` (m).

    The TCP is the back-projection of (u, v) at Z = depth. The approach axis (unit vector in the camera frame,
    default the optical axis) is kept; the closing axis is the direction perpendicular to it whose image runs
    along the rectangle's angle (the intersection of the plane through the camera centre and the rectangle's axis
    line with the plane perpendicular to the approach), signed to point along +angle. The width (m) is the distance
    between the points of that axis seen at the rectangle's two ends. The inverse of :func:`grasp_to_rectangle`.

    ValueError for a non-positive depth, a zero approach vector or an axis that cannot be resolved (the approach
    lying in the plane of the viewing rays of the axis).
    """
    if not (math.isfinite(depth) and depth > 0):
        raise ValueError(f"grasp depth must be a finite Z > 0 m, got {depth}")
    # plain floats below: this runs once per grasp, where numpy's per-call overhead on 3-vectors would dominate
    if isinstance(approach, tuple) and approach == (0.0, 0.0, 1.0):
        z: tuple[float, float, float] = approach
    else:
        z_axis = np.asarray(approach, dtype=float).reshape(-1)
        if z_axis.shape != (3,) or not np.all(np.isfinite(z_axis)) or np.linalg.norm(z_axis) < 1e-9:
            raise ValueError(f"approach must be a non-zero 3-vector, got {approach}")
        z_axis = z_axis / np.linalg.norm(z_axis)
        z = (float(z_axis[0]), float(z_axis[1]), float(z_axis[2]))
    fx, fy, cx, cy = float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy)
    ray_c = ((rect.u - cx) / fx, (rect.v - cy) / fy, 1.0)
    centre = (ray_c[0] * depth, ray_c[1] * depth, ray_c[2] * depth)
    du, dv = math.cos(rect.angle), math.sin(rect.angle)
    ray_2 = ((rect.u + du - cx) / fx, (rect.v + dv - cy) / fy, 1.0)
    y_axis = _cross3(_cross3(ray_c, ray_2), z)
    norm = _norm3(y_axis)
    if norm < 1e-9:
        raise ValueError("the approach is perpendicular to the plane of the rectangle's axis; no closing axis")
    y_axis = (y_axis[0] / norm, y_axis[1] / norm, y_axis[2] / norm)
    # sign: the image of centre + y must move along +angle
    ahead = tuple(c + y * 1e-3 * depth for c, y in zip(centre, y_axis))
    if ahead[2] <= 0:
        flip = True
    else:
        pu, pv = _project_point(intr, np.array(ahead))
        flip = (pu - rect.u) * du + (pv - rect.v) * dv < 0
    if flip:
        y_axis = (-y_axis[0], -y_axis[1], -y_axis[2])
    x_axis = _cross3(y_axis, z)
    quat = matrix_to_quaternion(np.array([x_axis, y_axis, z]).T)
    half = rect.width / 2.0
    ends = []
    for sign in (-1.0, 1.0):
        ray = ((rect.u + sign * half * du - cx) / fx, (rect.v + sign * half * dv - cy) / fy, 1.0)
        ends.append(_closest_on_line_to_ray(centre, y_axis, ray))
    return Grasp3D(np.array(centre), quat, float(abs(ends[1] - ends[0])), float(rect.quality))


def _cross3(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm3(a: tuple[float, float, float]) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _closest_on_line_to_ray(origin: tuple[float, float, float], direction: tuple[float, float, float],
                             ray: tuple[float, float, float]) -> float:
    """Parameter s of the point origin + s * direction (unit) closest to the line t * ray through the camera."""
    n = _norm3(ray)
    r = (ray[0] / n, ray[1] / n, ray[2] / n)
    b = direction[0] * r[0] + direction[1] * r[1] + direction[2] * r[2]
    denom = 1.0 - b * b
    if denom < 1e-12:
        raise ValueError("the grasp's closing axis points along a viewing ray; its width cannot be recovered")
    w0r = origin[0] * r[0] + origin[1] * r[1] + origin[2] * r[2]
    w0d = origin[0] * direction[0] + origin[1] * direction[1] + origin[2] * direction[2]
    return float((b * w0r - w0d) / denom)


def transform_grasp(grasp: Grasp3D, position: Sequence[float], quaternion: Sequence[float]) -> Grasp3D:
    """The grasp re-expressed in frame A, given the pose (position, quaternion xyzw) of its frame in A."""
    R = quaternion_to_matrix(quaternion)
    t = np.asarray(position, dtype=float).reshape(3)
    return Grasp3D(R @ grasp.position + t, matrix_to_quaternion(R @ grasp.rotation()), grasp.width, grasp.quality)
