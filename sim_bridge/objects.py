"""Object sets for the simulated scenes: pybullet_data's random_urdfs, procedural primitives, procedural household
objects (``sim_bridge.household``, docs/household_objects.md), or a directory of URDFs.

Every object has a stable key (``random_urdfs/042``, ``primitives/0137``, ``household/bowl/0003``,
``dir/<path relative to objects_dir>``) and a train / val / test split derived from a SHA-256 of that key, so splits
agree across machines and Python versions; household objects of the held-out categories form the split 'novel'.

Sizes: pybullet_data's ``random_urdfs`` are blobs of about 10-19 cm along their longest axis (median bounding box
about 10 x 11 x 10 cm; measured on pybullet 3.2.7), too big for an 8 cm parallel gripper and for packing 100 of them
on a table. They are therefore loaded with ``globalScaling = random_urdf_scale`` (default 0.6, giving about 6-11 cm,
median narrow side about 5 cm). Primitives and household objects are generated at graspable sizes directly (household
URDFs on demand, in their cache folder); ``dir`` objects are used as is.
"""
from __future__ import annotations

import colorsys
import functools
import os
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pybullet as p
import pybullet_data

from graspseg_ros import contract
from sim_bridge.object_keys import split_of, unit_floats

SOURCES = contract.OBJECT_SOURCES
SPLITS = ("train", "val", "test")
SPLIT_CHOICES = contract.OBJECT_SPLITS
PRIMITIVE_SHAPES = ("box", "cylinder", "sphere", "capsule")
NUM_RANDOM_URDFS = 1000

# Contact parameters given to every spawned object. Bullet multiplies the lateral friction of the two bodies (the
# table keeps pybullet's default 1.0); the rolling / spinning friction (m) make spheres and cylinders come to rest.
# 'dir' and household URDFs that declare a <contact><lateral_friction> keep theirs; pybullet_data's random_urdfs all
# declare the same generic 1.0 and get LATERAL_FRICTION like the primitives.
LATERAL_FRICTION = 0.9
ROLLING_FRICTION = 0.002
SPINNING_FRICTION = 0.002

# Primitive size ranges (full sizes in metres). Every primitive has a side in the 1.5-7 cm graspable range.
_NARROW_RANGE = (0.02, 0.065)
_WIDE_RANGE = (0.02, 0.14)
_CYL_RADIUS = (0.01, 0.035)
_CYL_LENGTH = (0.03, 0.14)
_CAPSULE_RADIUS = (0.01, 0.03)
_SPHERE_RADIUS = (0.0125, 0.035)
_DENSITY = (300.0, 1200.0)  # kg/m^3
_MASS_RANGE = (0.03, 0.5)  # kg
# Shape frequencies (cumulative thresholds on a uniform number) for box, cylinder, sphere, capsule.
_SHAPE_CUMULATIVE = (0.4, 0.7, 0.85, 1.0)


@dataclass(frozen=True)
class PrimitiveParams:
    """A procedural object.

    shape: 'box' | 'cylinder' | 'sphere' | 'capsule'.
    dims (m): box -> half extents (x, y, z); cylinder / capsule -> (radius, length) along the body z axis, where a
    capsule's length is the cylindrical part only (total length = length + 2 radius); sphere -> (radius,).
    mass (kg), rgba (0..1).
    """

    shape: str
    dims: tuple[float, ...]
    mass: float
    rgba: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        expected = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1}
        if self.shape not in expected:
            raise ValueError(f"primitive shape {self.shape!r} is not one of {PRIMITIVE_SHAPES}")
        if len(self.dims) != expected[self.shape] or min(self.dims) <= 0:
            raise ValueError(f"{self.shape} needs {expected[self.shape]} positive dims, got {self.dims}")
        if self.mass <= 0:
            raise ValueError(f"primitive mass must be > 0 kg, got {self.mass}")

    def full_size(self) -> tuple[float, float, float]:
        """Bounding-box size (x, y, z) in the body frame, metres."""
        if self.shape == "box":
            return tuple(2.0 * d for d in self.dims)  # type: ignore[return-value]
        if self.shape == "sphere":
            return (2.0 * self.dims[0],) * 3  # type: ignore[return-value]
        radius, length = self.dims
        z = length + 2.0 * radius if self.shape == "capsule" else length
        return (2.0 * radius, 2.0 * radius, z)

    def volume(self) -> float:
        """Volume in m^3."""
        if self.shape == "box":
            return 8.0 * self.dims[0] * self.dims[1] * self.dims[2]
        if self.shape == "sphere":
            return 4.0 / 3.0 * np.pi * self.dims[0] ** 3
        radius, length = self.dims
        cyl = np.pi * radius ** 2 * length
        return cyl + (4.0 / 3.0 * np.pi * radius ** 3 if self.shape == "capsule" else 0.0)


