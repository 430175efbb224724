"""The declutter task: stop rules, regions, scenarios, the episode loop over fake I/O (views, retries, stops, node
failures), the method sets of the benchmark (no ROS), and whole episodes through the launched graph (marked
integration: a 3-object scene is cleared; a node killed mid-episode ends it with a clear failure record)."""
from __future__ import annotations

import json
import math
import signal
import os
from pathlib import Path

import numpy as np
import pytest

from graspseg_nodes.declutter import SETTINGS
from graspseg_ros.camera_model import CameraIntrinsics, transform_points
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.episode import DeclutterTask
from graspseg_ros.tasks.declutter.io import (Capture, GraspOutcome, NodeFailure, Observation, SeenObject, TaskGrasp,
                                             WorldObject)
from graspseg_ros.tasks.declutter.launched import MethodSet, graph_overrides, run_declutter
from graspseg_ros.tasks.declutter.rules import (DEFAULT_BIN_REGION, DEFAULT_TABLE_REGION, STOP_CONSECUTIVE_FAILURES,
                                                STOP_MAX_ATTEMPTS, STOP_NO_GRASP, STOP_NODE_FAILURE,
                                                STOP_OBJECT_IN_HAND, STOP_TABLE_CLEAR, STOP_TIMEOUT, EpisodeLimits,
                                                NO_RETRY_FAILURES, PILE_DEPENDENT_FAILURES, PLANNING_FAILURES,
                                                EpisodeTracker, Scenario, WorldBox, avoid_failed, census,
                                                object_view_targets, perception_stop_reason, pulled_back,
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
    from graspseg_ros.tasks.declutter.records import ARM_FAILURE_REASONS, STOP_REASONS
    from graspseg_ros.tasks.declutter.rules import STUCK_IN_HAND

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


def test_grasps_not_retried_are_arm_failures_and_the_pile_dependent_ones_among_them() -> None:
    from graspseg_ros.tasks.declutter.records import ARM_FAILURE_REASONS

    assert set(PLANNING_FAILURES) <= set(NO_RETRY_FAILURES) <= set(ARM_FAILURE_REASONS)
    # after these the pile has changed: the same grasp may work now
    assert not {"empty_grasp", "slip_while_carrying"} & set(NO_RETRY_FAILURES)
    # a collision depends on the neighbours (tried again once an object is gone); the arm's reach does not
    assert set(PILE_DEPENDENT_FAILURES) <= set(NO_RETRY_FAILURES) and not set(PILE_DEPENDENT_FAILURES) & set(
        PLANNING_FAILURES)


def test_a_grasp_past_the_top_down_reach_is_reached_leaning_back() -> None:
    from graspseg_ros.arm.kinematics import RobotKinematics
    from graspseg_ros.arm.pick_planning import (PickConfig, plan_approach, plan_reachable_pregrasp, plan_to_pregrasp,
                                            reach_tilts, top_down_pose)
    from sim_bridge.robots import build_robot_description

    description = build_robot_description("panda")
    kin = RobotKinematics.from_description(description)
    home = np.asarray(description.home, float)
    far = top_down_pose((0.82, -0.22, 0.03), 0.0)  # a capsule rolled to the table's far edge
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
    # has IK at the grasp but not along the approach's overshoot past it)
    grasp, plan, tilt = plan_reachable_pregrasp(kin, home, far, PickConfig(reach_tilts_deg=(15.0, 30.0)))
    assert plan.ok and tilt == 30.0 and np.allclose(grasp.position, far.position)
    assert plan_approach(kin, plan.path.positions[-1], grasp, PickConfig()).ok
    near = top_down_pose((0.5, 0.0, 0.03), 0.3)  # reachable as given: unchanged
    assert plan_reachable_pregrasp(kin, home, near, PickConfig(reach_tilts_deg=(15.0,)))[0] is near
    none = plan_reachable_pregrasp(kin, home, far, PickConfig(reach_tilts_deg=()))  # no tilts: refused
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
    between = [0.1, 0.45, -0.1]
    assert not (DEFAULT_TABLE_REGION.contains(between)[0] and DEFAULT_BIN_REGION.contains(between)[0])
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


# ------------------------------------------------------------------------------------------------ the loop, fake I/O
HOME = (0.45, 0.0, 0.6)
DOWN = (1.0, 0.0, 0.0, 0.0)  # the camera looks straight down (180 degrees about world x)


class FakeIO:
    """A table seen by a downward camera: an object shows within ``fov`` of the camera (in x and y) and has its
    grasps (at the object, and at ``extra`` offsets) only within its own ``reach`` of it; each grasp gets the next
    of ``outcomes`` (a failure reason, '' = success, or an exception to raise). World, arm, perception and aligner
    in one."""

    def __init__(self, objects: dict[str, dict], outcomes: list, fov: float = 0.2) -> None:
        self.things = {name: {"xy": o["xy"], "reach": o.get("reach", 1.0), "quality": o.get("quality", 0.8),
                               "extra": o.get("extra", ()), "gone": False, "fails": o.get("fails", ""),
                               "rolls": o.get("rolls", (0.0, 0.0)), "plan": o.get("plan", "")}
                       for name, o in objects.items()}
        self.plans: list[str] = []  # the objects of the grasps the task asked the arm to plan, in turn
        self.outcomes, self.fov = list(outcomes), fov
        self.camera = np.array(HOME)
        self.stamp = 0.0
        self.poses: dict[float, tuple] = {}
        self.calls: list[tuple] = []
        self.yaws: list[int] = []  # degrees, of each grasp tried on an object that always fails
        self.can_clear_hand = False  # a real robot's cell: nothing takes an object off the hand
        self.in_hand: str | None = None  # the object of the last grasp that ended stuck_in_hand

    def _world(self, grasp: TaskGrasp) -> np.ndarray:
        return transform_points(np.array(grasp.position_m), *self.poses[grasp.source[1]])

    def _grasp(self, name: str, xy: tuple[float, float], quality: float, yaw: float = 0.0) -> TaskGrasp:
        c = self.camera
        label = sorted(self.things).index(name) + 1
        quaternion = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))  # turned about the camera's optical axis
        return TaskGrasp((xy[0] - c[0], -(xy[1] - c[1]), c[2] - 0.02), quaternion, 0.04, quality, label,
                         GraspRectangle(10.0, 10.0, yaw, 20.0, 8.0), (name, self.stamp))

    # world
    def reset_scene(self, scenario: Scenario, seed: int) -> None:
        self.calls.append(("reset", seed))

    def objects_on_table(self) -> list[str]:
        return [n for n, o in self.things.items() if not o["gone"] and not o.get("taken")]

    def clear_hand(self) -> list[str] | None:
        if not self.can_clear_hand:
            return None
        self.calls.append(("clear_hand", self.in_hand))
        taken, self.in_hand = [self.in_hand] if self.in_hand else [], None
        for name in taken:
            self.things[name]["taken"] = True
        return taken

    def objects(self, after_s: float | None = None) -> list[WorldObject]:
        out = []
        for label, (name, o) in enumerate(sorted(self.things.items()), start=1):
            if o.get("taken"):
                continue
            position = (-0.06, 0.55, -0.15) if o["gone"] else (o["xy"][0], o["xy"][1], 0.02)
            out.append(WorldObject(label, name, position, (0.0, 0.0, 0.0, 1.0), (-0.02, -0.03, -0.02),
                                   (0.02, 0.03, 0.02)))
        return out

    def instance_labels(self, capture: Capture) -> np.ndarray:
        return np.zeros((20, 20), np.int32)

    # arm
    def go_home(self) -> None:
        self.camera = np.array(HOME)
        self.calls.append(("home",))

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> tuple[bool, str]:
        self.camera = np.asarray(position, float)
        self.calls.append(("move", round(float(position[0]), 3), round(float(position[1]), 3)))
        return True, "reached"

    def plan_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        self.plans.append(grasp.source[0])
        reason = self.things[grasp.source[0]]["plan"]  # the arm cannot plan this object's grasps
        return GraspOutcome(not reason, reason, f"cannot plan: {reason}" if reason else "plannable")

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        world = self._world(grasp)
        self.calls.append(("execute", grasp.source[0], round(float(world[0]), 3), round(float(world[1]), 3)))
        thing = self.things[grasp.source[0]]
        if thing["fails"]:  # this object always fails, and may roll away from where it was
            thing["xy"] = (thing["xy"][0] + thing["rolls"][0], thing["xy"][1] + thing["rolls"][1])
            self.yaws.append(round(math.degrees(2 * math.atan2(grasp.quaternion_xyzw[2], grasp.quaternion_xyzw[3]))))
            return GraspOutcome(False, thing["fails"], "lost it", planning_time_s=0.5, execution_time_s=5.0)
        outcome = self.outcomes.pop(0)
        if isinstance(outcome, Exception):
            raise outcome
        if not outcome:
            self.things[grasp.source[0]]["gone"] = True
        if outcome == "stuck_in_hand":
            self.in_hand = grasp.source[0]
        return GraspOutcome(not outcome, outcome, outcome or "lifted", planning_time_s=0.5, execution_time_s=5.0)

    # perception
    def observe(self) -> Observation:
        self.stamp += 1.0
        self.poses[self.stamp] = (self.camera.copy(), np.array(DOWN))
        seen = []
        for name in sorted(self.objects_on_table()):
            o = self.things[name]
            d = np.abs(np.subtract(o["xy"], self.camera[:2]))
            if d.max() > self.fov:
                continue
            grasps = ()
            if d.max() <= o["reach"]:
                x, y = o["xy"]
                spots = [(o["xy"], o["quality"], 0.0)] + [((x + e[0], y + e[1]), e[2], e[3] if len(e) > 3 else 0.0)
                                                          for e in o["extra"]]
                grasps = tuple(sorted((self._grasp(name, xy, q, yaw) for xy, q, yaw in spots),
                                      key=lambda g: -g.quality))
            c = self.camera
            seen.append(SeenObject(sorted(self.things).index(name) + 1,
                                   (o["xy"][0] - c[0], -(o["xy"][1] - c[1]), c[2] - 0.02), grasps))
        best = max((o.grasps[0] for o in seen if o.grasps), key=lambda g: g.quality, default=None)
        self.calls.append(("observe", round(float(self.camera[0]), 3), round(float(self.camera[1]), 3)))
        return Observation(Capture(self.stamp), tuple(seen), best)

    def camera_pose(self, capture: Capture) -> tuple[np.ndarray, np.ndarray] | None:
        return self.poses.get(capture.stamp)

    def current_camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.camera.copy(), np.array(DOWN)

    def camera_intrinsics(self) -> CameraIntrinsics:
        """A square image whose footprint on the table region's floor (z = -0.03) from HOME's height is the fake's
        +-fov box."""
        f = 50.0 * (HOME[2] - DEFAULT_TABLE_REGION.lower[2]) / self.fov
        return CameraIntrinsics(width=100, height=100, fx=f, fy=f, cx=50.0, cy=50.0)

    def images(self, capture: Capture) -> dict[str, np.ndarray]:
        return {"depth": np.full((20, 20), 0.5, np.float32), "seg_overlay": np.zeros((20, 20, 3), np.uint8)}

    def stage_ends(self, capture: Capture) -> dict[str, float]:
        return {}

    def methods(self) -> dict[str, str]:
        return {"grasp_detection.method": "fake"}

    # aligner: above the first object on the table not avoided
    def align_and_observe(self) -> Observation:
        left = [n for n in sorted(self.objects_on_table()) if n not in self.avoided]
        self.target = left[0] if left else None
        if self.target is not None:
            self.camera = np.array([*self.things[self.target]["xy"], 0.45])
        self.calls.append(("align", self.target))
        return self.observe()

    def reset(self) -> None:
        self.avoided: set[str] = set()
        self.calls.append(("align_reset",))

    def avoid_last_target(self) -> None:
        self.avoided.add(self.target)
        self.calls.append(("avoid", self.target))


