"""One declutter run through the launched graph: the method set, the graph's parameters, the run and its records.

A `MethodSet` holds stage settings by registry name (``grasp_detection.method=net,segmentation.seeding=random``,
`graspseg_ros.registry.parse_overrides`); each goes, as the parameter ``STAGE.FIELD``, to every node of the graph
that runs the stage (`graspseg_ros.contract.NODE_STAGES`). A view alignment other than ``none`` runs the graph with
monozone_view_alignment (config/graph_declutter_mva.yaml), else config/graph_declutter.yaml. `run_declutter`
launches the graph, waits for the task node and reads its run folder (`report.load_run_folder`); the demo and
``graspseg-bench-declutter`` use it.
"""
from __future__ import annotations

import io
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from graspseg_ros import contract, registry
from graspseg_ros.tasks.declutter.records import episode_metrics
from graspseg_ros.tasks.declutter.report import load_run_folder
from graspseg_ros.tasks.declutter.rules import Scenario

GRAPH = "declutter"
ALIGNMENT_GRAPH = "declutter_mva"
NO_ALIGNMENT = "none"
DEFAULT_DOMAIN = 58


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ";".join(_text(v) for v in value)
    return str(value)


@dataclass(frozen=True)
class MethodSet:
    """The stage settings of one run set, {stage: {field: value}} (registry names); empty = every node's own."""

    stages: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    @classmethod
    def parse(cls, spec: str | Sequence[str]) -> "MethodSet":
        """``'grasp_detection.method=net,view_alignment.method=depth'`` (or '' / 'default'); ValueError names a
        bad stage, field or value."""
        return cls(registry.parse_overrides([spec] if isinstance(spec, str) else list(spec)))

    @property
    def view_alignment(self) -> str:
        """The view alignment method of the set ('none' when the set leaves the stage out)."""
        if "view_alignment" not in self.stages:
            return NO_ALIGNMENT
        return str(self.stages["view_alignment"].get(registry.METHOD_KEY, registry.default_method("view_alignment")))

    @property
    def graph(self) -> str:
        return GRAPH if self.view_alignment == NO_ALIGNMENT else ALIGNMENT_GRAPH

    def items(self) -> list[tuple[str, str, Any]]:
        """(stage, field, value) in registry stage order, each stage's method first."""
        out = []
        for stage in registry.STAGES:
            values = dict(self.stages.get(stage, {}))
            if registry.METHOD_KEY in values:
                out.append((stage, registry.METHOD_KEY, values.pop(registry.METHOD_KEY)))
            out += [(stage, name, value) for name, value in values.items()]
        return out

    def label(self) -> str:
        """``grasp_detection=net,view_alignment=depth,view_alignment.cps=false``; 'default' for the empty set."""
        return ",".join(f"{stage}={_text(value)}" if name == registry.METHOD_KEY else f"{stage}.{name}={_text(value)}"
                        for stage, name, value in self.items()) or "default"

    def record(self) -> dict[str, str]:
        """``STAGE.FIELD`` -> value as text (for the benchmark's rows)."""
        return {f"{stage}.{name}": _text(value) for stage, name, value in self.items()}

    def node_parameters(self, graph_nodes: Sequence[str]) -> dict[str, dict[str, Any]]:
        """{node: {'STAGE.FIELD': value}} for the nodes of ``graph_nodes`` that run each stage (view alignment
        ``none`` is the graph without an aligner: nothing to set); ValueError for a stage no node of the graph runs."""
        out: dict[str, dict[str, Any]] = {}
        for stage, name, value in self.items():
            if stage == "view_alignment" and self.view_alignment == NO_ALIGNMENT:
                continue
            nodes = [n for n in graph_nodes if stage in contract.NODE_STAGES.get(n, ())]
            if not nodes:
                raise ValueError(f"no node of the {self.graph} graph runs stage {stage} "
                                 f"(nodes: {', '.join(graph_nodes)})")
            for node in nodes:
                out.setdefault(node, {})[f"{stage}.{name}"] = list(value) if isinstance(value, tuple) else value
        return out


