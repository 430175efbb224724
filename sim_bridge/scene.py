"""The static world (floor, table, bin) and the randomised object scenes ('pile' and 'packed').

World frame: z up, table top surface at z = 0, robot base at the origin (the table spans x from 0.1 m by default).

Calling convention: the caller resets the pybullet client first -- ``p.resetSimulation``, gravity (0, 0, -9.81),
time step 1/240 s -- then calls :func:`build_static_world` (and adds the robot), then :func:`populate_scene`.
:func:`reset_world` does the first two steps. :func:`build_static_world` also turns on pybullet's
``deterministicOverlappingPairs`` so that a scene is reproducible: the same :class:`SceneConfig` in a freshly reset
client gives the same final object poses.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import pybullet as p

from sim_bridge.objects import ObjectCatalog, ObjectSpec, SOURCES, SPLIT_CHOICES, body_aabb, spawn_object

LOG = logging.getLogger(__name__)

PHYSICS_DT = 1.0 / 240.0
GRAVITY = -9.81
SCENE_TYPES = ("pile", "packed")
MAX_OBJECTS = 100

STATIC_LATERAL_FRICTION = 1.0
FLOOR_HALF_SIZE = 5.0  # m; the floor is a 10 m x 10 m box (visual == collision), top at ``floor_z``
FLOOR_THICKNESS = 0.02

# Settling: objects count as at rest below these speeds; checked every SETTLE_CHECK_STEPS steps.
REST_LINEAR_SPEED = 0.01  # m/s
REST_ANGULAR_SPEED = 0.1  # rad/s
SETTLE_CHECK_STEPS = 12
PILE_SPAWN_INTERVAL_STEPS = 6  # steps between two drops in a pile
PILE_DROP_CLEARANCE = 0.01  # m between a dropped object and the objects below it
PACKED_GAP = 0.006  # m of free space between two packed footprints
PACKED_TABLE_MARGIN = 0.02  # m kept free along the table edges
PACKED_TARGET_DENSITY = 0.3  # the packed area is grown until the footprints cover at most this fraction
PACKED_DROP_GAP = 0.001  # m between a packed object's bottom and the table top when placed
PACKED_ATTEMPTS_PER_AREA = 150  # rejection-sampling tries before the packing area grows
PACKED_ATTEMPTS_ON_TABLE = 4000  # tries once the area is the whole table, before giving an object up
PACKED_GROWTH = 1.2  # factor by which the packing area's half extents grow


@dataclass(frozen=True)
class TableConfig:
    """A box table with its top surface at z = 0: size along x and y (m), centre, slab thickness.

    ``height_below`` (m) extends the box further down (e.g. to the floor for a solid cabinet); 0 = a slab only.
    Default: 0.8 m x 1.2 m centred at (0.5, 0), so it spans x 0.1..0.9 and y -0.6..0.6 (holds 100 packed objects).
    """

    size_x: float = 0.8
    size_y: float = 1.2
    center_xy: tuple[float, float] = (0.5, 0.0)
    thickness: float = 0.04
    height_below: float = 0.0
    rgba: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)

    def __post_init__(self) -> None:
        if min(self.size_x, self.size_y, self.thickness) <= 0 or self.height_below < 0:
            raise ValueError(f"table sizes must be > 0 and height_below >= 0, got {self}")

    def bounds_xy(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(min xy, max xy) of the table top shrunk by ``margin`` on each side."""
        c = np.asarray(self.center_xy, dtype=float)
        half = np.array([self.size_x, self.size_y]) / 2.0 - margin
        return c - half, c + half


