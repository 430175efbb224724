"""Grasp-quality scores from the object's top-down footprint before and after a pick-and-place-back
(three-stage novel-object grasping paper, section III). numpy only.

* Overlap score, eq. (1): ``OS = |A_pre ∩ A_post| / |A_pre ∪ A_post|`` (Jaccard index of the top-down areas).
* Orientation error score, eq. (2): ``OE = 1 - |theta_post - theta_pre| / 180`` with the major orientations in
  degrees; from footprints OE lies in [0.5, 1] (`orientation_score`).

World frame (z up, table plane z = 0), metres; footprints are rasterised on a `FootprintGrid` (`top_down_footprint`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from graspseg_ros.camera_model import quaternion_to_matrix

DEFAULT_RESOLUTION = 0.001  # m per grid cell
FOOTPRINT_METHODS = ("hull", "points")


@dataclass(frozen=True)
class FootprintGrid:
    """A top-down grid: ``origin`` (x0, y0) of cell [0, 0]'s corner (m), ``resolution`` (m), ``shape`` (rows=y,
    cols=x). ``mask[i, j]`` covers x in [x0 + j r, x0 + (j + 1) r) and y in [y0 + i r, y0 + (i + 1) r); a cell is in
    a footprint when its centre is. Before / after masks must share the grid (`grid_for` builds one that covers
    both)."""

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x (cols,) and y (rows,) of the cell centres (m)."""
        xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.resolution
        return xs, ys

    @property
    def cell_area(self) -> float:
        return self.resolution * self.resolution


