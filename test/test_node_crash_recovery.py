"""Every node of the declutter graphs killed (SIGKILL) during an episode: the launcher respawns it (the same command
line, parameters and remaps), the task waits for it and goes on, and the records stay whole; a node that stays down
ends the episode naming it (integration; docs/declutter.md, "When a node dies").

One launched graph per class: the fixed-view graph runs six small episodes and each test kills one node in its own
episode (segmentation, grasp_detection, object_grasp_matching, arm_execution during a grasp, sim_bridge, then one
episode with no kill); the view-alignment graph runs one episode in which monozone_view_alignment is killed. The
task node stays up after its run (``exit_when_done: false``), so the arm's goals can be looked at before the graph
stops. Kill moments are drawn from ``GRASPSEG_CRASH_SEED`` (default 7).
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from graspseg_ros.tasks.declutter.launched import MethodSet, graph_overrides
from graspseg_ros.tasks.declutter.rules import Scenario

pytestmark = pytest.mark.integration
FIXTURES = Path(__file__).resolve().parent / "fixtures"

SEED = int(os.environ.get("GRASPSEG_CRASH_SEED", "7"))
EPISODES = 6
FAILED_ENDS = ("node_failure", "error", "timeout")
SCENARIO = Scenario("pile", "packed", 3, split="train", object_source="primitives", seed=3, max_rest_width=0.045)
FAST = {"declutter": {"perception_timeout_s": 20.0, "recapture_after_s": 2.0, "node_restart_timeout_s": 60.0,
                      "max_consecutive_failures": 3, "exit_when_done": False},
        "sim_bridge": {"camera": {"width_px": 320, "height_px": 240}}}
ROS_STAMP = re.compile(r"\[(\d+\.\d+)\] \[")


class Run:
    """A launched declutter run: its graph, client node, run folder and seeded kill moments."""

    def __init__(self, session: Any, run_dir: Path) -> None:
        self.session, self.graph, self.run_dir = session, session.graph, run_dir
        self.rng = random.Random(SEED)

    def line(self, pattern: str, node: str = "declutter", timeout: float = 240.0) -> str:
        return self.graph.wait_for_output(pattern, node=node, timeout=timeout)

    def next_line(self, pattern: str, node: str, timeout: float = 120.0) -> None:
        """Wait for a line of ``node`` matching ``pattern`` logged from now on (by its ROS time stamp)."""
        since, regex = time.time(), re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for text in self.graph.output_lines(node)[-40:]:
                stamp = ROS_STAMP.search(text)
                if regex.search(text) and stamp and float(stamp.group(1)) >= since:
                    return
            time.sleep(0.01)
        raise TimeoutError(f"no line {pattern!r} of {node} within {timeout} s")

    def kill(self, node: str, wait_s: float = 0.0) -> None:
        time.sleep(wait_s)
        os.kill(self.graph.node_pids()[node], signal.SIGKILL)

    def summary(self) -> dict:
        return json.loads((self.run_dir / "summary.json").read_text())

    def episode(self, index: int) -> tuple[dict, list[dict]]:
        """Episode ``index`` of the run folder (once it is done) and its attempts."""
        self.line(rf"episode {index} done:")
        summary = self.summary()
        return summary["episodes"][index], [a for a in summary["attempts"] if a["episode"] == index]

    def task_lines(self, pattern: str) -> list[str]:
        return [t for t in self.graph.output_lines("declutter") if re.search(pattern, t)]


def assert_whole(episode: dict, attempts: list[dict]) -> None:
    """One record per attempt, numbered 1, 2, ... with no gap or repeat, and none both failed and successful."""
    assert [a["attempt"] for a in attempts] == list(range(1, episode["attempts"] + 1)), attempts
    assert episode["successes"] == sum(a["success"] for a in attempts)
    assert all(a["success"] != bool(a["failure_reason"]) for a in attempts), attempts


def assert_went_on(run: Run, index: int, node: str) -> tuple[dict, list[dict]]:
    episode, attempts = run.episode(index)
    assert episode["stop_reason"] not in FAILED_ENDS, (episode, attempts)
    assert_whole(episode, attempts)
    assert run.graph.restart_counts()[node] == 1, run.graph.restart_counts()
    return episode, attempts


def open_goals(run: Run, actions: tuple[str, ...]) -> list[str]:
    """Goals the arm's action servers report as accepted, executing or canceling (their latched status)."""
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from rclpy.qos import qos_profile_action_status_default

    latest: dict[str, Any] = {}
    node = run.session.node
    subs = [node.create_subscription(GoalStatusArray, f"{a}/_action/status",
                                     lambda msg, a=a: latest.__setitem__(a, msg), qos_profile_action_status_default)
            for a in actions]
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and len(latest) < len(actions):
        run.session.executor.spin_once(timeout_sec=0.1)
    for sub in subs:
        node.destroy_subscription(sub)
    active = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING, GoalStatus.STATUS_CANCELING)
    return [f"{a}: {s.status}" for a, msg in latest.items() for s in msg.status_list if s.status in active]