def _task(io: FakeIO, tmp_path: Path, **config) -> DeclutterTask:
    cfg = DeclutterConfig(scenario="pile", num_objects=max(len(io.things), 1), **config)
    return DeclutterTask(cfg, io, io, io, io if cfg.view_alignment else None, run_dir=tmp_path / "run")


def _executed(io: FakeIO) -> list[str]:
    return [c[1] for c in io.calls if c[0] == "execute"]


def _moves(io: FakeIO) -> list[tuple[float, float]]:
    return [c[1:] for c in io.calls if c[0] == "move"]


def test_an_empty_table_is_looked_at_from_every_extra_view_and_ends_table_clear(tmp_path: Path) -> None:
    io = FakeIO({}, [])
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0, 0.0, -0.2), coverage_views=0)
    assert task.run() == 0
    (episode,) = task.episodes
    assert episode.stop_reason == STOP_TABLE_CLEAR and episode.attempts == 0
    assert _moves(io) == [(0.6, 0.0), (0.45, -0.2)]  # the observation camera shifted by each (dx, dy)
    assert episode.methods == {"grasp_detection.method": "fake"}
    assert (tmp_path / "run" / "summary.json").is_file()


def test_an_empty_table_is_looked_at_all_over_before_it_ends_table_clear(tmp_path: Path) -> None:
    io = FakeIO({}, [], fov=0.3)
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0), coverage_views=20)
    task.run()
    assert task.episodes[0].stop_reason == STOP_TABLE_CLEAR
    cameras = np.array([HOME[:2], *_moves(io)])
    table = DEFAULT_TABLE_REGION
    xs, ys = np.meshgrid(np.linspace(table.lower[0], table.upper[0], 30), np.linspace(table.lower[1], table.upper[1], 30))
    points = np.column_stack([xs.ravel(), ys.ravel()])
    reach = 0.3 * 0.8 + 0.02  # the footprint shrunk by the coverage's fill, plus a grid cell
    shown = (np.abs(points[:, None, :] - cameras[None, :, :]).max(axis=2) <= reach).any(axis=1)
    assert shown.all(), points[~shown]
    assert 6 <= len(cameras) <= 12  # a 0.84 x 1.24 m table in 0.48 m squares: no view wasted on a sliver