def _points_xy(points_world: object, what: str = "points_world") -> np.ndarray:
    try:
        points = np.asarray(points_world, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be numeric (N, 3) or (N, 2): {exc}") from None
    if points.ndim != 2 or points.shape[1] not in (2, 3) or points.shape[0] == 0:
        raise ValueError(f"{what} must have shape (N, 3) or (N, 2) with N >= 1, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{what} contains non-finite values")
    return points[:, :2]


def _check_resolution(resolution: float) -> float:
    if not (math.isfinite(resolution) and resolution > 0.0):
        raise ValueError(f"resolution must be > 0 m, got {resolution}")
    return float(resolution)


def grid_for(point_sets: Sequence[np.ndarray], resolution: float = DEFAULT_RESOLUTION,
             margin: float | None = None) -> FootprintGrid:
    """A grid covering the xy extent of all ``point_sets`` plus ``margin`` (m; default two cells), with its
    origin on a multiple of the resolution (so grids of the same resolution are aligned)."""
    res = _check_resolution(resolution)
    pad = 2.0 * res if margin is None else float(margin)
    xy = np.concatenate([_points_xy(p) for p in point_sets])
    low = np.floor((xy.min(axis=0) - pad) / res) * res
    high = np.ceil((xy.max(axis=0) + pad) / res) * res
    cols, rows = (int(round(v)) for v in (high - low) / res)
    return FootprintGrid((float(low[0]), float(low[1])), res, (max(rows, 1), max(cols, 1)))


def convex_hull_2d(points_xy: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise vertices, (M, 2)) of 2-D points by Andrew's monotone chain.

    Degenerate input gives fewer than 3 vertices (a point or a segment).
    """
    pts = np.unique(np.asarray(points_xy, dtype=float), axis=0)  # sorted by x, then y
    if len(pts) <= 2:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    def half(sequence: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for point in sequence:
            while len(chain) >= 2 and cross(chain[-2], chain[-1], point) <= 0.0:
                chain.pop()
            chain.append(point)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _rasterise_hull(hull: np.ndarray, grid: FootprintGrid) -> np.ndarray:
    xs, ys = grid.cell_centres()
    mask = np.zeros(grid.shape, dtype=bool)
    if len(hull) < 3:  # degenerate (a point or a segment): mark the cells it passes through
        return _rasterise_points(hull, grid, 0.5 * grid.resolution)
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    cols = np.nonzero((xs >= lo[0]) & (xs <= hi[0]))[0]
    rows = np.nonzero((ys >= lo[1]) & (ys <= hi[1]))[0]
    if cols.size == 0 or rows.size == 0:
        return mask
    gx, gy = np.meshgrid(xs[cols], ys[rows])
    inside = np.ones(gx.shape, dtype=bool)
    eps = 1e-12
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):  # counter-clockwise: inside is to the left of every edge
        inside &= (b[0] - a[0]) * (gy - a[1]) - (b[1] - a[1]) * (gx - a[0]) >= -eps
    mask[np.ix_(rows, cols)] = inside
    return mask


def _rasterise_points(points_xy: np.ndarray, grid: FootprintGrid, radius: float) -> np.ndarray:
    mask = np.zeros(grid.shape, dtype=bool)
    xs, ys = grid.cell_centres()
    reach = int(math.ceil(radius / grid.resolution))
    j0 = np.floor((points_xy[:, 0] - grid.origin[0]) / grid.resolution).astype(int)
    i0 = np.floor((points_xy[:, 1] - grid.origin[1]) / grid.resolution).astype(int)
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            i, j = i0 + di, j0 + dj
            ok = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
            i, j = i[ok], j[ok]
            near = (xs[j] - points_xy[ok, 0]) ** 2 + (ys[i] - points_xy[ok, 1]) ** 2 <= radius * radius
            mask[i[near], j[near]] = True
    # the cell each point falls in is always marked
    ok = (i0 >= 0) & (i0 < grid.shape[0]) & (j0 >= 0) & (j0 < grid.shape[1])
    mask[i0[ok], j0[ok]] = True
    return mask


def top_down_footprint(points_world: np.ndarray, resolution: float = DEFAULT_RESOLUTION,
                       origin: Sequence[float] | None = None, shape: tuple[int, int] | None = None, *,
                       method: str = "hull", point_radius: float | None = None) -> np.ndarray:
    """Boolean top-down footprint (rows = y, cols = x) of points (N, 3) (or (N, 2) xy) in the world frame.

    ``origin`` (x0, y0, m) and ``shape`` (rows, cols) fix the grid (give both, or neither for a grid around the
    points with a two-cell margin). ``method``: 'hull' (filled convex hull of the xy projection, default) or
    'points' (cells within ``point_radius`` m of a point, default 1.5 cells). Points outside the grid are
    clipped away.

    Why the hull: the points sample the object's surface (or collision shape) with a varying density, so marking
    only the cells hit by a point leaves holes that depend on the sampling; pybullet collides meshes as their convex
    hulls anyway, so for those the hull *is* the simulated body's footprint. For concave objects it over-estimates
    the area (an L shape becomes a triangle-ish blob); 'points' suits callers with dense samples.
    """
    xy = _points_xy(points_world)
    if (origin is None) != (shape is None):
        raise ValueError("give both origin and shape, or neither")
    if origin is None:
        grid = grid_for([xy], resolution)
    else:
        rows, cols = (int(v) for v in shape)  # type: ignore[union-attr]
        if rows < 1 or cols < 1:
            raise ValueError(f"grid shape must be positive, got {shape}")
        ox, oy = (float(v) for v in origin)
        grid = FootprintGrid((ox, oy), _check_resolution(resolution), (rows, cols))
    return rasterise(xy, grid, method=method, point_radius=point_radius)


def rasterise(points_xy: np.ndarray, grid: FootprintGrid, *, method: str = "hull",
              point_radius: float | None = None) -> np.ndarray:
    """Footprint of points (N, 2|3) on ``grid`` (see :func:`top_down_footprint`)."""
    xy = _points_xy(points_xy)
    if method == "hull":
        return _rasterise_hull(convex_hull_2d(xy), grid)
    if method == "points":
        radius = 1.5 * grid.resolution if point_radius is None else float(point_radius)
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"point_radius must be >= 0 m, got {point_radius}")
        return _rasterise_points(xy, grid, radius)
    raise ValueError(f"unknown footprint method {method!r}; expected one of {FOOTPRINT_METHODS}")


def footprint_mask(vertices_world: np.ndarray, resolution: float = DEFAULT_RESOLUTION,
                   bounds: Sequence[float] | None = None, *, method: str = "hull") -> np.ndarray:
    """Footprint on the grid spanning ``bounds`` = (xmin, ymin, xmax, ymax) (m); default: around the points.

    ``vertices_world``: (N, 3) points or hull vertices in the world frame (only x, y are used).
    """
    if bounds is None:
        return top_down_footprint(vertices_world, resolution, method=method)
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    res = _check_resolution(resolution)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax) with max > min, got {tuple(bounds)}")
    shape = (int(math.ceil((ymax - ymin) / res - 1e-9)), int(math.ceil((xmax - xmin) / res - 1e-9)))
    return top_down_footprint(vertices_world, res, (xmin, ymin), shape, method=method)


# ----------------------------------------------------------------------------------------------------------------
# Scores
# ----------------------------------------------------------------------------------------------------------------


def _mask(mask: np.ndarray, what: str) -> np.ndarray:
    array = np.asarray(mask)
    if array.ndim != 2:
        raise ValueError(f"{what} must be a 2-D mask, got shape {array.shape}")
    return array.astype(bool, copy=False)


def overlap_score(before: np.ndarray, after: np.ndarray) -> float:
    """OS = |A ∩ B| / |A ∪ B| of two footprints on the same grid, in [0, 1]. ValueError if both are empty."""
    a, b = _mask(before, "before"), _mask(after, "after")
    if a.shape != b.shape:
        raise ValueError(f"footprints must share a grid, got shapes {a.shape} and {b.shape}")
    union = int(np.count_nonzero(a | b))
    if union == 0:
        raise ValueError("both footprints are empty")
    return int(np.count_nonzero(a & b)) / union


def _second_moments(mask: np.ndarray) -> np.ndarray:
    m = _mask(mask, "mask")
    rows, cols = np.nonzero(m)
    if rows.size == 0:
        raise ValueError("the footprint is empty")
    x, y = cols.astype(float), rows.astype(float)
    x -= x.mean()
    y -= y.mean()
    return np.array([[x @ x, x @ y], [x @ y, y @ y]]) / rows.size


def major_orientation(mask: np.ndarray) -> float:
    """Direction (degrees in [0, 180), from world +x towards +y) of the footprint's major principal axis.

    The axis of the largest eigenvalue of the second moments of the footprint cells (PCA of the cell centres);
    ``mask`` rows are y, columns x (square cells). ValueError for an empty mask. For nearly equal principal moments
    (a disc, a square) the axis is ill-defined: :func:`footprint_anisotropy` tells how trustworthy it is.
    """
    cov = _second_moments(mask)
    angle = 0.5 * math.degrees(math.atan2(2.0 * cov[0, 1], cov[0, 0] - cov[1, 1]))
    return angle % 180.0


def footprint_anisotropy(mask: np.ndarray) -> float:
    """1 - lambda_min / lambda_max of the footprint's second moments: 0 for a disc or square (no major axis),
    0.75 for a 2:1 rectangle, -> 1 for a thin bar."""
    eigenvalues = np.linalg.eigvalsh(_second_moments(mask))
    return 0.0 if eigenvalues[1] <= 0.0 else float(1.0 - eigenvalues[0] / eigenvalues[1])


def wrap_angle_difference(angle_before_deg: float, angle_after_deg: float, period: float = 180.0) -> float:
    """after - before (degrees) wrapped to [-period / 2, period / 2)."""
    half = 0.5 * period
    return (float(angle_after_deg) - float(angle_before_deg) + half) % period - half


def orientation_score(angle_before_deg: float, angle_after_deg: float, period: float = 180.0) -> float:
    """OE = 1 - |delta| / 180 with delta = after - before wrapped to [-period/2, period/2] degrees.

    ``period`` 180 (default) for undirected axes such as :func:`major_orientation` (OE in [0.5, 1]); 360 for
    directed angles (OE in [0, 1], 0 for a half turn, as the paper states).

    The paper's OE of 0 for a 180-degree rotation only makes sense for a *directed* orientation: a top-down footprint
    cannot tell a half turn from none, so with period 180 the difference is wrapped to [-90, 90] degrees (179 and 1
    degree differ by 2) and a 90-degree turn, the largest detectable one, scores 0.5. Callers that know a directed
    angle (e.g. the yaw of the object's ground-truth pose) pass 360 for the full 0..1 range.
    """
    if period not in (180.0, 360.0):
        raise ValueError(f"period must be 180 (axes) or 360 (directed angles) degrees, got {period}")
    for value in (angle_before_deg, angle_after_deg):
        if not math.isfinite(float(value)):
            raise ValueError(f"angles must be finite degrees, got {value}")
    return 1.0 - abs(wrap_angle_difference(angle_before_deg, angle_after_deg, period)) / 180.0


def footprint_scores(points_before_world: np.ndarray, points_after_world: np.ndarray,
                     resolution: float = DEFAULT_RESOLUTION, *, method: str = "hull") -> tuple[float, float]:
    """(OS, OE) of an object's world-frame points before and after, on a common grid (`grid_for`), OE from the
    footprints' major orientations (period 180)."""
    before_xy = _points_xy(points_before_world, "points_before_world")
    after_xy = _points_xy(points_after_world, "points_after_world")
    grid = grid_for([before_xy, after_xy], resolution)
    before = rasterise(before_xy, grid, method=method)
    after = rasterise(after_xy, grid, method=method)
    os_score = overlap_score(before, after)
    oe_score = orientation_score(major_orientation(before), major_orientation(after))
    return os_score, oe_score


# ----------------------------------------------------------------------------------------------------------------
# Object points from poses
# ----------------------------------------------------------------------------------------------------------------


def _pose_arrays(pose: object, what: str) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(pose, "position") and hasattr(pose, "quaternion"):
        position, quaternion = pose.position, pose.quaternion  # type: ignore[attr-defined]
    else:
        try:
            position, quaternion = pose  # type: ignore[misc]
        except (TypeError, ValueError):
            raise ValueError(f"{what} must be a Pose or a (position, quaternion_xyzw) pair") from None
    p = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(quaternion, dtype=float).reshape(-1)
    if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError(f"{what}: position must be 3 and quaternion 4 finite values")
    if np.linalg.norm(q) < 1e-9:
        raise ValueError(f"{what}: zero quaternion")
    return p, q


def object_points_world(local_points: np.ndarray, position: Sequence[float] | object,
                        quaternion_xyzw: Sequence[float] | None = None) -> np.ndarray:
    """Object points (N, 3) given in the object's frame, mapped to the world with the object's pose.

    The pose is ``position`` (3,) + ``quaternion_xyzw`` (4,), or a single pose object with ``position`` and
    ``quaternion`` attributes (e.g. :class:`graspseg_ros.arm.kinematics.Pose`) passed as ``position``.
    """
    pose = position if quaternion_xyzw is None else (position, quaternion_xyzw)
    p, q = _pose_arrays(pose, "object pose")
    pts = np.asarray(local_points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0 or not np.all(np.isfinite(pts)):
        raise ValueError(f"local_points must be finite with shape (N, 3), got {pts.shape}")
    return pts @ quaternion_to_matrix(q).T + p


def footprint_scores_from_poses(local_points: np.ndarray, pose_before: object, pose_after: object,
                                resolution: float = DEFAULT_RESOLUTION, *,
                                method: str = "hull") -> tuple[float, float]:
    """(OS, OE) of one object from points in its own frame and its world poses before and after.

    Poses: :class:`graspseg_ros.arm.kinematics.Pose` or (position (3,), quaternion_xyzw (4,)) pairs, e.g. the sim's
    ground truth before the pick and after the place-back.
    """
    before = object_points_world(local_points, pose_before)
    after = object_points_world(local_points, pose_after)
    return footprint_scores(before, after, resolution, method=method)


def box_surface_points(half_extents: Sequence[float], spacing: float = 0.005) -> np.ndarray:
    """Points (N, 3) on the surface of a box centred at the origin (grid on each face, ``spacing`` m apart,
    corners included) -- a local point set for box-shaped objects."""
    h = np.asarray(half_extents, dtype=float).reshape(-1)
    if h.shape != (3,) or not np.all(np.isfinite(h)) or np.any(h <= 0.0):
        raise ValueError(f"half_extents must be 3 positive values (m), got {half_extents}")
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise ValueError(f"spacing must be > 0 m, got {spacing}")
    axes = [np.linspace(-e, e, max(2, int(math.ceil(2.0 * e / spacing)) + 1)) for e in h]
    faces = []
    for axis in range(3):
        u, v = (a for i, a in enumerate(axes) if i != axis)
        gu, gv = np.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.empty((gu.size, 3))
            face[:, axis] = sign * h[axis]
            others = [i for i in range(3) if i != axis]
            face[:, others[0]] = gu.ravel()
            face[:, others[1]] = gv.ravel()
            faces.append(face)
    return np.unique(np.concatenate(faces), axis=0)


def box_grid_points(lower: Sequence[float], upper: Sequence[float], per_axis: int = 8) -> np.ndarray:
    """A grid of ``per_axis`` ** 3 points (N, 3) filling the box ``lower``..``upper`` (an object's local bounding
    box: its top-down footprint is the hull of these under the object's pose)."""
    axes = [np.linspace(lo, hi, per_axis) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
