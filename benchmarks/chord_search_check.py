"""What the chord search (`search_when_blocked`) changes in the grasp_detection node's `mask_geometry` grasps (kept
script).

Two parts, ground-truth instances, the search off and on: on scattered objects, each object's top-1 grasp tried with
the floating Panda hand (outcomes and ``no_grasp`` per variant); on the declutter benchmark's high-clutter piles, how
many of the first 12 instances in isolated-first order get a grasp, and the detection time per frame (variants
alternated). ``--compare KEY=A,B`` compares two values of another ``grasp_detection`` setting instead, e.g.
``--compare width_margin_m=0.02,0.015``.

    .venv/bin/python benchmarks/chord_search_check.py [--scattered-scenes 8] [--pile-scenes 6] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from graspseg_benchmarks.grasp_setup import add_methods_option, grasp_detector, parse_methods


def build_and_capture(sim, num_objects: int, seed: int):
    """A pile of ``num_objects`` graspable test-split objects (seed ``seed``) in ``sim`` (None: a new simulation)
    and one capture from the eye-in-hand camera at the observation pose: (sim, capture)."""
    from graspseg_ros.tasks.declutter.rules import GRASPABLE_REST_WIDTH
    from sim_bridge.scene import SceneConfig
    from sim_bridge.simulation import SimConfig, Simulation

    scene = SceneConfig(scene_type="pile", num_objects=num_objects, seed=seed, source="mixed", split="test",
                        max_rest_width=GRASPABLE_REST_WIDTH)
    if sim is None:
        sim = Simulation(SimConfig(scene=scene))
    else:
        sim.reset(scene)
    return sim, sim.capture()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scattered-scenes", type=int, default=8)
    parser.add_argument("--scattered-objects", type=int, default=12)
    parser.add_argument("--pile-scenes", type=int, default=6)
    parser.add_argument("--json", default="")
    parser.add_argument("--compare", default="", help="KEY=A,B: two values of a grasp_detection setting")
    add_methods_option(parser)
    args = parser.parse_args(argv)

    from graspseg_ros.runtime.cpu_threads import limit_blas_threads

    limit_blas_threads(1)  # as the nodes
    from graspseg_ros.arm.kinematics import Pose
    from graspseg_benchmarks.grasping import trial_opening
    from graspseg_benchmarks.sim import write_figures
    from sim_bridge.floating_gripper import GraspTester

    changes = dict(parse_methods(parser, args.methods).get("grasp_detection", {}), method="mask_geometry")
    if args.compare:
        key, _, values = args.compare.partition("=")
        if len(values.split(",")) != 2:
            parser.error(f"--compare wants KEY=A,B with KEY a grasp_detection setting, got {args.compare!r}")
        settings = {f"{key}={v}": parse_methods(parser, [f"grasp_detection.{key}={v}"])["grasp_detection"]
                    for v in values.split(",")}
    else:
        settings = {"search_off": {"search_when_blocked": False}, "search_on": {"search_when_blocked": True}}
    variants = {name: grasp_detector(**dict(changes, **change)) for name, change in settings.items()}
    max_instances = next(iter(variants.values())).config.max_instances
    results: dict = {"scattered": {name: {"objects": 0, "outcomes": {}} for name in variants},
                     "piles": {name: {"instances": 0, "with_grasp": 0, "ms": []} for name in variants}}
    t0 = time.perf_counter()
    sim = None
    try:
        for k in range(args.scattered_scenes):
            sim, cap = build_and_capture(sim, args.scattered_objects, 100 + k)
            depth, labels, intr = cap.depth, cap.instances.astype(np.int32), cap.intrinsics
            body_of = {o.label: o.body_id for o in sim.objects}
            ids = [int(i) for i in np.unique(labels) if i in body_of and (labels == i).sum() >= 150]
            camera = Pose(cap.position, cap.quaternion_xyzw)
            tester = GraspTester(sim.client)
            try:
                for name, det in variants.items():
                    tally = results["scattered"][name]
                    grasps = det.detect_instances(depth, labels, intr, ids)
                    for i in ids:
                        tally["objects"] += 1
                        if not grasps[i]:
                            outcome = "no_grasp"
                        else:
                            g = grasps[i][0]
                            pose = camera @ Pose(g.position, g.quaternion)
                            outcome = tester.test(pose.position, pose.quaternion, trial_opening(g),
                                                  target_body=body_of[i]).outcome
                        tally["outcomes"][outcome] = tally["outcomes"].get(outcome, 0) + 1
            finally:
                tester.close()
            print(f"scattered scene {k}: {results['scattered']}", file=sys.stderr, flush=True)
        for k in range(args.pile_scenes):
            sim, cap = build_and_capture(sim, 50, k)
            depth, labels, intr = cap.depth, cap.instances.astype(np.int32), cap.intrinsics
            ids = next(iter(variants.values())).choose_instances(labels, depth)[:max_instances]
            for rep in range(3):
                for name, det in variants.items():
                    t = time.perf_counter()
                    grasps = det.detect_instances(depth, labels, intr, ids)
                    results["piles"][name]["ms"].append(1e3 * (time.perf_counter() - t))
                    if rep == 0:
                        results["piles"][name]["instances"] += len(ids)
                        results["piles"][name]["with_grasp"] += sum(bool(v) for v in grasps.values())
    finally:
        if sim is not None:
            sim.close()
    for name, tally in results["scattered"].items():
        tally["held"] = tally["outcomes"].get("success", 0)
    for name, pile in results["piles"].items():
        ms = np.asarray(pile.pop("ms"), float) if pile["ms"] else np.array([np.nan])
        pile["detection_ms"] = {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90))}
    results.update(scattered_scenes=args.scattered_scenes, scattered_objects=args.scattered_objects,
                   pile_scenes=args.pile_scenes, wall_s=time.perf_counter() - t0)
    print(json.dumps(results, indent=1))
    write_figures(Path(args.json) if args.json else None, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
