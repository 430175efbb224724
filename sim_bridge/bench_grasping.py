"""`graspseg-bench-grasping`: grasp detection on held-out objects (prints figures; not a test).

1. Rectangle accuracy: on labelled views of test-split objects (``graspseg-gen-grasps --split test``), the grasp net
   runs on each object's instance-masked depth (ground-truth instances, so this isolates the grasp stage); top-1 /
   top-5 = the best / any of the 5 best predictions matches a physically validated successful rectangle of that
   object (IoU > 0.25, angle difference < 30 degrees), object-wise.
2. Physical success: fresh held-out scenes; the whole perception pipeline (segmentation model -> grasp net per
   instance -> mask matching -> isolated-first selection) picks one grasp per scene, which the floating Panda hand
   then tries in that scene (approach, close, lift, shake).
3. Latency per stage (median, p90) at 640x480: segmentation, grasp detection, matching + selection.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from sim_bridge.bench import write_figures


def stats(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, float) if values else np.array([np.nan])
    return {"median": float(np.median(arr)), "p90": float(np.percentile(arr, 90)), "n": len(values)}


def rectangle_accuracy(detector, root: Path) -> dict:
    from graspseg_ros.grasping.grasp_maps import load_grasp_view
    from graspseg_ros.grasping.rectangles import rectangle_match, rectangles_from_array
    from graspseg_ros.segmentation_data import list_shards

    top1, top5, objects = 0, 0, 0
    for shard, count in list_shards(root):
        for index in range(count):
            stored = load_grasp_view(shard, index)
            view, labels = stored.view, stored.labels
            instances = view.instances.astype(np.int32)
            for label in np.unique(labels.labels[labels.success]):
                truths = rectangles_from_array(labels.rectangles[labels.success & (labels.labels == label)])
                if not truths or not np.any(instances == label):
                    continue
                try:
                    predictions = detector.detect_instance(view.depth, instances, int(label), view.intrinsics)
                except ValueError:
                    predictions = []
                objects += 1
                hits = [rectangle_match(g.rectangle, truths) for g in predictions[:5]]
                top1 += bool(hits and hits[0])
                top5 += any(hits)
    return {"objects": objects, "top1": top1 / max(objects, 1), "top5": top5 / max(objects, 1)}


def physical_trials(segmenter, detector, scenes: int, seed: int, policy: str) -> dict:
    from graspseg_ros.camera_model import backproject
    from graspseg_ros.grasping.matching import match_by_mask, summarise_objects
    from graspseg_ros.grasping.selection import select_grasp
    from graspseg_ros.kinematics import Pose
    from sim_bridge.floating_gripper import GraspTester
    from sim_bridge.grasp_labels import GenerationParams, GraspLabeler, scene_rng

    labeler = GraspLabeler(GenerationParams(num_scenes=scenes, views_per_scene=1, seed=seed, split="test",
                                            shard_size=1))
    outcomes: dict[str, int] = {}
    timings: dict[str, list[float]] = {"segmentation": [], "grasp_detection": [], "matching": [], "total": []}
    successes = attempts = 0
    try:
        for scene in range(scenes):
            rng = scene_rng(seed, scene)
            world, objects, _ = labeler._build_scene(rng)
            (view,) = labeler._render_views(rng, world, objects)
            cap = view["capture"]
            intr = labeler.intrinsics
            t0 = time.perf_counter()
            labels = segmenter.segment(backproject(cap.depth, intr)).labels.astype(np.int32)
            t1 = time.perf_counter()
            per_instance = detector.detect_instances(cap.depth, labels, intr) if labels.max() > 0 else {}
            grasps = [g for gs in per_instance.values() for g in gs]
            t2 = time.perf_counter()
            assignment = match_by_mask(grasps, labels) if grasps else []
            choice = select_grasp(summarise_objects(labels, cap.depth, intr, grasps, assignment), policy)
            t3 = time.perf_counter()
            for key, dt in (("segmentation", t1 - t0), ("grasp_detection", t2 - t1), ("matching", t3 - t2),
                            ("total", t3 - t0)):
                timings[key].append(1e3 * dt)
            attempts += 1
            if choice is None:
                outcomes["no_grasp"] = outcomes.get("no_grasp", 0) + 1
                continue
            g = choice.grasp
            world_pose = Pose(cap.position, cap.quaternion_xyzw) @ Pose(g.position, g.quaternion)
            tester = GraspTester(labeler.client)
            try:
                result = tester.test(world_pose.position, world_pose.quaternion, min(g.width_m + 0.02, 0.08))
            finally:
                tester.close()
            outcomes[result.outcome] = outcomes.get(result.outcome, 0) + 1
            successes += bool(result.success)
    finally:
        labeler.close()
    return {"scenes": attempts, "success_rate": successes / max(attempts, 1), "outcomes": outcomes,
            "latency_ms": {k: stats(v) for k, v in timings.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default="", help="grasp net checkpoint (default: weights/grasp_net.pt)")
    parser.add_argument("--segmentation-weights", default="", help="default: weights/fast_uois.pt")
    parser.add_argument("--labels", type=Path, default=Path("data/grasps/test"), help="labelled held-out views")
    parser.add_argument("--scenes", type=int, default=30, help="scenes for the physical trials")
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--policy", default="isolated_first")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

    from graspseg_ros.grasping.detector import GraspDetector
    from graspseg_ros.paths import weights_file
    from graspseg_ros.segmentation.segmenter import FastUOISSegmenter

    detector = GraspDetector(args.weights or str(weights_file("grasp_net.pt")), threads=args.threads, warmup_runs=3)
    segmenter = FastUOISSegmenter(args.segmentation_weights or str(weights_file("fast_uois.pt")),
                                  threads=args.threads, warmup_runs=3)
    results: dict = {"labels": str(args.labels), "policy": args.policy}
    t0 = time.perf_counter()
    results["rectangle"] = rectangle_accuracy(detector, args.labels)
    r = results["rectangle"]
    print(f"rectangle metric on {r['objects']} held-out objects: top-1 {100 * r['top1']:.1f} %, top-5 "
          f"{100 * r['top5']:.1f} % ({time.perf_counter() - t0:.0f} s)", flush=True)
    results["physical"] = physical_trials(segmenter, detector, args.scenes, args.seed, args.policy)
    ph = results["physical"]
    lat = ph["latency_ms"]
    print(f"physical trials of the selected grasp in {ph['scenes']} held-out scenes: success "
          f"{100 * ph['success_rate']:.1f} % ({ph['outcomes']})")
    print("latency at 640x480 (median / p90 ms): " + ", ".join(
        f"{k} {v['median']:.1f} / {v['p90']:.1f}" for k, v in lat.items()))
    write_figures(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