def test_an_object_no_fixed_view_shows_is_found_by_a_coverage_view(tmp_path: Path) -> None:
    # the far left corner of the table lies outside the observation pose's and the extra views' images
    io = FakeIO({"cup": {"xy": (0.12, 0.58)}}, [""], fov=0.2)
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0, 0.0, 0.2), object_views=2, coverage_views=0)
    task.run()
    assert _executed(io) == [] and task.episodes[0].stop_reason == STOP_TABLE_CLEAR
    io = FakeIO({"cup": {"xy": (0.12, 0.58)}}, [""], fov=0.2)
    task = _task(io, tmp_path / "b", extra_views_m=(0.15, 0.0, 0.0, 0.2), object_views=2, coverage_views=8)
    task.run()
    assert _executed(io) == ["cup"] and task.episodes[0].objects_removed == 1


def test_the_observation_pose_is_looked_from_at_home_after_the_last_grasps_view(tmp_path: Path) -> None:
    # the can shows only from extra view 1, the jar only from extra view 2: the second attempt starts at view 1,
    # then goes back to the observation pose before looking from it
    io = FakeIO({"can": {"xy": (0.45, 0.5)}, "jar": {"xy": (0.72, 0.0)}}, ["", ""], fov=0.15)
    task = _task(io, tmp_path, extra_views_m=(0.0, 0.5, 0.15, 0.0), object_views=0, coverage_views=0)
    task.run()
    assert _executed(io) == ["can", "jar"]
    looks = [c[1:] for c in io.calls if c[0] in ("observe", "execute")]
    assert looks[:3] == [(0.45, 0.0), (0.45, 0.5), ("can", 0.45, 0.5)]
    assert looks[3:6] == [(0.45, 0.5), (0.45, 0.0), (0.6, 0.0)]


