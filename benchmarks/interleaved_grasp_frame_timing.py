"""Grasp detection + matching of two source trees on the same views, timed in alternation, outputs compared.

The shared host's speed drifts (docs/results.md), so a speed-up is only measurable against the old code run in the
same minutes. The script renders ``--scenes`` held-out views and segments them once with the current tree; then, in
a fresh process per round and tree (old, new, old, new, ...), runs what the grasp_detection and object_grasp_matching
nodes do per frame, prints the median milliseconds per frame of each and compares every grasp, assignment and
selection of the two trees.

    git worktree add /tmp/old_tree <commit>
    OMP_WAIT_POLICY=PASSIVE .venv/bin/python benchmarks/interleaved_grasp_frame_timing.py --old-src /tmp/old_tree
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]  # the source tree

WORKER = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from graspseg_ros.runtime.cpu_threads import limit_blas_threads
limit_blas_threads(1)
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.matching.assignment import match_by_mask, summarise_objects
from graspseg_ros.matching.selection import select_grasp
data = dict(np.load(sys.argv[2]))
fx, fy, cx, cy, w, h = data["intr"]
intr = CameraIntrinsics(int(w), int(h), fx, fy, cx, cy)
n = sum(1 for k in data if k.startswith("depth_"))
max_instances = 12
try:  # a tree with the method registry
    from graspseg_ros import registry
    from graspseg_ros.gripper import GripperSpec
    from graspseg_ros.paths import node_parameters
    if sys.argv[3] == "node":  # the grasp_detection node's configuration, as the tree's config has it
        values = dict(node_parameters("grasp_detection"), **{"grasp_detection.method": "mask_geometry"})
        gripper = GripperSpec()
    else:  # the fixed configuration: a 2 cm width margin, no chord search, the palm's underside 4.5 cm above the TCP
        values = {"grasp_detection.method": "mask_geometry", "grasp_detection.width_margin_m": 0.02,
                  "grasp_detection.search_when_blocked": False}
        gripper = GripperSpec(finger_length_m=0.045)
    choice = registry.choice("grasp_detection", values)
    det = choice.build(gripper=gripper)
    max_instances = choice.config.max_instances
except ImportError:  # an older tree: make_instance_detector
    from graspseg_ros.grasping.clearance import GripperClearance
    from graspseg_ros.grasping.methods import detector_settings, make_instance_detector
    from graspseg_ros.paths import configured_parameters
    if sys.argv[3] == "node":
        params = configured_parameters("grasping.yaml", "grasp_detection")
        det = make_instance_detector("mask_geometry", **detector_settings(params))
        max_instances = int(params["max_instances"])
    else:
        det = make_instance_detector("mask_geometry", crop_size=224, quality_threshold=0.3, top_k=5,
                                     nms_distance_px=10, grasp_depth_offset_m=0.015, max_width_m=0.08,
                                     width_margin_m=0.02, clearance=GripperClearance(
                                         open_margin_m=0.02, max_opening_m=0.08, finger_length_m=0.045))
def frame(s):
    depth, labels = data[f"depth_{s}"], data[f"labels_{s}"]
    ids = det.choose_instances(labels, depth, "isolated_first")[:max_instances]
    per = det.detect_instances(depth, labels, intr, ids) if ids else {}
    grasps = [g for i in ids for g in per.get(i, [])]
    assignment = match_by_mask(grasps, labels) if grasps else []
    choice = select_grasp(summarise_objects(labels, depth, intr, grasps, assignment), "isolated_first")
    return grasps, assignment, choice
for s in range(n):
    frame(s)  # warm-up
times, record = [], []
for s in range(n):
    t = time.perf_counter()
    grasps, assignment, choice = frame(s)
    times.append(1e3 * (time.perf_counter() - t))
    record.append({"grasps": [[g.instance_id, *g.rectangle.as_array().tolist(), g.quality, *g.grasp.position.tolist(),
                               *g.grasp.quaternion.tolist(), g.width_m] for g in grasps],
                   "assignment": [int(a) for a in assignment],
                   "choice": None if choice is None
                   else [choice.instance_id, *choice.grasp.rectangle.as_array().tolist()]})
print(json.dumps({"median_ms": float(np.median(times)), "frames": record}))
'''


def render_views(scenes: int, seed: int, out: Path, node_config: bool = False) -> None:
    sys.path.insert(0, str(HERE))
    import numpy as np

    from graspseg_ros import registry
    from graspseg_ros.camera_model import backproject
    from graspseg_ros.paths import node_parameters, resolve_weights
    from graspseg_ros.runtime.cpu_threads import limit_blas_threads
    from graspseg_ros.segmentation.clustering import TUNED_CLUSTERING
    from graspseg_ros.segmentation.methods import DEFAULT_WEIGHTS
    from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
    from graspseg_ros.segmentation.table_plane import TablePlaneConfig
    from sim_bridge.datasets.grasp_labels import GenerationParams, GraspLabeler, scene_rng

    limit_blas_threads(1)
    if node_config:  # the segmentation node's configuration (config/segmentation.yaml)
        segmenter = registry.choice("segmentation", node_parameters("segmentation")).build()
    else:
        segmenter = FastUOISSegmenter(str(resolve_weights("", DEFAULT_WEIGHTS)), clustering=TUNED_CLUSTERING,
                                      label_upsampling="depth", threads=2, warmup_runs=1,
                                      table_plane=TablePlaneConfig())
    labeler = GraspLabeler(GenerationParams(num_scenes=scenes, views_per_scene=1, seed=seed, split="test",
                                            shard_size=1))
    arrays = {}
    try:
        for s in range(scenes):
            rng = scene_rng(seed, s)
            world, objects, _ = labeler.build_scene(rng)
            (view,) = labeler.render_views(rng, world, objects)
            depth = view["capture"].depth.astype(np.float32)
            arrays[f"depth_{s}"] = depth
            arrays[f"labels_{s}"] = segmenter.segment(backproject(depth, labeler.intrinsics)).labels.astype(np.int32)
        i = labeler.intrinsics
        arrays["intr"] = np.array([i.fx, i.fy, i.cx, i.cy, i.width, i.height])
    finally:
        labeler.close()
    np.savez_compressed(out, **arrays)


def close(a, b, tol: float = 1e-6) -> bool:
    """Equal, floats within ``tol`` (relative, at least absolute): the new code may round differently (e.g. it does
    not smooth maps that are constant), by about 1e-8."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(close(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return abs(a - b) <= tol * max(1.0, abs(a))
    return a == b


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old-src", type=Path, required=True, help="checkout of the code to compare with")
    parser.add_argument("--new-src", type=Path, default=HERE)
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=600)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--node-config", action="store_true",
                        help="segment with config/segmentation.yaml and detect as each tree's grasp_detection node "
                             "is configured (its max_instances too) instead of the fixed configuration")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        views = Path(tmp) / "views.npz"
        render_views(args.scenes, args.seed, views, args.node_config)
        medians: dict[str, list[float]] = {"old": [], "new": []}
        frames = {}
        for _ in range(args.rounds):
            for name, src in (("old", args.old_src), ("new", args.new_src)):
                out = subprocess.run([sys.executable, "-c", WORKER, str(src), str(views),
                                      "node" if args.node_config else "fixed"], check=True,
                                     capture_output=True, text=True).stdout
                result = json.loads(out.strip().splitlines()[-1])
                medians[name].append(result["median_ms"])
                frames[name] = result["frames"]
    same = sum(close(a, b) for a, b in zip(frames["old"], frames["new"]))
    config = "the nodes' configuration" if args.node_config else "the fixed configuration"
    print(f"{args.scenes} views (seed {args.seed}, {config}), detection + matching per frame, median ms per round:")
    for name in ("old", "new"):
        print(f"  {name}: " + ", ".join(f"{m:.1f}" for m in medians[name]))
    ratios = [o / n for o, n in zip(medians["old"], medians["new"])]
    print("  old / new per round: " + ", ".join(f"{r:.2f}" for r in ratios))
    print(f"  frames with the same grasps, assignments and selection: {same} of {args.scenes}")
    return 0 if same == args.scenes else 1


if __name__ == "__main__":
    sys.exit(main())
