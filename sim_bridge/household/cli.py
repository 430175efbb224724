"""``python -m sim_bridge.household list | build | export | check``: the catalogue, prebuilding the cache, a plain URDF
folder, and the physical check (build, drop on a plane, report decomposition time and rest).

``build`` generates the missing instances in parallel, in a spawn pool of ``--workers`` processes or, with
``--ray ADDRESS`` (``local`` starts a local Ray), as Ray tasks that return the files for this process to write.
Either way an instance's files are the same bytes.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from sim_bridge.household.catalog import (CATEGORIES, HOUSEHOLD_SPLITS, NOVEL_CATEGORIES, default_root,
                                          household_split, instance_keys, parse_key)
from sim_bridge.household.files import BuildResult, build_object, object_dir, object_files, urdf_path, write_object

DEFAULT_PER_CATEGORY = 40
RAY_HINT = "pip install 'graspseg_ros[ray]'"


def _no_setup() -> None:
    """Pool worker initializer: nothing to prepare (spawned workers import what they need)."""


def _build_task(args: tuple[str, str]) -> BuildResult:
    key, root = args
    return build_object(key, root)


def import_ray() -> Any:
    """The ``ray`` module; ImportError naming the extra to install when it is missing."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"--ray needs Ray, which is not installed: {RAY_HINT}") from exc
    return ray


def build_with_ray(keys: Sequence[str], root: Path, address: str, num_cpus: int | None = None) -> list[BuildResult]:
    """Build the instances as Ray tasks (``address`` 'local' starts a local Ray of ``num_cpus`` CPUs unless one is
    running already); the tasks return the files and this process writes them below ``root``."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=num_cpus, include_dashboard=False, logging_level="ERROR")
        else:
            ray.init(address=address, logging_level="ERROR")
        started = True
    try:
        task = ray.remote(num_cpus=1)(object_files)
        pending = [task.remote(key) for key in keys]
        results = []
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            built = ray.get(done[0])
            results.append(BuildResult(built.key, write_object(root, built), True, built.decomposition_s))
            _progress(len(results), len(keys), results[-1])
        return results
    finally:
        if started:
            ray.shutdown()


def _progress(done: int, total: int, result: BuildResult) -> None:
    print(f"[{done}/{total}] {result.key}  decomposition {result.decomposition_s:.2f} s", flush=True)


def build_keys(keys: Sequence[str], root: Path, workers: int = 2, ray_address: str | None = None
               ) -> list[BuildResult]:
    """Generate the instances whose URDF is missing below ``root``; one result per missing key (``generated`` is
    False where another process wrote the object first)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    missing = [k for k in keys if not urdf_path(root, k).is_file()]
    if not missing:
        return []
    if ray_address:
        return build_with_ray(missing, root, ray_address, num_cpus=workers)
    results: list[BuildResult] = []
    if workers == 1:
        for key in missing:
            results.append(build_object(key, root))
            _progress(len(results), len(missing), results[-1])
        return results
    from sim_bridge.datasets.worker_pool import spawn_pool

    with spawn_pool(min(workers, len(missing)), _no_setup) as pool:
        for result in pool.imap_unordered(_build_task, [(k, str(root)) for k in missing]):
            results.append(result)
            _progress(len(results), len(missing), result)
    return results


def export_split(dest: Path, keys: Sequence[str], root: Path) -> int:
    """Copy the (built) instances' folders to ``dest/<category>/<NNNN>/``; the number copied."""
    for key in keys:
        shutil.copytree(object_dir(root, key), object_dir(dest, key), dirs_exist_ok=True)
    return len(keys)


def _selected_keys(args: argparse.Namespace) -> list[str]:
    keys = instance_keys(args.per_category, args.split)
    if args.categories:
        wanted = [c.strip() for c in args.categories.split(",") if c.strip()]
        unknown = [c for c in wanted if c not in CATEGORIES]
        if unknown:
            raise ValueError(f"unknown household categories {unknown}; known: {', '.join(CATEGORIES)}")
        keys = [k for k in keys if parse_key(k)[0] in wanted]
    if not keys:
        raise ValueError(f"no household instances in split {args.split!r} with {args.per_category} per category")
    return keys