def test_what_a_view_shows_beyond_the_table_region_is_never_grasped(tmp_path: Path) -> None:
    # a wide view shows the floor past the table's edge (y > 0.62) as an object with the best grasp of the frame
    io = FakeIO({"floor": {"xy": (0.45, 0.66), "quality": 0.95}, "cup": {"xy": (0.45, 0.1), "quality": 0.5}},
                ["", ""], fov=0.7)
    task = _task(io, tmp_path, extra_views_m=(), reset_scene=True)
    task.run()
    (episode,) = task.episodes
    assert _executed(io) == ["cup"] and episode.attempts == 1
    assert episode.stop_reason == STOP_TABLE_CLEAR  # the floor is not an object on the table


def test_views_go_from_the_extra_views_to_above_the_objects_they_showed_without_a_grasp(tmp_path: Path) -> None:
    # the object shows from the observation pose and the extra view, but has a grasp only from straight above
    io = FakeIO({"cup": {"xy": (0.56, 0.12), "reach": 0.03}}, [""])
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0), object_views=2)
    task.run()
    (episode,) = task.episodes
    assert _moves(io)[:2] == [(0.6, 0.0), (0.56, 0.12)]  # extra view, then the object view above the cup
    assert _executed(io) == ["cup"] and episode.objects_removed == 1
    assert episode.stop_reason == STOP_TABLE_CLEAR
    names = {p.name for p in (tmp_path / "run" / "attempts").iterdir()}
    # the views that showed the cup without a grasp keep their images under the attempt's number
    assert {"ep00_att01_nograsp_view0_depth.png", "ep00_att01_nograsp_view1_depth.png"} <= names
    assert "ep00_att01_chosen_grasp.png" in names and "ep00_att01_nograsp_view2_depth.png" not in names


@pytest.mark.parametrize("sticky", [True, False])
def test_an_attempt_looks_first_from_the_view_that_showed_the_last_grasp(tmp_path: Path, sticky: bool) -> None:
    # two objects only the second extra view shows: the second attempt goes there first, or starts over from home
    io = FakeIO({"can": {"xy": (0.45, 0.5)}, "jar": {"xy": (0.5, 0.55)}}, ["", ""], fov=0.15)
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0, 0.0, 0.5), object_views=0,
                 start_at_last_grasp_view=sticky)
    task.run()
    assert _executed(io) == ["can", "jar"] and task.episodes[0].objects_removed == 2
    looks = [c[1:] for c in io.calls if c[0] in ("observe", "execute")]
    first = [(0.45, 0.0), (0.6, 0.0), (0.45, 0.5)]  # home, extra view 1, extra view 2: the can
    assert looks[:3] == first and looks[3][0] == "can"
    second = looks[4:looks.index(("jar", 0.5, 0.55))]
    assert second == ([(0.45, 0.5)] if sticky else first)


