"""The declutter task: stop rules, regions, scenarios, the harness's method/override plumbing (no ROS), and whole
episodes through the launched graph (a 3-object scene is cleared; a node killed mid-episode ends it with a clear
failure record)."""
from __future__ import annotations

import json
import math
import signal
import os
from pathlib import Path

import numpy as np
import pytest

from graspseg_benchmarks.declutter import Methods, graph_overrides, parse_methods, run_declutter
from graspseg_ros.tasks.declutter.rules import (DEFAULT_BIN_REGION, DEFAULT_TABLE_REGION, STOP_CONSECUTIVE_FAILURES,
                                    STOP_MAX_ATTEMPTS, STOP_NO_GRASP, STOP_TABLE_CLEAR, STOP_TIMEOUT, EpisodeLimits,
                                    NO_RETRY_FAILURES, PILE_DEPENDENT_FAILURES, PLANNING_FAILURES,
                                    EpisodeTracker, Scenario, WorldBox,
                                    avoid_failed, census, object_view_targets, perception_stop_reason, pulled_back,
                                    scenario_from, still_ruled_out)
from sim_bridge.objects import ObjectCatalog, box_urdf


def test_tracker_stops_after_consecutive_failures_not_after_interleaved_ones() -> None:
    tracker = EpisodeTracker(EpisodeLimits(max_consecutive_failures=2), num_objects=10)
    for outcome in (False, True, False, True, False):
        tracker.record(outcome)
        assert tracker.stop_reason(0.0) == ""
    tracker.record(False)
    assert tracker.stop_reason(0.0) == STOP_CONSECUTIVE_FAILURES
    assert (tracker.attempts, tracker.successes) == (6, 2)


def test_planning_failures_count_as_attempts_but_do_not_end_the_episode_by_default() -> None:
    tracker = EpisodeTracker(EpisodeLimits(max_consecutive_failures=2), num_objects=10)
    for reason in ("no_ik", "unreachable", "no_ik"):
        tracker.record(False, reason)
    assert tracker.stop_reason(0.0) == "" and (tracker.attempts, tracker.successes) == (3, 0)
    tracker.record(False, "collision_on_approach")
    tracker.record(False, "no_ik")  # neither breaks nor extends a run of physical failures
    assert tracker.stop_reason(0.0) == ""
    tracker.record(False, "empty_grasp")
    assert tracker.stop_reason(0.0) == STOP_CONSECUTIVE_FAILURES
    strict = EpisodeTracker(EpisodeLimits(max_consecutive_failures=2, planning_failures_end_episode=True), 10)
    strict.record(False, "no_ik")
    strict.record(False, "no_ik")
    assert strict.stop_reason(0.0) == STOP_CONSECUTIVE_FAILURES


def test_an_object_left_in_the_hand_ends_the_episode_at_once() -> None:
    from graspseg_ros.tasks.declutter.rules import STOP_OBJECT_IN_HAND, STUCK_IN_HAND
    from graspseg_ros.tasks.declutter.report import ARM_FAILURE_REASONS, STOP_REASONS

    tracker = EpisodeTracker(EpisodeLimits(max_consecutive_failures=3), num_objects=10)
    tracker.record(True)
    assert tracker.stop_reason(0.0) == ""
    tracker.record(False, STUCK_IN_HAND)  # one failure, far from three in a row: it still ends the episode
    assert tracker.stop_reason(0.0) == STOP_OBJECT_IN_HAND and tracker.consecutive_failures == 1
    assert STUCK_IN_HAND in ARM_FAILURE_REASONS and STOP_OBJECT_IN_HAND in STOP_REASONS


def test_the_release_tries_each_remedy_in_turn_while_a_finger_still_touches() -> None:
    from graspseg_ros.arm.pick_planning import release_object

    def arm(touching: list[bool]):
        calls: list[str] = []

        def open_jaws() -> bool:
            calls.append("open")
            return touching.pop(0)

        remedies = [lambda name=name: calls.append(name) for name in ("up", "close", "tilt")]
        return calls, open_jaws, remedies

    calls, open_jaws, remedies = arm([False])
    assert release_object(open_jaws, remedies) == 0 and calls == ["open"]
    calls, open_jaws, remedies = arm([True, False])  # leaning on a finger in the bin: moving up frees it
    assert release_object(open_jaws, remedies) == 1 and calls == ["open", "up", "open"]
    calls, open_jaws, remedies = arm([True, True, True, False])
    assert release_object(open_jaws, remedies) == 3
    assert calls == ["open", "up", "open", "close", "open", "tilt", "open"]
    calls, open_jaws, remedies = arm([True, True, True, True])
    assert release_object(open_jaws, remedies) is None  # stuck
    calls, open_jaws, remedies = arm([True])
    assert release_object(open_jaws, []) is None and calls == ["open"]


