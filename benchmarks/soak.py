"""`graspseg-bench-soak`: many declutter attempts back to back in one launched declutter graph, watching every node
for leaks (resident memory, open fds, threads), /dev/shm for segments that pile up and the perception stages for
latency drift (docs/benchmarks-soak.md)::

    graspseg-bench-soak --attempts 500 --json benchmarks/results/soak/soak500.json

The sampling is `graspseg_ros.runtime.process_stats`; the graph's parameters and the run folder are those of
`graspseg_ros.tasks.declutter.launched`. The JSON holds the figures, the time series and the provenance of
`graspseg_benchmarks.declutter`; a PNG of RSS per node over time is written beside it when matplotlib is there.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Sequence

from graspseg_benchmarks.declutter import provenance
from graspseg_ros.runtime import process_stats as ps
from graspseg_ros.runtime.signals import exit_on_sigterm
from graspseg_ros.tasks.declutter.launched import MethodSet, graph_nodes, graph_overrides, run_folder_name
from graspseg_ros.tasks.declutter.records import episode_metrics, json_safe, stage_names
from graspseg_ros.tasks.declutter.report import load_run_folder
from graspseg_ros.tasks.declutter.rules import GRASPABLE_REST_WIDTH, SCENARIOS, scenario_from

TOOL = "graspseg-bench-soak"
TASK_NODE = "declutter"
DEFAULT_SOAK_DOMAIN = 59  # next to graspseg-bench-declutter's 58, so both can run at once
TARGETS = {"rss_growth_pct": 5.0, "fds_growth": 0, "threads_growth": 0, "stage_drift_pct": 10.0}
ATTEMPT_LINE = re.compile(r"episode \d+ attempt \d+:")
ECHO_LINE = re.compile(r"episode \d+ (attempt \d+:|done:)|run done|ended")
STOP_GRACE_S = 120.0  # for the task node to write its run folder after SIGTERM


class TaskLines(io.TextIOBase):
    """The graph's node output: counts the task node's attempt lines and passes some lines on to ``echo``."""

    def __init__(self, echo: Callable[[str], None] | None) -> None:
        self._echo, self._buffer, self._lock = echo, "", threading.Lock()
        self.attempts = 0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        with self._lock:
            self._buffer += text
            *lines, self._buffer = self._buffer.split("\n")
        for line in lines:
            if not line.startswith(f"[{TASK_NODE}]"):
                continue
            if ATTEMPT_LINE.search(line):
                self.attempts += 1
            if self._echo is not None and ECHO_LINE.search(line):
                self._echo(line)
        return len(text)


@dataclass
class Series:
    """Samples of a soak: per node (`process_stats.Sample`s); in ``shm`` /dev/shm in all and the files the graph
    uses, with the host's 1-minute load average (other programs slow the stages down)."""

    nodes: dict[str, list[ps.Sample]] = field(default_factory=dict)
    shm: list[dict[str, Any]] = field(default_factory=list)

    def take(self, t_s: float, attempts: int, pids: dict[str, int]) -> list[str]:
        """One sample of every node alive and of /dev/shm; returns a line per node whose pid changed."""
        news = []
        for name, pid in pids.items():
            stats = ps.read_tree(pid)
            if stats is None:
                continue
            past = self.nodes.setdefault(name, [])
            if past and past[-1].stats.pid != pid:
                news.append(f"{name} restarted: pid {past[-1].stats.pid} -> {pid} (after attempt {attempts})")
            past.append(ps.Sample(t_s, attempts, stats))
        tree = [p for pid in pids.values() for p in ps.tree_pids(pid)]
        self.shm.append({"t_s": t_s, "attempts": attempts, "load_1m": os.getloadavg()[0],
                         "all": ps.shm_usage(ps.shm_files()).to_dict(),
                         "graph": ps.shm_usage(ps.shm_files_of(tree)).to_dict()})
        return news

    def columns(self) -> dict[str, Any]:
        """The series as columns (JSON): per node t_s, attempts, pid and each figure; /dev/shm likewise."""
        nodes = {}
        for name, samples in self.nodes.items():
            cols: dict[str, list] = {"t_s": [round(s.t_s, 2) for s in samples],
                                     "attempts": [s.attempts for s in samples]}
            for key in (f.name for f in fields(ps.ProcessStats)):
                cols[key] = [getattr(s.stats, key) for s in samples]
            nodes[name] = cols
        shm: dict[str, list] = {"t_s": [round(s["t_s"], 2) for s in self.shm],
                                "attempts": [s["attempts"] for s in self.shm],
                                "load_1m": [round(s["load_1m"], 2) for s in self.shm]}
        for scope in ("all", "graph"):
            for key in ("files", "size_bytes", "allocated_bytes"):
                shm[f"{scope}_{key}"] = [s[scope][key] for s in self.shm]
        return {"nodes": nodes, "shm": shm}


