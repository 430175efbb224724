"""The declutter loop in-process over the sim (`sim_bridge.inprocess.task`): an episode removes objects, the same
scenario gives the same attempts twice, method overrides reach the nodes' stages, MCIGP's depth alignment runs."""
from __future__ import annotations

import json

import pytest

from graspseg_ros import registry
from graspseg_ros.tasks.declutter.launched import MethodSet, graph_overrides
from graspseg_ros.tasks.declutter.rules import scenario_from
from sim_bridge.inprocess.task import build_harness, graph_values, run_in_process

SCENARIO = scenario_from("pile", num_objects=3, seed=0)


def run(folder, methods: str = "default", max_attempts: int = 2):
    return run_in_process(SCENARIO, MethodSet.parse(methods), 1, folder, "run", max_attempts=max_attempts,
                          save_images=False)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    return [run(tmp_path_factory.mktemp(f"run{i}")) for i in range(2)]


def test_an_episode_removes_objects(two_runs):
    outcome = two_runs[0]
    assert outcome.returncode == 0 and not outcome.error
    (episode,) = outcome.episodes
    assert episode.objects_present == 3
    assert 1 <= episode.attempts <= 2 and episode.successes >= 1
    assert episode.objects_removed >= 1
    success = next(a for a in outcome.attempts if a.success)
    assert success.object_name  # the ground truth names the object under the grasp
    assert success.objects_on_table_after == success.objects_on_table_before - 1
    summary = json.loads((outcome.run_dir / "summary.json").read_text())
    assert summary["metrics"]["objects_removed"] == episode.objects_removed
    assert "attempt 1" in (outcome.run_dir / "logs" / "declutter.log").read_text()


def test_the_same_scenario_gives_the_same_attempts(two_runs):
    def attempts(outcome):  # all but the arm's own planning and execution times, which are wall times
        return [(a.attempt, a.instance_id, a.object_name, a.grasp_quality, a.grasp_width_m, a.success,
                 a.failure_reason, a.objects_on_table_before, a.objects_on_table_after, a.wall_time_s,
                 a.stage_times_s) for a in outcome.attempts]

    first, second = two_runs
    assert attempts(first) == attempts(second)
    assert [(e.stop_reason, e.objects_removed, e.wall_time_s, e.objects_left) for e in first.episodes] == \
        [(e.stop_reason, e.objects_removed, e.wall_time_s, e.objects_left) for e in second.episodes]


def test_the_graph_and_run_settings_reach_the_nodes():
    methods = MethodSet.parse("grasp_detection.method=net")
    values = graph_values(methods.graph, graph_overrides(SCENARIO, methods, 2, "/tmp", "x"))
    assert values["sim_bridge"]["real_time_factor"] == 0.0  # the graph file's inline value over sim_bridge.yaml's
    assert values["grasp_detection"]["grasp_detection.method"] == "net"
    assert values["declutter"]["num_objects"] == 3 and values["declutter"]["episodes"] == 2
    assert "monozone_view_alignment" not in values


def test_a_method_override_reaches_the_pipeline(tmp_path):
    override = "selection.method=closest_to_camera"
    harness = build_harness(SCENARIO, MethodSet.parse(override), 1, tmp_path, "run", save_images=False)
    try:
        expected = registry.choice("selection", {"selection.method": "closest_to_camera"}).build()
        assert harness.perception.pipeline.selector == expected
        assert harness.perception.methods()["selection.method"] == "closest_to_camera"
        harness.task.world.reset_scene(SCENARIO, SCENARIO.seed)
        observation = harness.perception.observe()
        assert observation.objects and observation.selected is not None
        assert observation.selected.instance_id in {o.instance_id for o in observation.objects if o.grasps}
    finally:
        harness.close()


def test_a_stage_no_node_of_the_graph_runs_is_refused(tmp_path):
    with pytest.raises(ValueError, match="matching"):
        build_harness(SCENARIO, MethodSet.parse("view_alignment.method=depth,matching.method=keypoint"), 1, tmp_path,
                      "run")


def test_depth_view_alignment_runs_an_attempt(tmp_path):
    outcome = run(tmp_path, "view_alignment.method=depth", max_attempts=1)
    assert outcome.returncode == 0 and not outcome.error
    (episode,) = outcome.episodes
    assert episode.methods["view_alignment.method"] == "depth"
    assert episode.attempts == 1
    (attempt,) = outcome.attempts
    assert "alignment" in attempt.stage_times_s and attempt.failure_reason != "no_result"


def test_the_benchmark_runs_in_process(tmp_path):
    from graspseg_benchmarks.declutter import main

    rows_file = tmp_path / "rows.json"
    code = main(["--in-process", "--scenarios", "pile", "--num-objects", "2", "--max-episode-minutes", "0.1",
                 "--no-images", "--quiet", "--no-progress", "--out", str(tmp_path / "bench"), "--json",
                 str(rows_file)])
    assert code == 0
    (row,) = json.loads(rows_file.read_text())
    assert row["harness"] == "in_process" and row["graph"] == "declutter" and not row["error"]
    assert row["metrics"]["attempts"] == 1  # the episode's time (sim seconds) ran out after the first attempt
    assert (tmp_path / "bench" / row["label"] / "summary.json").is_file()
    assert (tmp_path / "bench" / "benchmark.md").is_file()
