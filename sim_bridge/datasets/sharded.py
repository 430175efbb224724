"""The sharded, resumable, multi-process generation that every data generator of `sim_bridge.datasets` shares.

A data set is ``num_scenes`` scenes x ``views_per_scene`` views; shard ``k`` holds views [k * shard_size, (k + 1) *
shard_size), so no scene straddles two shards. Scene ``s`` draws from a random stream of (seed, s) alone and shards
are written atomically with fixed zip timestamps, so a set is byte-identical whatever the number of workers.
`generate` keeps the finished shards of an earlier call with the same parameters (``num_scenes`` may grow), refuses
a folder made with others, runs the rest in spawn-started worker processes and keeps ``manifest.json`` current.
A generator is a `ShardGenerator` subclass: it makes the views of one scene; this module does the rest.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Mapping, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.segmentation import data as sd
from sim_bridge.datasets.worker_pool import exit_on_sigterm, spawn_pool
from sim_bridge.objects import SOURCES, SPLIT_CHOICES

LOG = logging.getLogger(__name__)

SOURCE_CHOICES = SOURCES


def scene_rng(seed: int, scene_index: int, salt: int) -> np.random.Generator:
    """The random stream of one scene (independent of which worker makes it); ``salt`` tells generators apart."""
    return np.random.default_rng([int(seed), int(scene_index), int(salt)])


@dataclass(frozen=True)
class ShardedParams:
    """What every sharded data set is made of (a generator's parameters extend this; all of them determine the
    content, are stored in the manifest and checked on resume)."""

    scene_salt: ClassVar[int] = 0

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

    def __post_init__(self) -> None:
        for name in ("num_scenes", "views_per_scene", "shard_size"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v}")
        width, height = self.width, self.height
        if int(width) != width or int(height) != height or min(width, height) < 16:
            raise ValueError(f"image size must be integers >= 16, got {self.width}x{self.height}")
        if self.shard_size % self.views_per_scene:
            raise ValueError(f"shard_size ({self.shard_size}) must be a multiple of views_per_scene "
                             f"({self.views_per_scene}) so that no scene straddles two shards")
        if self.split not in SPLIT_CHOICES:
            raise ValueError(f"split {self.split!r} is not one of {SPLIT_CHOICES}")
        if self.source not in SOURCE_CHOICES:
            raise ValueError(f"source {self.source!r} is not one of {SOURCE_CHOICES}")
        if (self.source == "dir") != (self.objects_dir is not None):
            raise ValueError("objects_dir is needed with source 'dir' and only then")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed}")

    @property
    def num_views(self) -> int:
        return self.num_scenes * self.views_per_scene

    @property
    def num_shards(self) -> int:
        return -(-self.num_views // self.shard_size)

    def shard_views(self, shard: int) -> int:
        """Number of views in shard ``shard``."""
        return min(self.shard_size, self.num_views - shard * self.shard_size)

    def shard_scenes(self, shard: int) -> range:
        """The scene indices of shard ``shard``."""
        first = shard * self.shard_size // self.views_per_scene
        return range(first, first + self.shard_views(shard) // self.views_per_scene)

    def scene_rng(self, scene_index: int) -> np.random.Generator:
        return scene_rng(self.seed, scene_index, self.scene_salt)

    def intrinsics(self) -> CameraIntrinsics:
        """RealSense-D435-like pinhole scaled to the image size."""
        return CameraIntrinsics.realsense_d435(int(self.width), int(self.height))

    @classmethod
    def identity_of(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        """The parameters (as stored in a manifest) that must match for shards to be reused: all but num_scenes."""
        d = dict(params)
        d.pop("num_scenes", None)
        return d

    def identity(self) -> dict[str, Any]:
        return self.identity_of(json.loads(json.dumps(asdict(self))))


@dataclass
class ShardResult:
    """What one worker did for one shard: views written, object keys, counts (deterministic) and the seconds its
    steps took; ``skipped``: not started (time limit)."""

    shard: int
    num_views: int
    keys: list[str]
    counts: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    skipped: bool = False


@dataclass
class GenerationReport:
    """What a `generate` call did. ``counts`` and ``worker_seconds`` cover this call's shards (all workers
    together), ``totals`` every shard of the set; rates are per wall-clock second of this call."""

    out_dir: Path
    num_views: int
    num_shards: int
    shards_written: int
    shards_skipped: int
    shards_left: int
    seconds: float
    views_written: int
    bytes_on_disk: int
    counts: dict[str, Any]
    worker_seconds: dict[str, float]
    totals: dict[str, Any]

    def per_second(self, count: str) -> float:
        value = self.views_written if count == "views" else self.counts.get(count, 0)
        return value / self.seconds if value and self.seconds > 0 else 0.0

    @property
    def views_per_second(self) -> float:
        return self.per_second("views")


def merge_counts(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Sum two count dictionaries (nested dictionaries key by key)."""
    out = dict(a)
    for k, v in b.items():
        out[k] = merge_counts(out.get(k, {}), v) if isinstance(v, dict) else out.get(k, 0) + v
    return out