def test_a_grasp_that_failed_is_not_tried_again_from_another_view(tmp_path: Path) -> None:
    # the box's only grasp meets something on the way down; from the extra view it is the same grasp in the world
    # (another place in that camera's frame) and is left out; the ball, seen only from there, is tried instead
    io = FakeIO({"box": {"xy": (0.5, 0.0), "quality": 0.9}, "ball": {"xy": (0.7, 0.05), "reach": 0.12}},
                ["collision_on_approach", ""], fov=0.2)
    task = _task(io, tmp_path, extra_views_m=(0.15, 0.0), object_views=0, max_episode_time_s=60.0)
    task.run()
    assert _executed(io)[:2] == ["box", "ball"]
    second = [c for c in io.calls if c[0] in ("observe", "execute")]
    assert second[2:5] == [("observe", 0.45, 0.0), ("observe", 0.6, 0.0), ("execute", "ball", 0.7, 0.05)]
    (episode,) = task.episodes
    assert episode.stop_reason == STOP_NO_GRASP  # the box stays ruled out: nothing next to it was taken away
    assert [a.failure_reason for a in task.attempts] == ["collision_on_approach", ""]


@pytest.mark.parametrize("radius, executed, stop", [(0.1, ["lid", "jar", "lid"], STOP_TABLE_CLEAR),
                                                    (0.0, ["lid", "jar"], STOP_NO_GRASP)])
def test_an_approach_collision_is_tried_again_after_a_success_next_to_it(tmp_path: Path, radius: float,
                                                                          executed: list[str], stop: str) -> None:
    io = FakeIO({"lid": {"xy": (0.45, 0.0), "quality": 0.9}, "jar": {"xy": (0.45, 0.06), "quality": 0.5}},
                ["collision_on_approach", "", ""])
    task = _task(io, tmp_path, extra_views_m=(), collision_retry_radius_m=radius)
    task.run()
    assert _executed(io) == executed  # the jar, 6 cm away, may have been what the finger met
    assert task.episodes[0].stop_reason == stop


def test_a_failed_grasp_is_swapped_for_the_best_clear_one_of_the_view(tmp_path: Path) -> None:
    io = FakeIO({"mug": {"xy": (0.45, 0.0), "quality": 0.9, "extra": ((0.0, 0.05, 0.6), (0.0, 0.01, 0.85))}},
                ["empty_grasp", ""])
    task = _task(io, tmp_path, extra_views_m=())
    task.run()
    worlds = [c[2:] for c in io.calls if c[0] == "execute"]
    assert worlds == [(0.45, 0.0), (0.45, 0.05)]  # 1 cm from the failure is not clear of it
    assert task.attempts[1].grasp_quality == pytest.approx(0.6) and task.attempts[1].success


def _rolling_ball() -> FakeIO:
    # the ball is the selection's favourite, the jaws lose it every time and it rolls 5 cm each time (its grasps
    # are never within the grasp-level exclusion radius of the failed ones); it has one grasp, at its middle
    return FakeIO({"ball": {"xy": (0.45, 0.0), "quality": 0.95, "fails": "empty_grasp", "rolls": (0.0, 0.05)},
                   "box": {"xy": (0.40, -0.10)}, "can": {"xy": (0.52, -0.12)}, "cup": {"xy": (0.35, 0.12)}},
                  ["", "", ""])


def test_an_object_with_no_grasp_unlike_the_one_that_failed_is_not_tried_the_same_way_again(tmp_path: Path) -> None:
    io = _rolling_ball()
    task = _task(io, tmp_path, extra_views_m=())
    task.run()
    (episode,) = task.episodes
    assert _executed(io) == ["ball", "box", "can", "cup"] or sorted(_executed(io)[1:]) == ["box", "can", "cup"]
    assert _executed(io).count("ball") == 1 and episode.stop_reason == STOP_NO_GRASP
    (ball,) = episode.objects_left
    assert ball["name"] == "ball" and ball["why"] == "1 failure, no grasp unlike the failed ones"


def test_an_object_that_keeps_failing_waits_for_the_others_then_is_set_aside(tmp_path: Path) -> None:
    io = _rolling_ball()
    task = _task(io, tmp_path, extra_views_m=(), retry_shift_m=0.0)  # the same grasp may be tried again
    task.run()
    (episode,) = task.episodes
    executed = _executed(io)
    assert executed[0] == "ball" and set(executed[1:4]) == {"box", "can", "cup"}  # the others before a retry
    assert executed.count("ball") == 3 and executed[-1] == "ball"
    assert episode.stop_reason == STOP_NO_GRASP and episode.objects_removed == 3
    (ball,) = episode.objects_left
    assert ball["name"] == "ball" and ball["why"] == "set aside after 3 failures"
    (given_up,) = episode.objects_given_up
    assert given_up["attempts"] == [1, 5, 6] and given_up["failure_reasons"] == ["empty_grasp"] * 3
    assert given_up["y"] == pytest.approx(0.15, abs=0.01)  # tracked as it rolled, to where it was last seen
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes"][0]["objects_given_up"][0]["attempts"] == [1, 5, 6]


