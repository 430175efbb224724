"""How well does the open-gripper clearance check predict what the hand meets on the way down? (kept script)

On the declutter benchmark's high-clutter scenes (from the eye-in-hand camera at the observation pose, ground-truth
instances), the `mask_geometry` candidates of every object without the check are checked by
`clearance.blocking_depths` and swept kinematically with a floating Panda hand (`sweep`). Printed: per sweep outcome,
how many candidates the check lets through and blocks; then the same for the grasps the `grasp_detection` node would
publish (config/grasp_detection.yaml; ``--methods grasp_detection.FIELD=VALUE`` changes it).

    .venv/bin/python benchmarks/clearance_sweep.py --scenes 6 [--seed 0] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import pybullet as p

from graspseg_benchmarks.grasp_setup import add_methods_option, grasp_detector, parse_methods


def sweep(hand, position: np.ndarray, rotation: np.ndarray, opening: float, bodies: list[int], target: int,
          pregrasp: float = 0.10, step: float = 0.0025, early: float = 0.03) -> str:
    """The outcome of moving the floating hand from ``pregrasp`` m back along the approach (the rotation's z) to the
    TCP pose (``position`` m, ``rotation`` 3x3, world) in ``step`` m steps: 'finger_early' (a finger touches an object
    more than ``early`` m before the grasp pose: what the arm reports as ``collision_on_approach``, arm.yaml
    pick.early_contact_distance), else 'palm_other' / 'palm_target' (the hand's body touches another object / the
    target before the grasp pose: it pushes the pile, the arm does not notice), else 'clear' (a finger may touch the
    target in the last ``early`` m: the arm's contact stop)."""
    from graspseg_ros.camera_model import matrix_to_quaternion

    quat = matrix_to_quaternion(rotation)
    approach = rotation[:, 2]
    fingers = set(hand.finger_joints)
    palm = ""
    for s in np.arange(pregrasp, -1e-9, -step):
        hand.teleport(position - s * approach, quat, opening)
        p.performCollisionDetection(physicsClientId=hand.client)
        for body in bodies:
            for c in p.getContactPoints(bodyA=hand.body_id, bodyB=body, physicsClientId=hand.client):
                if c[8] > 0:
                    continue
                if c[3] in fingers:
                    if s > early:
                        return "finger_early"
                elif body != target:
                    palm = "palm_other"
                elif not palm:
                    palm = "palm_target"
    return palm or "clear"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects", type=int, default=50)
    parser.add_argument("--json", default="")
    add_methods_option(parser)
    args = parser.parse_args(argv)

    from graspseg_ros.camera_model import quaternion_to_matrix
    from graspseg_ros.tasks.declutter.rules import GRASPABLE_REST_WIDTH
    from graspseg_ros.grasping.clearance import blocking_depths
    from sim_bridge.floating_gripper import FloatingGripper
    from sim_bridge.scene import SceneConfig
    from sim_bridge.simulation import SimConfig, Simulation

    changes = dict(parse_methods(parser, args.methods).get("grasp_detection", {}), method="mask_geometry",
                   collision_check=True)
    detector = grasp_detector(**dict(changes, collision_check=False))  # candidates without the check
    pipeline = grasp_detector(**changes)  # the node's: check + turns
    clearance = pipeline.clearance
    pipeline_counts: dict[str, int] = {}
    objects_with_grasps = 0
    counts: dict[str, dict[str, int]] = {}
    offsets: list[float] = []
    blocked_by: dict[str, int] = {}  # sweep outcome / the part the check named
    t0 = time.perf_counter()
    sim = None
    try:
        for k in range(args.scenes):
            scene = SceneConfig(scene_type="pile", num_objects=args.objects, seed=args.seed + k, source="mixed",
                                split="test", max_rest_width=GRASPABLE_REST_WIDTH)
            if sim is None:
                sim = Simulation(SimConfig(scene=scene))
            else:
                sim.reset(scene)
            cap = sim.capture()
            depth, labels, intr = cap.depth, cap.instances.astype(np.int32), cap.intrinsics
            ids = detector.choose_instances(labels, depth, "isolated_first")
            per = detector.detect_instances(depth, labels, intr, ids) if ids else {}
            grasps = [g for i in ids for g in per.get(i, [])]
            if not grasps:
                continue
            values, parts = blocking_depths(depth, intr, [g.rectangle for g in grasps],
                                            [float(g.grasp.position[2]) for g in grasps],
                                            [g.width_m for g in grasps], clearance)
            hand = FloatingGripper(sim.client)
            bodies = [o.body_id for o in sim.objects]
            body_of = {o.label: o.body_id for o in sim.objects}
            R_cam = quaternion_to_matrix(np.asarray(cap.quaternion_xyzw))

            def sweep_grasp(g) -> str:
                """`sweep` of a camera-frame grasp of this capture, opened as the arm opens it."""
                position = np.asarray(cap.position) + R_cam @ np.asarray(g.grasp.position)
                rotation = R_cam @ quaternion_to_matrix(np.asarray(g.grasp.quaternion))
                opening = min(g.width_m + clearance.open_margin_m, clearance.hand.max_opening_m)
                return sweep(hand, position, rotation, opening, bodies, body_of.get(g.instance_id, -1))

            for g, value, part in zip(grasps, values, parts):
                outcome = sweep_grasp(g)
                verdict = "passed" if value <= 0 else "blocked"
                counts.setdefault(outcome, {"passed": 0, "blocked": 0})[verdict] += 1
                if verdict == "blocked":
                    key = f"{outcome}/{part}"
                    blocked_by[key] = blocked_by.get(key, 0) + 1
                offsets.append(float(np.hypot(g.rectangle.u - intr.cx, g.rectangle.v - intr.cy)))
            # the grasp_detection node's output (blocked candidates turned until they fit, else dropped)
            kept = pipeline.detect_instances(depth, labels, intr, ids)
            objects_with_grasps += sum(bool(v) for v in kept.values())
            for g in (g for i in ids for g in kept.get(i, [])):
                outcome = sweep_grasp(g)
                pipeline_counts[outcome] = pipeline_counts.get(outcome, 0) + 1
            p.removeBody(hand.body_id, physicsClientId=sim.client)
            print(f"scene {k}: {len(grasps)} candidates; so far {counts}", file=sys.stderr, flush=True)
    finally:
        if sim is not None:
            sim.close()
    passed = sum(c["passed"] for c in counts.values())
    blocked = sum(c["blocked"] for c in counts.values())
    bad_passed = counts.get("finger_early", {}).get("passed", 0)
    clear_blocked = counts.get("clear", {}).get("blocked", 0)
    summary = {"scenes": args.scenes, "seed": args.seed, "objects": args.objects, "candidates": passed + blocked,
               "counts": counts, "blocked_by": blocked_by, "passed": passed, "blocked": blocked,
               "finger_early_among_passed": bad_passed / max(passed, 1),
               "clear_among_blocked": clear_blocked / max(blocked, 1),
               "median_offset_px": float(np.median(offsets)) if offsets else float("nan"),
               "pipeline": {"grasps": sum(pipeline_counts.values()), "objects_with_grasps": objects_with_grasps,
                            "counts": pipeline_counts,
                            "finger_early": pipeline_counts.get("finger_early", 0)
                            / max(sum(pipeline_counts.values()), 1)},
               "wall_s": time.perf_counter() - t0}
    print(json.dumps(summary, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
