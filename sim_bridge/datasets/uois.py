"""`graspseg-gen-uois`: synthetic tabletop scenes for training unseen-object instance segmentation (TOD-like).

Every scene is a fresh pybullet DIRECT world: a table of random size, thickness, height and colour (top at z = 0),
the floor and the bin beside it, and 1-25 objects of one split of the object catalogue (procedural random_urdfs and
primitives by default; never the test split unless asked) dropped into a pile or packed upright. Each scene is seen
from ``views_per_scene`` free-floating cameras (no robot): the optical axis points at a point near the objects from
0.35-1.0 m away, tilted 0-40 degrees from straight down, with a random roll about the optical axis. The views are
rendered with pybullet's TinyRenderer and stored clean (depth, instances, 3-class semantics, intrinsics, pose) in
compressed shards; see graspseg_ros.segmentation.data for the format, the noise added at load time and the Dataset.

Reproducibility: scene ``s`` depends only on (seed, s), shard ``k`` holds views [k * shard_size, (k + 1) *
shard_size) and is written atomically with fixed zip timestamps, so two runs give byte-identical shards whatever
the number of workers, and ``resume`` skips the shards already on disk.
"""
from __future__ import annotations

import argparse
import colorsys
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from graspseg_ros.segmentation import data as sd
from graspseg_ros.camera_model import CameraIntrinsics, matrix_to_quaternion
from sim_bridge.datasets.worker_pool import exit_on_sigterm, spawn_pool

LOG = logging.getLogger(__name__)

GENERATOR_VERSION = 1
MAX_VIEW_TRIES = 10  # camera poses tried per view before a view without a visible object is accepted
MAX_SCENE_TRIES = 3  # scene layouts tried when every object fell off the table
SOURCE_CHOICES = ("mixed", "random_urdfs", "primitives", "dir")
SPLIT_CHOICES = ("train", "val", "test", "all")


@dataclass(frozen=True)
class SceneRandomization:
    """Ranges the scenes and cameras are drawn from (uniformly unless said otherwise). Lengths in m, angles in deg.

    num_objects: inclusive integer range; pile_probability: chance of a pile (else packed); table_size_x / _y;
    table_thickness; table_height: floor depth below the table top; solid_table_probability: chance the table is a
    block down to the floor (else a slab); table_from_object_colour_probability: chance the table takes a colour
    close to an object's (primitive) colour; spawn_half_extent: half size of the spawn area per axis;
    drop_height: pile drop height; object_scale: per-scene factor on every object's size; settle_time: max
    simulated settling (s); camera_distance: to the look-at point; max_tilt_deg: optical axis vs straight down;
    look_at_jitter: std of the look-at point around the chosen object / centroid (xy).
    """

    num_objects: tuple[int, int] = (1, 25)
    pile_probability: float = 0.6
    table_size_x: tuple[float, float] = (0.6, 1.4)
    table_size_y: tuple[float, float] = (0.6, 1.6)
    table_thickness: tuple[float, float] = (0.02, 0.06)
    table_height: tuple[float, float] = (0.6, 0.9)
    solid_table_probability: float = 0.3
    table_from_object_colour_probability: float = 0.3
    spawn_half_extent: tuple[float, float] = (0.06, 0.22)
    drop_height: tuple[float, float] = (0.05, 0.2)
    object_scale: tuple[float, float] = (0.8, 1.25)
    settle_time: float = 2.0
    camera_distance: tuple[float, float] = (0.35, 1.0)
    max_tilt_deg: float = 40.0
    look_at_jitter: float = 0.03

    def __post_init__(self) -> None:
        lo, hi = self.num_objects
        if int(lo) != lo or int(hi) != hi or not 1 <= lo <= hi <= 100:
            raise ValueError(f"num_objects must be integers with 1 <= low <= high <= 100, got {self.num_objects}")
        for name in ("table_size_x", "table_size_y", "table_thickness", "table_height", "spawn_half_extent",
                     "drop_height", "object_scale", "camera_distance"):
            a, b = getattr(self, name)
            if not (0 < a <= b and math.isfinite(b)):
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {(a, b)}")
        for name in ("pile_probability", "solid_table_probability", "table_from_object_colour_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.max_tilt_deg < 90.0 or self.settle_time < 0 or self.look_at_jitter < 0:
            raise ValueError("need 0 <= max_tilt_deg < 90, settle_time >= 0 and look_at_jitter >= 0")
        if self.table_height[0] <= self.table_thickness[1] + 0.25:
            raise ValueError("table_height must exceed the table thickness by more than the bin depth (0.25 m)")


def check_dataset_params(params: Any) -> None:
    """ValueError for generation parameters no data set can be made from (shared by every sharded generator:
    num_scenes, views_per_scene, shard_size, width, height, split, source, objects_dir, seed)."""
    for name in ("num_scenes", "views_per_scene", "shard_size"):
        v = getattr(params, name)
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v}")
    width, height = params.width, params.height
    if int(width) != width or int(height) != height or min(width, height) < 16:
        raise ValueError(f"image size must be integers >= 16, got {params.width}x{params.height}")
    if params.shard_size % params.views_per_scene:
        raise ValueError(f"shard_size ({params.shard_size}) must be a multiple of views_per_scene "
                         f"({params.views_per_scene}) so that no scene straddles two shards")
    if params.split not in SPLIT_CHOICES:
        raise ValueError(f"split {params.split!r} is not one of {SPLIT_CHOICES}")
    if params.source not in SOURCE_CHOICES:
        raise ValueError(f"source {params.source!r} is not one of {SOURCE_CHOICES}")
    if (params.source == "dir") != (params.objects_dir is not None):
        raise ValueError("objects_dir is needed with source 'dir' and only then")
    if int(params.seed) != params.seed or params.seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {params.seed}")