def _lerp(t: float, bounds: tuple[float, float]) -> float:
    return bounds[0] + t * (bounds[1] - bounds[0])


def primitive_params(index: int) -> PrimitiveParams:
    """The primitive with this index: shape, size, mass and colour depend on the index alone (via SHA-256).

    Every primitive has a side between 2 and 7 cm (graspable by an 8 cm parallel gripper), a longest side <= 15 cm and
    a mass of 0.03-0.5 kg (density 300-1200 kg/m^3, clipped).
    """
    if int(index) != index or index < 0:
        raise ValueError(f"primitive index must be a non-negative integer, got {index}")
    t = unit_floats(f"primitive/{int(index)}", 11)
    shape = PRIMITIVE_SHAPES[next(i for i, c in enumerate(_SHAPE_CUMULATIVE) if t[0] < c)]
    if shape == "box":
        sizes = [_lerp(t[1], _NARROW_RANGE), _lerp(t[2], _WIDE_RANGE), _lerp(t[3], _WIDE_RANGE)]
        order = np.argsort(t[4:7])  # which body axis gets which size
        dims = tuple(round(sizes[int(i)] / 2.0, 5) for i in order)
    elif shape == "cylinder":
        dims = (round(_lerp(t[1], _CYL_RADIUS), 5), round(_lerp(t[2], _CYL_LENGTH), 5))
    elif shape == "capsule":
        radius = _lerp(t[1], _CAPSULE_RADIUS)
        length = _lerp(t[2], (0.02, 0.15 - 2.0 * radius))
        dims = (round(radius, 5), round(length, 5))
    else:
        dims = (round(_lerp(t[1], _SPHERE_RADIUS), 5),)
    r, g, b = colorsys.hsv_to_rgb(t[7], _lerp(t[8], (0.45, 1.0)), _lerp(t[9], (0.35, 1.0)))
    probe = PrimitiveParams(shape, dims, 1.0, (r, g, b, 1.0))
    density = _lerp(t[10], _DENSITY)
    mass = float(np.clip(probe.volume() * density, *_MASS_RANGE))
    return PrimitiveParams(shape, dims, round(mass, 5), (round(r, 4), round(g, 4), round(b, 4), 1.0))


@dataclass(frozen=True)
class ObjectSpec:
    """One catalogue entry: what to spawn and where it came from.

    key: stable id; source: 'random_urdfs' | 'primitives' | 'household' | 'dir'; split: 'train' | 'val' | 'test'
    ('novel' for household objects of held-out categories); urdf_path: the URDF file (None for primitives; for
    household objects its place in the cache, written on first spawn); primitive: the shape (None for URDFs);
    scale: uniform scale applied when spawning (URDF globalScaling, or multiplied into the primitive dims).
    """

    key: str
    source: str
    split: str
    urdf_path: Path | None
    primitive: PrimitiveParams | None
    scale: float

    @property
    def name(self) -> str:
        """Short human-readable name: the key without its source prefix."""
        return self.key.split("/", 1)[1] if "/" in self.key else self.key


