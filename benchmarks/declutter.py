"""`graspseg-bench-declutter`: declutter episodes over scenarios, robots and stage methods, with GSR / DR / OS / OE /
time, written as JSON + CSV + a Markdown table + plots.

Each run (one scenario x robot x method set) launches the declutter graph (config/graph_declutter.yaml) in a private
ROS domain; its task node runs ``--rounds`` episodes (seeds ``--seed`` .. ``--seed + rounds - 1``) and writes a run
folder (`graspseg_ros.tasks.declutter.report`); this tool gathers them into ``--out``::

    graspseg-bench-declutter --scenarios mid,high --rounds 3 --out runs/bench
    graspseg-bench-declutter --scenarios mid --methods detector=net --methods detector=mask_geometry
    graspseg-bench-declutter --scenarios mid --place-back-attempts 5      # OS / OE in place-back mode

Methods are ``key=value`` lists (comma separated) over `Methods` fields: seeding (adaptive | distance | random),
detector (mask_geometry | net), matching (mask | keypoint | detector), policy (isolated_first | closest_to_camera |
best_quality), view_alignment (off | depth | quality | fixed: MCIGP's monozone view alignment, D-MVA / Q-MVA, or its
instance-specific detection without moving), cps and gco (on | off: MCIGP's ablations). The tool holds no ROS code: it only starts graphs and reads files.
"""
from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from graspseg_ros.tasks.declutter.rules import GRASPABLE_REST_WIDTH, SCENARIOS, Scenario, scenario_from
from graspseg_ros.tasks.declutter.report import episode_metrics, load_run_folder, write_benchmark_report
from graspseg_ros.runtime.signals import exit_on_sigterm

SEEDINGS = ("adaptive", "distance", "random")
DETECTORS = ("mask_geometry", "net")
MATCHINGS = ("mask", "keypoint", "detector")
POLICIES = ("isolated_first", "closest_to_camera", "best_quality")
# off: the fixed view and the matching node; depth / quality: MCIGP's D-MVA / Q-MVA (monozone_view_alignment);
# fixed: monozone_view_alignment without moving (instance-specific detection on the fixed view's shallowest object)
VIEW_ALIGNMENTS = ("off", "depth", "quality", "fixed")
SWITCHES = ("on", "off")
DEFAULT_DOMAIN = 58