def test_the_tilts_turn_the_hand_about_its_tcp_and_come_back() -> None:
    from graspseg_ros.arm.kinematics import RobotKinematics
    from graspseg_ros.arm.pick_planning import plan_tilts, plan_to_bin, PickConfig
    from sim_bridge.robots import build_robot_description

    description = build_robot_description("panda")
    kin = RobotKinematics.from_description(description)
    q = plan_to_bin(kin, np.asarray(description.home, float), PickConfig()).path.positions[-1]  # over the bin
    plans = plan_tilts(kin, q, math.radians(45.0))
    assert plans and len(plans) % 2 == 0
    here = kin.fk(q)
    for tilt, back in zip(plans[::2], plans[1::2]):
        reached = kin.fk(tilt.path.positions[-1])
        assert np.linalg.norm(reached.position - here.position) < 0.005  # about the TCP
        cos = float(np.clip(np.trace(reached.rotation().T @ here.rotation()), -1.0, 3.0) - 1.0) / 2.0
        assert abs(math.degrees(math.acos(max(min(cos, 1.0), -1.0))) - 45.0) < 2.0
        assert np.allclose(back.path.positions[-1], q)


def test_planning_failure_names_match_the_arm() -> None:
    from graspseg_ros.arm import pick_planning

    assert set(PLANNING_FAILURES) == {pick_planning.REASON_NO_IK, pick_planning.REASON_UNREACHABLE}


def test_grasps_not_retried_are_the_planning_failures_and_approach_collisions() -> None:
    from graspseg_ros.tasks.declutter.report import ARM_FAILURE_REASONS

    assert set(NO_RETRY_FAILURES) == set(PLANNING_FAILURES) | {"collision_on_approach"}
    assert set(NO_RETRY_FAILURES) <= set(ARM_FAILURE_REASONS)
    # after these the pile has changed: the same grasp may work now
    for reason in ("empty_grasp", "slip_while_carrying"):
        assert reason in ARM_FAILURE_REASONS and reason not in NO_RETRY_FAILURES
    # a collision depends on the neighbours (tried again once an object is gone); the arm's reach does not
    assert set(PILE_DEPENDENT_FAILURES) == {"collision_on_approach"}
    assert not set(PILE_DEPENDENT_FAILURES) & set(PLANNING_FAILURES)


def test_a_grasp_past_the_top_down_reach_is_reached_leaning_back() -> None:
    from graspseg_ros.arm.kinematics import RobotKinematics
    from graspseg_ros.arm.pick_planning import (PickConfig, plan_approach, plan_reachable_pregrasp, plan_to_pregrasp,
                                            reach_tilts, top_down_pose)
    from sim_bridge.robots import build_robot_description

    description = build_robot_description("panda")
    kin = RobotKinematics.from_description(description)
    home = np.asarray(description.home, float)
    far = top_down_pose((0.82, -0.22, 0.03), 0.0)  # where a capsule rolled in a mid-clutter episode (v12)
    assert plan_to_pregrasp(kin, home, far, PickConfig()).reason == "no_ik"
    tilts = reach_tilts(far, (15.0, 30.0))
    assert [a for a, _ in tilts] == sorted(a for a, _ in tilts) and {a for a, _ in tilts} == {15.0, 30.0}
    radial = np.array([0.82, -0.22]) / np.hypot(0.82, -0.22)
    for angle, pose in tilts:
        assert np.allclose(pose.position, far.position)  # turned about the TCP
        approach = pose.rotation()[:, 2]
        assert math.degrees(math.acos(-approach[2])) == pytest.approx(angle, abs=1e-6)
        assert approach[:2] @ radial >= 0.25 * math.sin(math.radians(angle))  # leaning back: approach points away
        closing, jaw = pose.rotation()[:, 1], pose.rotation()[:, 0]
        assert np.allclose(closing, far.rotation()[:, 1]) or np.allclose(jaw, far.rotation()[:, 0])
    reachable = [a for a, pose in tilts if plan_to_pregrasp(kin, home, pose, PickConfig()).ok]
    assert reachable and min(reachable) == 30.0
    # the arm's choice: the first tilt with both the pre-grasp and the straight approach from it (the 15-degree one
    # has IK at the grasp but not along the approach's overshoot past it, as in a high-clutter episode, v13)
    grasp, plan, tilt = plan_reachable_pregrasp(kin, home, far, PickConfig(reach_tilts_deg=(15.0, 30.0)))
    assert plan.ok and tilt == 30.0 and np.allclose(grasp.position, far.position)
    assert plan_approach(kin, plan.path.positions[-1], grasp, PickConfig()).ok
    near = top_down_pose((0.5, 0.0, 0.03), 0.3)  # reachable as given: unchanged
    assert plan_reachable_pregrasp(kin, home, near, PickConfig(reach_tilts_deg=(15.0,)))[0] is near
    none = plan_reachable_pregrasp(kin, home, far, PickConfig())  # no tilts configured: refused as before
    assert none[0] is far and not none[1].ok and none[1].reason == "no_ik" and none[2] == 0.0
    # a closing axis along the way to the base: only the turn about the jaw axis leans back
    along = reach_tilts(top_down_pose((0.8, 0.0, 0.03), math.pi / 2), (20.0,))
    assert len(along) == 1 and np.allclose(along[0][1].rotation()[:, 0], top_down_pose((0.8, 0, 0.03), math.pi / 2)
                                           .rotation()[:, 0])
    assert reach_tilts(top_down_pose((0.0, 0.0, 0.3)), (15.0,)) == [] and reach_tilts(far, (0.0, -5.0)) == []


