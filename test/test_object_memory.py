"""Object tracks of the declutter task: which object each failure was on, and which object to try next."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.tasks.declutter.io import Capture, Observation, SeenObject, TaskGrasp
from graspseg_ros.tasks.declutter.object_memory import (ObjectTracks, axis_difference, choose_object,
                                                        closing_axis_angle, grasp_shape, is_new_retry, why_left)

DOWN = (np.array([0.45, 0.0, 0.6]), np.array([1.0, 0.0, 0.0, 0.0]))  # a camera looking straight down


def grasp(instance: int, quality: float = 0.8, yaw_deg: float = 0.0) -> TaskGrasp:
    yaw = math.radians(yaw_deg)
    return TaskGrasp((0.0, 0.0, 0.5), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)), 0.04, quality, instance,
                     GraspRectangle(10.0, 10.0, yaw, 20.0, 8.0))


def seen(instance: int, world_xy: tuple[float, float], *grasps: TaskGrasp) -> SeenObject:
    c = DOWN[0]  # camera frame of DOWN: x = world x - 0.45, y = -(world y), z = 0.6 - world z
    return SeenObject(instance, (world_xy[0] - c[0], -(world_xy[1] - c[1]), 0.58), tuple(grasps))


def observation(*objects: SeenObject) -> Observation:
    best = max((o.grasps[0] for o in objects if o.grasps), key=lambda g: g.quality, default=None)
    return Observation(Capture(1.0), tuple(objects), best)


def test_objects_keep_their_track_across_captures_and_new_ones_get_new_tracks():
    tracks = ObjectTracks(0.04, 0.15, 3)
    first = tracks.observe(observation(seen(1, (0.40, 0.0)), seen(2, (0.50, 0.05))), DOWN)
    # instance ids change between captures; positions move a little
    second = tracks.observe(observation(seen(7, (0.51, 0.05)), seen(3, (0.41, 0.01)), seen(4, (0.3, -0.1))), DOWN)
    assert second[3] is first[1] and second[7] is first[2]
    assert second[4] not in (first[1], first[2]) and len(tracks.tracks) == 3
    np.testing.assert_allclose(first[1].position, (0.41, 0.01, 0.02), atol=1e-9)  # moved to the last sighting


def test_the_object_of_the_last_failure_is_followed_when_it_rolls():
    tracks = ObjectTracks(0.04, 0.15, 3)
    ball = tracks.observe(observation(seen(1, (0.45, 0.0)), seen(2, (0.30, 0.10))), DOWN)[1]
    assert not tracks.record(ball, 1, False, "empty_grasp", 0.0)
    after = tracks.observe(observation(seen(5, (0.45, 0.11)), seen(6, (0.30, 0.10))), DOWN)
    assert after[5] is ball and ball.failures == 1
    # a detection too far from the failure is a new object
    far = tracks.observe(observation(seen(8, (0.45, 0.40))), DOWN)
    assert far[8] is not ball


def test_a_neighbour_near_where_the_failed_object_was_keeps_its_own_track():
    tracks = ObjectTracks(0.04, 0.15, 3)
    first = tracks.observe(observation(seen(1, (0.45, 0.0)), seen(2, (0.45, 0.035))), DOWN)
    ball, box = first[1], first[2]
    tracks.record(ball, 1, False, "empty_grasp", 0.0)
    # the ball rolled 9 cm; the box, 3.5 cm from where the ball was, is nearer that place than the ball now is
    after = tracks.observe(observation(seen(3, (0.45, 0.035)), seen(4, (0.45, -0.09))), DOWN)
    assert after[3] is box and after[4] is ball


def test_a_hidden_object_does_not_claim_the_failed_one_that_rolls_where_it_was():
    tracks = ObjectTracks(0.04, 0.15, 3)
    first = tracks.observe(observation(seen(1, (0.45, 0.10)), seen(2, (0.45, 0.0))), DOWN)
    ball = first[2]
    tracks.observe(observation(seen(2, (0.45, 0.0))), DOWN)  # the other object is hidden now
    tracks.record(ball, 1, False, "empty_grasp", 0.0)
    assert tracks.observe(observation(seen(9, (0.45, 0.10))), DOWN)[9] is ball  # rolled to where the other was


def test_track_keys_stay_unique_after_objects_are_removed():
    tracks = ObjectTracks(0.04, 0.15, 3)
    first = tracks.observe(observation(seen(1, (0.45, 0.0)), seen(2, (0.30, 0.1))), DOWN)
    tracks.record(first[1], 1, True, "", 0.0)
    again = tracks.observe(observation(seen(2, (0.30, 0.1)), seen(5, (0.6, -0.1))), DOWN)
    assert again[5].key not in (first[2].key, first[1].key)
    tracks.record(again[5], 2, False, "empty_grasp", 0.0)
    assert tracks.observe(observation(seen(2, (0.30, 0.1)), seen(5, (0.6, -0.1))), DOWN)[5] is again[5]


def test_failures_set_an_object_aside_planning_failures_do_not_count_and_a_success_removes_it():
    tracks = ObjectTracks(0.04, 0.15, 2)
    a = tracks.observe(observation(seen(1, (0.45, 0.0))), DOWN)[1]
    assert not tracks.record(a, 0, False, "goal_lost", 0.0)  # the arm node died: nothing of the object
    assert a.failures == 0 and not a.failed_axes
    assert not tracks.record(a, 1, False, "no_ik", 0.0)
    assert not tracks.record(a, 2, False, "empty_grasp", 0.0)
    assert tracks.record(a, 3, False, "slip_while_carrying", 0.0)  # the second counted failure
    assert a.given_up and tracks.given_up() == [a]
    assert a.report()["attempts"] == [2, 3] and a.report()["failure_reasons"] == ["empty_grasp", "slip_while_carrying"]
    b = tracks.observe(observation(seen(1, (0.30, 0.0))), DOWN)[1]
    tracks.record(b, 4, True, "", 0.0)
    assert b not in tracks.tracks


def test_objects_without_a_centroid_get_no_track_and_no_camera_pose_means_camera_frame():
    tracks = ObjectTracks(0.04, 0.15, 3)
    blind = SeenObject(1, (math.nan, 0.0, 0.5), (grasp(1),))
    assert tracks.observe(observation(blind), DOWN) == {}
    here = tracks.observe(observation(seen(2, (0.45, 0.0))), None)[2]
    np.testing.assert_allclose(here.position, (0.0, 0.0, 0.58))


def test_the_object_that_failed_fewer_times_goes_first_and_set_aside_ones_never():
    tracks = ObjectTracks(0.04, 0.15, 2)
    obs = observation(seen(1, (0.45, 0.0), grasp(1, 0.95)), seen(2, (0.30, 0.1), grasp(2, 0.6), grasp(2, 0.5)))
    by_id = tracks.observe(obs, DOWN)
    assert choose_object(obs, by_id, obs.selected, DOWN).grasp is obs.selected
    tracks.record(by_id[1], 1, False, "empty_grasp", 0.0)
    choice = choose_object(obs, by_id, obs.selected, DOWN)
    assert choice.grasp.instance_id == 2 and choice.grasp.quality == 0.6 and "failed before" in choice.why
    assert [o.instance_id for o in choice.objects] == [2]
    tracks.record(by_id[2], 2, False, "empty_grasp", 0.0)
    assert choose_object(obs, by_id, obs.selected, DOWN).grasp is obs.selected  # both failed once: back to the best
    tracks.record(by_id[1], 3, False, "empty_grasp", 0.0)  # set aside
    assert choose_object(obs, by_id, obs.selected, DOWN).grasp.instance_id == 2
    assert choose_object(obs, by_id, obs.selected, DOWN, skip={2}).grasp is None


@pytest.mark.parametrize("yaws, failed, chosen", [((0, 10, 90), 0, 90), ((0, 20), 0, 0), ((45, 0), 0, 45)])
def test_a_retry_turns_the_closing_axis_where_a_grasp_allows(yaws, failed, chosen):
    tracks = ObjectTracks(0.04, 0.15, 3)
    obs = observation(seen(1, (0.45, 0.0), *(grasp(1, 0.9 - 0.1 * k, y) for k, y in enumerate(yaws))))
    by_id = tracks.observe(obs, DOWN)
    tracks.record(by_id[1], 1, False, "empty_grasp", closing_axis_angle(grasp(1, yaw_deg=failed), DOWN))
    picked = choose_object(obs, by_id, obs.selected, DOWN).grasp
    assert round(math.degrees(picked.rectangle.angle)) == chosen


@pytest.mark.parametrize("change, new", [
    ({}, False),  # the same grasp: nothing changed
    ({"yaw_deg": 20}, False),  # a closing axis turned less than 30 degrees, practically the same
    ({"yaw_deg": 40}, True),
    ({"shift": (0.02, 0.0)}, True),  # 2 cm further along the object
    ({"shift": (0.0, 0.01)}, False),
    ({"tilt_deg": 20}, True),  # approached from another view
])
def test_a_retry_must_change_what_failed_on_the_object(change, new):
    def on_object(yaw_deg=0.0, shift=(0.0, 0.0), tilt_deg=0.0, at=(0.45, 0.0)):
        g = grasp(1, yaw_deg=yaw_deg)
        position = (at[0] - DOWN[0][0] + shift[0], -(at[1] - DOWN[0][1]) + shift[1], 0.5)
        t = math.radians(tilt_deg) / 2  # about the camera's x, after the yaw
        x, y, z, w = g.quaternion_xyzw
        q = (w * math.sin(t) + x * math.cos(t), y * math.cos(t) + z * math.sin(t),
             z * math.cos(t) - y * math.sin(t), w * math.cos(t) - x * math.sin(t))
        return TaskGrasp(position, q, g.width_m, g.quality, 1, g.rectangle)

    ball = seen(1, (0.45, 0.0), on_object())
    failed = [grasp_shape(on_object(), ball.centroid_m, DOWN)]
    # the object rolled 5 cm: the same grasp on it is still the same grasp
    rolled = seen(1, (0.45, 0.05))
    assert not is_new_retry(on_object(at=(0.45, 0.05)), rolled.centroid_m, DOWN, failed, 0.015)
    assert is_new_retry(on_object(**change), ball.centroid_m, DOWN, failed, 0.015) is new
    tracks = ObjectTracks(0.04, 0.15, 3)
    obs = observation(seen(1, (0.45, 0.0), on_object(**change)))
    by_id = tracks.observe(obs, DOWN)
    tracks.record(by_id[1], 1, False, "empty_grasp", failed[0].axis, failed[0])
    choice = choose_object(obs, by_id, obs.selected, DOWN, retry_shift_m=0.015)
    assert (choice.grasp is not None) is new
    if new:  # the selection's own grasp, its copy in the per-object list (no note: nothing was changed)
        assert choice.grasp is obs.selected and choice.why == ""
    copy = dataclasses.replace(obs.selected)
    assert choose_object(obs, {}, copy, DOWN).grasp is copy  # no failures: the selection as it came
    assert choose_object(obs, by_id, obs.selected, DOWN).grasp is not None  # off: the same may be tried again


def test_axis_angles_are_undirected_and_in_the_world():
    assert axis_difference(0.1, math.pi + 0.1) == pytest.approx(0.0)
    assert axis_difference(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    # grasp +y turned 30 deg about the camera's z: (-0.5, 0.87, 0); the downward camera flips y and z, so the world
    # axis is (-0.5, -0.87, 0), at -120 deg = 60 deg as an undirected axis; without a pose, in the camera: 120 deg
    assert math.degrees(closing_axis_angle(grasp(1, yaw_deg=30), DOWN)) == pytest.approx(60.0)
    assert math.degrees(closing_axis_angle(grasp(1, yaw_deg=30), None)) == pytest.approx(120.0)


def test_why_an_object_was_left():
    tracks = ObjectTracks(0.04, 0.15, 1)
    ball = tracks.observe(observation(seen(1, (0.45, 0.0))), DOWN)[1]
    tracks.record(ball, 1, False, "empty_grasp", 0.0)
    assert why_left((0.46, 0.01, 0.02), 0.035, 0.065, tracks.given_up()) == "set aside after 1 failure"
    assert why_left((0.30, 0.10, 0.02), 0.14, 0.065, tracks.given_up()) == "wider than the hand opens"
    assert why_left((0.30, 0.10, 0.02), 0.04, 0.065, tracks.given_up()) == "no grasp from any view"