@dataclass(frozen=True)
class Methods:
    """The method of each stage; each maps to a parameter of the node that runs the stage."""

    seeding: str = "adaptive"
    detector: str = "mask_geometry"
    matching: str = "mask"
    policy: str = "isolated_first"
    view_alignment: str = "off"
    cps: str = "on"
    gco: str = "on"

    def __post_init__(self) -> None:
        for name, choices in (("seeding", SEEDINGS), ("detector", DETECTORS), ("matching", MATCHINGS),
                              ("policy", POLICIES), ("view_alignment", VIEW_ALIGNMENTS), ("cps", SWITCHES),
                              ("gco", SWITCHES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")

    @property
    def graph(self) -> str:
        """The graph to launch: the fixed-view one, or the one with monozone_view_alignment."""
        return "declutter" if self.view_alignment == "off" else "declutter_mva"

    def label(self) -> str:
        parts = [self.seeding, self.detector]
        if self.view_alignment == "off":
            parts += [self.matching, self.policy]
        else:
            parts += [f"mva-{self.view_alignment}", f"cps-{self.cps}", f"gco-{self.gco}"]
        return "/".join(parts)

    def overrides(self) -> dict[str, dict[str, Any]]:
        """Parameters of the graph's nodes that select these methods."""
        if self.view_alignment != "off":
            alignment = "none" if self.view_alignment == "fixed" else self.view_alignment
            return {"segmentation": {"seeding": self.seeding},
                    "monozone_view_alignment": {"alignment": alignment, "method": self.detector,
                                                "cps": self.cps == "on", "gco": self.gco == "on"}}
        return {"segmentation": {"seeding": self.seeding},
                "grasp_detection": {"method": self.detector},
                "object_grasp_matching": {"strategy": self.matching, "policy": self.policy}}


def parse_methods(spec: str) -> Methods:
    """'detector=net,policy=best_quality' (or '' / 'default') -> Methods; ValueError names a bad key or value."""
    spec = spec.strip()
    if spec in ("", "default"):
        return Methods()
    fields = {f.name for f in dataclasses.fields(Methods)}
    values: dict[str, str] = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in fields:
            raise ValueError(f"bad method item {item!r}: expected KEY=VALUE with KEY in {sorted(fields)}")
        values[key] = value
    return Methods(**values)


def graph_overrides(scenario: Scenario, methods: Methods, episodes: int, out_dir: Path, run_name: str, *,
                    place_back: bool = False, max_attempts: int = 0, save_images: bool = True,
                    extra: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """Per-node parameter overrides of the declutter graph for one run."""
    overrides: dict[str, dict[str, Any]] = {
        "sim_bridge": {"robot": scenario.robot},
        "arm_execution": {"robot": scenario.robot},
        "declutter": {"scenario": scenario.name, "scene_type": scenario.scene_type,
                      "num_objects": scenario.num_objects, "split": scenario.split,
                      "object_source": scenario.object_source, "objects_dir": scenario.objects_dir,
                      "robot": scenario.robot, "seed": scenario.seed, "episodes": int(episodes),
                      "max_rest_width": float(scenario.max_rest_width),
                      "place_back": bool(place_back), "max_attempts": int(max_attempts),
                      "output_dir": str(out_dir), "run_name": run_name, "save_images": bool(save_images)},
    }
    for node, params in methods.overrides().items():
        overrides.setdefault(node, {}).update(params)
    for node, params in (extra or {}).items():
        overrides.setdefault(node, {}).update(params)
    return overrides


@dataclass
class RunOutcome:
    """One launched run: the launcher's exit code, its run folder and what it measured."""

    returncode: int
    run_dir: Path
    metrics: dict
    episodes: list
    attempts: list
    wall_time_s: float
    error: str = ""


class _LineFilter(io.TextIOBase):
    """A text stream that passes on only the lines ``keep`` accepts (node output of a graph)."""

    def __init__(self, keep: Callable[[str], bool], sink: Callable[[str], None]) -> None:
        self._keep, self._sink, self._buffer = keep, sink, ""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self._buffer += text
        *lines, self._buffer = self._buffer.split("\n")
        for line in lines:
            if self._keep(line):
                self._sink(line)
        return len(text)


def run_timeout_s(scenario: Scenario, episodes: int) -> float:
    """Generous wall-time budget of one run: start-up + per episode a reset and ~40 s per object."""
    return 180.0 + episodes * (120.0 + 40.0 * scenario.num_objects)


def run_declutter(scenario: Scenario, methods: Methods, episodes: int, out_dir: Path, run_name: str, *,
                  domain_id: int = DEFAULT_DOMAIN, timeout_s: float | None = None, place_back: bool = False,
                  max_attempts: int = 0, save_images: bool = True, echo: Callable[[str], None] | None = None,
                  extra: dict[str, dict[str, Any]] | None = None, config_dir: str | None = None) -> RunOutcome:
    """Launch the declutter graph for one run and read its run folder. ``echo`` receives the task node's output
    lines (None: silent). Never raises for a failed run: the outcome carries the exit code and the error."""
    from graspseg_ros.launch.launcher import GraphProcess

    run_dir = Path(out_dir) / run_name
    overrides = graph_overrides(scenario, methods, episodes, Path(out_dir), run_name, place_back=place_back,
                                max_attempts=max_attempts, save_images=save_images, extra=extra)
    output = _LineFilter(lambda line: line.startswith("[declutter]"), echo) if echo is not None else None
    started = time.monotonic()
    error = ""
    graph = GraphProcess(output=output, messages=None, colour=False)
    try:
        graph.start(methods.graph, domain_id=domain_id, overrides=overrides, log_dir=run_dir / "logs",
                    config_dir=config_dir)
        code = graph.wait(timeout_s if timeout_s is not None else run_timeout_s(scenario, episodes))
    except TimeoutError as exc:
        error = f"run timed out: {exc}"
        code = graph.stop() or 1
    except Exception as exc:  # a bad graph or override: report, never crash the whole benchmark
        error = f"{type(exc).__name__}: {exc}"
        code = graph.stop() or 1
    finally:
        graph.stop()
    if not error and graph.failures:
        error = "; ".join(f.reason for f in graph.failures)
    wall = time.monotonic() - started
    try:
        eps, atts = load_run_folder(run_dir)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        return RunOutcome(code or 1, run_dir, episode_metrics([], []), [], [], wall,
                          error or f"no results in {run_dir}: {exc}")
    return RunOutcome(code, run_dir, episode_metrics(eps, atts), eps, atts, wall, error)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="mid", help=f"comma list of {sorted(SCENARIOS)}")
    parser.add_argument("--robots", default="panda", help="comma list of panda, ur5")
    parser.add_argument("--split", default="test", help="object split: train | val | test | all")
    parser.add_argument("--objects-dir", default="", help="folder of object URDFs instead of a built-in split")
    parser.add_argument("--scene-type", default="", help="override the scenarios' layout: pile | packed")
    parser.add_argument("--num-objects", type=int, default=0, help="override the scenarios' object count")
    parser.add_argument("--max-rest-width", type=float, default=0.0,
                        help="m; > 0 = draw only objects whose narrower side lying on their largest face is at most "
                             "this wide (0 = every object of the split)")
    parser.add_argument("--graspable-only", action="store_true",
                        help=f"= --max-rest-width {GRASPABLE_REST_WIDTH}: only objects the hand can grip from above "
                             "when they lie flat")
    parser.add_argument("--methods", action="append", default=None,
                        help="KEY=VALUE,... (repeatable; one run set per value; default: the default methods)")
    parser.add_argument("--rounds", type=int, default=1, help="episodes per run (seeds seed..seed+rounds-1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--place-back-attempts", type=int, default=0,
                        help="> 0: place-back mode (OS / OE) with this many attempts per episode")
    parser.add_argument("--max-consecutive-failures", type=int, default=0, help="0 = the node's default (2)")
    parser.add_argument("--max-episode-minutes", type=float, default=0.0, help="0 = the node's default (30)")
    parser.add_argument("--no-images", action="store_true", help="skip per-attempt images")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_declutter"))
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("GRASPSEG_BENCH_DOMAIN", DEFAULT_DOMAIN)))
    parser.add_argument("--quiet", action="store_true", help="do not echo the task node's lines")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    exit_on_sigterm()  # `kill` unwinds through run_declutter's clean-up: the launched graph is stopped, not orphaned
    try:
        methods_list = [parse_methods(m) for m in (args.methods or ["default"])]
        scenarios = []
        for name in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
            for robot in [r.strip() for r in args.robots.split(",") if r.strip()]:
                scenarios.append(scenario_from(
                    name, robot=robot, split=args.split, seed=args.seed,
                    object_source="dir" if args.objects_dir else None, objects_dir=args.objects_dir or None,
                    scene_type=args.scene_type or None, num_objects=args.num_objects or None,
                    max_rest_width=GRASPABLE_REST_WIDTH if args.graspable_only else args.max_rest_width))
        if args.rounds < 1:
            raise ValueError(f"--rounds must be >= 1, got {args.rounds}")
    except ValueError as exc:
        print(f"graspseg-bench-declutter: {exc}", file=sys.stderr)
        return 2
    runs = [(sc, m) for sc in scenarios for m in methods_list]
    progress = None
    if not args.no_progress:
        from tqdm import tqdm
        progress = tqdm(total=len(runs), unit="run", dynamic_ncols=True)
    say = (progress.write if progress is not None else print)
    rows: list[dict] = []
    code = 0
    extra: dict[str, dict[str, Any]] = {}
    if args.max_consecutive_failures:
        extra.setdefault("declutter", {})["max_consecutive_failures"] = args.max_consecutive_failures
    if args.max_episode_minutes:
        extra.setdefault("declutter", {})["max_episode_time"] = 60.0 * args.max_episode_minutes
    for sc, methods in runs:
        label = f"{sc.name}-{sc.robot}-{methods.label().replace('/', '-')}"
        outcome = run_declutter(sc, methods, args.rounds, args.out, label, domain_id=args.domain_id,
                                place_back=args.place_back_attempts > 0, max_attempts=args.place_back_attempts,
                                save_images=not args.no_images, echo=None if args.quiet else say, extra=extra)
        m = outcome.metrics
        say(f"{label}: GSR {100 * m['gsr']:.1f} % ({m['successes']}/{m['attempts']}; "
            f"{100 * m['gsr_executed']:.1f} % of executed grasps), DR {100 * m['dr']:.1f} % "
            f"(of graspable objects {100 * m['dr_graspable']:.1f} %), {outcome.wall_time_s:.0f} s"
            + (f"; ERROR: {outcome.error}" if outcome.error else ""))
        if outcome.returncode != 0:
            code = 1
        rows.append({"label": label, "scenario": sc.name, "robot": sc.robot, "methods": dataclasses.asdict(methods),
                     "scenario_params": sc.to_dict(), "rounds": args.rounds, "metrics": m,
                     "wall_time_s": outcome.wall_time_s, "run_dir": str(outcome.run_dir), "error": outcome.error,
                     "command": "graspseg-bench-declutter " + " ".join(argv if argv is not None else sys.argv[1:])})
        write_benchmark_report(args.out, rows)  # after every run: partial results survive an interruption
        if progress is not None:
            progress.update(1)
    if progress is not None:
        progress.close()
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2, default=float))
    print(f"results in {args.out}/ (benchmark.md, benchmark.json, benchmark.csv, benchmark.png)")
    return code


if __name__ == "__main__":
    sys.exit(main())