def test_an_object_view_out_of_reach_is_pulled_back_towards_the_base() -> None:
    assert pulled_back((0.8, 0.0), [0.05, 0.1]) == [(0.8, 0.0), pytest.approx((0.75, 0.0)), pytest.approx((0.7, 0.0))]
    back = pulled_back((0.6, -0.8), [0.5, 2.0])  # 1 m from the base: 0.5 m back halves it; 2 m would pass the base
    assert back[0] == (0.6, -0.8) and back[1] == pytest.approx((0.3, -0.4)) and len(back) == 2


def test_a_grasp_that_failed_is_swapped_for_a_clear_one_and_an_unreachable_one_is_never_repeated() -> None:
    failed_here = (0.0, 0.0, 0.5)
    other = ("other", (0.10, 0.0, 0.5), 0.4)
    # far from every failure: kept
    assert avoid_failed("a", (0.2, 0.0, 0.5), [other], [failed_here], 0.03) == ("a", False)
    # near a failure: the best clear alternative
    assert avoid_failed("a", (0.01, 0.0, 0.5), [("a", (0.01, 0.0, 0.5), 0.9), other], [failed_here], 0.03) == \
        ("other", True)
    # near a failure with nothing clear: tried again (the pile may have moved) ...
    assert avoid_failed("a", (0.01, 0.0, 0.5), [], [failed_here], 0.03) == ("a", False)
    # ... unless the arm found no way to it: nothing to try from this view
    assert avoid_failed("a", (0.01, 0.0, 0.5), [], [failed_here], 0.03, [failed_here]) == (None, False)
    assert avoid_failed("a", (0.01, 0.0, 0.5), [other], [failed_here], 0.03, [failed_here]) == ("other", True)
    assert avoid_failed("a", (0.01, 0.0, 0.5), [], [failed_here], 0.0, [failed_here]) == ("a", False)  # off


def test_a_collision_may_be_retried_only_after_a_success_next_to_it() -> None:
    flags, reasons = [True, True, False], ["collision_on_approach", "no_ik", "slipped_on_lift"]
    failed = [(0.5, 0.0, 0.02), (0.5, 0.02, 0.02), (0.6, 0.0, 0.02)]
    # the object taken 6 cm from the collision may be what the finger met; the unreachable grasp stays ruled out
    assert still_ruled_out(flags, reasons, failed, (0.5, 0.06, 0.03), 0.1) == [False, True, False]
    # a success 30 cm away changes nothing, nor one without a known position, nor radius 0 (never)
    assert still_ruled_out(flags, reasons, failed, (0.8, 0.0, 0.03), 0.1) == flags
    assert still_ruled_out(flags, reasons, failed, None, 0.1) == flags
    assert still_ruled_out(flags, reasons, failed, (0.5, 0.0, 0.02), 0.0) == flags
    assert still_ruled_out(flags, reasons, [None, None, None], (0.5, 0.0, 0.02), 0.1) == flags
    assert still_ruled_out(flags, reasons, failed, (3.0, 0.0, 0.0), math.inf) == [False, True, False]  # any success