def test_a_retry_on_the_same_object_turns_the_closing_axis(tmp_path: Path) -> None:
    io = FakeIO({"egg": {"xy": (0.45, 0.0), "quality": 0.9, "fails": "empty_grasp",
                         "extra": ((0.0, 0.0, 0.7, math.radians(10)), (0.0, 0.0, 0.6, math.radians(90)))}}, [])
    task = _task(io, tmp_path, extra_views_m=(), retry_exclusion_radius_m=0.0)
    task.run()
    assert io.yaws[:2] == [0, 90]  # not the 10-degree one: the same axis, practically
    assert task.episodes[0].stop_reason in (STOP_CONSECUTIVE_FAILURES, STOP_NO_GRASP)


def test_objects_are_not_given_up_with_give_up_after_0(tmp_path: Path) -> None:
    io = FakeIO({"ball": {"xy": (0.45, 0.0), "fails": "empty_grasp"}}, [])
    task = _task(io, tmp_path, extra_views_m=(), retry_exclusion_radius_m=0.0, give_up_after_failures=0,
                 max_consecutive_failures=5, retry_shift_m=0.0)
    task.run()
    (episode,) = task.episodes
    assert episode.stop_reason == STOP_CONSECUTIVE_FAILURES and episode.attempts == 5
    assert episode.objects_given_up == []


@pytest.mark.parametrize("outcomes, limits, stop, attempts", [
    (["empty_grasp"] * 3, {}, STOP_CONSECUTIVE_FAILURES, 3),
    (["empty_grasp", "no_ik", "empty_grasp", "slip_while_carrying"], {}, STOP_CONSECUTIVE_FAILURES, 4),
    (["no_ik", "no_ik"], {"planning_failures_end_episode": True, "max_consecutive_failures": 2},
     STOP_CONSECUTIVE_FAILURES, 2),
    (["stuck_in_hand"], {}, STOP_OBJECT_IN_HAND, 1),
    (["empty_grasp"] * 4, {"max_attempts": 2, "max_consecutive_failures": 5}, STOP_MAX_ATTEMPTS, 2),
])
def test_stop_rules_end_the_episode(tmp_path: Path, outcomes: list[str], limits: dict, stop: str,
                                    attempts: int) -> None:
    io = FakeIO({"brick": {"xy": (0.45, 0.0)}}, outcomes)
    task = _task(io, tmp_path, extra_views_m=(), retry_exclusion_radius_m=0.0, retry_shift_m=0.0, **limits)
    task.run()
    (episode,) = task.episodes
    assert (episode.stop_reason, episode.attempts, episode.successes) == (stop, attempts, 0)


@pytest.mark.parametrize("allowed", [True, False])
def test_an_object_stuck_on_the_fingers_is_taken_off_by_the_world_and_the_episode_goes_on(tmp_path: Path,
                                                                                         allowed: bool) -> None:
    io = FakeIO({"ring": {"xy": (0.45, 0.0), "quality": 0.9}, "cup": {"xy": (0.5, 0.05)}}, ["stuck_in_hand", ""])
    io.can_clear_hand = True
    task = _task(io, tmp_path, extra_views_m=(), reset_scene=True, clear_stuck_hand=allowed)
    task.run()
    (episode,) = task.episodes
    if not allowed:
        assert episode.stop_reason == STOP_OBJECT_IN_HAND and episode.attempts == 1
        assert ("clear_hand", "ring") not in io.calls and episode.objects_taken_off_hand == []
        return
    assert ("clear_hand", "ring") in io.calls and _executed(io) == ["ring", "cup"]
    assert episode.stop_reason == STOP_TABLE_CLEAR and episode.objects_taken_off_hand == ["ring"]
    # the ring left the scene but not into the bin: it is not counted as removed
    assert (episode.objects_present, episode.objects_removed, episode.successes) == (2, 1, 1)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes"][0]["objects_taken_off_hand"] == ["ring"]


def test_a_node_failure_ends_the_episode_and_the_run(tmp_path: Path) -> None:
    io = FakeIO({"a": {"xy": (0.45, 0.0)}, "b": {"xy": (0.5, 0.0)}}, [NodeFailure("ExecuteGrasp: no result")])
    task = _task(io, tmp_path, extra_views_m=(), episodes=2)
    assert task.run() == 1  # the second episode is not started
    (episode,) = task.episodes
    assert episode.stop_reason == STOP_NODE_FAILURE and "no result" in episode.message
    (attempt,) = task.attempts
    assert attempt.failure_reason == "no_result" and attempt.objects_on_table_before == 2
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes"][0]["stop_reason"] == STOP_NODE_FAILURE