def shm_summary(samples: Sequence[dict[str, Any]], warmup_attempts: int) -> dict[str, Any]:
    """/dev/shm after warm-up and at the end, in all and for the graph's own files."""
    if not samples:
        return {}
    warm = next((s for s in samples if s["attempts"] >= warmup_attempts), samples[-1])
    last = samples[-1]
    out: dict[str, Any] = {"warm_s": warm["t_s"], "end_s": last["t_s"]}
    for scope in ("all", "graph"):
        out[scope] = {"warm": warm[scope], "end": last[scope],
                      "files_growth": last[scope]["files"] - warm[scope]["files"],
                      "allocated_growth_bytes": last[scope]["allocated_bytes"] - warm[scope]["allocated_bytes"]}
    return out


def window_load(samples: Sequence[dict[str, Any]], warmup: int, done: int, window_fraction: float) -> dict[str, float]:
    """Mean host load (1 min) while the first and the last drift windows of attempts ran (NaN without samples)."""
    k = max(1, int(window_fraction * max(done - warmup, 0)))

    def mean(lo: int, hi: int) -> float:
        values = [s["load_1m"] for s in samples if lo < s["attempts"] <= hi]
        return sum(values) / len(values) if values else math.nan

    return {"first_window": mean(warmup, warmup + k), "last_window": mean(done - k, done)}


def checks(nodes: Sequence[dict[str, Any]], drift: dict[str, dict[str, float]]) -> dict[str, bool]:
    """Each target (`TARGETS`) per node and per stage: True = met; an unmeasured figure (NaN) is left out."""
    out: dict[str, bool] = {}
    for row in nodes:
        for lifetime in row["lifetimes"]:
            if lifetime["warm"] is None:
                continue
            where = row["node"] if len(row["lifetimes"]) == 1 else f"{row['node']}[pid {lifetime['pid']}]"
            out[f"{where}.rss_growth_pct"] = lifetime["rss_growth_pct"] <= TARGETS["rss_growth_pct"]
            out[f"{where}.fds_growth"] = lifetime["fds_growth"] <= TARGETS["fds_growth"]
            out[f"{where}.threads_growth"] = lifetime["threads_growth"] <= TARGETS["threads_growth"]
    for stage, figures in drift.items():
        if math.isfinite(figures["drift_pct"]):
            out[f"stage.{stage}.drift_pct"] = figures["drift_pct"] <= TARGETS["stage_drift_pct"]
    return out


