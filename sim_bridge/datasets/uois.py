"""`graspseg-gen-uois`: synthetic tabletop scenes for training unseen-object instance segmentation (TOD-like).

Every scene is a fresh pybullet DIRECT world: a table of random size, thickness, height and colour (top at z = 0),
the floor and the bin beside it, and 1-25 objects of one split of the object catalogue (procedural random_urdfs and
primitives by default; never the test split unless asked) dropped into a pile or packed upright. Each scene is seen
from ``views_per_scene`` free-floating cameras (no robot): the optical axis points at a point near the objects from
0.35-1.0 m away, tilted 0-40 degrees from straight down, with a random roll about the optical axis. The views are
rendered with pybullet's TinyRenderer and stored clean (depth, instances, 3-class semantics, intrinsics, pose) in
compressed shards; see graspseg_ros.segmentation.data for the format, the noise added at load time and the Dataset.
Sharding, resuming and the worker processes: `sim_bridge.datasets.sharded`.
"""
from __future__ import annotations

import argparse
import colorsys
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Sequence

import numpy as np

from graspseg_ros.segmentation import data as sd
from sim_bridge.datasets import sharded
from sim_bridge.datasets.sharded import GenerationReport, ShardedParams
from sim_bridge.datasets.tabletop import SceneRanges, TabletopGenerator


@dataclass(frozen=True)
class SceneRandomization(SceneRanges):
    """`SceneRanges` with wider defaults, and the table's (uniform unless said otherwise; lengths in m).

    table_size_x / _y; table_thickness; table_height: floor depth below the table top; solid_table_probability:
    chance the table is a block down to the floor (else a slab); table_from_object_colour_probability: chance the
    table takes a colour close to an object's (primitive) colour.
    """

    num_objects: tuple[int, int] = (1, 25)
    table_size_x: tuple[float, float] = (0.6, 1.4)
    table_size_y: tuple[float, float] = (0.6, 1.6)
    pile_probability: float = 0.6
    table_thickness: tuple[float, float] = (0.02, 0.06)
    table_height: tuple[float, float] = (0.6, 0.9)
    solid_table_probability: float = 0.3
    spawn_half_extent: tuple[float, float] = (0.06, 0.22)
    table_from_object_colour_probability: float = 0.3
    drop_height: tuple[float, float] = (0.05, 0.2)
    max_tilt_deg: float = 40.0
    object_scale: tuple[float, float] = (0.8, 1.25)
    camera_distance: tuple[float, float] = (0.35, 1.0)

    def __post_init__(self) -> None:
        self.check(("table_size_x", "table_size_y", "table_thickness", "table_height", "spawn_half_extent",
                    "drop_height", "object_scale", "camera_distance"),
                   ("pile_probability", "solid_table_probability", "table_from_object_colour_probability"))
        if self.table_height[0] <= self.table_thickness[1] + 0.25:
            raise ValueError("table_height must exceed the table thickness by more than the bin depth (0.25 m)")


@dataclass(frozen=True)
class GenerationParams(ShardedParams):
    """Everything that determines the content of a data set (stored in the manifest, checked on resume)."""

    scene_salt: ClassVar[int] = 0x55D15

    randomization: SceneRandomization = field(default_factory=SceneRandomization)


def random_table_rgba(rng: np.random.Generator, object_rgbas: Sequence[Sequence[float]], p_object: float
                      ) -> tuple[float, float, float, float]:
    """A table colour: with probability ``p_object`` close to one of ``object_rgbas``, else any hue/sat/value."""
    if object_rgbas and rng.uniform() < p_object:
        base = np.asarray(object_rgbas[int(rng.integers(len(object_rgbas)))][:3], dtype=float)
        rgb = np.clip(base + rng.normal(0.0, 0.05, size=3), 0.0, 1.0)
    else:
        rgb = np.asarray(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 1.0), rng.uniform(0.15, 1.0)))
    return (round(float(rgb[0]), 4), round(float(rgb[1]), 4), round(float(rgb[2]), 4), 1.0)