def rounded(value: Any, digits: int = 6) -> Any:
    """Floats rounded (JSON metadata stays short and stable)."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    return value


class ShardGenerator:
    """Makes the shards of one data set in one process. A subclass names itself in the manifest (``GENERATOR``,
    ``GENERATOR_VERSION``), may add version members to its shards (``SHARD_VERSIONS``, checked on resume), a
    ``shard_stats`` member of counts (their sums are the manifest's ``totals``: ``WRITES_COUNTS``) and a per-call
    record to the manifest (``RECORDS_RUNS``), and implements `scene_views`."""

    GENERATOR: ClassVar[str]
    GENERATOR_VERSION: ClassVar[int] = 1
    PROGRESS_LABEL: ClassVar[str] = "views"
    SHARD_VERSIONS: ClassVar[Mapping[str, int]] = {}
    WRITES_COUNTS: ClassVar[bool] = False
    RECORDS_RUNS: ClassVar[bool] = False

    def __init__(self, params: ShardedParams) -> None:
        self.params = params
        self.intrinsics = params.intrinsics()
        self.seconds: dict[str, float] = {}  # time per step of scene making, summed over this worker's scenes

    def close(self) -> None:
        pass

    def scene_views(self, scene_index: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
        """The per-view shard arrays of one scene (names without the view suffix) and its counts."""
        raise NotImplementedError

    # ---------------------------------------------------------------------------------------- manifest hooks
    @classmethod
    def manifest_fields(cls, params: Any, keys: Sequence[str]) -> dict[str, Any]:
        """Fields of this generator's manifest beside the common ones (a dict value merges into the common one)."""
        return {}

    @classmethod
    def run_record(cls, workers: int, report: GenerationReport) -> dict[str, Any]:
        """The manifest's record of one call that wrote shards (``RECORDS_RUNS``)."""
        return {"workers": int(workers), "shards": report.shards_written, "views": report.views_written,
                "seconds": round(report.seconds, 1)}

    @classmethod
    def progress_postfix(cls, counts: Mapping[str, Any]) -> dict[str, Any]:
        return {}

    # ----------------------------------------------------------------------------------------------- shards
    def make_shard(self, shard: int, out_dir: Path) -> ShardResult:
        """Make shard ``shard`` and write it atomically."""
        params = self.params
        before = dict(self.seconds)
        views: list[dict[str, np.ndarray]] = []
        scene_ids: list[int] = []
        view_ids: list[int] = []
        counts: dict[str, Any] = {}
        for s in params.shard_scenes(shard):
            scene_views, scene_counts = self.scene_views(s)
            counts = merge_counts(counts, scene_counts)
            for v, arrays in enumerate(scene_views):
                views.append(arrays)
                scene_ids.append(s)
                view_ids.append(v)
        intr = self.intrinsics
        row = [intr.fx, intr.fy, intr.cx, intr.cy, float(intr.width), float(intr.height)]
        used = sorted({str(k) for arrays in views for k in arrays["object_keys"]})
        members: dict[str, np.ndarray] = {"format_version": np.array(sd.FORMAT_VERSION, dtype=np.int64)}
        for name, version in self.SHARD_VERSIONS.items():
            members[name] = np.array(version, dtype=np.int64)
        members.update({
            "num_views": np.array(len(views), dtype=np.int64),
            "depth_unit_m": np.array(sd.DEPTH_UNIT_M, dtype=np.float64),
            "intrinsics": np.array([row] * len(views), dtype=np.float64).reshape(-1, 6),
            "scene_ids": np.array(scene_ids, dtype=np.int64),
            "view_ids": np.array(view_ids, dtype=np.int64),
            "shard_keys": np.array(used, dtype=str),
        })
        if self.WRITES_COUNTS:
            counts["views"] = len(views)
            members["shard_stats"] = np.array(json.dumps(counts, sort_keys=True))
        for i, arrays in enumerate(views):
            for name, value in arrays.items():
                members[f"{name}_{i:04d}"] = value
        sd.write_npz_atomic(out_dir / sd.shard_name(shard), members)
        seconds = {k: v - before.get(k, 0.0) for k, v in self.seconds.items()}
        return ShardResult(shard, len(views), used, counts, seconds)


# ---------------------------------------------------------------------------------------------------- workers
_WORKER: ShardGenerator | None = None  # the generator of a pool worker process


def _worker_init(generator: type[ShardGenerator], params: ShardedParams) -> None:
    global _WORKER
    _WORKER = generator(params)


def _expired(deadline: float | None) -> bool:
    return deadline is not None and time.time() >= deadline


def _worker_shard(task: tuple[int, str, float | None]) -> ShardResult:
    shard, out_dir, deadline = task
    assert _WORKER is not None, "worker not initialised"
    if _expired(deadline):
        return ShardResult(shard, 0, [], skipped=True)
    return _WORKER.make_shard(shard, Path(out_dir))


def _run_shards(generator: type[ShardGenerator], params: ShardedParams, out_dir: Path, todo: list[int],
                workers: int, deadline: float | None) -> Iterator[ShardResult]:
    """Make the shards in ``todo``: in this process for one worker, else in a spawn-started pool."""
    if workers <= 1 or len(todo) <= 1:
        worker = generator(params)
        try:
            for shard in todo:
                yield ShardResult(shard, 0, [], skipped=True) if _expired(deadline) else worker.make_shard(
                    shard, out_dir)
        finally:
            worker.close()
        return
    with spawn_pool(min(workers, len(todo)), _worker_init, (generator, params)) as pool:
        yield from pool.imap_unordered(_worker_shard, [(k, str(out_dir), deadline) for k in todo], chunksize=1)


# --------------------------------------------------------------------------------------------------- manifest
def _finished_shard(generator: type[ShardGenerator], path: Path, expected_views: int
                    ) -> tuple[list[str], dict[str, Any]] | None:
    """(object keys, counts) of a finished shard with the expected number of views and versions, else None."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            versions = {"format_version": sd.FORMAT_VERSION, **generator.SHARD_VERSIONS}
            if sd.shard_num_views(npz) != expected_views or any(int(npz[k]) != v for k, v in versions.items()):
                return None
            counts = json.loads(str(npz["shard_stats"])) if generator.WRITES_COUNTS else {}
            return [str(k) for k in npz["shard_keys"]], counts
    except Exception as exc:  # a damaged file is made again
        LOG.warning("shard %s is unreadable (%s); making it again", path, exc)
        return None


def _check_manifest(generator: type[ShardGenerator], out_dir: Path, params: ShardedParams) -> list[dict[str, Any]]:
    """Raise if ``out_dir`` holds a data set of another generator or other parameters; returns its run records."""
    manifest = out_dir / sd.MANIFEST_NAME
    if not manifest.is_file():
        return []
    info = json.loads(manifest.read_text())
    if info.get("generator") != generator.GENERATOR:
        raise ValueError(f"{out_dir} holds a data set of another generator ({info.get('generator')})")
    old = params.identity_of(info.get("params", {}))
    new = params.identity()
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"{out_dir} holds a data set made with other parameters ({', '.join(diff)}); "
                         "use another folder or resume=False")
    return list(info.get("runs", []))


def _write_manifest(generator: type[ShardGenerator], out_dir: Path, params: ShardedParams,
                    done: Mapping[int, tuple[list[str], dict[str, Any]]], runs: list[dict[str, Any]]
                    ) -> dict[str, Any]:
    from sim_bridge.objects import split_of

    keys = sorted({k for ks, _ in done.values() for k in ks})
    totals: dict[str, Any] = {}
    for _, counts in done.values():
        totals = merge_counts(totals, counts)
    intr = params.intrinsics()
    info: dict[str, Any] = {
        "generator": generator.GENERATOR, "generator_version": generator.GENERATOR_VERSION,
        "format_version": sd.FORMAT_VERSION, "complete": len(done) == params.num_shards,
        "params": json.loads(json.dumps(asdict(params))),
        "num_scenes": params.num_scenes, "num_views": params.num_views, "num_shards": params.num_shards,
        "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width,
                       "height": intr.height},
        "depth_unit_m": sd.DEPTH_UNIT_M,
        "classes": {"background": sd.BACKGROUND, "table": sd.TABLE, "object": sd.OBJECT},
        "objects": {"split": params.split, "source": params.source, "num_used": len(keys),
                    "splits_of_used": sorted({split_of(k) for k in keys}), "keys": keys},
        "shards": [{"file": sd.shard_name(k), "num_views": params.shard_views(k)} for k in sorted(done)],
    }
    for name, value in generator.manifest_fields(params, keys).items():
        info[name] = {**info[name], **value} if isinstance(value, dict) and name in info else value
    if generator.WRITES_COUNTS:
        info["totals"] = totals
    if generator.RECORDS_RUNS:
        info["runs"] = runs
    tmp = out_dir / f"{sd.MANIFEST_NAME}.tmp{os.getpid()}"
    tmp.write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, out_dir / sd.MANIFEST_NAME)
    return info


# ----------------------------------------------------------------------------------------------------- driver
def generate(generator: type[ShardGenerator], params: ShardedParams, out_dir: str | Path, workers: int = 2,
             resume: bool = True, max_minutes: float | None = None, progress: bool = True) -> GenerationReport:
    """Make the shards of ``params`` that ``out_dir`` lacks, with ``workers`` processes (each with its own pybullet
    client), and write ``manifest.json``.

    ``resume`` keeps finished shards (the manifest's other parameters must match, else ValueError); ``resume=False``
    makes every shard again. ``max_minutes``: no shard is started after that much wall time (the ones running
    finish); the manifest then lists the finished shards and says ``complete: false``, and a later call completes
    the set. ``progress`` shows a tqdm bar over views.
    """
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be > 0, got {max_minutes}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(f"{sd.SHARD_PREFIX}*.npz.tmp*"):
        stale.unlink()
    runs = _check_manifest(generator, out, params) if resume else []
    done: dict[int, tuple[list[str], dict[str, Any]]] = {}
    if resume:
        for k in range(params.num_shards):
            found = _finished_shard(generator, out / sd.shard_name(k), params.shard_views(k))
            if found is not None:
                done[k] = found
    todo = [k for k in range(params.num_shards) if k not in done]
    _write_manifest(generator, out, params, done, runs)
    report = GenerationReport(out_dir=out, num_views=params.num_views, num_shards=params.num_shards,
                              shards_written=0, shards_skipped=params.num_shards - len(todo), shards_left=0,
                              seconds=0.0, views_written=0, bytes_on_disk=0, counts={}, worker_seconds={}, totals={})
    started = time.perf_counter()
    deadline = None if max_minutes is None else time.time() + 60.0 * float(max_minutes)
    from tqdm import tqdm

    with tqdm(total=params.num_views, initial=sum(params.shard_views(k) for k in done), unit="view",
              disable=not progress, desc=f"{generator.PROGRESS_LABEL} {params.split}", dynamic_ncols=True) as bar:
        for res in _run_shards(generator, params, out, todo, int(workers), deadline):
            if res.skipped:
                report.shards_left += 1
                continue
            done[res.shard] = (res.keys, res.counts)
            report.shards_written += 1
            report.views_written += res.num_views
            report.counts = merge_counts(report.counts, res.counts)
            report.worker_seconds = merge_counts(report.worker_seconds, res.seconds)
            bar.update(res.num_views)
            postfix = generator.progress_postfix(report.counts)
            if postfix:
                bar.set_postfix(**postfix)
    report.seconds = time.perf_counter() - started
    if report.shards_written and generator.RECORDS_RUNS:
        runs.append(generator.run_record(int(workers), report))
    report.totals = _write_manifest(generator, out, params, done, runs).get("totals", {})
    report.bytes_on_disk = sum((out / sd.shard_name(k)).stat().st_size for k in done)
    return report


# -------------------------------------------------------------------------------------------------------- CLI
def parse_size(text: str) -> tuple[int, int]:
    """argparse type for WIDTHxHEIGHT."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must look like WIDTHxHEIGHT (320x240), got {text!r}") from exc
    return w, h


def add_set_arguments(ap: argparse.ArgumentParser, defaults: ShardedParams, max_objects: int) -> None:
    """The options every generator has that say what the set holds (``defaults``: its default parameters)."""
    ap.add_argument("--out", required=True, help="output folder (shards + manifest.json)")
    ap.add_argument("--scenes", type=int, required=True, help="number of scenes")
    ap.add_argument("--views", type=int, default=defaults.views_per_scene,
                    help=f"camera views per scene (default {defaults.views_per_scene})")
    ap.add_argument("--size", type=parse_size, default=(defaults.width, defaults.height),
                    help=f"image WIDTHxHEIGHT (default {defaults.width}x{defaults.height})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--shard-size", type=int, default=defaults.shard_size,
                    help=f"views per shard (multiple of --views; default {defaults.shard_size})")
    ap.add_argument("--split", choices=SPLIT_CHOICES, default="train", help="object split (default train)")
    ap.add_argument("--source", choices=SOURCE_CHOICES, default="mixed", help="object source (default mixed)")
    ap.add_argument("--objects-dir", default=None, help="folder of URDFs (only with --source dir)")
    ap.add_argument("--min-objects", type=int, default=1)
    ap.add_argument("--max-objects", type=int, default=max_objects)


def add_run_arguments(ap: argparse.ArgumentParser, verb: str) -> None:
    """The options of how a call runs (``verb``: what the generator does to a shard, for the help)."""
    ap.add_argument("--rgb", action="store_true", help="also store the RGB images")
    ap.add_argument("--no-resume", action="store_true", help=f"{verb} every shard again")
    ap.add_argument("--no-progress", action="store_true")


def set_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of a generator's ``generate`` from the options of `add_set_arguments` and
    `add_run_arguments`."""
    return dict(views_per_scene=args.views, width=args.size[0], height=args.size[1], seed=args.seed,
                workers=args.workers, shard_size=args.shard_size, split=args.split, resume=not args.no_resume,
                source=args.source, objects_dir=args.objects_dir, save_rgb=args.rgb, progress=not args.no_progress)


def run_command(prog: str, run: Callable[[], dict[str, Any]]) -> int:
    """A generator's command: SIGTERM unwinds like Ctrl-C, logs go to stderr, ``run()`` makes the set and returns
    the summary printed as one JSON line; a ValueError is printed as a usage error (exit status 2)."""
    exit_on_sigterm()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        summary = run()
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0