def _fmt(value: Any, spec: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def report_lines(result: dict[str, Any]) -> list[str]:
    """The figures as text: the run, a line per node, /dev/shm, a line per stage and the targets missed."""
    r = result["result"]
    lines = [f"soak: {r['attempts']} attempts in {r['episodes']} episode(s), GSR {_fmt(100 * r['gsr'])} %, "
             f"wall {_fmt(r['wall_time_s'], '.0f')} s ({_fmt(r['s_per_attempt'])} s per attempt), warm-up "
             f"{r['warmup_attempts']} attempts, stopped: {r['stopped_by']}" + (f"; ERROR: {r['error']}" if r["error"]
                                                                               else "")]
    lines.append(f"{'node':<24}{'RSS warm MB':>12}{'RSS end MB':>11}{'growth %':>9}{'anon %':>8}"
                 f"{'fds':>10}{'threads':>10}{'restarts':>9}")
    for row in result["nodes"]:
        warm, end = row.get("warm"), row.get("end")
        rss = (f"{_fmt(warm['rss_kb'] / 1024 if warm else None):>12}"
               f"{_fmt(end['rss_kb'] / 1024 if end else None):>11}")
        fds = f"{warm['fds']}->{end['fds']}" if warm and end else "-"
        threads = f"{warm['threads']}->{end['threads']}" if warm and end else "-"
        lines.append(f"{row['node']:<24}{rss}{_fmt(row.get('rss_growth_pct')):>9}"
                     f"{_fmt(row.get('rss_anon_growth_pct')):>8}{fds:>10}{threads:>10}{row['restarts']:>9}")
    for scope, what in (("graph", "the graph's segments"), ("all", "all of /dev/shm")):
        s = result["shm"].get(scope)
        if s:
            lines.append(f"/dev/shm, {what}: {s['warm']['files']} -> {s['end']['files']} files, "
                         f"{s['warm']['allocated_bytes'] / 2**20:.1f} -> {s['end']['allocated_bytes'] / 2**20:.1f} MB")
    load = result["host_load_1m"]
    lines.append(f"host load (1 min, {os.cpu_count()} cores): {_fmt(load['first_window'], '.2f')} in the first "
                 f"window, {_fmt(load['last_window'], '.2f')} in the last")
    for stage, d in result["stage_drift"].items():
        lines.append(f"stage {stage:<13} median first {_fmt(d['first_median'], '.3f')} s, last "
                     f"{_fmt(d['last_median'], '.3f')} s (windows of {d['window']}): drift {_fmt(d['drift_pct'])} %")
    missed = [k for k, ok in result["checks"].items() if not ok]
    lines.append("targets (RSS <= 5 %, fds and threads no growth, stage drift <= 10 %): "
                 + ("all met" if not missed else "missed " + ", ".join(missed)))
    return lines


def plot(path: Path, series: Series, warm_s: float | None) -> bool:
    """RSS per node over time (and the graph's /dev/shm memory) as a PNG; False when matplotlib is missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return False
    fig = Figure(figsize=(12, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    ax, shm_ax = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for name, samples in sorted(series.nodes.items()):
        for i, run in enumerate(ps.lifetimes(samples)):  # a restart draws a new line
            label = name if i == 0 else f"{name} (pid {run[0].stats.pid})"
            ax.plot([s.t_s / 60 for s in run], [s.stats.rss_kb / 1024 for s in run], lw=1.2, label=label)
    shm_ax.plot([s["t_s"] / 60 for s in series.shm], [s["graph"]["allocated_bytes"] / 2**20 for s in series.shm],
                label="graph's segments", color="tab:purple")
    shm_ax.plot([s["t_s"] / 60 for s in series.shm], [s["all"]["allocated_bytes"] / 2**20 for s in series.shm],
                label="all of /dev/shm", color="grey", ls="--")
    for axis in (ax, shm_ax):
        if warm_s is not None and math.isfinite(warm_s):
            axis.axvline(warm_s / 60, color="k", ls=":", lw=1)
        axis.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: the lines span the width
        axis.grid(alpha=0.3)
    ax.set_ylabel("RSS (MB)")
    ax.set_title("resident memory per node (dotted: end of warm-up)")
    shm_ax.set_ylabel("/dev/shm allocated (MB)")
    shm_ax.set_xlabel("minutes since the graph started")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(path))
    return True


@dataclass
class SoakRun:
    """What a launched soak left: the series, the attempts counted live, the run folder and how it ended."""

    series: Series
    counted: int
    wall_time_s: float
    returncode: int
    stopped_by: str
    error: str
    run_dir: Path
    restarts: dict[str, int] = field(default_factory=dict)  # the launcher's respawn counts


def sample_until(proc: Any, series: Series, lines: TaskLines, attempts: int, interval_s: float, started: float,
                 timeout_s: float, say: Callable[[str], None]) -> tuple[str, str]:
    """Sample the running graph every ``interval_s``; returns (why it stopped, error): ``attempts_done``,
    ``graph_ended`` (every episode done, or a failure), ``timeout`` or ``interrupted`` (Ctrl-C / SIGTERM)."""
    try:
        while True:
            now = time.monotonic() - started
            for line in series.take(now, lines.attempts, proc.node_pids()):
                say(line)
            if lines.attempts >= attempts:
                return "attempts_done", ""
            if now > timeout_s:
                return "timeout", f"{lines.attempts} attempts after {timeout_s:.0f} s"
            try:
                proc.wait(interval_s)
                return "graph_ended", ""
            except TimeoutError:
                pass
    except (KeyboardInterrupt, SystemExit):  # keep what was sampled: the figures are still written
        return "interrupted", f"interrupted after {lines.attempts} attempts"


def run_soak(overrides: dict[str, dict[str, Any]], graph: str, run_dir: Path, attempts: int, interval_s: float,
             domain_id: int, timeout_s: float, echo: Callable[[str], None] | None,
             messages: Any = None) -> SoakRun:
    """Launch the graph, sample every ``interval_s`` until ``attempts`` attempts are done (then SIGTERM the task
    node, which writes its run folder and ends the graph), the graph ends by itself or ``timeout_s`` passes."""
    from graspseg_ros.launch import GraphProcess

    lines = TaskLines(echo)
    proc = GraphProcess(output=lines, messages=messages, colour=False)
    series = Series()
    started = time.monotonic()
    stopped_by, error = "not_started", ""
    try:
        proc.start(graph, domain_id=domain_id, overrides=overrides, log_dir=run_dir / "logs")
        stopped_by, error = sample_until(proc, series, lines, attempts, interval_s, started, timeout_s,
                                         echo or print)
        task = proc.node_pids().get(TASK_NODE)
        if task is not None:
            os.kill(task, signal.SIGTERM)  # the node writes what it measured, exits 0 and ends the graph
        try:
            proc.wait(STOP_GRACE_S)
        except TimeoutError:
            error = error or f"the task node did not end within {STOP_GRACE_S:.0f} s of SIGTERM"
    except Exception as exc:  # a bad graph or override: report it with whatever was sampled
        error = f"{type(exc).__name__}: {exc}"
    finally:
        code = proc.stop()  # the graph's exit code once it has ended (stopping it first if it has not)
    restarts = {name: n for name, n in proc.restart_counts().items() if n}
    if not error and proc.failures:
        error = "; ".join(f.reason for f in proc.failures)
    return SoakRun(series, lines.attempts, time.monotonic() - started, code, stopped_by, error, run_dir, restarts)


def warmup_attempts(done: int, fraction: float, first_episode: int) -> int:
    """Attempts left out as warm-up: ``fraction`` of those done and the first (finished) episode's and one more,
    since the task node first writes its run folder (and loads the plotting libraries, some 40 MB) when that
    episode ends; at most half of the attempts, at least one."""
    if done <= 0:
        return 0
    wanted = max(math.ceil(fraction * done), first_episode + 1 if first_episode else 0)
    return max(1, min(wanted, done // 2))


def summarise(run: SoakRun, warmup_fraction: float, window_fraction: float) -> dict[str, Any]:
    """The soak's figures from its series and its run folder's attempt records."""
    try:
        episodes, attempts = load_run_folder(run.run_dir)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        episodes, attempts = [], []
        run.error = run.error or f"no results in {run.run_dir}: {exc}"
    done = len(attempts) or run.counted
    first = min((a.episode for a in attempts), default=None)
    finished = {e.episode for e in episodes}
    first_episode = sum(a.episode == first for a in attempts) if first in finished else 0
    warmup = warmup_attempts(done, warmup_fraction, first_episode)
    nodes = [{"node": name, **ps.node_summary(samples, warmup)} for name, samples in run.series.nodes.items()]
    drift = ps.stage_drift([a.stage_times_s for a in attempts], warmup, window_fraction, stage_names(attempts))
    metrics = episode_metrics(episodes, attempts)
    warm_times = [r["warm_s"] for r in nodes if r.get("warm") is not None]
    result = {"attempts": len(attempts), "attempts_counted": run.counted, "successes": metrics["successes"],
              "gsr": metrics["gsr"], "episodes": len({a.episode for a in attempts}),
              "episodes_finished": len(episodes), "dr": metrics["dr"], "wall_time_s": run.wall_time_s,
              "s_per_attempt": run.wall_time_s / done if done else math.nan, "warmup_attempts": warmup,
              "warmup_s": min(warm_times) if warm_times else math.nan, "returncode": run.returncode,
              "stopped_by": run.stopped_by, "error": run.error, "run_dir": str(run.run_dir),
              "launcher_restarts": run.restarts}
    return {"result": result, "nodes": nodes, "shm": shm_summary(run.series.shm, warmup), "stage_drift": drift,
            "host_load_1m": window_load(run.series.shm, warmup, done, window_fraction),
            "checks": checks(nodes, drift), "targets": TARGETS}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=30, help="attempts of the soak (the target run: 500)")
    parser.add_argument("--scenario", default="pile", help=f"one of {sorted(SCENARIOS)} (pile: 10 objects)")
    parser.add_argument("--num-objects", type=int, default=0, help="override the scenario's object count")
    parser.add_argument("--robot", default="panda", help="panda | ur5")
    parser.add_argument("--split", default="test", help="object split: train | val | test | all")
    parser.add_argument("--graspable-only", action="store_true",
                        help=f"only objects at most {GRASPABLE_REST_WIDTH} m wide lying flat")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    parser.add_argument("--methods", default="default", help="STAGE.FIELD=VALUE,... (registry names)")
    parser.add_argument("--interval", type=float, default=5.0, help="s between samples")
    parser.add_argument("--warmup-fraction", type=float, default=0.1,
                        help="attempts left out as warm-up (RSS, fds, threads and latencies count from there); "
                             "at least the first episode, at most half")
    parser.add_argument("--window-fraction", type=float, default=0.2,
                        help="stage drift: median of the last vs the first this fraction of attempts after warm-up")
    parser.add_argument("--no-images", action="store_true", help="the task node saves no per-attempt images")
    parser.add_argument("--timeout-min", type=float, default=0.0,
                        help="stop after this many minutes whatever the attempts (0 = 3 + 1 per attempt)")
    parser.add_argument("--out", type=Path, default=Path("runs/soak"), help="parent folder of the run folder")
    parser.add_argument("--json", type=Path, default=None, help="the figures + series (default <out>/<run>.json)")
    parser.add_argument("--plot", type=Path, default=None, help="the RSS plot (default: the JSON's name, .png)")
    parser.add_argument("--domain-id", type=int,
                        default=int(os.environ.get("GRASPSEG_SOAK_DOMAIN", DEFAULT_SOAK_DOMAIN)))
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    parser.add_argument("--quiet", action="store_true", help="do not echo the task node's attempt lines")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    argv = list(argv if argv is not None else sys.argv[1:])
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    exit_on_sigterm()  # `kill` unwinds through run_soak's clean-up: the launched graph is stopped, not orphaned
    try:
        if args.attempts < 1 or args.interval <= 0:
            raise ValueError("--attempts must be >= 1 and --interval > 0")
        methods = MethodSet.parse(args.methods)
        methods.node_parameters(graph_nodes(methods.graph))
        scenario = scenario_from(args.scenario, robot=args.robot, split=args.split, seed=args.seed,
                                 num_objects=args.num_objects or None,
                                 max_rest_width=GRASPABLE_REST_WIDTH if args.graspable_only else 0.0)
    except ValueError as exc:
        print(f"{TOOL}: {exc}", file=sys.stderr)
        return 2
    name = f"soak-{run_folder_name(scenario, methods)}"
    # one episode has at least one attempt, mostly more: the task node never runs out of episodes first
    overrides = graph_overrides(scenario, methods, args.attempts, args.out, name, save_images=not args.no_images,
                                extra={"sim_bridge": {"real_time_factor": 0.0}})
    timeout_s = 60.0 * (args.timeout_min or (3.0 + args.attempts))
    record = {**provenance(argv), "command": f"{TOOL} " + " ".join(argv)}
    echo = None if args.quiet else print
    run = run_soak(overrides, methods.graph, args.out / name, args.attempts, args.interval, args.domain_id,
                   timeout_s, echo, messages=None if args.quiet else sys.stderr)
    summary = summarise(run, args.warmup_fraction, args.window_fraction)
    json_path = args.json or args.out / f"{name}.json"
    plot_path = args.plot or json_path.with_suffix(".png")
    plotted = plot(plot_path, run.series, summary["result"]["warmup_s"])
    settings = {"attempts_target": args.attempts, "scenario": scenario.to_dict(), "methods": methods.record(),
                "graph": methods.graph, "interval_s": args.interval, "warmup_fraction": args.warmup_fraction,
                "window_fraction": args.window_fraction, "save_images": not args.no_images,
                "domain_id": args.domain_id}
    out = {"provenance": record, "settings": settings, **summary, "plot": str(plot_path) if plotted else None,
           "samples": run.series.columns()}
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(json_safe(out), indent=1, allow_nan=False) + "\n")  # NaN as null
    for line in report_lines(out):
        print(line)
    print(f"figures and series in {json_path}" + (f", plot {plot_path}" if plotted else " (no matplotlib: no plot)"))
    if run.error or not summary["result"]["attempts"]:
        return 1
    return 1 if args.check and not all(summary["checks"].values()) else 0


if __name__ == "__main__":
    sys.exit(main())