def _random_urdf_specs(scale: float) -> list[ObjectSpec]:
    root = Path(pybullet_data.getDataPath()) / "random_urdfs"
    if not root.is_dir():
        raise FileNotFoundError(f"pybullet_data has no random_urdfs directory at {root}")
    specs = []
    for i in range(NUM_RANDOM_URDFS):
        key = f"random_urdfs/{i:03d}"
        specs.append(ObjectSpec(key, "random_urdfs", split_of(key), root / f"{i:03d}" / f"{i:03d}.urdf", None, scale))
    return specs


def _primitive_specs(count: int) -> list[ObjectSpec]:
    if count < 0:
        raise ValueError(f"num_primitives must be >= 0, got {count}")
    specs = []
    for i in range(count):
        key = f"primitives/{i:04d}"
        specs.append(ObjectSpec(key, "primitives", split_of(key), None, primitive_params(i), 1.0))
    return specs


def _household_specs(per_category: int, household_dir: str | Path | None) -> list[ObjectSpec]:
    from sim_bridge.household.catalog import default_root, household_split, instance_keys
    from sim_bridge.household.files import urdf_path

    if int(per_category) != per_category or per_category < 0:
        raise ValueError(f"num_household_per_category must be a non-negative integer, got {per_category}")
    root = default_root() if household_dir is None or str(household_dir) == "" else Path(household_dir).expanduser()
    return [ObjectSpec(key, "household", household_split(key), urdf_path(root, key), None, 1.0)
            for key in instance_keys(int(per_category))]


def _dir_specs(objects_dir: str | Path | None) -> list[ObjectSpec]:
    if objects_dir is None or str(objects_dir) == "":
        raise ValueError("object source 'dir' needs objects_dir")
    root = Path(objects_dir).expanduser()
    if not root.is_dir():
        raise ValueError(f"objects_dir {str(root)!r} is not a directory")
    paths = sorted(root.rglob("*.urdf"), key=lambda q: q.relative_to(root).as_posix())
    if not paths:
        raise ValueError(f"no *.urdf files found below {str(root)!r}")
    specs = []
    for path in paths:
        key = f"dir/{path.relative_to(root).as_posix()}"
        specs.append(ObjectSpec(key, "dir", split_of(key), path.resolve(), None, 1.0))
    return specs


