"""The household categories, instance keys, splits, and the object an instance key stands for.

Key ``household/<category>/<NNNN>``. Everything about an instance -- shape, size, mass, friction, colour, texture --
follows from SHA-256 streams of its key (``<key>#shape``, ``<key>#material``), so the catalogue is known without
generating a file. Instances of NOVEL_CATEGORIES form the split 'novel' and never appear in train / val / test.
"""
from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sim_bridge.household import assorted, blocks, revolved, tools
from sim_bridge.household.draw import Draw, Shape
from sim_bridge.household.mesh import Mesh, mass_properties
from sim_bridge.household.texture import TEXTURE_KINDS, Texture, draw_texture
from sim_bridge.object_keys import split_of

# Bump when any shape, material or file format changes: it names the cache folder.
GENERATOR_VERSION = "2"
# Held out of train / val / test; each has neighbours in shape that stay in training (cup; spoon, brush; the unions
# of primitives of hammer, clamp and fruit).
NOVEL_CATEGORIES = ("mug", "spatula", "toy")
HOUSEHOLD_SPLITS = ("train", "val", "test", "novel")
MASS_RANGE = (0.02, 0.8)  # kg
MAX_INDEX = 9999


@dataclass(frozen=True)
class Category:
    """A kind of household object: its builder, material density (kg/m^3) and lateral friction ranges, the hue
    range of its colour (0..1, may pass 1), its texture kinds and UV projection."""

    name: str
    builder: Callable[[Draw], Shape]
    density: tuple[float, float]
    friction: tuple[float, float]
    hue: tuple[float, float] = (0.0, 1.0)
    textures: tuple[str, ...] = TEXTURE_KINDS
    projection: str = "box"


def _categories() -> dict[str, Category]:
    b = {**revolved.BUILDERS, **tools.BUILDERS, **blocks.BUILDERS, **assorted.BUILDERS}
    turned = "cylindrical"
    table = [
        Category("bowl", b["bowl"], (900.0, 2400.0), (0.4, 0.8), projection=turned),
        Category("plate", b["plate"], (900.0, 2400.0), (0.4, 0.8), projection=turned),
        Category("cup", b["cup"], (600.0, 1400.0), (0.5, 0.9), projection=turned),
        Category("mug", b["mug"], (1800.0, 2400.0), (0.5, 0.9), projection=turned),
        Category("bottle", b["bottle"], (200.0, 900.0), (0.4, 0.8), projection=turned),
        Category("can", b["can"], (300.0, 1000.0), (0.4, 0.7), projection=turned),
        Category("jar", b["jar"], (500.0, 1200.0), (0.5, 0.9), projection=turned),
        Category("box", b["box"], (100.0, 600.0), (0.5, 0.9)),
        Category("spoon", b["spoon"], (1100.0, 7800.0), (0.4, 0.7), textures=("plain", "noise")),
        Category("fork", b["fork"], (1100.0, 7800.0), (0.4, 0.7), textures=("plain", "noise")),
        Category("spatula", b["spatula"], (900.0, 1600.0), (0.5, 0.9)),
        Category("screwdriver", b["screwdriver"], (1000.0, 2500.0), (0.5, 0.9)),
        Category("brush", b["brush"], (400.0, 900.0), (0.5, 1.0)),
        Category("hammer", b["hammer"], (1500.0, 4000.0), (0.5, 0.9)),
        Category("clamp", b["clamp"], (1500.0, 4500.0), (0.4, 0.8)),
        Category("scissors", b["scissors"], (2500.0, 6000.0), (0.4, 0.7), textures=("plain", "noise")),
        Category("book", b["book"], (500.0, 900.0), (0.5, 0.9), textures=("plain", "stripes")),
        Category("remote", b["remote"], (500.0, 1000.0), (0.6, 1.0), textures=("plain", "noise")),
        Category("phone", b["phone"], (1800.0, 2600.0), (0.4, 0.7), textures=("plain", "noise")),
        Category("fruit", b["fruit"], (700.0, 1000.0), (0.5, 0.9), hue=(-0.03, 0.3), textures=("noise",)),
        Category("toy", b["toy"], (200.0, 700.0), (0.5, 0.9)),
    ]
    return {c.name: c for c in table}


CATEGORIES: dict[str, Category] = _categories()
SEEN_CATEGORIES = tuple(name for name in CATEGORIES if name not in NOVEL_CATEGORIES)
_KEY = re.compile(r"household/([a-z_]+)/(\d{4})")