@dataclass(frozen=True)
class BinConfig:
    """An open-top bin of boxes beside the robot base, off the table, for dropping grasped objects.

    center_xy, inner_size (x, y) in m, wall_height above the bin floor, floor_z = z of the inner floor surface,
    wall_thickness. The rim (floor_z + wall_height = -0.08 m by default) is below the table top and well below the
    robot's home TCP height. ``pedestal`` adds a block below the bin down to the world floor.
    """

    center_xy: tuple[float, float] = (-0.06, 0.55)
    inner_size: tuple[float, float] = (0.30, 0.30)
    wall_height: float = 0.12
    floor_z: float = -0.20
    wall_thickness: float = 0.01
    rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.55, 1.0)
    pedestal: bool = True

    def __post_init__(self) -> None:
        if min(*self.inner_size, self.wall_height, self.wall_thickness) <= 0:
            raise ValueError(f"bin sizes must be > 0, got {self}")


@dataclass(frozen=True)
class SceneConfig:
    """What to put on the table.

    scene_type: 'pile' (dropped heap) or 'packed' (upright, separated); num_objects 1..100; seed for object choice
    and placement; source / split / objects_dir select the catalogue (see ObjectCatalog.from_source);
    spawn_center_xy / spawn_half_extents: the spawn area on the table (m); drop_height: height of the lowest point of
    a dropped object above the table (m); settle_time: maximum simulated settling time (s); random_urdf_scale: scale
    of pybullet's random_urdfs; max_rest_width: when > 0, only objects whose width lying on their largest face is
    at most this (m) are drawn (see ObjectCatalog.resting_within), 0 = every object of the split; max_reach: when
    > 0, packed objects are placed with their centre at most this far (m, horizontally) from the robot's base at the
    world origin, where the arm can reach them (a 100-object packing otherwise covers the whole table).
    """

    scene_type: str = "pile"
    num_objects: int = 10
    seed: int = 0
    source: str = "mixed"
    split: str = "train"
    objects_dir: str | None = None
    spawn_center_xy: tuple[float, float] = (0.5, 0.0)
    spawn_half_extents: tuple[float, float] = (0.15, 0.2)
    drop_height: float = 0.15
    settle_time: float = 2.0
    random_urdf_scale: float = 0.6
    max_rest_width: float = 0.0
    max_reach: float = 0.0

    def __post_init__(self) -> None:
        if self.scene_type not in SCENE_TYPES:
            raise ValueError(f"scene type {self.scene_type!r} is not one of {SCENE_TYPES}")
        if int(self.num_objects) != self.num_objects or not 1 <= self.num_objects <= MAX_OBJECTS:
            raise ValueError(f"num_objects must be an integer in 1..{MAX_OBJECTS}, got {self.num_objects}")
        if self.source not in SOURCES:
            raise ValueError(f"object source {self.source!r} is not one of {SOURCES}")
        if self.split not in SPLIT_CHOICES:
            raise ValueError(f"split {self.split!r} is not one of {SPLIT_CHOICES}")
        if min(self.spawn_half_extents) <= 0:
            raise ValueError(f"spawn_half_extents must be > 0, got {self.spawn_half_extents}")
        if not self.drop_height > 0 or self.settle_time < 0:
            raise ValueError(f"drop_height must be > 0 and settle_time >= 0, got {self.drop_height}, "
                             f"{self.settle_time}")
        if not (np.isfinite(self.max_rest_width) and self.max_rest_width >= 0):
            raise ValueError(f"max_rest_width must be >= 0 m (0 = no limit), got {self.max_rest_width}")
        if not (np.isfinite(self.max_reach) and self.max_reach >= 0):
            raise ValueError(f"max_reach must be >= 0 m (0 = no limit), got {self.max_reach}")


@dataclass
class PlacedObject:
    """An object in the scene: pybullet body id, instance label (1..N, its value in the instance image), spec."""

    body_id: int
    label: int
    spec: ObjectSpec


@dataclass
class StaticWorld:
    """Body ids of the static world."""

    table_id: int
    bin_id: int
    plane_id: int


@dataclass
class PopulateResult:
    """Outcome of populate_scene_detailed: the objects on the table and the specs removed (fell off / no room)."""

    objects: list[PlacedObject]
    dropped: list[ObjectSpec] = field(default_factory=list)