@dataclass(frozen=True)
class GenerationParams:
    """Everything that determines the content of a data set (stored in the manifest, checked on resume)."""

    num_scenes: int
    views_per_scene: int = 2
    width: int = 320
    height: int = 240
    seed: int = 0
    shard_size: int = 32
    split: str = "train"
    source: str = "mixed"
    objects_dir: str | None = None
    save_rgb: bool = False
    randomization: SceneRandomization = field(default_factory=SceneRandomization)

    def __post_init__(self) -> None:
        check_dataset_params(self)

    @property
    def num_views(self) -> int:
        return self.num_scenes * self.views_per_scene

    @property
    def num_shards(self) -> int:
        return -(-self.num_views // self.shard_size)

    def shard_views(self, shard: int) -> int:
        """Number of views in shard ``shard``."""
        return min(self.shard_size, self.num_views - shard * self.shard_size)

    def intrinsics(self) -> CameraIntrinsics:
        """RealSense-D435-like pinhole scaled to the image size."""
        return CameraIntrinsics.realsense_d435(int(self.width), int(self.height))

    def identity(self) -> dict[str, Any]:
        """The parameters that must match for shards to be reused (all but num_scenes)."""
        d = asdict(self)
        d.pop("num_scenes")
        return d


@dataclass
class GenerationReport:
    """What a generate() call did. ``views_per_second`` counts the views rendered in this call only."""

    out_dir: Path
    num_views: int
    num_shards: int
    shards_written: int
    shards_skipped: int
    seconds: float
    views_per_second: float
    bytes_on_disk: int


# ------------------------------------------------------------------------------------------------- sampling
def scene_rng(seed: int, scene_index: int) -> np.random.Generator:
    """The random stream of one scene (independent of which worker renders it)."""
    return np.random.default_rng([int(seed), int(scene_index), 0x55D15])


def random_table_rgba(rng: np.random.Generator, object_rgbas: Sequence[Sequence[float]], p_object: float
                      ) -> tuple[float, float, float, float]:
    """A table colour: with probability ``p_object`` close to one of ``object_rgbas``, else any hue/sat/value."""
    if object_rgbas and rng.uniform() < p_object:
        base = np.asarray(object_rgbas[int(rng.integers(len(object_rgbas)))][:3], dtype=float)
        rgb = np.clip(base + rng.normal(0.0, 0.05, size=3), 0.0, 1.0)
    else:
        rgb = np.asarray(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 1.0), rng.uniform(0.15, 1.0)))
    return (round(float(rgb[0]), 4), round(float(rgb[1]), 4), round(float(rgb[2]), 4), 1.0)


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
                  rnd: SceneRandomization) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """(position, quaternion xyzw of the optical frame, info) of a free camera looking at the objects.

    Look-at point: the centroid of the object centres or one random object's centre (even odds), jittered in xy;
    camera at distance d from it along a direction tilted by t from world +z at azimuth a; uniform roll.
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


# ------------------------------------------------------------------------------------------------- one worker
class SceneRenderer:
    """Builds and renders the scenes of a data set in one pybullet DIRECT client (one per process)."""

    def __init__(self, params: GenerationParams) -> None:
        import pybullet as p

        from sim_bridge.objects import ObjectCatalog

        self.params = params
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect in DIRECT mode")
        self.catalog = ObjectCatalog.from_source(params.source, params.split, params.objects_dir)
        self.intrinsics = params.intrinsics()
        self.object_rgbas = [s.primitive.rgba for s in self.catalog.specs if s.primitive is not None]
        self._scene_log = logging.getLogger("sim_bridge.scene")
        self._scene_log_level = self._scene_log.level
        self._scene_log.setLevel(logging.ERROR)  # objects that fall off are counted in the metadata instead

    def close(self) -> None:
        import pybullet as p

        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1
            self._scene_log.setLevel(self._scene_log_level)

    def _build_scene(self, rng: np.random.Generator) -> tuple[Any, list[Any], dict[str, Any]]:
        """A random table + bin + objects in the reset world; returns (static world, placed objects, meta)."""
        from sim_bridge.objects import ObjectCatalog
        from sim_bridge.scene import BinConfig, SceneConfig, TableConfig, populate_scene_detailed, reset_world

        rnd = self.params.randomization
        size = np.array([rng.uniform(*rnd.table_size_x), rng.uniform(*rnd.table_size_y)])
        centre = np.array([0.5, 0.0])
        thickness = rng.uniform(*rnd.table_thickness)
        floor_z = -rng.uniform(*rnd.table_height)
        solid = bool(rng.uniform() < rnd.solid_table_probability)
        rgba = random_table_rgba(rng, self.object_rgbas, rnd.table_from_object_colour_probability)
        table = TableConfig(size_x=float(size[0]), size_y=float(size[1]), center_xy=(0.5, 0.0),
                            thickness=float(thickness),
                            height_below=float(-floor_z - thickness - 1e-6) if solid else 0.0, rgba=rgba)
        side = int(rng.integers(4))  # the bin stands just beside one edge of the table, below its top
        axis, sign = side // 2, (1.0 if side % 2 else -1.0)
        bin_xy = centre.copy()
        bin_xy[axis] += sign * (size[axis] / 2.0 + 0.2 + rng.uniform(0.0, 0.2))
        bin_xy[1 - axis] += rng.uniform(-0.5, 0.5) * size[1 - axis]
        bin_cfg = BinConfig(center_xy=(float(bin_xy[0]), float(bin_xy[1])))
        scale = rng.uniform(*rnd.object_scale)
        catalog = ObjectCatalog(tuple(replace(s, scale=s.scale * scale) for s in self.catalog.specs))
        num = int(rng.integers(rnd.num_objects[0], rnd.num_objects[1] + 1))
        scene_type = "pile" if rng.uniform() < rnd.pile_probability else "packed"
        half = np.array([rng.uniform(*rnd.spawn_half_extent), rng.uniform(*rnd.spawn_half_extent)])
        room = np.maximum(size / 2.0 - half - 0.05, 0.0)
        spawn = centre + rng.uniform(-1.0, 1.0, size=2) * room
        drop = rng.uniform(*rnd.drop_height)
        for attempt in range(MAX_SCENE_TRIES):
            world = reset_world(self.client, table, bin_cfg, floor_z=float(floor_z))
            config = SceneConfig(scene_type=scene_type, num_objects=num, seed=int(rng.integers(2 ** 31)),
                                 source=self.params.source, split=self.params.split,
                                 objects_dir=self.params.objects_dir,
                                 spawn_center_xy=(float(spawn[0]), float(spawn[1])),
                                 spawn_half_extents=(float(half[0]), float(half[1])), drop_height=float(drop),
                                 settle_time=rnd.settle_time)
            result = populate_scene_detailed(self.client, config, table, catalog)
            if result.objects:
                break
        meta = {"scene_type": scene_type, "num_requested": num, "num_placed": len(result.objects),
                "num_dropped": len(result.dropped), "object_scale": float(scale),
                "table": {"size": [float(v) for v in size], "center": [0.5, 0.0], "thickness": float(thickness),
                          "solid": solid, "rgba": list(rgba), "floor_z": float(floor_z)},
                "bin_center": [float(v) for v in bin_xy], "layout_attempts": attempt + 1}
        return world, result.objects, meta

    def render_scene(self, scene_index: int) -> list[dict[str, np.ndarray]]:
        """All views of one scene, as the per-view arrays of a shard (names without the view suffix)."""
        import pybullet as p

        from sim_bridge.objects import body_aabb, split_of
        from sim_bridge.rendering import render

        params = self.params
        rnd = params.randomization
        rng = scene_rng(params.seed, scene_index)
        world, objects, meta = self._build_scene(rng)
        if params.split != "all":
            wrong = [o.spec.key for o in objects if split_of(o.spec.key) != params.split]
            if wrong:
                raise RuntimeError(f"objects outside split {params.split!r} were placed: {wrong}")
        body_to_label = {o.body_id: o.label for o in objects}
        keys = np.array([o.spec.key for o in objects], dtype=str)
        centres = np.array([np.mean(body_aabb(self.client, o.body_id), axis=0) for o in objects]).reshape(-1, 3)
        min_pixels = max(5, int(1e-3 * params.width * params.height))
        views = []
        for view_id in range(params.views_per_scene):
            for attempt in range(MAX_VIEW_TRIES):
                position, quat, cam_info = sample_camera(rng, centres, np.array([0.5, 0.0, 0.0]), rnd)
                cap = render(self.client, self.intrinsics, position, quat, body_to_label,
                             renderer=p.ER_TINY_RENDERER)
                valid = np.isfinite(cap.depth)
                instances = np.where(valid, cap.instances, 0)
                counts = np.bincount(instances.ravel().astype(np.int64))[1:]
                if not objects or (counts.size and counts.max() >= min_pixels):
                    break
            semantic = sd.semantic_labels(cap.body_ids, cap.depth, instances, world.table_id)
            view_meta = dict(meta, camera=dict(cam_info, attempts=attempt + 1),
                             visible_objects=int(np.count_nonzero(counts >= 1)) if counts.size else 0)
            arrays = {
                "depth": sd.encode_depth(cap.depth),
                "instances": instances.astype(np.uint8),
                "semantic": semantic,
                "object_keys": keys,
                "camera_pose": np.concatenate([np.asarray(position, float), np.asarray(quat, float)]),
                "meta": np.array(json.dumps(_rounded(view_meta), sort_keys=True)),
            }
            if params.save_rgb:
                arrays["rgb"] = cap.rgb
            views.append(arrays)
        return views

    def make_shard(self, shard: int, out_dir: Path) -> tuple[int, list[str]]:
        """Render shard ``shard`` and write it atomically; returns (views written, object keys used)."""
        params = self.params
        n = params.shard_views(shard)
        first_view = shard * params.shard_size
        first_scene = first_view // params.views_per_scene
        views: list[dict[str, np.ndarray]] = []
        scene_ids: list[int] = []
        view_ids: list[int] = []
        for s in range(first_scene, first_scene + n // params.views_per_scene):
            for v, arrays in enumerate(self.render_scene(s)):
                views.append(arrays)
                scene_ids.append(s)
                view_ids.append(v)
        intr = self.intrinsics
        row = [intr.fx, intr.fy, intr.cx, intr.cy, float(intr.width), float(intr.height)]
        used = sorted({str(k) for arrays in views for k in arrays["object_keys"]})
        members: dict[str, np.ndarray] = {
            "format_version": np.array(sd.FORMAT_VERSION, dtype=np.int64),
            "num_views": np.array(len(views), dtype=np.int64),
            "depth_unit_m": np.array(sd.DEPTH_UNIT_M, dtype=np.float64),
            "intrinsics": np.array([row] * len(views), dtype=np.float64).reshape(-1, 6),
            "scene_ids": np.array(scene_ids, dtype=np.int64),
            "view_ids": np.array(view_ids, dtype=np.int64),
            "shard_keys": np.array(used, dtype=str),
        }
        for i, arrays in enumerate(views):
            for name, value in arrays.items():
                members[f"{name}_{i:04d}"] = value
        sd.write_npz_atomic(out_dir / sd.shard_name(shard), members)
        return len(views), used


def _rounded(value: Any, digits: int = 6) -> Any:
    """Floats rounded (JSON metadata stays short and stable)."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, digits) for v in value]
    return value