def test_object_views_look_at_objects_away_from_where_the_camera_was_once_each() -> None:
    seen = [(0.5, 0.0), (0.52, 0.01), (0.8, 0.3), (0.3, -0.4), (0.81, 0.31), (float("nan"), 0.0), (2.0, 0.0)]
    # (0.52, 0.01) is next to the first; (0.81, 0.31) next to the third; (2.0, 0.0) is off the table
    assert object_view_targets(seen, [], 0.08, 5, DEFAULT_TABLE_REGION) == [(0.5, 0.0), (0.8, 0.3), (0.3, -0.4)]
    # where the camera already looked from counts as looked at; the limit caps the views
    assert object_view_targets(seen, [(0.49, 0.02)], 0.08, 5, DEFAULT_TABLE_REGION) == [(0.8, 0.3), (0.3, -0.4)]
    assert object_view_targets(seen, [], 0.08, 1) == [(0.5, 0.0)]
    assert object_view_targets(seen, [], 0.08, 0) == []
    assert len(object_view_targets(seen, [], 0.08, 9)) == 4  # without a region the far one stays


def test_tracker_attempt_budget_and_time_limit() -> None:
    tracker = EpisodeTracker(EpisodeLimits(max_consecutive_failures=5), num_objects=2)
    assert tracker.limits.attempt_budget(2) == 9  # 2 x objects + 5
    for _ in range(9):
        assert tracker.stop_reason(0.0) == ""
        tracker.record(True)
    assert tracker.stop_reason(0.0) == STOP_MAX_ATTEMPTS
    limited = EpisodeTracker(EpisodeLimits(max_attempts=3, max_episode_s=10.0), num_objects=50)
    assert limited.stop_reason(10.0) == STOP_TIMEOUT
    with pytest.raises(ValueError):
        EpisodeLimits(max_consecutive_failures=0)


def test_perception_stop_reasons() -> None:
    assert perception_stop_reason(0, 0) == STOP_TABLE_CLEAR
    assert perception_stop_reason(3, 0) == STOP_NO_GRASP
    assert perception_stop_reason(3, 1) == ""


def test_census_sorts_objects_into_table_bin_and_elsewhere() -> None:
    positions = np.array([[0.5, 0.0, 0.03],      # on the table
                          [-0.06, 0.55, -0.18],  # in the bin
                          [0.5, 0.0, -0.7],      # fell to the floor under the table
                          [0.95, 0.0, 0.02]])    # just past the table edge
    c = census([1, 2, 3, 4], positions)
    assert c.on_table == (1,) and c.in_bin == (2,) and c.elsewhere == (3, 4)
    assert census([], np.zeros((0, 3))).on_table == ()
    # the default regions do not overlap
    assert not (DEFAULT_TABLE_REGION.contains([0.1, 0.45, -0.1])[0] and DEFAULT_BIN_REGION.contains([0.1, 0.45, -0.1])[0])
    with pytest.raises(ValueError):
        WorldBox((0, 0, 0), (1, -1, 1))


def test_scenarios_and_their_checks() -> None:
    mid = scenario_from("mid")
    assert (mid.num_objects, mid.scene_type, mid.split) == (20, "pile", "test")
    assert scenario_from("high").num_objects == 50 and scenario_from("dense").num_objects == 100
    assert scenario_from("mid", robot="ur5", num_objects=None).robot == "ur5"
    with pytest.raises(ValueError, match="unknown scenario"):
        scenario_from("huge")
    with pytest.raises(ValueError):
        Scenario("x", num_objects=101)
    with pytest.raises(ValueError):
        Scenario("x", object_source="dir")  # needs objects_dir
    with pytest.raises(ValueError, match="max_rest_width"):
        Scenario("x", max_rest_width=-0.05)


