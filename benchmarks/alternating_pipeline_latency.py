"""`graspseg-bench-grasping`'s pipeline latency for two source trees, run in alternation, medians side by side.

The shared host's speed drifts (docs/results.md), so a change to the pipeline's speed is only measurable against the
old code run in the same minutes. Each round runs the benchmark's pipeline pass (``--no-rectangle --top1-scenes 0
--scenes N --physical-methods M``) in a fresh process per tree, each tree importing its own ``graspseg_ros`` and
``sim_bridge``, and prints each run's median milliseconds per stage and the ratio of the totals; the JSON of every
run goes to ``--out-dir``.

    git worktree add /tmp/old_tree <commit>
    .venv/bin/python benchmarks/alternating_pipeline_latency.py --old-src /tmp/old_tree --rounds 3 \
        --out-dir /tmp/latency
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]  # the source tree
STAGES = ("segmentation", "grasp_detection", "matching", "total")
RUN = "import sys; import graspseg_benchmarks.grasping as b; sys.exit(b.main(sys.argv[1:]))"


def run_once(src: Path, scenes: int, out: Path, method: str = "mask_geometry") -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    with tempfile.TemporaryDirectory() as cwd:
        subprocess.run([sys.executable, "-c", RUN, "--no-rectangle", "--top1-scenes", "0", "--scenes", str(scenes),
                        "--physical-methods", method, "--json", str(out)], check=True, cwd=cwd, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    figures = json.loads(out.read_text())
    trials = figures["physical" if method == "net" else f"physical_{method}"]
    return {"stages": {k: trials["latency_ms"][k]["median"] for k in STAGES},
            "net_ms_per_crop": figures["net_ms_per_crop"]["median"], "success_rate": trials["success_rate"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old-src", type=Path, required=True, help="checkout of the code to compare with")
    parser.add_argument("--new-src", type=Path, default=HERE)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--out-dir", type=Path, required=True, help="folder for the JSON of every run")
    parser.add_argument("--method", default="mask_geometry", choices=["mask_geometry", "net"],
                        help="the grasp detection method of the pipeline (default: the node's)")
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[dict]] = {"old": [], "new": []}
    for r in range(1, args.rounds + 1):
        for name, src in (("old", args.old_src.resolve()), ("new", args.new_src.resolve())):
            res = run_once(src, args.scenes, (args.out_dir / f"{name}_{r}.json").resolve(), args.method)
            results[name].append(res)
            print(f"round {r} {name}: " + ", ".join(f"{k} {res['stages'][k]:.1f}" for k in STAGES)
                  + f" ms; grasp net {res['net_ms_per_crop']:.1f} ms per crop; selected grasp held "
                  f"{100 * res['success_rate']:.0f} %", flush=True)
    ratios = [o["stages"]["total"] / n["stages"]["total"] for o, n in zip(results["old"], results["new"])]
    print("old / new total per round: " + ", ".join(f"{x:.2f}" for x in ratios))
    for k in STAGES:
        old = sorted(x["stages"][k] for x in results["old"])
        new = sorted(x["stages"][k] for x in results["new"])
        print(f"  {k}: old {old[len(old) // 2]:.1f}, new {new[len(new) // 2]:.1f} ms (median of the runs' medians)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
