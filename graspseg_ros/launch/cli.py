"""The `graspseg-launch` command line: arguments, `--dry-run`, signals to the running graph, exit codes."""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from graspseg_ros.launch.commands import (
    DEFAULT_DOMAIN_ID,
    MAX_DOMAIN_ID,
    MIN_DOMAIN_ID,
    check_domain_id,
    default_domain_id,
    format_plan,
    plan_graph,
)
from graspseg_ros.launch.graph import apply_overrides, load_graph, resolve_graph_path
from graspseg_ros.launch.processes import DEFAULT_SIGINT_TIMEOUT_S, DEFAULT_SIGTERM_TIMEOUT_S, EXIT_OK, GraphProcess
from graspseg_ros.paths import config_dir as default_config_dir

EXIT_USAGE = 2


def build_arg_parser() -> argparse.ArgumentParser:
    """The `graspseg-launch` argument parser."""
    parser = argparse.ArgumentParser(
        prog="graspseg-launch",
        description="Start a graspseg_ros node graph from a YAML graph file (see docs/launcher.md).",
    )
    parser.add_argument(
        "graph", metavar="GRAPH", help="graph file, or a bare name NAME for <config-dir>/graph_NAME.yaml or NAME.yaml"
    )
    parser.add_argument(
        "--domain-id", default=None,
        help=f"ROS_DOMAIN_ID ({MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}; default env ROS_DOMAIN_ID, else {DEFAULT_DOMAIN_ID})",
    )
    parser.add_argument(
        "--config-dir", default=None, help="directory of params files and the Fast DDS profile (default: see docs)"
    )
    parser.add_argument("--log-dir", default=None, help="also write each node's output to LOG_DIR/<node>.log")
    parser.add_argument("--timeout", type=float, default=None, help="stop the graph after this many seconds")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
        help="override a parameter (value parsed as YAML); repeatable",
    )
    parser.add_argument("--dry-run", action="store_true", help="print commands and environment, start nothing")
    parser.add_argument(
        "--sigint-timeout", type=float, default=DEFAULT_SIGINT_TIMEOUT_S,
        help="seconds to wait after SIGINT before SIGTERM",
    )
    parser.add_argument(
        "--sigterm-timeout", type=float, default=DEFAULT_SIGTERM_TIMEOUT_S,
        help="seconds to wait after SIGTERM before SIGKILL",
    )
    parser.add_argument("--no-color", action="store_true", help="never colour the node prefixes")
    return parser


def _install_signal_handlers(graph: GraphProcess) -> dict[int, Any]:
    """Route SIGINT/SIGTERM to `graph` (first: stop, later: hurry); returns the old handlers."""
    def handler(signum: int, _frame: object) -> None:
        if graph.stop_requested():
            graph.hurry_stop()
        else:
            graph.request_stop(f"received {signal.Signals(signum).name}")

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def _usage_error(exc: Exception) -> int:
    print(f"graspseg-launch: error: {exc}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    """Entry point of `graspseg-launch` / `python -m graspseg_ros.launch`; returns the exit code."""
    args = build_arg_parser().parse_args(argv)
    try:
        domain = check_domain_id(args.domain_id) if args.domain_id is not None else default_domain_id()
        if args.timeout is not None and args.timeout <= 0:
            raise ValueError(f"--timeout must be > 0 seconds, got {args.timeout}")
        cfg = Path(args.config_dir) if args.config_dir else default_config_dir()
        if args.config_dir and not cfg.is_dir():
            raise ValueError(f"--config-dir {args.config_dir}: no such directory")
        graph = apply_overrides(load_graph(resolve_graph_path(args.graph, cfg)), args.overrides)
        if args.dry_run:
            print(format_plan(plan_graph(graph, domain, cfg), domain, graph))
            return EXIT_OK
        runner = GraphProcess(
            colour=False if args.no_color else None,
            sigint_timeout=args.sigint_timeout,
            sigterm_timeout=args.sigterm_timeout,
        )
    except (ValueError, OSError) as exc:
        return _usage_error(exc)
    old_handlers = _install_signal_handlers(runner)
    try:
        try:
            runner.start(graph, domain_id=domain, config_dir=cfg, log_dir=args.log_dir)
        except (ValueError, OSError) as exc:
            return _usage_error(exc)
        return _wait_for_graph(runner, args.timeout)
    finally:
        for sig, old in old_handlers.items():
            signal.signal(sig, old)


def _wait_for_graph(runner: GraphProcess, timeout: float | None) -> int:
    """Wait for the graph to end, stopping it after `timeout` s if given; its exit code."""
    deadline = time.monotonic() + timeout if timeout is not None else None
    while True:
        try:
            return runner.wait(0.2)
        except TimeoutError:
            if deadline is not None and time.monotonic() >= deadline:
                runner.request_stop(f"timeout of {timeout:g} s reached")
                deadline = None