@dataclass(frozen=True)
class ObjectCatalog:
    """An ordered, immutable set of object specs (sorted by key source-wise, so sampling is reproducible)."""

    specs: tuple[ObjectSpec, ...]

    @classmethod
    def from_source(cls, source: str, split: str = "train", objects_dir: str | Path | None = None,
                    random_urdf_scale: float = 0.6, num_primitives: int = 1000, num_household_per_category: int = 40,
                    household_dir: str | Path | None = None) -> "ObjectCatalog":
        """Build the catalogue of one source and split.

        source: 'random_urdfs' | 'primitives' | 'mixed' (both) | 'household' | 'mixed_household' (all three) | 'dir'.
        ``split`` is 'train' | 'val' | 'test' | 'novel' (household objects of held-out categories) | 'all'. 'dir'
        takes every ``*.urdf`` below ``objects_dir`` (recursively); 'household' takes instances 0..N-1 of every
        category, their URDFs in ``household_dir`` (default ``$GRASPSEG_HOUSEHOLD_DIR`` or the user cache).
        Raises ValueError for unknown names, a missing / empty directory, or an empty split.
        """
        if source not in SOURCES:
            raise ValueError(f"object source {source!r} is not one of {SOURCES}")
        if split not in SPLIT_CHOICES:
            raise ValueError(f"split {split!r} is not one of {SPLIT_CHOICES}")
        if not (np.isfinite(random_urdf_scale) and random_urdf_scale > 0):
            raise ValueError(f"random_urdf_scale must be > 0, got {random_urdf_scale}")
        specs: list[ObjectSpec] = []
        if source in ("random_urdfs", "mixed", "mixed_household"):
            specs += _random_urdf_specs(float(random_urdf_scale))
        if source in ("primitives", "mixed", "mixed_household"):
            specs += _primitive_specs(int(num_primitives))
        if source in ("household", "mixed_household"):
            specs += _household_specs(num_household_per_category, household_dir)
        if source == "dir":
            specs += _dir_specs(objects_dir)
        if split != "all":
            specs = [s for s in specs if s.split == split]
        if not specs:
            raise ValueError(f"object source {source!r} has no objects in split {split!r}"
                             + (" (use split 'all' for small directories)" if source == "dir" else ""))
        return cls(tuple(specs))

    def __len__(self) -> int:
        return len(self.specs)

    def resting_within(self, max_width: float) -> "ObjectCatalog":
        """The specs whose :func:`rest_width` is at most ``max_width`` (m): objects a parallel-jaw hand can grip
        from above when they lie on their largest face (VGN likewise keeps its objects within the gripper's reach).
        Raises ValueError when none is left."""
        if not (np.isfinite(max_width) and max_width > 0):
            raise ValueError(f"max_width must be > 0 m, got {max_width}")
        kept = tuple(s for s in self.specs if rest_width(s) <= max_width)
        if not kept:
            raise ValueError(f"no object of the catalogue rests narrower than {max_width:.3f} m")
        return ObjectCatalog(kept)

    def sample(self, rng: np.random.Generator, n: int) -> list[ObjectSpec]:
        """n specs drawn without replacement when n <= len(self); otherwise every spec once plus random repeats."""
        if int(n) != n or n < 0:
            raise ValueError(f"number of objects to sample must be a non-negative integer, got {n}")
        n = int(n)
        if not self.specs:
            raise ValueError("cannot sample from an empty object catalogue")
        count = len(self.specs)
        if n <= count:
            idx = rng.choice(count, size=n, replace=False)
        else:
            idx = np.concatenate([rng.permutation(count), rng.integers(0, count, size=n - count)])
        return [self.specs[int(i)] for i in idx]


def _primitive_shapes(client: int, prim: PrimitiveParams, scale: float) -> tuple[int, int]:
    """(collision shape id, visual shape id) of a primitive, dims multiplied by ``scale``."""
    dims = [d * scale for d in prim.dims]
    if prim.shape == "box":
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=dims, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=dims, rgbaColor=prim.rgba, physicsClientId=client)
    elif prim.shape == "sphere":
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=dims[0], physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=dims[0], rgbaColor=prim.rgba, physicsClientId=client)
    else:
        geom = p.GEOM_CYLINDER if prim.shape == "cylinder" else p.GEOM_CAPSULE
        col = p.createCollisionShape(geom, radius=dims[0], height=dims[1], physicsClientId=client)
        vis = p.createVisualShape(geom, radius=dims[0], length=dims[1], rgbaColor=prim.rgba, physicsClientId=client)
    if col < 0 or vis < 0:
        raise RuntimeError(f"pybullet could not create the shapes of {prim}")
    return col, vis


@functools.lru_cache(maxsize=4096)
def declared_lateral_friction(urdf_path: str) -> dict[str, float]:
    """Link name -> the ``<contact><lateral_friction value=...>`` that a URDF file declares for it (links that
    declare none are absent). ValueError for a file that is not readable URDF."""
    try:
        root = ElementTree.parse(urdf_path).getroot()
        declared = {}
        for link in root.iter("link"):
            element = link.find("contact/lateral_friction")
            if element is not None and element.get("value") is not None:
                declared[str(link.get("name"))] = float(element.get("value", ""))
        return declared
    except (OSError, ElementTree.ParseError, ValueError) as exc:
        raise ValueError(f"cannot read the contact friction of URDF {urdf_path}: {exc}") from exc