StepHook = Callable[[], None]


# ------------------------------------------------------------------------------------------------- static world
def reset_world(client: int, table: TableConfig = TableConfig(), bin: BinConfig = BinConfig(),
                floor_z: float = -0.75) -> StaticWorld:
    """resetSimulation, gravity -9.81, time step 1/240 s, then build_static_world."""
    p.resetSimulation(physicsClientId=client)
    p.setGravity(0.0, 0.0, GRAVITY, physicsClientId=client)
    p.setTimeStep(PHYSICS_DT, physicsClientId=client)
    return build_static_world(client, table, bin, floor_z=floor_z)


def _static_box(client: int, half_extents: Sequence[float], center: Sequence[float],
                rgba: Sequence[float]) -> int:
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(rgba),
                              physicsClientId=client)
    body = p.createMultiBody(0.0, col, vis, basePosition=list(center), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=STATIC_LATERAL_FRICTION, physicsClientId=client)
    return body


def _bin_boxes(bin: BinConfig, floor_z: float) -> list[tuple[list[float], list[float]]]:
    """(half extents, centre) of the boxes that make the bin: floor slab, 4 walls, optional pedestal."""
    cx, cy = bin.center_xy
    ix, iy = bin.inner_size[0] / 2.0, bin.inner_size[1] / 2.0
    t, h = bin.wall_thickness, bin.wall_height
    wall_z = bin.floor_z + h / 2.0
    boxes = [
        ([ix + t, iy + t, t / 2.0], [cx, cy, bin.floor_z - t / 2.0]),
        ([t / 2.0, iy + t, h / 2.0], [cx - ix - t / 2.0, cy, wall_z]),
        ([t / 2.0, iy + t, h / 2.0], [cx + ix + t / 2.0, cy, wall_z]),
        ([ix, t / 2.0, h / 2.0], [cx, cy - iy - t / 2.0, wall_z]),
        ([ix, t / 2.0, h / 2.0], [cx, cy + iy + t / 2.0, wall_z]),
    ]
    bottom = bin.floor_z - t
    if bin.pedestal and bottom - floor_z > 1e-3:
        half = (bottom - floor_z) / 2.0
        boxes.append(([ix * 0.8, iy * 0.8, half], [cx, cy, floor_z + half]))
    return boxes


def _build_bin(client: int, bin: BinConfig, floor_z: float) -> int:
    boxes = _bin_boxes(bin, floor_z)
    base = np.asarray(boxes[0][1])
    n = len(boxes)
    halves = [b[0] for b in boxes]
    offsets = [list(np.asarray(b[1]) - base) for b in boxes]
    col = p.createCollisionShapeArray([p.GEOM_BOX] * n, halfExtents=halves, collisionFramePositions=offsets,
                                      physicsClientId=client)
    vis = p.createVisualShapeArray([p.GEOM_BOX] * n, halfExtents=halves, visualFramePositions=offsets,
                                   physicsClientId=client)
    body = p.createMultiBody(0.0, col, vis, basePosition=list(base), physicsClientId=client)
    p.changeVisualShape(body, -1, rgbaColor=list(bin.rgba), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=STATIC_LATERAL_FRICTION, physicsClientId=client)
    return body