def _list(args: argparse.Namespace) -> int:
    keys = instance_keys(args.per_category)
    counts = {c: {s: 0 for s in HOUSEHOLD_SPLITS} for c in CATEGORIES}
    for key in keys:
        counts[parse_key(key)[0]][household_split(key)] += 1
    print(f"{'category':12s} {'kind':6s} " + " ".join(f"{s:>6s}" for s in HOUSEHOLD_SPLITS))
    for category, by_split in counts.items():
        kind = "novel" if category in NOVEL_CATEGORIES else "seen"
        print(f"{category:12s} {kind:6s} " + " ".join(f"{by_split[s]:6d}" for s in HOUSEHOLD_SPLITS))
    totals = [sum(c[s] for c in counts.values()) for s in HOUSEHOLD_SPLITS]
    print(f"{'total':12s} {'':6s} " + " ".join(f"{t:6d}" for t in totals)
          + f"   ({args.per_category} per category, cache {_root(args)})")
    return 0


def _root(args: argparse.Namespace) -> Path:
    return Path(args.root).expanduser() if args.root else default_root()


def _build(args: argparse.Namespace) -> int:
    root = _root(args)
    keys = _selected_keys(args)
    start = time.perf_counter()
    results = build_keys(keys, root, args.workers, args.ray)
    seconds = sum(r.decomposition_s for r in results)
    print(f"{len(results)} generated, {len(keys) - len(results)} already cached, in {root} "
          f"({time.perf_counter() - start:.1f} s; decomposition {seconds:.1f} s in all)")
    return 0


def _export(args: argparse.Namespace) -> int:
    root = _root(args)
    keys = _selected_keys(args)
    build_keys(keys, root, args.workers, args.ray)
    count = export_split(Path(args.dest).expanduser(), keys, root)
    print(f"{count} objects of split {args.split!r} in {args.dest}; use them with --objects-dir {args.dest} "
          f"--split all (the 'dir' source splits a folder by its own keys)")
    return 0


def _check(args: argparse.Namespace) -> int:
    from sim_bridge.household.check import drop_check
    from sim_bridge.household.catalog import household_object
    from sim_bridge.objects import ObjectSpec

    root = _root(args)
    keys = _selected_keys(args)
    built = {r.key: r for r in build_keys(keys, root, args.workers, args.ray)}
    by_category: dict[str, list[tuple[float, bool]]] = {}
    for key in keys:
        drop = drop_check(ObjectSpec(key, "household", household_split(key), urdf_path(root, key), None, 1.0),
                          args.seconds)
        seconds = built[key].decomposition_s if key in built else float("nan")
        ok = drop.at_rest and not drop.sunk
        by_category.setdefault(parse_key(key)[0], []).append((seconds, ok))
        print(f"{key:28s} {household_object(key).variant:12s} decomposition {seconds:5.2f} s  "
              f"speed {drop.speed * 1000.0:7.3f} mm/s  angular {drop.angular_speed:6.3f} rad/s  "
              f"lowest {drop.lowest * 1000.0:6.2f} mm  {'ok' if ok else 'FAIL'}", flush=True)
    print(f"{'category':12s} {'mean s':>7s} {'max s':>7s}  at rest")
    for category, rows in by_category.items():
        times = [t for t, _ in rows]
        at_rest = sum(ok for _, ok in rows)
        print(f"{category:12s} {sum(times) / len(times):7.2f} {max(times):7.2f}  {at_rest}/{len(rows)}")
    failed = sum(not ok for rows in by_category.values() for _, ok in rows)
    print(f"{len(keys) - failed}/{len(keys)} at rest after {args.seconds:g} s without sinking")
    return 0 if failed == 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bridge.household", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, split_default in (("list", None), ("build", "all"), ("export", "test"), ("check", "all")):
        cmd = sub.add_parser(name)
        if name == "export":
            cmd.add_argument("dest", help="folder to write <category>/<NNNN>/model.urdf into")
        if name == "check":
            cmd.add_argument("--seconds", type=float, default=3.0, help="sim time after the drop (default 3)")
        per_category = 3 if name == "check" else DEFAULT_PER_CATEGORY
        cmd.add_argument("--per-category", type=int, default=per_category,
                         help=f"instances 0..N-1 of every category (default {per_category})")
        cmd.add_argument("--root", default=None, help="cache folder (default $GRASPSEG_HOUSEHOLD_DIR or "
                                                      "~/.cache/graspseg_ros/household/<version>)")
        if split_default is None:
            continue
        cmd.add_argument("--split", choices=HOUSEHOLD_SPLITS + ("all",), default=split_default)
        cmd.add_argument("--categories", default="", help="comma-separated subset of the categories")
        cmd.add_argument("--workers", type=int, default=2, help="processes (or Ray CPUs with --ray local)")
        cmd.add_argument("--ray", default=None, metavar="ADDRESS",
                         help=f"build as Ray tasks on this cluster ('local': start one here; {RAY_HINT})")
    args = parser.parse_args(argv)
    try:
        return {"list": _list, "build": _build, "export": _export, "check": _check}[args.command](args)
    except (ValueError, ImportError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
