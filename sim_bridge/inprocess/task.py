"""One declutter run in-process: the declutter graph's nodes, as configured, built in this process over one sim.

`graph_values` gives every node the flat parameters the launcher would start it with, `build_harness` builds the
sim, the arm, each node's stage and the task from them, and `run_in_process` is `launched.run_declutter` without
processes (the same run folder and `RunOutcome`). The loop's clock is the sim time, which only the arm's waits (and a
capture's single step) advance, so a run is deterministic and the records' times are sim seconds, in which
perception takes no time; the outcome's ``wall_time_s`` is the real time of the run.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

from graspseg_ros import contract, registry, settings
from graspseg_ros.arm.config import arm_configs
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.mcigp.methods import build_aligner
from graspseg_ros.paths import configured_parameters, flatten_parameters
from graspseg_ros.perception.pipeline import PerceptionPipeline
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.episode import DeclutterTask
from graspseg_ros.tasks.declutter.io import RECORDED_FIELDS
from graspseg_ros.tasks.declutter.launched import MethodSet, RunOutcome, graph_overrides
from graspseg_ros.tasks.declutter.records import episode_metrics
from graspseg_ros.tasks.declutter.rules import Scenario
from sim_bridge.config import SimBridgeConfig, sim_config
from sim_bridge.inprocess.alignment import DEFAULT_POSITION_TOLERANCE_M, SimCameraIO, SimViewAligner
from sim_bridge.inprocess.arm import in_process_arm
from sim_bridge.inprocess.camera import SimCamera
from sim_bridge.inprocess.declutter_arm import SimTaskArm
from sim_bridge.inprocess.perception import SimPerception
from sim_bridge.inprocess.world import SimWorld
from sim_bridge.simulation import Simulation



class RunLog:
    """A log for the library's loops (``info`` / ``warning`` / ``error``): lines ``[LEVEL] [name]: text`` to the
    file ``path`` (None: none) and, prefixed ``[name]``, to ``echo``."""

    def __init__(self, name: str, path: Path | None = None, echo: Callable[[str], None] | None = None) -> None:
        self.name, self.echo = name, echo
        self.file: TextIO | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.file = path.open("a", encoding="utf-8")

    def _line(self, level: str, text: str) -> None:
        line = f"[{level}] [{self.name}]: {text}"
        if self.file is not None:
            self.file.write(line + "\n")
            self.file.flush()
        if self.echo is not None:
            self.echo(f"[{self.name}] {line}")

    def info(self, text: str) -> None:
        self._line("INFO", text)

    def warning(self, text: str) -> None:
        self._line("WARN", text)

    warn = warning

    def error(self, text: str) -> None:
        self._line("ERROR", text)

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None


def graph_values(graph: str, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """{node: flat parameters} of every node of the graph file ``graph`` (a bare name: config/graph_<name>.yaml):
    its params files in order, the graph's inline parameters, then ``overrides`` ({node: {name: value}})."""
    from graspseg_ros.launch import load_graph, resolve_graph_path

    values: dict[str, dict[str, Any]] = {}
    for spec in load_graph(resolve_graph_path(graph)).nodes:
        flat: dict[str, Any] = {}
        for params_file in spec.params:
            flat.update(flatten_parameters(configured_parameters(params_file, spec.name)))
        flat.update(flatten_parameters(dict(spec.parameters)))
        flat.update(flatten_parameters(dict((overrides or {}).get(spec.name, {}))))
        values[spec.name] = flat
    return values


def recorded_methods(values: Mapping[str, Mapping[str, Any]], view_alignment: bool) -> dict[str, str]:
    """``STAGE.method`` and `RECORDED_FIELDS` of every node in ``values`` that runs a stage, as text (booleans
    lower-case), as the task node records them; ``view_alignment.method`` 'none' without view alignment."""
    methods: dict[str, str] = {}
    for node, stages in contract.NODE_STAGES.items():
        if node not in values:
            continue
        for stage in stages:
            defaults = {info.name: info.default for info in registry.stage_settings(stage)}
            for name in (f"{stage}.{f}" for f in (registry.METHOD_KEY,) + RECORDED_FIELDS.get(stage, ())):
                value = values[node].get(name, defaults.get(name))
                if value is not None:
                    methods.setdefault(name, str(value).lower() if isinstance(value, bool) else str(value))
    if not view_alignment:
        methods.setdefault("view_alignment.method", "none")
    return methods


@dataclass
class Harness:
    """A built in-process run: the sim, its parts and the task over them; `close` when done."""

    sim: Simulation
    task: DeclutterTask
    perception: SimPerception
    aligner: SimViewAligner | None
    values: dict[str, dict[str, Any]]
    logs: list[RunLog] = field(default_factory=list)

    def close(self) -> None:
        for log in self.logs:
            log.close()
        self.sim.close()