def build_static_world(client: int, table: TableConfig = TableConfig(), bin: BinConfig = BinConfig(),
                       floor_z: float = -0.75) -> StaticWorld:
    """Create the floor (10 m box, top at ``floor_z``), the table (top at z = 0) and the open-top bin.

    Also enables ``deterministicOverlappingPairs`` (reproducible contacts). Returns their body ids.
    """
    if floor_z >= min(0.0 - table.thickness - table.height_below, bin.floor_z - bin.wall_thickness) + 1e-9:
        raise ValueError(f"floor_z {floor_z} must be below the table and the bin")
    p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=client)
    plane = _static_box(client, [FLOOR_HALF_SIZE, FLOOR_HALF_SIZE, FLOOR_THICKNESS / 2.0],
                        [0.0, 0.0, floor_z - FLOOR_THICKNESS / 2.0], [0.85, 0.85, 0.85, 1.0])
    depth = table.thickness + table.height_below
    table_id = _static_box(client, [table.size_x / 2.0, table.size_y / 2.0, depth / 2.0],
                           [table.center_xy[0], table.center_xy[1], -depth / 2.0], table.rgba)
    bin_id = _build_bin(client, bin, floor_z)
    return StaticWorld(table_id=table_id, bin_id=bin_id, plane_id=plane)


# ------------------------------------------------------------------------------------------------- helpers
def _step(client: int, n: int, step_hook: StepHook | None) -> None:
    for _ in range(n):
        p.stepSimulation(physicsClientId=client)
        if step_hook is not None:
            step_hook()


def _at_rest(client: int, bodies: Sequence[int]) -> bool:
    for body in bodies:
        lin, ang = p.getBaseVelocity(body, physicsClientId=client)
        if np.linalg.norm(lin) > REST_LINEAR_SPEED or np.linalg.norm(ang) > REST_ANGULAR_SPEED:
            return False
    return True


def _settle(client: int, bodies: Sequence[int], min_time: float, max_time: float,
            step_hook: StepHook | None) -> float:
    """Step at least ``min_time`` and at most ``max_time`` simulated seconds, stopping once all bodies are at rest.

    Returns the simulated time stepped.
    """
    max_steps = max(0, int(round(max_time / PHYSICS_DT)))
    min_steps = min(max_steps, int(math.ceil(min_time / PHYSICS_DT)))
    _step(client, min_steps, step_hook)
    done = min_steps
    while done < max_steps and not _at_rest(client, bodies):
        n = min(SETTLE_CHECK_STEPS, max_steps - done)
        _step(client, n, step_hook)
        done += n
    return done * PHYSICS_DT


