"""What the declutter task does when a node dies, without ROS: which process runs a node (`io.node_changes`,
`node_watch.NodeWatch` over a fake graph) and the episode loop over a fake cell whose arm loses a goal, restarts
before taking one, or whose world restarts (docs/declutter.md, "When a node dies")."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from graspseg_nodes import node_watch
from graspseg_nodes.node_watch import NodeWatch, reply_topic
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.episode import DeclutterTask
from graspseg_ros.tasks.declutter.io import (GONE, RESTARTED, Capture, GoalLost, GraspOutcome, NodeFailure,
                                             NodeRestarted, Observation, SeenObject, TaskGrasp, WorldLost,
                                             describe_changes, node_changes)
from graspseg_ros.tasks.declutter.rules import STOP_NODE_FAILURE, STOP_TABLE_CLEAR


# ------------------------------------------------------------------------------------------------ which process
def test_a_new_process_is_a_restart_even_while_the_dead_one_is_listed() -> None:
    known = {"arm": frozenset({"p1"}), "sim": frozenset({"s1"}), "late": frozenset()}
    assert node_changes(known, {"arm": frozenset({"p1"}), "sim": frozenset({"s1"})}) == {}
    now = {"arm": frozenset({"p1", "p2"}), "sim": frozenset(), "late": frozenset({"l1"})}
    assert node_changes(known, now) == {"arm": RESTARTED, "sim": GONE}  # a node never seen has no change
    assert node_changes({"arm": frozenset({"p1", "p2"})}, {"arm": frozenset({"p2"})}) == {}  # lease ended
    assert describe_changes({"sim": GONE, "arm": RESTARTED}) == "arm restarted, sim gone"


def _gid(process: int, entity: int) -> list[int]:
    return [process] * 12 + [0, 0, entity, 3]


class FakeGraph:
    """The publishers of each topic as (node name, gid), as rclpy lists them."""

    def __init__(self) -> None:
        self.writers: dict[str, list[tuple[str, list[int]]]] = {}

    def get_publishers_info_by_topic(self, topic: str, no_mangle: bool = False) -> list[SimpleNamespace]:
        return [SimpleNamespace(node_name=n, endpoint_gid=g) for n, g in self.writers.get(topic, [])]


def test_the_watch_tells_processes_apart_by_participant(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(node_watch, "WATCH_PERIOD_S", 0.0)
    graph = FakeGraph()
    graph.writers["/rosout"] = [("arm_execution", _gid(1, 1)), ("other", _gid(9, 1))]
    watch = NodeWatch(graph, ["arm_execution", "sim_bridge"])  # type: ignore[arg-type]
    watch.accept()
    assert watch.changes() == {}
    graph.writers["/rosout"].append(("sim_bridge", _gid(2, 1)))  # seen for the first time: known from now on
    assert watch.changes() == {} and watch.known["sim_bridge"] == {bytes(_gid(2, 1)[:12]).hex()}
    graph.writers["/rosout"].append(("arm_execution", _gid(3, 1)))  # respawned; the killed one still listed
    assert watch.changes() == {"arm_execution": RESTARTED}
    new = watch.now()["arm_execution"] - watch.known["arm_execution"]
    service = reply_topic("/arm/go_home")
    graph.writers[service] = [("arm_execution", _gid(1, 7))]
    assert not watch.serves(new, ["/arm/go_home"])  # only the dead process serves it
    graph.writers[service].append(("arm_execution", _gid(3, 7)))
    assert watch.serves(new, ["/arm/go_home"]) and watch.serves(new, ["/not/listed"])
    watch.accept(["arm_execution"])
    graph.writers["/rosout"] = [w for w in graph.writers["/rosout"] if w[1] != _gid(1, 1)]  # lease ran out
    assert watch.changes() == {}
    graph.writers["/rosout"] = [w for w in graph.writers["/rosout"] if w[0] != "sim_bridge"]
    assert watch.changes(["sim_bridge"]) == {"sim_bridge": GONE}


# ------------------------------------------------------------------------------------------------ the loop
HOME, DOWN = np.array([0.45, 0.0, 0.6]), np.array([1.0, 0.0, 0.0, 0.0])  # camera straight down
PLACES = {"a": (0.40, -0.10), "b": (0.50, 0.10), "c": (0.45, 0.20)}


class Cell:
    """World, arm and perception of a table seen from above: every object shows with one grasp, best first in
    name order; each grasp gets the next of ``outcomes`` ('' = success, a failure reason, or an exception)."""

    def __init__(self, names: list[str], outcomes: list) -> None:
        self.names, self.outcomes = list(names), list(outcomes)
        self.left = list(names)
        self.stamp = 0.0
        self.calls: list[str] = []
        self.plan_failures: list[Exception] = []  # raised by the next plan checks, in turn

    def reset_scene(self, scenario: object, seed: int) -> None:
        self.left = list(self.names)
        self.calls.append("reset")

    def objects(self, after_s: float | None = None) -> None:
        return None

    def instance_labels(self, capture: Capture) -> None:
        return None

    def go_home(self) -> None:
        self.calls.append("home")

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[bool, str]:
        return True, "reached"

    def plan_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        self.calls.append(f"plan {grasp.source}")
        if self.plan_failures:  # the arm dies while it plans
            raise self.plan_failures.pop(0)
        return GraspOutcome(True, "", "plannable")

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        self.calls.append(f"execute {grasp.source}")
        outcome = self.outcomes.pop(0)
        if isinstance(outcome, Exception):
            raise outcome
        if not outcome:
            self.left.remove(grasp.source)
        return GraspOutcome(not outcome, outcome, outcome or "lifted")

    def observe(self) -> Observation:
        self.stamp += 1.0
        self.calls.append("observe")
        seen = []
        for i, name in enumerate(sorted(self.left)):
            x, y = PLACES[name]
            position = (x - HOME[0], -(y - HOME[1]), 0.58)
            grasp = TaskGrasp(position, (0.0, 0.0, 0.0, 1.0), 0.04, 0.9 - 0.1 * i, self.names.index(name) + 1,
                              GraspRectangle(10.0, 10.0, 0.0, 20.0, 8.0), name)
            seen.append(SeenObject(grasp.instance_id, position, (grasp,)))
        return Observation(Capture(self.stamp), tuple(seen), seen[0].grasps[0] if seen else None)

    def camera_pose(self, capture: Capture) -> tuple[np.ndarray, np.ndarray]:
        return HOME.copy(), DOWN.copy()

    def current_camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return HOME.copy(), DOWN.copy()

    def camera_intrinsics(self) -> None:
        return None  # no coverage views

    def images(self, capture: Capture) -> dict:
        return {}

    def stage_ends(self, capture: Capture) -> dict:
        return {}

    def methods(self) -> dict:
        return {}


def _run(cell: Cell, tmp_path: Path, **config: object) -> tuple[DeclutterTask, int]:
    cfg = DeclutterConfig(scenario="pile", num_objects=len(cell.names), extra_views_m=(), save_images=False,
                          use_ground_truth=False, **config)
    task = DeclutterTask(cfg, cell, cell, cell, run_dir=tmp_path / "run")
    return task, task.run()


def _numbers(task: DeclutterTask, episode: int) -> list[int]:
    return [a.attempt for a in task.attempts if a.episode == episode]


def test_a_goal_lost_with_the_arm_is_one_failed_attempt_and_the_episode_goes_on(tmp_path: Path) -> None:
    cell = Cell(["a", "b"], ["", GoalLost("ExecuteGrasp: arm_execution died"), ""])
    task, code = _run(cell, tmp_path)
    assert code == 0
    (episode,) = task.episodes
    assert episode.stop_reason == STOP_TABLE_CLEAR and (episode.attempts, episode.successes) == (3, 2)
    assert _numbers(task, 0) == [1, 2, 3]
    lost = task.attempts[1]
    assert not lost.success and lost.failure_reason == "goal_lost" and "arm_execution died" in lost.message


def test_an_arm_that_restarted_before_taking_the_goal_makes_no_attempt_and_the_task_looks_again(
        tmp_path: Path) -> None:
    cell = Cell(["a", "b"], ["", NodeRestarted("arm_execution restarted before it took the grasp goal"), ""])
    task, code = _run(cell, tmp_path)
    assert code == 0 and task.episodes[0].stop_reason == STOP_TABLE_CLEAR
    assert _numbers(task, 0) == [1, 2] and all(a.success for a in task.attempts)
    executes = [i for i, c in enumerate(cell.calls) if c.startswith("execute")]
    assert len(executes) == 3 and "observe" in cell.calls[executes[1]:executes[2]]  # captured again


def test_an_arm_that_restarted_while_it_planned_makes_no_attempt_and_the_task_looks_again(tmp_path: Path) -> None:
    cell = Cell(["a", "b"], ["", ""])
    cell.plan_failures = [NodeRestarted("arm_execution restarted while it planned a grasp")]
    task, code = _run(cell, tmp_path)
    assert code == 0 and task.episodes[0].stop_reason == STOP_TABLE_CLEAR
    assert _numbers(task, 0) == [1, 2] and all(a.success for a in task.attempts)
    plans = [i for i, c in enumerate(cell.calls) if c.startswith("plan")]
    assert "observe" in cell.calls[plans[0]:plans[1]]  # captured again after the lost plan


def test_a_world_that_restarted_ends_the_episode_and_the_next_one_gets_a_new_scene(tmp_path: Path) -> None:
    cell = Cell(["a", "b"], ["", WorldLost("sim_bridge restarted: the episode's scene is gone"), "", ""])
    task, code = _run(cell, tmp_path, episodes=2)
    assert code == 1  # the run says a node failed
    first, second = task.episodes
    assert first.stop_reason == STOP_NODE_FAILURE and "scene is gone" in first.message
    assert [a.failure_reason for a in task.attempts if a.episode == 0] == ["", "world_lost"]
    assert second.stop_reason == STOP_TABLE_CLEAR and _numbers(task, 1) == [1, 2]
    assert cell.calls.count("reset") == 2


@pytest.mark.parametrize("failure, reset", [(WorldLost("sim_bridge restarted"), False),
                                            (NodeFailure("ExecuteGrasp: no result"), True)])
def test_without_a_new_scene_or_a_node_back_the_run_stops(tmp_path: Path, failure: NodeFailure,
                                                          reset: bool) -> None:
    cell = Cell(["a", "b"], ["", failure])
    task, code = _run(cell, tmp_path, episodes=2, reset_scene=reset)
    assert code == 1 and len(task.episodes) == 1
    assert task.episodes[0].stop_reason == STOP_NODE_FAILURE and task.attempts[-1].failure_reason == failure.reason


@pytest.mark.parametrize("name", ["declutter", "declutter_mva"])
def test_every_node_of_the_declutter_graphs_but_the_task_respawns(name: str) -> None:
    from graspseg_ros.launch import load_graph, resolve_graph_path

    graph = load_graph(resolve_graph_path(name))
    assert {n.name for n in graph.nodes if not n.respawn} == {"declutter"}
    assert all(n.max_respawns >= 1 and n.respawn_delay <= 2.0 for n in graph.nodes if n.respawn)
    assert graph.node("declutter").ends_graph