def graph_nodes(graph: str, config_dir: str | Path | None = None) -> list[str]:
    """The node names of the graph file ``graph`` (a bare name: config/graph_<name>.yaml)."""
    from graspseg_ros.launch import load_graph, resolve_graph_path

    return [n.name for n in load_graph(resolve_graph_path(graph, Path(config_dir) if config_dir else None)).nodes]


def graph_overrides(scenario: Scenario, methods: MethodSet, episodes: int, out_dir: Path, run_name: str, *,
                    place_back: bool = False, max_attempts: int = 0, save_images: bool = True,
                    extra: dict[str, dict[str, Any]] | None = None,
                    config_dir: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Per-node parameter overrides of the declutter graph for one run (``extra`` last)."""
    overrides: dict[str, dict[str, Any]] = {
        "sim_bridge": {"robot": scenario.robot},
        "arm_execution": {"robot": scenario.robot},
        "declutter": {"scenario": scenario.name, "scene_type": scenario.scene_type,
                      "num_objects": scenario.num_objects, "split": scenario.split,
                      "object_source": scenario.object_source, "objects_dir": scenario.objects_dir,
                      "robot": scenario.robot, "seed": scenario.seed, "episodes": int(episodes),
                      "max_rest_width_m": float(scenario.max_rest_width),
                      "place_back": bool(place_back), "max_attempts": int(max_attempts),
                      "output_dir": str(out_dir), "run_name": run_name, "save_images": bool(save_images)},
    }
    for node, params in methods.node_parameters(graph_nodes(methods.graph, config_dir)).items():
        overrides.setdefault(node, {}).update(params)
    for node, params in (extra or {}).items():
        overrides.setdefault(node, {}).update(params)
    return overrides


def run_folder_name(scenario: Scenario, methods: MethodSet) -> str:
    """``<scenario>-<robot>-<methods label>`` with characters other than letters, digits and ``_.=+-`` as '+'."""
    return re.sub(r"[^A-Za-z0-9_.=+-]", "+", f"{scenario.name}-{scenario.robot}-{methods.label()}")


@dataclass
class RunOutcome:
    """One launched run: the launcher's exit code, its run folder, what it measured and the nodes the launcher
    respawned (name -> respawns, those respawned only)."""

    returncode: int
    run_dir: Path
    metrics: dict
    episodes: list
    attempts: list
    wall_time_s: float
    error: str = ""
    restarts: dict[str, int] = field(default_factory=dict)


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


def run_declutter(scenario: Scenario, methods: MethodSet, episodes: int, out_dir: Path, run_name: str, *,
                  domain_id: int = DEFAULT_DOMAIN, timeout_s: float | None = None, place_back: bool = False,
                  max_attempts: int = 0, save_images: bool = True, echo: Callable[[str], None] | None = None,
                  extra: dict[str, dict[str, Any]] | None = None, config_dir: str | None = None) -> RunOutcome:
    """Launch the declutter graph for one run and read its run folder. ``echo`` receives the task node's output
    lines (None: silent). Never raises for a failed run: the outcome carries the exit code and the error."""
    from graspseg_ros.launch import GraphProcess

    run_dir = Path(out_dir) / run_name
    started = time.monotonic()
    error = ""
    code = 1
    output = _LineFilter(lambda line: line.startswith("[declutter]"), echo) if echo is not None else None
    graph = GraphProcess(output=output, messages=None, colour=False)
    try:
        overrides = graph_overrides(scenario, methods, episodes, Path(out_dir), run_name, place_back=place_back,
                                    max_attempts=max_attempts, save_images=save_images, extra=extra,
                                    config_dir=config_dir)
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
    restarts = {name: n for name, n in graph.restart_counts().items() if n}
    try:
        eps, atts = load_run_folder(run_dir)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        return RunOutcome(code or 1, run_dir, episode_metrics([], []), [], [], wall,
                          error or f"no results in {run_dir}: {exc}", restarts)
    return RunOutcome(code, run_dir, episode_metrics(eps, atts), eps, atts, wall, error, restarts)