def _random_quaternion(rng: np.random.Generator) -> list[float]:
    """Uniformly distributed unit quaternion (x, y, z, w)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return q.tolist()


def _yaw_quaternion(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


def rest_orientation(spec: ObjectSpec) -> list[float]:
    """Orientation (xyzw) an object stands in when packed: the URDF / body default, except capsules lie down."""
    if spec.primitive is not None and spec.primitive.shape == "capsule":
        s = math.sqrt(0.5)
        return [s, 0.0, 0.0, s]  # body z axis horizontal (along world -y)
    return [0.0, 0.0, 0.0, 1.0]


def _on_table(client: int, body: int, table: TableConfig) -> bool:
    lo, hi = body_aabb(client, body)
    centre = (lo + hi) / 2.0
    tmin, tmax = table.bounds_xy()
    return bool(centre[2] > 0.0 and np.all(centre[:2] >= tmin) and np.all(centre[:2] <= tmax))


def _finish(client: int, specs: Sequence[ObjectSpec], bodies: Sequence[int], table: TableConfig,
            dropped: list[ObjectSpec]) -> PopulateResult:
    """Remove the bodies that are not on the table and label the others 1..K in spawn order."""
    placed: list[PlacedObject] = []
    for spec, body in zip(specs, bodies):
        if _on_table(client, body, table):
            placed.append(PlacedObject(body_id=body, label=len(placed) + 1, spec=spec))
        else:
            p.removeBody(body, physicsClientId=client)
            dropped.append(spec)
    if dropped:
        LOG.warning("%d object(s) removed from the scene (fell off the table or did not fit): %s", len(dropped),
                    ", ".join(s.key for s in dropped))
    return PopulateResult(placed, dropped)


# ------------------------------------------------------------------------------------------------- pile
def _xy_overlap(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray) -> bool:
    return bool(np.all(lo_a[:2] <= hi_b[:2]) and np.all(lo_b[:2] <= hi_a[:2]))


def _drop_one(client: int, spec: ObjectSpec, xy: np.ndarray, orientation: list[float], drop_height: float,
              others: Sequence[int]) -> tuple[int, float]:
    """Spawn one object above xy with its lowest point at max(drop_height, top of what is below + clearance).

    Returns (body id, z of its lowest point).
    """
    body = spawn_object(client, spec, [float(xy[0]), float(xy[1]), 1.0], orientation)
    lo, hi = body_aabb(client, body)
    bottom = drop_height
    for other in others:
        olo, ohi = body_aabb(client, other)
        if _xy_overlap(lo, hi, olo, ohi):
            bottom = max(bottom, float(ohi[2]) + PILE_DROP_CLEARANCE)
    pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
    p.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] + bottom - float(lo[2])], orientation,
                                      physicsClientId=client)
    return body, bottom


def _populate_pile(client: int, config: SceneConfig, specs: Sequence[ObjectSpec], rng: np.random.Generator,
                   step_hook: StepHook | None, table: TableConfig) -> list[int]:
    centre = np.asarray(config.spawn_center_xy, dtype=float)
    # A big pile needs a bigger footprint: the area grows with the object count beyond 25 (so 100 objects get
    # twice the half extents), clipped to the table less a 5 cm margin.
    half = np.asarray(config.spawn_half_extents, dtype=float) * max(1.0, math.sqrt(len(specs) / 25.0))
    lo, hi = table.bounds_xy(0.05)
    half = np.minimum(half, np.minimum(centre - lo, hi - centre))
    bodies: list[int] = []
    highest = config.drop_height
    for spec in specs:
        xy = centre + rng.uniform(-1.0, 1.0, size=2) * half
        body, bottom = _drop_one(client, spec, xy, _random_quaternion(rng), config.drop_height, bodies)
        bodies.append(body)
        highest = max(highest, bottom)
        _step(client, PILE_SPAWN_INTERVAL_STEPS, step_hook)
    fall_time = math.sqrt(2.0 * highest / -GRAVITY) + 0.25
    _settle(client, bodies, min(fall_time, config.settle_time), config.settle_time, step_hook)
    return bodies


# ------------------------------------------------------------------------------------------------- packed
@dataclass(frozen=True)
class _Footprint:
    """The outline of an upright object on the table, in its rest frame (yaw 0) relative to the base position.

    A circle (radius) for cylinders and spheres, otherwise the rectangle of the bounding box (half sizes).
    ``offset`` is the outline centre minus the base position (xy); ``bottom`` is the lowest z minus the base z.
    """

    circle: bool
    half: tuple[float, float]
    offset: tuple[float, float]
    bottom: float

    @property
    def area(self) -> float:
        if self.circle:
            return math.pi * self.half[0] ** 2
        return 4.0 * self.half[0] * self.half[1]


def _footprint(client: int, spec: ObjectSpec, body: int) -> _Footprint:
    pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
    lo, hi = body_aabb(client, body)
    lo = lo - np.asarray(pos)
    hi = hi - np.asarray(pos)
    half = (hi[:2] - lo[:2]) / 2.0
    offset = (hi[:2] + lo[:2]) / 2.0
    circle = spec.primitive is not None and spec.primitive.shape in ("cylinder", "sphere")
    if circle:
        r = float(max(half))
        half = np.array([r, r])
    return _Footprint(circle, (float(half[0]), float(half[1])), (float(offset[0]), float(offset[1])), float(lo[2]))


@dataclass
class _Placed2D:
    """Footprints already placed on the table (world frame), as arrays for vectorised overlap tests."""

    centres: list[np.ndarray] = field(default_factory=list)
    halves: list[np.ndarray] = field(default_factory=list)
    yaws: list[float] = field(default_factory=list)
    circles: list[bool] = field(default_factory=list)

    def add(self, centre: np.ndarray, fp: _Footprint, yaw: float) -> None:
        self.centres.append(np.asarray(centre, dtype=float))
        self.halves.append(np.asarray(fp.half, dtype=float))
        self.yaws.append(float(yaw))
        self.circles.append(fp.circle)

    def overlaps(self, centre: np.ndarray, fp: _Footprint, yaw: float, gap: float) -> bool:
        """Whether an outline at (centre, yaw) comes closer than ``gap`` to any placed outline."""
        if not self.centres:
            return False
        c = np.asarray(self.centres)
        h = np.asarray(self.halves)
        yaws = np.asarray(self.yaws)
        circ = np.asarray(self.circles)
        d = c - centre
        hit = np.zeros(len(c), dtype=bool)
        if fp.circle:
            r = fp.half[0]
            hit[circ] = np.hypot(d[circ, 0], d[circ, 1]) < h[circ, 0] + r + gap
            rect = ~circ
            hit[rect] = _circle_rect_overlap(-d[rect], r + gap, h[rect], yaws[rect])
        else:
            half = np.asarray(fp.half)
            hit[circ] = _circle_rect_overlap(d[circ], h[circ, 0] + gap,
                                             np.broadcast_to(half, (int(circ.sum()), 2)),
                                             np.full(int(circ.sum()), yaw))
            rect = ~circ
            hit[rect] = _rect_rect_overlap(d[rect], half + gap / 2.0, yaw, h[rect] + gap / 2.0, yaws[rect])
        return bool(hit.any())


def _circle_rect_overlap(circle_rel: np.ndarray, radius: np.ndarray | float, rect_half: np.ndarray,
                         rect_yaw: np.ndarray) -> np.ndarray:
    """Circles (centre relative to the rectangle centres, world axes) vs rectangles: overlap flags."""
    if len(circle_rel) == 0:
        return np.zeros(0, dtype=bool)
    cos, sin = np.cos(rect_yaw), np.sin(rect_yaw)
    local = np.stack([cos * circle_rel[:, 0] + sin * circle_rel[:, 1],
                      -sin * circle_rel[:, 0] + cos * circle_rel[:, 1]], axis=1)
    q = np.abs(local) - rect_half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside < radius


def _rect_rect_overlap(rel: np.ndarray, half_a: np.ndarray, yaw_a: float, half_b: np.ndarray,
                       yaw_b: np.ndarray) -> np.ndarray:
    """Separating-axis test: rectangle A (at the origin) vs rectangles B at ``rel`` (centre of B minus A)."""
    if len(rel) == 0:
        return np.zeros(0, dtype=bool)
    ax = np.array([[math.cos(yaw_a), math.sin(yaw_a)], [-math.sin(yaw_a), math.cos(yaw_a)]])  # rows: A's axes
    bx = np.stack([np.stack([np.cos(yaw_b), np.sin(yaw_b)], axis=1),
                   np.stack([-np.sin(yaw_b), np.cos(yaw_b)], axis=1)], axis=1)  # (n, 2 axes, 2)
    separated = np.zeros(len(rel), dtype=bool)
    axes = [np.broadcast_to(ax[0], rel.shape), np.broadcast_to(ax[1], rel.shape), bx[:, 0], bx[:, 1]]
    for axis in axes:
        ra = half_a[0] * np.abs(axis @ ax[0]) + half_a[1] * np.abs(axis @ ax[1])
        rb = half_b[:, 0] * np.abs(np.sum(axis * bx[:, 0], axis=1)) + \
            half_b[:, 1] * np.abs(np.sum(axis * bx[:, 1], axis=1))
        separated |= np.abs(np.sum(rel * axis, axis=1)) > ra + rb
    return ~separated


def _world_half_extents(fp: _Footprint, yaw: float) -> np.ndarray:
    if fp.circle:
        return np.array(fp.half)
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return np.array([fp.half[0] * c + fp.half[1] * s, fp.half[0] * s + fp.half[1] * c])


def _rotate(v: Sequence[float], yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _initial_packed_area(config: SceneConfig, table: TableConfig, footprints: Sequence[_Footprint]
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half extents) of the area to pack into: the spawn area, grown (uniformly, within the table) until
    the footprints cover at most PACKED_TARGET_DENSITY of it."""
    centre = np.asarray(config.spawn_center_xy, dtype=float)
    half = np.asarray(config.spawn_half_extents, dtype=float)
    need = sum((2 * fp.half[0] + PACKED_GAP) * (2 * fp.half[1] + PACKED_GAP) for fp in footprints)
    scale = max(1.0, math.sqrt(need / PACKED_TARGET_DENSITY / (4.0 * half[0] * half[1])))
    return _clip_area(centre, half * scale, table)