class SceneRenderer(TabletopGenerator):
    """Builds and renders the scenes of a data set in one pybullet DIRECT client (one per process)."""

    GENERATOR: ClassVar[str] = "sim_bridge.uois_data"  # the name manifests give this generator's sets
    PROGRESS_LABEL: ClassVar[str] = "uois"
    params: GenerationParams

    def __init__(self, params: GenerationParams) -> None:
        super().__init__(params)
        self.object_rgbas = [s.primitive.rgba for s in self.catalog.specs if s.primitive is not None]

    @classmethod
    def manifest_fields(cls, params: Any, keys: Sequence[str]) -> dict[str, Any]:
        sources: dict[str, int] = {}
        for k in keys:
            sources[k.split("/", 1)[0]] = sources.get(k.split("/", 1)[0], 0) + 1
        return {"objects": {"used_per_source": sources}}

    def build_scene(self, rng: np.random.Generator) -> tuple[Any, list[Any], dict[str, Any]]:
        """A random table + bin + objects in the reset world; returns (static world, placed objects, meta)."""
        from sim_bridge.scene import BinConfig, TableConfig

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
        world, objects, meta = self.place_objects(rng, rnd, table, spawn_margin_m=0.05, bin_cfg=bin_cfg,
                                                  floor_z=float(floor_z))
        meta.update(table={"size": [float(v) for v in size], "center": [0.5, 0.0], "thickness": float(thickness),
                           "solid": solid, "rgba": list(rgba), "floor_z": float(floor_z)},
                    bin_center=[float(v) for v in bin_xy])
        return world, objects, meta

    def render_scene(self, scene_index: int) -> list[dict[str, np.ndarray]]:
        """All views of one scene, as the per-view arrays of a shard (names without the view suffix)."""
        params = self.params
        rng = params.scene_rng(scene_index)
        world, objects, meta = self.build_scene(rng)
        keys = np.array([o.spec.key for o in objects], dtype=str)
        min_pixels = max(5, int(1e-3 * params.width * params.height))
        views = []
        for view in self.sample_views(rng, params.randomization, world, objects, min_pixels):
            view_meta = dict(meta, camera=view.camera, visible_objects=int(np.count_nonzero(view.counts[1:] >= 1)))
            arrays = {
                "depth": sd.encode_depth(view.capture.depth),
                "instances": view.instances.astype(np.uint8),
                "semantic": view.semantic,
                "object_keys": keys,
                "camera_pose": np.concatenate([np.asarray(view.position, float), np.asarray(view.quaternion, float)]),
                "meta": np.array(json.dumps(sharded.rounded(view_meta), sort_keys=True)),
            }
            if params.save_rgb:
                arrays["rgb"] = view.capture.rgb
            views.append(arrays)
        return views

    def scene_views(self, scene_index: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
        return self.render_scene(scene_index), {}


def generate(out_dir: str | Path, num_scenes: int, views_per_scene: int = 2, width: int = 320, height: int = 240,
             seed: int = 0, workers: int = 2, shard_size: int = 32, split: str = "train", resume: bool = True,
             source: str = "mixed", objects_dir: str | None = None, save_rgb: bool = False,
             randomization: SceneRandomization = SceneRandomization(), progress: bool = True) -> GenerationReport:
    """Render ``num_scenes`` x ``views_per_scene`` views into ``out_dir`` (shards + manifest.json);
    `sharded.generate` says how ``workers``, ``resume`` and ``progress`` work."""
    params = GenerationParams(num_scenes=int(num_scenes), views_per_scene=int(views_per_scene), width=int(width),
                              height=int(height), seed=int(seed), shard_size=int(shard_size), split=split,
                              source=source, objects_dir=None if objects_dir is None else str(objects_dir),
                              save_rgb=bool(save_rgb), randomization=randomization)
    return sharded.generate(SceneRenderer, params, out_dir, workers=workers, resume=resume, progress=progress)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="graspseg-gen-uois", description=__doc__.split("\n\n")[0])
    sharded.add_set_arguments(ap, GenerationParams(num_scenes=1), max_objects=25)
    sharded.add_run_arguments(ap, "render")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> dict[str, Any]:
        rnd = SceneRandomization(num_objects=(args.min_objects, args.max_objects))
        report = generate(args.out, args.scenes, randomization=rnd, **sharded.set_arguments(args))
        return {"out": str(report.out_dir), "views": report.num_views, "shards": report.num_shards,
                "shards_written": report.shards_written, "shards_skipped": report.shards_skipped,
                "seconds": round(report.seconds, 1), "views_per_second": round(report.views_per_second, 2),
                "megabytes": round(report.bytes_on_disk / 1e6, 1)}

    return sharded.run_command("graspseg-gen-uois", run)


if __name__ == "__main__":
    # Re-import under the package name so that pool workers (spawn) unpickle sim_bridge.datasets.uois, not __main__.
    from sim_bridge.datasets import uois as _module

    raise SystemExit(_module.main())