def _perception_pipeline(values: Mapping[str, Mapping[str, Any]]) -> PerceptionPipeline:
    """The stages the graph's perception nodes run, each built as its node builds it (no grasp detection, matching
    or selection where the graph has no such node)."""
    segmenter = registry.choice("segmentation", values["segmentation"]).build()
    detector = matcher = selector = None
    if "grasp_detection" in values:
        v = values["grasp_detection"]
        detector = registry.choice("grasp_detection", v).build(
            gripper=settings.from_parameters(GripperSpec, v, "gripper."))
    if "object_grasp_matching" in values:
        v = values["object_grasp_matching"]
        matcher, selector = registry.choice("matching", v).build(), registry.choice("selection", v).build()
    return PerceptionPipeline(segmenter, detector, matcher, selector)  # type: ignore[arg-type]


def build_harness(scenario: Scenario, methods: MethodSet, episodes: int, out_dir: Path | str, run_name: str, *,
                  place_back: bool = False, max_attempts: int = 0, save_images: bool = True,
                  extra: dict[str, dict[str, Any]] | None = None,
                  echo: Callable[[str], None] | None = None) -> Harness:
    """Everything of one run: from `graph_values` (with the run's `launched.graph_overrides`, so scenario, robot and
    ``--methods`` reach the same nodes' settings) the sim (`sim_bridge.config.sim_config`), the arm
    (`inprocess.arm.in_process_arm`), each node's stage (segmentation; grasp_detection, matching and selection, or
    with view alignment the monozone node's aligner and detector) and the task (`DeclutterTask`) over
    `world.SimWorld`, `declutter_arm.SimTaskArm`, `perception.SimPerception` and `alignment.SimViewAligner`. The
    arguments are `launched.run_declutter`'s. ValueError for a setting no node of the graph takes or a bad value."""
    run_dir = Path(out_dir) / run_name
    overrides = graph_overrides(scenario, methods, episodes, Path(out_dir), run_name, place_back=place_back,
                                max_attempts=max_attempts, save_images=save_images, extra=extra)
    values = graph_values(methods.graph, overrides)
    config = settings.from_parameters(DeclutterConfig, values["declutter"])
    sim = Simulation(sim_config(settings.from_parameters(SimBridgeConfig, values["sim_bridge"])))
    logs = [RunLog("declutter", run_dir / "logs" / "declutter.log", echo),
            RunLog("arm_execution", run_dir / "logs" / "arm_execution.log")]
    try:
        arm = in_process_arm(sim, *arm_configs(values["arm_execution"]), log=logs[1])

        def clock() -> float:
            return sim.time

        camera = SimCamera(sim, arm.io)
        perception = SimPerception(camera, _perception_pipeline(values), clock,
                                   recorded_methods(values, config.view_alignment), config.save_images)
        aligner = None
        if config.view_alignment:
            v = values["monozone_view_alignment"]
            camera_io = SimCameraIO(camera, arm, perception.segment,
                                    float(v.get("position_tolerance_m", DEFAULT_POSITION_TOLERANCE_M)))
            built = build_aligner(v, camera_io, settings.from_parameters(GripperSpec, v, "gripper."))
            if built is None:
                raise ValueError("view_alignment.method none runs no MCIGP: view_alignment needs depth, quality or "
                                 "fixed")
            aligner = SimViewAligner(built, camera_io, perception, clock, log=logs[0])
        task = DeclutterTask(config, SimWorld(sim, camera, logs[0]), SimTaskArm(arm), perception, aligner,
                             run_dir=run_dir, log=logs[0], clock=clock)
    except BaseException:
        for log in logs:
            log.close()
        sim.close()
        raise
    return Harness(sim, task, perception, aligner, values, logs)


def run_in_process(scenario: Scenario, methods: MethodSet, episodes: int, out_dir: Path | str, run_name: str, *,
                   place_back: bool = False, max_attempts: int = 0, save_images: bool = True,
                   echo: Callable[[str], None] | None = None,
                   extra: dict[str, dict[str, Any]] | None = None) -> RunOutcome:
    """`launched.run_declutter` in this process (`build_harness`): ``echo`` receives the task's lines; the outcome
    holds the records of the episodes done, the run folder the logs as ``logs/declutter.log`` and
    ``logs/arm_execution.log``. Never raises for a failed run: the outcome carries the exit code (1) and the
    error."""
    from graspseg_ros.runtime.cpu_threads import limit_blas_threads

    limit_blas_threads(1)  # as every node process does
    started = time.monotonic()
    code, error = 1, ""
    harness: Harness | None = None
    try:
        harness = build_harness(scenario, methods, episodes, out_dir, run_name, place_back=place_back,
                                max_attempts=max_attempts, save_images=save_images, extra=extra, echo=echo)
        code = harness.task.run()
    except Exception as exc:  # a bad setting or a broken build: report, never crash the whole benchmark
        error = f"{type(exc).__name__}: {exc}"
    except KeyboardInterrupt:
        if harness is not None and (harness.task.attempts or harness.task.episodes):
            harness.task.write()  # keep what was measured
        raise
    finally:
        if harness is not None:
            harness.close()
    episodes_done = list(harness.task.episodes) if harness is not None else []
    attempts_done = list(harness.task.attempts) if harness is not None else []
    return RunOutcome(code, Path(out_dir) / run_name, episode_metrics(episodes_done, attempts_done), episodes_done,
                      attempts_done, time.monotonic() - started, error)