def test_methods_parse_and_map_to_node_parameters(tmp_path: Path) -> None:
    m = parse_methods("detector=net, policy=best_quality")
    assert m == Methods(detector="net", policy="best_quality")
    assert parse_methods("default") == Methods()
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_methods("detector")
    with pytest.raises(ValueError):
        parse_methods("detector=magic")
    o = graph_overrides(scenario_from("high", robot="ur5"), m, 3, tmp_path, "run1", place_back=True, max_attempts=4)
    assert o["grasp_detection"] == {"method": "net"}
    assert o["object_grasp_matching"] == {"strategy": "mask", "policy": "best_quality"}
    assert o["sim_bridge"]["robot"] == o["arm_execution"]["robot"] == "ur5"
    d = o["declutter"]
    assert (d["num_objects"], d["episodes"], d["place_back"], d["max_attempts"], d["run_name"]) == (50, 3, True, 4,
                                                                                                    "run1")
    assert d["max_rest_width"] == 0.0
    narrow = graph_overrides(scenario_from("mid", max_rest_width=0.065), Methods(), 1, tmp_path, "run2")
    assert narrow["declutter"]["max_rest_width"] == 0.065


# ------------------------------------------------------------------------------------------------ launched graph
FAST = {"declutter": {"perception_timeout": 20.0, "max_consecutive_failures": 3},
        "sim_bridge": {"camera": {"width": 320, "height": 240}}}


def test_three_object_episode_clears_the_table(tmp_path: Path, domain_id: int) -> None:
    # objects at most 4.5 cm across lying flat: max_rest_width goes through ResetScene to the sim
    scenario = Scenario("pile", "packed", 3, split="train", object_source="primitives", seed=3, max_rest_width=0.045)
    outcome = run_declutter(scenario, Methods(), 1, tmp_path, "three", domain_id=domain_id, timeout_s=420,
                            extra=FAST)
    assert outcome.returncode == 0, (outcome.error, _log_tail(outcome.run_dir))
    (episode,) = outcome.episodes
    assert episode.objects_present == 3
    assert episode.stop_reason == STOP_TABLE_CLEAR, (episode.message, [a.to_dict() for a in outcome.attempts])
    assert episode.objects_removed == 3
    assert outcome.metrics["dr"] == 1.0
    assert outcome.metrics["successes"] >= 3 and len(outcome.attempts) >= outcome.metrics["successes"]  # an object
    # dropped on the way to the bin is picked again: a 4th success is possible, a 4th object is not
    summary = json.loads((outcome.run_dir / "summary.json").read_text())
    assert summary["episodes"][0]["methods"]["grasp_detection.method"] == "mask_geometry"
    assert summary["episodes"][0]["scenario"]["max_rest_width"] == 0.045
    narrow = {s.key for s in ObjectCatalog.from_source("primitives", "train").resting_within(0.045).specs}
    assert {a.object_name for a in outcome.attempts} <= narrow
    first = outcome.attempts[0]
    assert first.object_name and math.isfinite(first.grasp_quality) and first.wall_time_s > 0
    assert {"capture", "segmentation", "detection", "matching", "execution"} <= set(first.stage_times_s)
    for name in ("attempts.csv", "contact_sheet.png", "success_per_attempt.png", "stage_times.png"):
        assert (outcome.run_dir / name).is_file(), name
    assert all((outcome.run_dir / p).is_file() for p in first.images.values()) and "chosen_grasp" in first.images


def test_node_dying_mid_episode_ends_it_with_a_failure_record(tmp_path: Path, domain_id: int) -> None:
    from graspseg_ros.launch.launcher import GraphProcess

    overrides = graph_overrides(Scenario("pile", "packed", 4, split="train", object_source="primitives", seed=5),
                                Methods(), 1, tmp_path, "dies", save_images=False,
                                extra={**FAST, "declutter": {"perception_timeout": 8.0}})
    graph = GraphProcess(output=None, messages=None)
    with graph.start("declutter", domain_id=domain_id, overrides=overrides, log_dir=tmp_path / "logs"):
        graph.wait_for_output(r"episode 0 attempt 1:", node="declutter", timeout=300)
        os.kill(graph.node_pids()["grasp_detection"], signal.SIGKILL)
        code = graph.wait(timeout=120)  # not a hang: the task notices within its timeouts
    assert code == 1
    summary = json.loads((tmp_path / "dies" / "summary.json").read_text())
    (episode,) = summary["episodes"]
    assert episode["stop_reason"] == "node_failure"
    assert "grasp_detection" in episode["message"]
    assert episode["attempts"] >= 1


def _log_tail(run_dir: Path, lines: int = 40) -> str:
    log = run_dir / "logs" / "declutter.log"
    return "\n".join(log.read_text().splitlines()[-lines:]) if log.exists() else "(no log)"


