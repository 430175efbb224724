"""Tabletop scenes and free cameras for the data generators: one pybullet DIRECT world per worker process.

`TabletopGenerator` (a `ShardGenerator`) holds the world and the object catalogue, places a scene's objects on a
table (`place_objects`: pile or packed, `sim_bridge.scene`) and renders views from cameras aimed at them like an
eye-in-hand camera with no robot (`sample_views`), drawn from the generator's `SceneRanges`.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from graspseg_ros.camera_model import matrix_to_quaternion
from graspseg_ros.segmentation import data as sd
from sim_bridge.datasets.sharded import ShardedParams, ShardGenerator

MAX_VIEW_TRIES = 10  # camera poses tried per view before a view without a visible object is accepted
MAX_SCENE_TRIES = 3  # scene layouts tried when every object fell off the table
LOOK_AT_FALLBACK = (0.5, 0.0, 0.0)  # what a camera looks at in a scene without objects (the table centre)


@dataclass(frozen=True)
class SceneRanges:
    """Ranges a tabletop scene and its cameras are drawn from (uniform). Lengths in m, angles in degrees.

    num_objects: inclusive range; pile_probability: chance of a pile (else packed); spawn_half_extent: half size of
    the spawn area per axis; drop_height: pile drop height; object_scale: per-scene factor on every object's size;
    settle_time: max simulated settling (s); camera_distance: to the look-at point; max_tilt_deg: optical axis vs
    straight down; look_at_jitter: std of the look-at point around the chosen object / centroid (xy).
    """

    num_objects: tuple[int, int] = (1, 15)
    pile_probability: float = 0.5
    spawn_half_extent: tuple[float, float] = (0.06, 0.2)
    drop_height: tuple[float, float] = (0.05, 0.15)
    object_scale: tuple[float, float] = (0.8, 1.2)
    settle_time: float = 2.0
    camera_distance: tuple[float, float] = (0.35, 0.7)
    max_tilt_deg: float = 25.0
    look_at_jitter: float = 0.03

    def __post_init__(self) -> None:
        self.check(("spawn_half_extent", "drop_height", "object_scale", "camera_distance"), ("pile_probability",))

    def check(self, ranges: Sequence[str], probabilities: Sequence[str]) -> None:
        """ValueError unless ``num_objects`` is 1 <= low <= high <= 100, each of ``ranges`` 0 < low <= high < inf,
        each of ``probabilities`` in [0, 1], 0 <= ``max_tilt_deg`` < 90 and ``settle_time``, ``look_at_jitter`` >= 0."""
        lo, hi = self.num_objects
        if int(lo) != lo or int(hi) != hi or not 1 <= lo <= hi <= 100:
            raise ValueError(f"num_objects must be integers with 1 <= low <= high <= 100, got {self.num_objects}")
        for name in ranges:
            a, b = getattr(self, name)
            if not (0 < a <= b and math.isfinite(b)):
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {(a, b)}")
        for name in probabilities:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.max_tilt_deg < 90.0 or self.settle_time < 0 or self.look_at_jitter < 0:
            raise ValueError("need 0 <= max_tilt_deg < 90, settle_time >= 0 and look_at_jitter >= 0")


def look_at_rotation(position: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """Optical-frame rotation (columns x, y, z in world) of a camera at ``position`` whose z axis points at
    ``target``, turned by ``roll`` (rad) about that axis. The roll's zero is arbitrary (any roll is drawn)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    norm = np.linalg.norm(z)
    if norm < 1e-9:
        raise ValueError("camera position and look-at target coincide")
    z /= norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, helper)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    return np.column_stack([x, y, z]) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sample_camera(rng: np.random.Generator, object_centres: np.ndarray, fallback_target: np.ndarray,
                  rnd: SceneRanges) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """(position, quaternion xyzw of the optical frame, info) of a free camera looking at the objects.

    Look-at point: the centroid of the object centres or one random object's centre (even odds), jittered in xy by
    ``rnd.look_at_jitter``; camera at a distance in ``rnd.camera_distance`` from it along a direction tilted by up
    to ``rnd.max_tilt_deg`` from world +z at a random azimuth; uniform roll.
    """
    if len(object_centres):
        if rng.uniform() < 0.5:
            target = object_centres.mean(axis=0)
        else:
            target = object_centres[int(rng.integers(len(object_centres)))].copy()
    else:
        target = np.asarray(fallback_target, dtype=float).copy()
    target = target + np.array([*rng.normal(0.0, rnd.look_at_jitter, size=2), 0.0])
    distance = rng.uniform(*rnd.camera_distance)
    tilt = math.radians(rng.uniform(0.0, rnd.max_tilt_deg))
    azimuth = rng.uniform(-math.pi, math.pi)
    roll = rng.uniform(-math.pi, math.pi)
    direction = np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)])
    position = target + distance * direction
    quat = matrix_to_quaternion(look_at_rotation(position, target, roll))
    info = {"distance": distance, "tilt_deg": math.degrees(tilt), "azimuth_deg": math.degrees(azimuth),
            "roll_deg": math.degrees(roll), "target": [float(v) for v in target]}
    return position, quat, info