def instance_key(category: str, index: int) -> str:
    """``household/<category>/<NNNN>``; ValueError for an unknown category or an index outside 0..9999."""
    if category not in CATEGORIES:
        raise ValueError(f"unknown household category {category!r}; known: {', '.join(CATEGORIES)}")
    if int(index) != index or not 0 <= index <= MAX_INDEX:
        raise ValueError(f"household instance index must be an integer in 0..{MAX_INDEX}, got {index}")
    return f"household/{category}/{int(index):04d}"


def parse_key(key: str) -> tuple[str, int]:
    """(category, index) of a key ``household/<category>/<NNNN>``; ValueError for anything else."""
    match = _KEY.fullmatch(key) if isinstance(key, str) else None
    if match is None:
        raise ValueError(f"{key!r} is not a household key 'household/<category>/<NNNN>'")
    if match.group(1) not in CATEGORIES:
        raise ValueError(f"unknown household category {match.group(1)!r} in {key!r}; known: {', '.join(CATEGORIES)}")
    return match.group(1), int(match.group(2))


def household_split(key: str) -> str:
    """'novel' for the held-out categories, otherwise 'train' | 'val' | 'test' from the key's SHA-256."""
    category, _ = parse_key(key)
    return "novel" if category in NOVEL_CATEGORIES else split_of(key)


def instance_keys(per_category: int, split: str = "all") -> list[str]:
    """The keys of indices 0..per_category-1 of every category, in the given split ('all' or HOUSEHOLD_SPLITS)."""
    if int(per_category) != per_category or not 0 <= per_category <= MAX_INDEX + 1:
        raise ValueError(f"instances per category must be an integer in 0..{MAX_INDEX + 1}, got {per_category}")
    if split != "all" and split not in HOUSEHOLD_SPLITS:
        raise ValueError(f"household split {split!r} is not one of {HOUSEHOLD_SPLITS + ('all',)}")
    keys = [instance_key(c, i) for c in CATEGORIES for i in range(int(per_category))]
    return keys if split == "all" else [k for k in keys if household_split(k) == split]


def default_root() -> Path:
    """``$GRASPSEG_HOUSEHOLD_DIR``, else ``~/.cache/graspseg_ros/household/<GENERATOR_VERSION>``."""
    env = os.environ.get("GRASPSEG_HOUSEHOLD_DIR", "")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "graspseg_ros" / "household" / GENERATOR_VERSION


@dataclass(frozen=True)
class HouseholdObject:
    """One instance: its mesh in the body frame (bounding box centred in x, y; lowest point at z = 0), the widths of
    its graspable parts (m), its variant, mass (kg), volume (m^3), centroid (m), inertia about the centroid (kg m^2,
    body axes), lateral friction and texture."""

    key: str
    category: str
    index: int
    variant: str
    mesh: Mesh
    grasp_widths: tuple[tuple[str, float], ...]
    mass: float
    volume: float
    centroid: np.ndarray
    inertia: np.ndarray
    friction: float
    texture: Texture

    @property
    def split(self) -> str:
        return household_split(self.key)

    @property
    def projection(self) -> str:
        return CATEGORIES[self.category].projection


@functools.lru_cache(maxsize=64)
def household_object(key: str) -> HouseholdObject:
    """The instance a key stands for (pure function of the key; ValueError for a bad key)."""
    category, index = parse_key(key)
    spec = CATEGORIES[category]
    shape = spec.builder(Draw(f"{key}#shape"))
    lo, hi = shape.mesh.bounds()
    mesh = shape.mesh.transformed(translation=(-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2]))
    props = mass_properties(mesh)
    material = Draw(f"{key}#material")
    density = material.uniform(*spec.density)
    mass = float(np.clip(props.volume * density, *MASS_RANGE))
    friction = round(material.uniform(*spec.friction), 4)
    texture = draw_texture(material, spec.textures, spec.hue)
    inertia = props.inertia * (mass / props.volume)
    for array in (mesh.vertices, mesh.faces, props.centroid, inertia):  # shared by every caller of the cache
        array.setflags(write=False)
    return HouseholdObject(key, category, index, shape.variant, mesh, shape.grasp_widths, mass, props.volume,
                           props.centroid, inertia, friction, texture)


@functools.lru_cache(maxsize=None)
def household_extents(key: str) -> tuple[float, float, float]:
    """Bounding-box size (x, y, z) of an instance's mesh in its body frame, m (no files needed)."""
    return tuple(float(v) for v in household_object(key).mesh.extents())  # type: ignore[return-value]