def _clip_area(centre: np.ndarray, half: np.ndarray, table: TableConfig) -> tuple[np.ndarray, np.ndarray]:
    tmin, tmax = table.bounds_xy(PACKED_TABLE_MARGIN)
    lo = np.maximum(centre - half, tmin)
    hi = np.minimum(centre + half, tmax)
    return (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 0.0)


def _place_footprint(fp: _Footprint, placed: _Placed2D, area: tuple[np.ndarray, np.ndarray],
                     rng: np.random.Generator, attempts: int, reach: float = 0.0) -> tuple[np.ndarray, float] | None:
    """Rejection-sample (outline centre, yaw) inside the area, within ``reach`` of the origin when that is > 0, that
    overlaps nothing placed; None if none found."""
    centre, half = area
    for _ in range(attempts):
        yaw = float(rng.uniform(-math.pi, math.pi))
        u = rng.uniform(-1.0, 1.0, size=2)
        room = half - _world_half_extents(fp, yaw)
        if np.any(room < 0):
            continue
        candidate = centre + u * room
        if reach > 0 and math.hypot(float(candidate[0]), float(candidate[1])) > reach:
            continue
        if not placed.overlaps(candidate, fp, yaw, PACKED_GAP):
            return candidate, yaw
    return None


def _populate_packed(client: int, config: SceneConfig, table: TableConfig, specs: Sequence[ObjectSpec],
                     rng: np.random.Generator, dropped: list[ObjectSpec], step_hook: StepHook | None
                     ) -> tuple[list[ObjectSpec], list[int]]:
    bodies, footprints = [], []
    for i, spec in enumerate(specs):  # spawned far away first, only to measure their outlines
        body = spawn_object(client, spec, [0.0, 0.0, 20.0 + 1.0 * i], rest_orientation(spec))
        bodies.append(body)
        footprints.append(_footprint(client, spec, body))
    area = _initial_packed_area(config, table, footprints)
    table_area = _clip_area(np.asarray(table.center_xy, float), np.array([table.size_x, table.size_y]), table)
    placed = _Placed2D()
    order = sorted(range(len(specs)), key=lambda k: -footprints[k].area)  # biggest first packs best
    keep = np.ones(len(specs), dtype=bool)
    reach = config.max_reach
    for k in order:
        fp = footprints[k]
        spot = _place_footprint(fp, placed, area, rng, PACKED_ATTEMPTS_PER_AREA, reach)
        while spot is None and not np.allclose(area[1], table_area[1]):
            area = _clip_area(area[0], area[1] * PACKED_GROWTH, table)
            spot = _place_footprint(fp, placed, area, rng, PACKED_ATTEMPTS_PER_AREA, reach)
        if spot is None:
            spot = _place_footprint(fp, placed, area, rng, PACKED_ATTEMPTS_ON_TABLE, reach)
        if spot is None:
            keep[k] = False
            continue
        outline_centre, yaw = spot
        placed.add(outline_centre, fp, yaw)
        base_xy = outline_centre - _rotate(fp.offset, yaw)
        _, orientation = p.multiplyTransforms([0, 0, 0], _yaw_quaternion(yaw), [0, 0, 0], rest_orientation(specs[k]))
        p.resetBasePositionAndOrientation(bodies[k], [float(base_xy[0]), float(base_xy[1]),
                                                      PACKED_DROP_GAP - fp.bottom], orientation,
                                          physicsClientId=client)
    for k in np.flatnonzero(~keep):
        p.removeBody(bodies[k], physicsClientId=client)
        dropped.append(specs[k])
    kept_specs = [s for s, ok in zip(specs, keep) if ok]
    kept_bodies = [b for b, ok in zip(bodies, keep) if ok]
    _settle(client, kept_bodies, min(0.1, config.settle_time), config.settle_time, step_hook)
    return kept_specs, kept_bodies