@dataclass
class SampledView:
    """One rendered view: the capture, its instances (0 where the depth is invalid), 3-class semantics, the pixel
    count of each label (index = label), where the camera was drawn and its info (with the poses tried)."""

    capture: Any
    instances: np.ndarray
    semantic: np.ndarray
    counts: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    camera: dict[str, Any]


class TabletopGenerator(ShardGenerator):
    """A `ShardGenerator` with one pybullet DIRECT client and the object catalogue of its parameters."""

    def __init__(self, params: ShardedParams) -> None:
        import pybullet as p

        from sim_bridge.objects import ObjectCatalog

        super().__init__(params)
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect in DIRECT mode")
        self.catalog = ObjectCatalog.from_source(params.source, params.split, params.objects_dir)
        self._scene_log = logging.getLogger("sim_bridge.scene")
        self._scene_log_level = self._scene_log.level
        self._scene_log.setLevel(logging.ERROR)  # objects that fall off are counted in the metadata instead

    def close(self) -> None:
        import pybullet as p

        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1
            self._scene_log.setLevel(self._scene_log_level)

    def place_objects(self, rng: np.random.Generator, rnd: SceneRanges, table: Any, spawn_margin_m: float,
                      spawn_reach_m: float = math.inf, bin_cfg: Any = None, floor_z: float = -0.75
                      ) -> tuple[Any, list[Any], dict[str, Any]]:
        """Reset the world to ``table`` (and the bin) and drop or pack a random number of catalogue objects, all
        scaled by one random factor, around a random point of the table (at most ``spawn_reach_m`` from its centre
        per axis, the spawn area ``spawn_margin_m`` inside its edges). A layout where every object fell off is
        drawn again. Returns (static world, placed objects, meta)."""
        from sim_bridge.objects import ObjectCatalog
        from sim_bridge.scene import BinConfig, SceneConfig, populate_scene_detailed, reset_world

        scale = rng.uniform(*rnd.object_scale)
        catalog = ObjectCatalog(tuple(replace(s, scale=s.scale * scale) for s in self.catalog.specs))
        num = int(rng.integers(rnd.num_objects[0], rnd.num_objects[1] + 1))
        scene_type = "pile" if rng.uniform() < rnd.pile_probability else "packed"
        half = np.array([rng.uniform(*rnd.spawn_half_extent), rng.uniform(*rnd.spawn_half_extent)])
        room = np.maximum(np.array([table.size_x, table.size_y]) / 2.0 - half - spawn_margin_m, 0.0)
        room = np.minimum(room, spawn_reach_m)
        spawn = np.asarray(table.center_xy, dtype=float) + rng.uniform(-1.0, 1.0, size=2) * room
        drop = rng.uniform(*rnd.drop_height)
        params = self.params
        for attempt in range(MAX_SCENE_TRIES):
            world = reset_world(self.client, table, bin_cfg or BinConfig(), floor_z=float(floor_z))
            config = SceneConfig(scene_type=scene_type, num_objects=num, seed=int(rng.integers(2 ** 31)),
                                 source=params.source, split=params.split, objects_dir=params.objects_dir,
                                 spawn_center_xy=(float(spawn[0]), float(spawn[1])),
                                 spawn_half_extents=(float(half[0]), float(half[1])), drop_height=float(drop),
                                 settle_time=rnd.settle_time)
            result = populate_scene_detailed(self.client, config, table, catalog)
            if result.objects:
                break
        if params.split != "all":
            wrong = [o.spec.key for o in result.objects if o.spec.split != params.split]
            if wrong:
                raise RuntimeError(f"objects outside split {params.split!r} were placed: {wrong}")
        meta = {"scene_type": scene_type, "num_requested": num, "num_placed": len(result.objects),
                "num_dropped": len(result.dropped), "object_scale": float(scale), "layout_attempts": attempt + 1}
        return world, result.objects, meta

    def sample_views(self, rng: np.random.Generator, rnd: SceneRanges, world: Any, objects: list[Any], min_pixels: int
                     ) -> list[SampledView]:
        """``views_per_scene`` views of the scene; a camera pose is drawn again (up to MAX_VIEW_TRIES times) while
        no object covers ``min_pixels`` valid pixels."""
        import pybullet as p

        from sim_bridge.objects import body_aabb
        from sim_bridge.rendering import render

        body_to_label = {o.body_id: o.label for o in objects}
        centres = np.array([np.mean(body_aabb(self.client, o.body_id), axis=0) for o in objects]).reshape(-1, 3)
        views = []
        for _ in range(self.params.views_per_scene):
            for attempt in range(MAX_VIEW_TRIES):
                position, quat, cam_info = sample_camera(rng, centres, np.array(LOOK_AT_FALLBACK), rnd)
                cap = render(self.client, self.intrinsics, position, quat, body_to_label,
                             renderer=p.ER_TINY_RENDERER)
                instances = np.where(np.isfinite(cap.depth), cap.instances, 0)
                counts = np.bincount(instances.ravel().astype(np.int64), minlength=len(objects) + 1)
                if not objects or counts[1:].max() >= min_pixels:
                    break
            semantic = sd.semantic_labels(cap.body_ids, cap.depth, instances, world.table_id)
            views.append(SampledView(cap, instances, semantic, counts, position, quat,
                                     dict(cam_info, attempts=attempt + 1)))
        return views
