"""Benchmark of the kinematics library: IK solve time and success per robot, trajectory generation time.

``graspseg-bench-ik [--robots panda ur5] [--n 200] [--seed 0] [--json PATH]``. The workloads per robot are
`bench_robot`'s. Times are wall-clock per call on this machine's CPU (single thread), in milliseconds; no
simulation, the library alone (Pinocchio).
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from graspseg_ros.arm.kinematics import Pose, RobotKinematics, rotation_about_z
from graspseg_ros.arm.robot_models import ROBOT_KINDS, build_robot_description
from graspseg_ros.arm.trajectories import PathError, cartesian_line, joint_move

TOP_DOWN = np.diag([1.0, -1.0, -1.0])
APPROACH = 0.12  # m


def _timed(call: Callable[[], object]) -> tuple[float, object]:
    start = time.perf_counter()
    result = call()
    return (time.perf_counter() - start) * 1000.0, result


def _summary(times_ms: Sequence[float], successes: Sequence[bool] | None = None,
             iterations: Sequence[int] | None = None) -> dict[str, float]:
    t = np.asarray(times_ms, dtype=float)
    out = {"n": int(t.size), "median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)),
           "max_ms": float(t.max()), "mean_ms": float(t.mean())}
    if successes is not None:
        out["success_rate"] = float(np.mean(successes))
    if iterations is not None:
        out["median_iterations"] = float(np.median(iterations))
    return out


def _top_down_targets(rng: np.random.Generator, n: int) -> list[Pose]:
    targets = []
    for _ in range(n):
        position = [rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(0.02, 0.25)]
        targets.append(Pose.from_rotation(position, TOP_DOWN) @ rotation_about_z(rng.uniform(-math.pi, math.pi)))
    return targets


def bench_robot(kind: str, n: int, seed: int) -> dict[str, dict[str, float]]:
    """All workloads for one robot kind ('panda' | 'ur5'), on the URDFs of `graspseg_ros.arm.robot_models`:

    * ``ik_random``: random configurations within the limits -> FK -> IK, seeded alternately from home and from the
      true configuration perturbed by N(0, 0.2 rad);
    * ``ik_top_down``: top-down grasp poses over the table (x 0.3..0.7, y -0.3..0.3, z 0.02..0.25 m, random yaw,
      approach straight down) solved by plain ``ik`` from home;
    * ``ik_top_down_sym``: the same poses with ``ik_top_down`` (solves both jaw orientations, keeps the closer one);
    * ``ik_unreachable``: a tenth of those poses moved 1.5 m further out (what a failed solve costs);
    * ``joint_move``: home -> the top-down pre-grasp configurations (quintic, dt 0.05 s);
    * ``cartesian_line``: a 12 cm vertical approach (pre-grasp -> grasp), 5 mm steps.
    """
    description = build_robot_description(kind)
    kin = RobotKinematics(description.urdf_path, description.arm_joints, tcp_frame=description.tcp_link)
    home = np.array(description.home)
    rng = np.random.default_rng(seed)
    kin.ik(kin.fk(home), home)  # warm-up

    times, ok, its = [], [], []
    for i in range(n):
        q = kin.random_configuration(rng)
        target = kin.fk(q)
        q_seed = home if i % 2 == 0 else kin.clamp(q + rng.normal(0.0, 0.2, kin.dof))
        ms, result = _timed(lambda: kin.ik(target, q_seed, rng=rng))
        times.append(ms), ok.append(result.success), its.append(result.iterations)
    report = {"ik_random": _summary(times, ok, its)}

    targets = _top_down_targets(rng, n)
    for name, solve in (("ik_top_down", kin.ik), ("ik_top_down_sym", kin.ik_top_down)):
        times, ok, its = [], [], []
        for target in targets:
            ms, result = _timed(lambda: solve(target, home, rng=rng))
            times.append(ms), ok.append(result.success), its.append(result.iterations)
        report[name] = _summary(times, ok, its)

    times, ok = [], []
    for target in targets[: max(1, n // 10)]:  # the same grasps moved 1.5 m out: unreachable
        far = Pose(target.position + np.array([1.5, 0.0, 0.0]), target.quaternion)
        ms, result = _timed(lambda: kin.ik(far, home, rng=rng))
        times.append(ms), ok.append(result.success)
    report["ik_unreachable"] = _summary(times, ok)

    move_times, line_times, line_ok, samples = [], [], [], []
    for grasp in targets:
        pre_grasp = Pose(grasp.position + np.array([0.0, 0.0, APPROACH]), grasp.quaternion)
        pre = kin.ik_top_down(pre_grasp, home)
        if not pre.success:
            continue
        ms, _ = _timed(lambda: joint_move(home, pre.q, kin.velocity_limits))
        move_times.append(ms)
        grasp_solved = Pose(grasp.position, pre.target.quaternion)
        try:
            ms, path = _timed(lambda: cartesian_line(kin, pre.q, pre.target, grasp_solved))
            line_times.append(ms), line_ok.append(True), samples.append(len(path))
        except PathError:
            line_ok.append(False)
    report["joint_move"] = _summary(move_times)
    report["cartesian_line"] = _summary(line_times or [math.nan], line_ok)
    report["cartesian_line"]["samples"] = float(np.median(samples)) if samples else 0.0
    return report


def _print_table(results: dict[str, dict[str, dict[str, float]]]) -> None:
    header = (f"{'robot':6} {'workload':16} {'n':>4} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} "
              f"{'success':>8} {'iters':>6}")
    print(header)
    print("-" * len(header))
    for kind, report in results.items():
        for name, s in report.items():
            success = f"{100 * s['success_rate']:.1f}%" if "success_rate" in s else ""
            iterations = f"{s['median_iterations']:.0f}" if "median_iterations" in s else ""
            print(f"{kind:6} {name:16} {s['n']:>4} {s['median_ms']:>10.3f} {s['p95_ms']:>8.3f} {s['max_ms']:>8.2f} "
                  f"{success:>8} {iterations:>6}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="+", default=list(ROBOT_KINDS), choices=list(ROBOT_KINDS))
    parser.add_argument("--n", type=int, default=200, help="targets per workload (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("--n must be >= 1")
    results = {kind: bench_robot(kind, args.n, args.seed) for kind in args.robots}
    _print_table(results)
    if args.json is not None:
        payload = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                               "processor": platform.processor()},
                   "n": args.n, "seed": args.seed, "results": results}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