def test_ground_truth_counts_the_objects_carried_into_the_bin_and_names_those_left(tmp_path: Path) -> None:
    io = FakeIO({"pen": {"xy": (0.45, 0.0)}, "slab": {"xy": (0.5, 0.1), "reach": 0.0}}, [""])
    task = _task(io, tmp_path, extra_views_m=(), reset_scene=True)
    task.run()
    (episode,) = task.episodes
    assert io.calls[0] == ("reset", 0) and episode.objects_present == 2 and episode.objects_removed == 1
    assert [o["name"] for o in episode.objects_left] == ["slab"] and episode.objects_left_graspable == 1
    assert episode.objects_left[0]["why"] == "no grasp from any view"
    assert task.attempts[0].objects_on_table_before == 2 and task.attempts[0].objects_on_table_after == 1


@pytest.mark.parametrize("plan_first", [True, False])
def test_a_grasp_the_arm_cannot_plan_is_passed_over_without_an_attempt(tmp_path: Path, plan_first: bool) -> None:
    io = FakeIO({"corner": {"xy": (0.45, 0.0), "quality": 0.95, "plan": "no_ik"},
                 "cup": {"xy": (0.5, 0.05), "quality": 0.8}}, ["no_ik", ""] if not plan_first else [""])
    task = _task(io, tmp_path, extra_views_m=(), plan_before_execute=plan_first)
    task.run()
    (episode,) = task.episodes
    if not plan_first:  # sent as it is: the arm refuses it, and that refusal is an attempt
        assert _executed(io) == ["corner", "cup"] and io.plans == []
        assert (episode.attempts, episode.successes, episode.grasps_passed_over) == (2, 1, 0)
        return
    # asked first: the corner's grasp is never sent, the cup's is; then only the corner is left, ruled out
    assert _executed(io) == ["cup"] and io.plans[:2] == ["corner", "cup"]
    assert (episode.attempts, episode.successes) == (1, 1) and episode.grasps_passed_over >= 1
    assert episode.stop_reason == STOP_NO_GRASP and [o["name"] for o in episode.objects_left] == ["corner"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["metrics"]["grasps_passed_over"] >= 1


def test_with_view_alignment_the_aligner_chooses_the_view_and_hears_of_planning_failures(tmp_path: Path) -> None:
    io = FakeIO({"far": {"xy": (0.85, 0.3)}, "near": {"xy": (0.5, 0.0)}}, ["no_ik", ""])
    task = _task(io, tmp_path, view_alignment=True, extra_views_m=())
    task.run()
    kinds = [c for c in io.calls if c[0] in ("align_reset", "align", "avoid", "execute", "move")]
    assert kinds == [("align_reset",), ("align", "far"), ("execute", "far", 0.85, 0.3), ("avoid", "far"),
                     ("align", "near"), ("execute", "near", 0.5, 0.0), ("align", None)]
    after_align = [io.calls[i + 2] for i, c in enumerate(io.calls[:-2]) if c[0] == "align"]
    assert after_align == [("home",)] * 3  # the pick is planned from the observation pose
    assert task.episodes[0].stop_reason == STOP_TABLE_CLEAR  # the far one is not handed out again


# ------------------------------------------------------------------------------------------------ method sets
def test_method_sets_parse_registry_names_and_go_to_the_nodes_that_run_each_stage(tmp_path: Path) -> None:
    methods = MethodSet.parse("selection.method=best_quality, segmentation.seeding=random")
    assert methods.label() == "segmentation.seeding=random,selection=best_quality"
    assert methods.graph == MethodSet.parse("view_alignment.method=none").graph == "declutter"
    assert methods.record() == {"segmentation.seeding": "random", "selection.method": "best_quality"}
    assert MethodSet.parse("default") == MethodSet() and MethodSet().label() == "default"
    with pytest.raises(ValueError, match="STAGE.FIELD=VALUE"):
        MethodSet.parse("selection")
    with pytest.raises(ValueError):
        MethodSet.parse("selection.method=magic")
    nodes = ["sim_bridge", "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution", "declutter"]
    assert methods.node_parameters(nodes) == {"segmentation": {"segmentation.seeding": "random"},
                                              "object_grasp_matching": {"selection.method": "best_quality"}}
    aligned = MethodSet({"view_alignment": {"method": "depth", "cps": False}, "grasp_detection": {"method": "net"}})
    assert aligned.graph == "declutter_mva" and aligned.label().endswith("view_alignment.cps=false")
    mva_nodes = ["sim_bridge", "segmentation", "monozone_view_alignment", "arm_execution", "declutter"]
    assert aligned.node_parameters(mva_nodes) == {"monozone_view_alignment": {
        "grasp_detection.method": "net", "view_alignment.method": "depth", "view_alignment.cps": False}}
    assert MethodSet.parse("view_alignment.method=none").node_parameters(nodes) == {}
    assert MethodSet.parse("view_alignment.method=fixed").graph == "declutter_mva"
    with pytest.raises(ValueError, match="runs stage matching"):
        MethodSet({"matching": {"method": "mask"}, "view_alignment": {"method": "depth"}}).node_parameters(mva_nodes)
    o = graph_overrides(scenario_from("high", robot="ur5"), methods, 3, tmp_path, "run1", place_back=True,
                        max_attempts=4)
    assert o["object_grasp_matching"] == {"selection.method": "best_quality"}
    assert o["sim_bridge"]["robot"] == o["arm_execution"]["robot"] == "ur5"
    d = o["declutter"]
    assert (d["num_objects"], d["episodes"], d["place_back"], d["max_attempts"], d["run_name"]) == (50, 3, True, 4,
                                                                                                    "run1")
    assert set(d) <= {i.name for i in SETTINGS.infos()}  # every override is a parameter of the task node


def test_the_task_nodes_parameters_build_its_config() -> None:
    config = SETTINGS.config("", {"extra_views_m": (0.1, 0.0), "max_episode_time_s": 60.0})
    assert config.extra_views() == [(0.1, 0.0)] and config.limits().max_episode_s == 60.0
    with pytest.raises(ValueError, match="pairs"):
        SETTINGS.config("", {"extra_views_m": (0.1,)})
    with pytest.raises(ValueError, match="unknown scenario|must be one of"):
        SETTINGS.config("", {"scenario": "huge"})


# ------------------------------------------------------------------------------------------------ launched graph
FAST = {"declutter": {"perception_timeout_s": 20.0, "max_consecutive_failures": 3},
        "sim_bridge": {"camera": {"width_px": 320, "height_px": 240}}}


@pytest.mark.integration
def test_three_object_episode_clears_the_table(tmp_path: Path, domain_id: int) -> None:
    # objects at most 4.5 cm across lying flat: max_rest_width goes through ResetScene to the sim
    scenario = Scenario("pile", "packed", 3, split="train", object_source="primitives", seed=3, max_rest_width=0.045)
    outcome = run_declutter(scenario, MethodSet(), 1, tmp_path, "three", domain_id=domain_id, timeout_s=420,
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
    methods = summary["episodes"][0]["methods"]  # read back from the nodes, by registry names
    assert methods["grasp_detection.method"] == "mask_geometry" and methods["matching.method"] == "mask"
    assert methods["segmentation.seeding"] == "adaptive" and methods["view_alignment.method"] == "none"
    assert summary["episodes"][0]["scenario"]["max_rest_width"] == 0.045
    narrow = {s.key for s in ObjectCatalog.from_source("primitives", "train").resting_within(0.045).specs}
    assert {a.object_name for a in outcome.attempts} <= narrow
    first = outcome.attempts[0]
    assert first.object_name and math.isfinite(first.grasp_quality) and first.wall_time_s > 0
    assert {"capture", "segmentation", "detection", "matching", "execution"} <= set(first.stage_times_s)
    for name in ("attempts.csv", "summary.html", "contact_sheets/episode_00.png", "success_per_attempt.png",
                 "stage_times.png"):
        assert (outcome.run_dir / name).is_file(), name
    assert all((outcome.run_dir / p).is_file() for p in first.images.values()) and "chosen_grasp" in first.images


def _log_tail(run_dir: Path, lines: int = 40) -> str:
    log = run_dir / "logs" / "declutter.log"
    return "\n".join(log.read_text().splitlines()[-lines:]) if log.exists() else "(no log)"


@pytest.mark.integration
def test_episode_with_monozone_view_alignment_goes_through_the_alignment_node(tmp_path: Path, domain_id: int) -> None:
    # objects at most 4.5 cm across lying flat: max_rest_width goes through ResetScene to the sim
    scenario = Scenario("pile", "packed", 3, split="train", object_source="primitives", seed=3, max_rest_width=0.045)
    depth = MethodSet({"view_alignment": {"method": "depth"}})
    outcome = run_declutter(scenario, depth, 1, tmp_path, "mva", domain_id=domain_id,
                            timeout_s=420, extra=FAST)
    assert outcome.returncode == 0, (outcome.error, _log_tail(outcome.run_dir))
    (episode,) = outcome.episodes
    assert episode.methods["view_alignment.method"] == "depth"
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


@pytest.mark.integration
def test_an_object_too_wide_for_the_hand_ends_the_episode_with_no_grasp_and_its_images(tmp_path: Path,
                                                                                         domain_id: int) -> None:
    objects = tmp_path / "objects"
    objects.mkdir()
    (objects / "slab.urdf").write_text(box_urdf((0.16, 0.14, 0.04), 0.3, "slab"))
    scenario = Scenario("pile", "packed", 1, split="all", object_source="dir", objects_dir=str(objects))
    outcome = run_declutter(scenario, MethodSet(), 1, tmp_path, "slab", domain_id=domain_id, timeout_s=300,
                            extra={**FAST, "declutter": {**FAST["declutter"], "extra_views_m": [], "object_views": 1,
                                                         "object_view_spacing_m": 0.0}})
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
