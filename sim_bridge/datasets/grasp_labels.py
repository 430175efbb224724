"""`graspseg-gen-grasps`: physically validated grasp labels for training and scoring a grasp net (Jacquard-like).

Every scene is a fresh pybullet DIRECT world (the default table, top at z = 0, and the bin) with 1-15 objects of one
split of the object catalogue, dropped into a pile or packed upright, seen from ``views_per_scene`` cameras placed
like an eye-in-hand camera above the table (0.35-0.7 m from a point near the objects, tilted 0-25 degrees from
straight down, random roll). Grasp candidates of every visible object (antipodal, perturbed, random) are tried with
the floating Panda hand; successes and failures become per-view image rectangles plus the 3D grasp.

The parts: `grasp_params` (what a set is made with), `grasp_candidates` (sampling), `grasp_labeler` (one worker),
`sharded` (shards, resuming, worker processes; a set is byte-identical whatever the number of workers). This
module is the command and `generate`; docs/grasp_labels.md describes the format.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Sequence

from graspseg_ros.grasping.rectangles import DEFAULT_JAW_SIZE_M
from sim_bridge.datasets import sharded
from sim_bridge.datasets.grasp_labeler import GraspLabeler
from sim_bridge.datasets.grasp_params import CandidateParams, GenerationParams, GraspSceneRandomization, scene_rng
from sim_bridge.datasets.sharded import GenerationReport
from sim_bridge.floating_gripper import GripperConfig, TrialConfig

# what the benchmarks and tests use of a grasp label set, in one place
__all__ = ["CandidateParams", "GenerationParams", "GenerationReport", "GraspLabeler", "GraspSceneRandomization",
           "build_parser", "generate", "main", "scene_rng"]


def generate(out_dir: str | Path, num_scenes: int, views_per_scene: int = 4, width: int = 640, height: int = 480,
             seed: int = 0, workers: int = 2, shard_size: int = 16, split: str = "train", resume: bool = True,
             source: str = "mixed", objects_dir: str | None = None, save_rgb: bool = False,
             randomization: GraspSceneRandomization = GraspSceneRandomization(),
             candidates: CandidateParams = CandidateParams(), trial: TrialConfig = TrialConfig(),
             gripper: GripperConfig = GripperConfig(), jaw_size_m: float = DEFAULT_JAW_SIZE_M,
             max_minutes: float | None = None, progress: bool = True) -> GenerationReport:
    """Label ``num_scenes`` x ``views_per_scene`` views into ``out_dir`` (shards + manifest.json);
    `sharded.generate` says how ``workers``, ``resume``, ``max_minutes`` and ``progress`` work. The report's
    ``counts`` hold this call's trials and successes, its ``totals`` the whole set's."""
    params = GenerationParams(num_scenes=int(num_scenes), views_per_scene=int(views_per_scene), width=int(width),
                              height=int(height), seed=int(seed), shard_size=int(shard_size), split=split,
                              source=source, objects_dir=None if objects_dir is None else str(objects_dir),
                              save_rgb=bool(save_rgb), jaw_size_m=float(jaw_size_m), randomization=randomization,
                              candidates=candidates, trial=trial, gripper=gripper)
    return sharded.generate(GraspLabeler, params, out_dir, workers=workers, resume=resume, max_minutes=max_minutes,
                            progress=progress)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="graspseg-gen-grasps", description=__doc__.split("\n\n")[0])
    sharded.add_set_arguments(ap, GenerationParams(num_scenes=1), max_objects=15)
    ap.add_argument("--antipodal", type=int, default=6, help="antipodal candidates per object (default 6)")
    ap.add_argument("--perturbed", type=int, default=2, help="perturbed candidates per object (default 2)")
    ap.add_argument("--random", type=int, default=2, help="random candidates per object (default 2)")
    ap.add_argument("--min-trials-per-object", type=int, default=0,
                    help="top an object's candidates up to this many with random ones (default 0: no top-up)")
    ap.add_argument("--max-trials-per-scene", type=int, default=120)
    ap.add_argument("--proposals", type=int, default=CandidateParams.proposals_per_object,
                    help="surface points / directions drawn per object, the antipodal candidates are picked from "
                         "them (default %(default)s)")
    ap.add_argument("--max-minutes", type=float, default=None, help="start no shard after this many minutes")
    sharded.add_run_arguments(ap, "label")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> dict[str, Any]:
        rnd = GraspSceneRandomization(num_objects=(args.min_objects, args.max_objects))
        cand = CandidateParams(antipodal_per_object=args.antipodal, perturbed_per_object=args.perturbed,
                               random_per_object=args.random, max_trials_per_scene=args.max_trials_per_scene,
                               proposals_per_object=args.proposals,
                               min_trials_per_object=args.min_trials_per_object)
        report = generate(args.out, args.scenes, randomization=rnd, candidates=cand, max_minutes=args.max_minutes,
                          **sharded.set_arguments(args))
        totals = report.totals
        return {"out": str(report.out_dir), "views": report.num_views, "shards": report.num_shards,
                "shards_written": report.shards_written, "shards_skipped": report.shards_skipped,
                "shards_left": report.shards_left, "seconds": round(report.seconds, 1),
                "trials": int(report.counts.get("trials", 0)), "successes": int(report.counts.get("successes", 0)),
                "trials_per_hour": round(3600.0 * report.per_second("trials")),
                "total_trials": totals.get("trials", 0), "total_successes": totals.get("successes", 0),
                "total_views": totals.get("views", 0), "megabytes": round(report.bytes_on_disk / 1e6, 1)}

    return sharded.run_command("graspseg-gen-grasps", run)


if __name__ == "__main__":
    raise SystemExit(main())