def test_episode_with_monozone_view_alignment_goes_through_the_alignment_node(tmp_path: Path, domain_id: int) -> None:
    # objects at most 4.5 cm across lying flat: max_rest_width goes through ResetScene to the sim
    scenario = Scenario("pile", "packed", 3, split="train", object_source="primitives", seed=3, max_rest_width=0.045)
    outcome = run_declutter(scenario, Methods(view_alignment="depth"), 1, tmp_path, "mva", domain_id=domain_id,
                            timeout_s=420, extra=FAST)
    assert outcome.returncode == 0, (outcome.error, _log_tail(outcome.run_dir))
    (episode,) = outcome.episodes
    assert episode.methods["monozone_view_alignment.alignment"] == "depth"
    assert episode.objects_removed >= 2, [a.to_dict() for a in outcome.attempts]
    first = outcome.attempts[0]
    assert "mva_debug" in first.images and "alignment" in first.stage_times_s
    log = (outcome.run_dir / "logs" / "monozone_view_alignment.log").read_text()
    assert "global move 1" in log


def test_footprint_width_of_boxes_in_any_pose() -> None:
    from graspseg_ros.tasks.declutter.rules import footprint_width

    lo, hi = (-0.02, -0.06, -0.015), (0.02, 0.06, 0.015)  # a 4 x 12 x 3 cm box
    assert footprint_width(lo, hi, (0.5, 0, 0.015), (0, 0, 0, 1)) == pytest.approx(0.04, abs=1e-4)
    yawed = (0, 0, math.sin(0.35), math.cos(0.35))  # 40 degrees about z
    assert footprint_width(lo, hi, (0.5, 0, 0.015), yawed) == pytest.approx(0.04, abs=1e-4)
    on_end = (math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4))  # stood on its 4 x 3 cm end (90 deg about x)
    assert footprint_width(lo, hi, (0.5, 0, 0.06), on_end) == pytest.approx(0.03, abs=1e-4)




def test_an_object_too_wide_for_the_hand_ends_the_episode_with_no_grasp_and_its_images(tmp_path: Path,
                                                                                         domain_id: int) -> None:
    objects = tmp_path / "objects"
    objects.mkdir()
    (objects / "slab.urdf").write_text(box_urdf((0.16, 0.14, 0.04), 0.3, "slab"))
    scenario = Scenario("pile", "packed", 1, split="all", object_source="dir", objects_dir=str(objects))
    outcome = run_declutter(scenario, Methods(), 1, tmp_path, "slab", domain_id=domain_id, timeout_s=300,
                            extra={**FAST, "declutter": {**FAST["declutter"], "extra_views": [], "object_views": 1,
                                                         "object_view_spacing": 0.0}})
    assert outcome.returncode == 0, (outcome.error, _log_tail(outcome.run_dir))
    (episode,) = outcome.episodes
    assert episode.stop_reason == STOP_NO_GRASP, episode.message
    assert episode.attempts == 0 and episode.objects_present == 1 and episode.objects_removed == 0
    assert episode.objects_left_graspable == 0  # 14 cm is past what the hand spans
    (left,) = episode.objects_left  # what was left, by name, with its footprint and place
    assert "slab" in left["name"] and left["footprint_width_m"] == pytest.approx(0.14, abs=0.005)
    assert 0.2 < left["x"] < 0.8 and abs(left["y"]) < 0.3
    kept = sorted(p.name for p in (outcome.run_dir / "attempts").glob("ep00_att01_nograsp_view0_*.png"))
    assert "ep00_att01_nograsp_view0_depth.png" in kept and "ep00_att01_nograsp_view0_seg_overlay.png" in kept
    # with no grasp from the observation pose the camera went straight above the slab (one object view) and looked
    assert (outcome.run_dir / "attempts" / "ep00_att01_nograsp_view1_depth.png").is_file()


def test_benchmark_unwinds_on_sigterm(tmp_path, monkeypatch):
    """`kill` of the benchmark must reach run_declutter's clean-up (which stops the launched graph) instead of
    ending the process with the graph's nodes left running."""
    import time

    from graspseg_benchmarks import declutter as bench_declutter

    cleaned: list[bool] = []

    def fake_run(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5.0)  # the handler interrupts this
            raise AssertionError("SIGTERM did not interrupt the run")
        finally:
            cleaned.append(True)

    previous = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(bench_declutter, "run_declutter", fake_run)
    try:
        with pytest.raises(SystemExit) as exc:
            bench_declutter.main(["--scenarios", "mid", "--out", str(tmp_path), "--no-progress", "--quiet"])
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert exc.value.code == 128 + signal.SIGTERM and cleaned == [True]