# ------------------------------------------------------------------------------------------------- public API
def catalog_for(config: SceneConfig) -> ObjectCatalog:
    """The objects a scene draws from: its source and split, narrowed by ``max_rest_width`` when that is set."""
    catalog = ObjectCatalog.from_source(config.source, config.split, config.objects_dir,
                                        random_urdf_scale=config.random_urdf_scale)
    return catalog.resting_within(config.max_rest_width) if config.max_rest_width > 0 else catalog


def populate_scene_detailed(client: int, config: SceneConfig, table: TableConfig = TableConfig(),
                            catalog: ObjectCatalog | None = None, step_hook: StepHook | None = None
                            ) -> PopulateResult:
    """Like :func:`populate_scene`, but also returns the specs that were removed."""
    if catalog is None:
        catalog = catalog_for(config)
    rng = np.random.default_rng(config.seed)
    specs = catalog.sample(rng, config.num_objects)
    dropped: list[ObjectSpec] = []
    if config.scene_type == "pile":
        bodies = _populate_pile(client, config, specs, rng, step_hook, table)
    else:
        specs, bodies = _populate_packed(client, config, table, specs, rng, dropped, step_hook)
    return _finish(client, specs, bodies, table, dropped)


def populate_scene(client: int, config: SceneConfig, table: TableConfig = TableConfig(),
                   catalog: ObjectCatalog | None = None, step_hook: StepHook | None = None) -> list[PlacedObject]:
    """Spawn ``config.num_objects`` objects on the table and let them settle; returns the objects on the table.

    'pile': dropped one by one (every 6 steps) at uniformly random orientations from ``drop_height`` (or just above
    whatever lies below) over random points of the spawn area, then stepped at 240 Hz until every object is at rest
    or ``settle_time`` passed. 'packed': upright (rest orientation, random yaw), with non-overlapping outlines
    (rectangles / circles, 6 mm apart) rejection-sampled in the spawn area, which grows towards the whole table when
    the objects need more room; then settled briefly. Objects that end up off the table, or that found no room, are
    removed (logged as a warning); labels are 1..K in spawn order. ``step_hook()`` is called after every physics step.

    The caller must have reset the client (see module docstring). Objects come from ``catalog`` if given, otherwise
    from ObjectCatalog.from_source(config.source, config.split, config.objects_dir, config.random_urdf_scale).
    """
    return populate_scene_detailed(client, config, table, catalog, step_hook).objects


def object_poses(client: int, objects: Sequence[PlacedObject]) -> list[tuple[np.ndarray, np.ndarray]]:
    """World pose (base position m, quaternion xyzw) of each object, as float64 arrays."""
    poses = []
    for obj in objects:
        pos, quat = p.getBasePositionAndOrientation(obj.body_id, physicsClientId=client)
        poses.append((np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)))
    return poses


def remove_objects(client: int, objects: Sequence[PlacedObject]) -> None:
    """Remove the objects' bodies from the simulation."""
    for obj in objects:
        p.removeBody(obj.body_id, physicsClientId=client)