def set_object_friction(client: int, body_id: int, declared: Mapping[str, float] | None = None) -> None:
    """Give every link of a body the standard object friction (lateral, rolling, spinning); a link named in
    ``declared`` (link name -> lateral friction, see :func:`declared_lateral_friction`) keeps that lateral value."""
    declared = declared or {}
    for link in range(-1, p.getNumJoints(body_id, physicsClientId=client)):
        if link == -1:
            name = p.getBodyInfo(body_id, physicsClientId=client)[0].decode()
        else:
            name = p.getJointInfo(body_id, link, physicsClientId=client)[12].decode()
        p.changeDynamics(body_id, link, lateralFriction=declared.get(name, LATERAL_FRICTION),
                         rollingFriction=ROLLING_FRICTION, spinningFriction=SPINNING_FRICTION, physicsClientId=client)


def spawn_object(client: int, spec: ObjectSpec, position: Sequence[float],
                 orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> int:
    """Create the object's body at a world pose (base frame position m, quaternion xyzw); returns the body id.

    URDFs are loaded with ``globalScaling = spec.scale`` (inertia computed by pybullet from the collision shapes,
    except for household objects, which bring the inertia of their mesh); primitives are built from collision +
    visual shapes with their mass and colour. A household object whose URDF is missing is generated first (into its
    cache folder, see ``sim_bridge.household``). Friction: see module constants.
    """
    pos = [float(v) for v in position]
    orn = [float(v) for v in orientation_xyzw]
    if len(pos) != 3 or len(orn) != 4:
        raise ValueError(f"position needs 3 and orientation 4 numbers, got {pos} and {orn}")
    if spec.primitive is not None:
        col, vis = _primitive_shapes(client, spec.primitive, spec.scale)
        body = p.createMultiBody(baseMass=spec.primitive.mass * spec.scale ** 3, baseCollisionShapeIndex=col,
                                 baseVisualShapeIndex=vis, basePosition=pos, baseOrientation=orn,
                                 physicsClientId=client)
    elif spec.urdf_path is not None:
        flags = 0
        if spec.source == "household":
            _ensure_household_urdf(spec)
            flags = p.URDF_USE_INERTIA_FROM_FILE
        if not os.path.isfile(spec.urdf_path):
            raise FileNotFoundError(f"URDF of {spec.key} not found: {spec.urdf_path}")
        body = p.loadURDF(str(spec.urdf_path), basePosition=pos, baseOrientation=orn, globalScaling=spec.scale,
                          flags=flags, physicsClientId=client)
    else:
        raise ValueError(f"object spec {spec.key} has neither a URDF nor a primitive")
    if body < 0:
        raise RuntimeError(f"pybullet could not spawn {spec.key}")
    if spec.source == "household" and spec.scale != 1.0:  # the file's inertia is not scaled by pybullet
        inertia = p.getDynamicsInfo(body, -1, physicsClientId=client)[2]
        p.changeDynamics(body, -1, localInertiaDiagonal=[v * spec.scale ** 2 for v in inertia],
                         physicsClientId=client)
    keeps_own = spec.urdf_path is not None and spec.source in ("dir", "household")
    set_object_friction(client, body, declared_lateral_friction(str(spec.urdf_path)) if keeps_own else None)
    return body


def _ensure_household_urdf(spec: ObjectSpec) -> None:
    """Generate a household object's files into the cache folder its spec points at, if they are missing."""
    from sim_bridge.household.files import build_object, urdf_path

    path = Path(str(spec.urdf_path))
    if path.is_file():
        return
    root = path.parents[2]
    if urdf_path(root, spec.key) != path:
        raise ValueError(f"household spec {spec.key} points at {path}, not at its place in a cache folder")
    build_object(spec.key, root)


def body_aabb(client: int, body_id: int) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounding box (min, max) of all links of a body, metres."""
    lows, highs = [], []
    for link in range(-1, p.getNumJoints(body_id, physicsClientId=client)):
        lo, hi = p.getAABB(body_id, link, physicsClientId=client)
        lows.append(lo)
        highs.append(hi)
    return np.min(np.asarray(lows), axis=0), np.max(np.asarray(highs), axis=0)


def rest_width(spec: ObjectSpec) -> float:
    """The middle side (m) of the object's bounding box in its own frame, at its scale: how wide the narrower
    horizontal side is when the object lies on its largest face, its most stable pose. URDFs are measured once
    in a private DIRECT client (an upper bound for meshes not aligned with their frame); household objects from
    their mesh alone, without files."""
    if spec.primitive is not None:
        return float(sorted(spec.primitive.full_size())[1] * spec.scale)
    if spec.source == "household":
        from sim_bridge.household.catalog import household_extents

        return float(sorted(household_extents(spec.key))[1] * spec.scale)
    if spec.urdf_path is None:
        raise ValueError(f"object spec {spec.key} has neither a URDF nor a primitive")
    return _urdf_rest_width(str(spec.urdf_path), float(spec.scale))


@functools.lru_cache(maxsize=None)
def _urdf_rest_width(urdf_path: str, scale: float) -> float:
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf_path, globalScaling=scale, physicsClientId=client)
        if body < 0:
            raise RuntimeError(f"pybullet could not load {urdf_path}")
        low, high = body_aabb(client, body)
        return float(np.sort(high - low)[1])
    finally:
        p.disconnect(client)


def box_urdf(size: Sequence[float], mass: float = 0.1, name: str = "box") -> str:
    """The text of a one-link URDF of a solid box: full sizes (x, y, z) in m, mass in kg, its inertia that of a
    uniform box. For `dir` object folders (``--objects-dir``) and tests."""
    x, y, z = (float(v) for v in size)
    if min(x, y, z) <= 0 or not mass > 0:
        raise ValueError(f"a box needs positive sizes and mass, got {tuple(size)} and {mass}")
    ixx, iyy, izz = (mass * (a * a + b * b) / 12.0 for a, b in ((y, z), (x, z), (x, y)))
    geometry = f'<geometry><box size="{x:g} {y:g} {z:g}"/></geometry>'
    return (f'<?xml version="1.0"?>\n<robot name="{name}">\n  <link name="base">\n'
            f'    <inertial><mass value="{mass:g}"/>'
            f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>\n'
            f'    <visual>{geometry}</visual>\n    <collision>{geometry}</collision>\n  </link>\n</robot>\n')


def sphere_urdf(radius: float, mass: float, friction: float = 0.5, name: str = "sphere") -> str:
    """The text of a one-link URDF of a solid sphere: radius (m), mass (kg), lateral friction; its inertia that of a
    uniform ball. A light, slippery one squirts out of closing jaws (a hard case for the task's retries)."""
    r, m, mu = float(radius), float(mass), float(friction)
    if not (r > 0 and m > 0 and mu >= 0):
        raise ValueError(f"a sphere needs a positive radius and mass and a friction >= 0, got {radius}, {mass}, "
                         f"{friction}")
    inertia = 0.4 * m * r * r
    geometry = f'<geometry><sphere radius="{r:g}"/></geometry>'
    return (f'<?xml version="1.0"?>\n<robot name="{name}">\n  <link name="base">\n'
            f'    <contact><lateral_friction value="{mu:g}"/></contact>\n'
            f'    <inertial><mass value="{m:g}"/>'
            f'<inertia ixx="{inertia:.6g}" ixy="0" ixz="0" iyy="{inertia:.6g}" iyz="0" izz="{inertia:.6g}"/></inertial>\n'
            f'    <visual>{geometry}</visual>\n    <collision>{geometry}</collision>\n  </link>\n</robot>\n')
