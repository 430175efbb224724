"""Object folders for hard cases of the declutter task, written on demand (``--objects-dir`` of the benchmarks).

``light-ball-pile``: 14 boxes the hand can hold and one light, slippery 3.5 cm ball that the closing jaws squeeze
out of reach (the case of an object that keeps failing)::

    python -m sim_bridge.hard_sets light-ball-pile /tmp/light_ball_pile
    graspseg-bench-declutter --in-process --scenarios mid --objects-dir /tmp/light_ball_pile --split all \\
        --num-objects 15
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sim_bridge.objects import box_urdf, sphere_urdf

LIGHT_BALL = {"radius": 0.0175, "mass": 0.003, "friction": 0.15}  # m, kg


def write_light_ball_pile(folder: Path | str, seed: int = 7, boxes: int = 14) -> list[Path]:
    """``boxes`` boxes (narrow side 2.5-5.5 cm, 50-200 g) and the light ball as URDFs in ``folder``; the paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(int(boxes)):
        size = (rng.uniform(0.025, 0.055), rng.uniform(0.03, 0.09), rng.uniform(0.025, 0.07))
        path = out / f"box{i:02d}.urdf"
        path.write_text(box_urdf(size, float(rng.uniform(0.05, 0.2)), f"box{i:02d}"))
        paths.append(path)
    ball = out / "light_ball.urdf"
    ball.write_text(sphere_urdf(name="light_ball", **LIGHT_BALL))
    return paths + [ball]


SETS = {"light-ball-pile": write_light_ball_pile}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("set", choices=sorted(SETS))
    parser.add_argument("folder", type=Path)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    paths = SETS[args.set](args.folder, seed=args.seed)
    print(f"{len(paths)} objects written to {args.folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