# Per-process state of the pool workers.
_WORKER: SceneRenderer | None = None


def _worker_init(params: GenerationParams) -> None:
    global _WORKER
    _WORKER = SceneRenderer(params)


def _worker_shard(task: tuple[int, str]) -> tuple[int, int, list[str]]:
    shard, out_dir = task
    assert _WORKER is not None, "worker not initialised"
    n, keys = _WORKER.make_shard(shard, Path(out_dir))
    return shard, n, keys


# ------------------------------------------------------------------------------------------------- driver
def _existing_shard(path: Path, expected_views: int) -> list[str] | None:
    """The object keys of a finished shard with the expected number of views, else None."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            if sd.shard_num_views(npz) != expected_views or int(npz["format_version"]) != sd.FORMAT_VERSION:
                return None
            return [str(k) for k in npz["shard_keys"]]
    except Exception as exc:  # a damaged file is re-rendered
        LOG.warning("shard %s is unreadable (%s); rendering it again", path, exc)
        return None


def _check_manifest(out_dir: Path, params: GenerationParams) -> None:
    manifest = out_dir / sd.MANIFEST_NAME
    if not manifest.is_file():
        return
    old = json.loads(manifest.read_text()).get("params", {})
    old.pop("num_scenes", None)
    new = json.loads(json.dumps(params.identity()))
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"{out_dir} holds a data set made with other parameters ({', '.join(diff)}); "
                         "use another folder or resume=False")


def _write_manifest(out_dir: Path, params: GenerationParams, shard_keys: dict[int, list[str]],
                    complete: bool) -> None:
    from sim_bridge.objects import split_of

    keys = sorted({k for ks in shard_keys.values() for k in ks})
    sources: dict[str, int] = {}
    for k in keys:
        sources[k.split("/", 1)[0]] = sources.get(k.split("/", 1)[0], 0) + 1
    intr = params.intrinsics()
    info = {
        "generator": "sim_bridge.datasets.uois", "generator_version": GENERATOR_VERSION,
        "format_version": sd.FORMAT_VERSION, "complete": complete,
        "params": json.loads(json.dumps(asdict(params))),
        "num_scenes": params.num_scenes, "num_views": params.num_views, "num_shards": params.num_shards,
        "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width,
                       "height": intr.height},
        "depth_unit_m": sd.DEPTH_UNIT_M,
        "classes": {"background": sd.BACKGROUND, "table": sd.TABLE, "object": sd.OBJECT},
        "objects": {"split": params.split, "source": params.source, "num_used": len(keys),
                    "used_per_source": sources, "splits_of_used": sorted({split_of(k) for k in keys}),
                    "keys": keys},
        "shards": [{"file": sd.shard_name(k), "num_views": params.shard_views(k)} for k in sorted(shard_keys)],
    }
    tmp = out_dir / f"{sd.MANIFEST_NAME}.tmp{os.getpid()}"
    tmp.write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, out_dir / sd.MANIFEST_NAME)


def _run_shards(params: GenerationParams, out_dir: Path, todo: list[int], workers: int
                ) -> Iterator[tuple[int, int, list[str]]]:
    """Render the shards in ``todo``: in this process for one worker, else in a spawn-started Pool."""
    if workers <= 1 or len(todo) <= 1:
        renderer = SceneRenderer(params)
        try:
            for shard in todo:
                n, keys = renderer.make_shard(shard, out_dir)
                yield shard, n, keys
        finally:
            renderer.close()
        return
    with spawn_pool(min(workers, len(todo)), _worker_init, (params,)) as pool:
        yield from pool.imap_unordered(_worker_shard, [(k, str(out_dir)) for k in todo], chunksize=1)


def generate(out_dir: str | Path, num_scenes: int, views_per_scene: int = 2, width: int = 320, height: int = 240,
             seed: int = 0, workers: int = 2, shard_size: int = 32, split: str = "train", resume: bool = True,
             source: str = "mixed", objects_dir: str | None = None, save_rgb: bool = False,
             randomization: SceneRandomization = SceneRandomization(), progress: bool = True) -> GenerationReport:
    """Render ``num_scenes`` x ``views_per_scene`` views into ``out_dir`` (shards + manifest.json).

    ``resume`` keeps finished shards that have the expected number of views (the manifest's other parameters must
    match, else ValueError); ``resume=False`` renders every shard again. ``workers`` processes render shards in
    parallel, each with its own pybullet client. ``progress`` shows a tqdm bar over views.
    """
    params = GenerationParams(num_scenes=int(num_scenes), views_per_scene=int(views_per_scene), width=int(width),
                              height=int(height), seed=int(seed), shard_size=int(shard_size), split=split,
                              source=source, objects_dir=None if objects_dir is None else str(objects_dir),
                              save_rgb=bool(save_rgb), randomization=randomization)
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(f"{sd.SHARD_PREFIX}*.npz.tmp*"):
        stale.unlink()
    if resume:
        _check_manifest(out, params)
    done: dict[int, list[str]] = {}
    if resume:
        for k in range(params.num_shards):
            keys = _existing_shard(out / sd.shard_name(k), params.shard_views(k))
            if keys is not None:
                done[k] = keys
    todo = [k for k in range(params.num_shards) if k not in done]
    _write_manifest(out, params, done, complete=not todo)
    skipped_views = sum(params.shard_views(k) for k in done)
    started = time.perf_counter()
    written = 0
    from tqdm import tqdm

    with tqdm(total=params.num_views, initial=skipped_views, unit="view", disable=not progress,
              desc=f"uois {params.split}", dynamic_ncols=True) as bar:
        for shard, n, keys in _run_shards(params, out, todo, int(workers)):
            done[shard] = keys
            written += n
            bar.update(n)
    seconds = time.perf_counter() - started
    _write_manifest(out, params, done, complete=True)
    size = sum((out / sd.shard_name(k)).stat().st_size for k in done)
    return GenerationReport(out_dir=out, num_views=params.num_views, num_shards=params.num_shards,
                            shards_written=len(todo), shards_skipped=params.num_shards - len(todo),
                            seconds=seconds, views_per_second=written / seconds if written and seconds > 0 else 0.0,
                            bytes_on_disk=size)


# ------------------------------------------------------------------------------------------------- CLI
def parse_size(text: str) -> tuple[int, int]:
    """argparse type for WIDTHxHEIGHT."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must look like WIDTHxHEIGHT (320x240), got {text!r}") from exc
    return w, h


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="graspseg-gen-uois", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder (shards + manifest.json)")
    ap.add_argument("--scenes", type=int, required=True, help="number of scenes")
    ap.add_argument("--views", type=int, default=2, help="camera views per scene (default 2)")
    ap.add_argument("--size", type=parse_size, default=(320, 240), help="image WIDTHxHEIGHT (default 320x240)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--shard-size", type=int, default=32, help="views per shard (multiple of --views; default 32)")
    ap.add_argument("--split", choices=SPLIT_CHOICES, default="train", help="object split (default train)")
    ap.add_argument("--source", choices=SOURCE_CHOICES, default="mixed", help="object source (default mixed)")
    ap.add_argument("--objects-dir", default=None, help="folder of URDFs (only with --source dir)")
    ap.add_argument("--min-objects", type=int, default=1)
    ap.add_argument("--max-objects", type=int, default=25)
    ap.add_argument("--rgb", action="store_true", help="also store the RGB images")
    ap.add_argument("--no-resume", action="store_true", help="render every shard again")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    exit_on_sigterm()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        rnd = SceneRandomization(num_objects=(args.min_objects, args.max_objects))
        report = generate(args.out, args.scenes, views_per_scene=args.views, width=args.size[0],
                          height=args.size[1], seed=args.seed, workers=args.workers, shard_size=args.shard_size,
                          split=args.split, resume=not args.no_resume, source=args.source,
                          objects_dir=args.objects_dir, save_rgb=args.rgb, randomization=rnd,
                          progress=not args.no_progress)
    except ValueError as exc:
        print(f"graspseg-gen-uois: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"out": str(report.out_dir), "views": report.num_views, "shards": report.num_shards,
                      "shards_written": report.shards_written, "shards_skipped": report.shards_skipped,
                      "seconds": round(report.seconds, 1), "views_per_second": round(report.views_per_second, 2),
                      "megabytes": round(report.bytes_on_disk / 1e6, 1)}))
    return 0


if __name__ == "__main__":
    # Re-import under the package name so that pool workers (spawn) unpickle sim_bridge.datasets.uois, not __main__.
    from sim_bridge.datasets import uois as _module

    raise SystemExit(_module.main())