def _launch(launch_graph: Any, graph: str, methods: MethodSet, episodes: int, domain: int,
            out: Path) -> Iterator[Run]:
    overrides = graph_overrides(SCENARIO, methods, episodes, out, "run", save_images=False, extra=FAST)
    with launch_graph(graph, domain, overrides, out / "run" / "logs") as session:
        yield Run(session, out / "run")


# ------------------------------------------------------------------------------------------------ fixed views
@pytest.fixture(scope="class")
def fixed(launch_graph: Any, module_domain_id: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    yield from _launch(launch_graph, "declutter", MethodSet(), EPISODES, module_domain_id,
                       tmp_path_factory.mktemp("fixed"))


class TestFixedViewGraph:
    def test_segmentation_killed_while_the_task_captures_is_waited_for(self, fixed: Run) -> None:
        fixed.line(r"episode 0 attempt 1:")
        before = len(fixed.task_lines(""))
        fixed.kill("segmentation")
        assert_went_on(fixed, 0, "segmentation")
        lines = fixed.task_lines("")[before:]
        episode = lines[:next((i for i, t in enumerate(lines) if "episode 0 done" in t), len(lines))]
        unanswered = [t for t in episode if "no answer to the capture" in t]
        # the captures it did not answer name it: stuck there, or restarted and waited for (for how long); on a
        # loaded machine a slow later stage may miss the 2 s of one capture too, named as such
        named = [t for t in unanswered if re.search(r"stuck at segmentation|segmentation restarted; waiting up to "
                                                    r"60 s", t)]
        assert named and all(re.search(r"stuck at [a-z_]+|restarted; waiting", t) for t in unanswered), unanswered

    def test_grasp_detection_killed_at_a_random_moment(self, fixed: Run) -> None:
        fixed.line(r"episode 1 attempt 1:")
        fixed.kill("grasp_detection", fixed.rng.uniform(0.0, 1.5))
        assert_went_on(fixed, 1, "grasp_detection")

    def test_object_grasp_matching_killed_at_a_random_moment(self, fixed: Run) -> None:
        fixed.line(r"episode 2 attempt 1:")
        fixed.kill("object_grasp_matching", fixed.rng.uniform(0.0, 1.5))
        assert_went_on(fixed, 2, "object_grasp_matching")

    def test_arm_killed_during_a_grasp_records_that_attempt_once_as_lost(self, fixed: Run) -> None:
        fixed.line(r"episode 3 attempt 1:")
        fixed.next_line(r"pick: approach", "arm_execution")
        fixed.kill("arm_execution", fixed.rng.uniform(0.0, 0.1))
        episode, attempts = assert_went_on(fixed, 3, "arm_execution")
        lost = [a for a in attempts if a["failure_reason"] == "goal_lost"]
        assert len(lost) == 1 and not lost[0]["success"], attempts
        assert "arm_execution died" in lost[0]["message"]
        assert fixed.task_lines(r"waiting up to 60 s for arm_execution to come back")
        assert fixed.task_lines(r"arm_execution back after")

    def test_sim_killed_ends_its_episode_and_the_next_one_has_a_new_scene(self, fixed: Run) -> None:
        fixed.line(r"episode 4 attempt 1:")
        fixed.kill("sim_bridge", fixed.rng.uniform(0.0, 1.5))
        episode, attempts = fixed.episode(4)
        assert episode["stop_reason"] == "node_failure" and "sim_bridge restarted" in episode["message"], episode
        assert_whole(episode, attempts)
        lost = [a["attempt"] for a in attempts if a["failure_reason"] == "world_lost"]  # a grasp it cut short
        assert lost in ([], [episode["attempts"]]), attempts
        # counted on the last ground truth of its own world (3 objects), not on the new sim's one-object scene
        assert episode["objects_present"] == 3 and episode["objects_removed"] <= episode["successes"], episode
        assert episode["objects_removed"] + len(episode["objects_left"]) >= 2, episode
        assert fixed.graph.restart_counts()["sim_bridge"] == 1
        following, more = fixed.episode(5)
        assert following["stop_reason"] not in FAILED_ENDS and following["objects_present"] == 3, following
        assert_whole(following, more)

    def test_the_run_keeps_every_attempt_once_and_no_goal_open(self, fixed: Run) -> None:
        fixed.line(r"run done:")
        summary = fixed.summary()
        assert len(summary["episodes"]) == EPISODES
        keys = [(a["episode"], a["attempt"]) for a in summary["attempts"]]
        assert len(keys) == len(set(keys)) == sum(e["attempts"] for e in summary["episodes"])
        assert open_goals(fixed, ("/arm/execute_grasp", "/arm/move_camera")) == []
        busy = [t for t in fixed.graph.output_lines("arm_execution") if "arm is busy" in t]
        assert not busy, busy  # no goal of the task was still running when the next one came
        assert {n for n, k in fixed.graph.restart_counts().items() if k} == {
            "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution", "sim_bridge"}


# ------------------------------------------------------------------------------------------------ view alignment
@pytest.fixture(scope="class")
def aligned(launch_graph: Any, domain_picker: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    yield from _launch(launch_graph, "declutter_mva", MethodSet({"view_alignment": {"method": "depth"}}), 1,
                       domain_picker.next_domain_id(), tmp_path_factory.mktemp("aligned"))


class TestViewAlignmentGraph:
    def test_view_alignment_killed_at_a_random_moment_is_asked_again(self, aligned: Run) -> None:
        aligned.line(r"episode 0 attempt 1:")
        aligned.kill("monozone_view_alignment", aligned.rng.uniform(0.0, 1.0))
        assert_went_on(aligned, 0, "monozone_view_alignment")
        assert aligned.task_lines(r"waiting up to 60 s for monozone_view_alignment to come back")
        assert open_goals(aligned, ("/arm/execute_grasp", "/arm/move_camera")) == []


# ------------------------------------------------------------------------------------------------ the launcher
def test_a_respawned_node_gets_the_same_command_line_parameters_and_remaps(domain_id: int) -> None:
    from graspseg_ros.launch import GraphProcess, graph_from_dict

    again = {"respawn": True, "respawn_delay": 0.0, "max_respawns": 1, "remap": {"/a": "/b"}}
    graph = graph_from_dict({"nodes": [
        {"name": "probe", "executable": str(FIXTURES / "launcher_param_probe.py"),
         "parameters": {"speed": 2.5, "arm": {"name": "panda"}}, **again},  # prints its parameters, exits 0
        {"name": "dummy", "executable": str(FIXTURES / "launcher_dummy_node.py"), "args": ["--print-argv"], **again},
    ]})
    with GraphProcess(output=None, messages=None).start(graph, domain_id=domain_id) as launched:
        launched.wait_for_output(r"^argv ", node="dummy")
        os.kill(launched.node_pids()["dummy"], signal.SIGKILL)

        def printed(node: str, prefix: str) -> list[str]:
            return [t for t in launched.output_lines(node) if t.startswith(prefix)]

        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and min(len(printed("dummy", "argv ")), len(printed("probe", "params "))) < 2:
            time.sleep(0.05)
        argv, params = printed("dummy", "argv "), printed("probe", "params ")
        assert launched.restart_counts() == {"probe": 1, "dummy": 1}
    assert len(argv) == len(params) == 2 and argv[0] == argv[1] and params[0] == params[1], (argv, params)
    values = json.loads(params[0][7:])
    assert "/a:=/b" in json.loads(argv[0][5:]) and (values["arm.name"], values["speed"]) == ("panda", 2.5)


def test_a_node_that_stays_down_ends_the_episode_naming_it(tmp_path: Path, domain_id: int) -> None:
    from graspseg_ros.launch import GraphProcess, load_graph, resolve_graph_path

    graph = load_graph(resolve_graph_path("declutter"))
    graph.node("grasp_detection").respawn = False  # as when its respawns are used up
    extra = {**FAST, "declutter": {**FAST["declutter"], "perception_timeout_s": 6.0, "exit_when_done": True}}
    overrides = graph_overrides(SCENARIO, MethodSet(), 1, tmp_path, "run", save_images=False, extra=extra)
    launched = GraphProcess(output=None, messages=None)
    with launched.start(graph, domain_id=domain_id, overrides=overrides, log_dir=tmp_path / "run" / "logs"):
        launched.wait_for_output(r"episode 0 attempt 1:", node="declutter", timeout=240)
        os.kill(launched.node_pids()["grasp_detection"], signal.SIGKILL)
        code = launched.wait(timeout=120)
    assert code == 1 and launched.restart_counts()["grasp_detection"] == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    (episode,) = summary["episodes"]
    assert episode["stop_reason"] == "node_failure" and "stuck at grasp_detection" in episode["message"], episode
    assert_whole(episode, summary["attempts"])
