"""graspseg_ros.arm.trajectories: joint moves, straight Cartesian lines resolved by IK, concatenation."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from graspseg_ros.arm.kinematics import Pose, RobotKinematics, rotation_about_z
from graspseg_ros.arm.robot_models import ROBOT_KINDS, build_robot_description
from graspseg_ros.arm.trajectories import JointPath, PathError, cartesian_line, concatenate, joint_move, move_duration

TOP_DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module", params=ROBOT_KINDS)
def robot(request: pytest.FixtureRequest):
    description = build_robot_description(request.param)
    return description, RobotKinematics(description.urdf_path, description.arm_joints)


def distance_to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    direction = (b - a) / np.linalg.norm(b - a)
    offsets = points - a
    along = np.clip(offsets @ direction, 0.0, np.linalg.norm(b - a))
    return np.linalg.norm(offsets - along[:, None] * direction, axis=1)


# ------------------------------------------------------------------------------------------------- joint moves


@pytest.mark.parametrize("scaling", ["quintic", "cubic"])
def test_joint_move_respects_limits_and_ends_at_rest_on_the_goal(scaling):
    q0 = np.array([0.0, -0.5, 1.0])
    q1 = np.array([1.5, 0.5, -1.0])
    vmax = np.array([1.0, 2.0, 0.5])
    path = joint_move(q0, q1, vmax, scaling=scaling, dt=0.01)
    assert np.array_equal(path.positions[0], q0) and np.array_equal(path.positions[-1], q1)
    assert np.all(path.velocities[0] == 0.0) and np.all(path.velocities[-1] == 0.0)
    assert np.all(np.abs(path.velocities) <= vmax + 1e-12)
    assert np.all(np.diff(path.times) > 0) and path.times[0] == 0.0
    assert np.max(np.diff(path.times)) <= 0.01 + 1e-12
    # the slowest joint (joint 3: 2 rad at 0.5 rad/s) sets the duration, at the safety factor's peak speed
    assert np.max(np.abs(path.velocities[:, 2])) == pytest.approx(0.8 * 0.5, rel=0.01)
    # velocities are the derivative of the positions
    numeric = np.gradient(path.positions, path.times, axis=0)
    assert np.allclose(numeric[2:-2], path.velocities[2:-2], atol=0.01)
    # monotone, no overshoot
    assert np.all(np.diff(path.positions[:, 0]) >= 0) and np.all(np.diff(path.positions[:, 2]) <= 0)


def test_joint_move_acceleration_limit_and_minimum_duration():
    q0, q1, vmax = np.zeros(2), np.array([0.01, 0.0]), np.array([1.0, 1.0])
    assert joint_move(q0, q1, vmax, min_duration=0.5).duration == pytest.approx(0.5)
    slow = move_duration(np.zeros(1), np.ones(1), [10.0], [0.5], min_duration=0.1)
    assert slow == pytest.approx(math.sqrt(10 / math.sqrt(3) / (0.8 * 0.5)))
    path = joint_move(np.zeros(1), np.ones(1), [10.0], acceleration_limits=[0.5], min_duration=0.1, dt=0.001)
    acceleration = np.gradient(path.velocities[:, 0], path.times)
    assert np.max(np.abs(acceleration)) <= 0.5 * 0.8 * 1.01


def test_joint_move_rejects_bad_input():
    with pytest.raises(PathError):
        joint_move([0.0, 0.0], [1.0], [1.0, 1.0])
    with pytest.raises(PathError):
        joint_move([0.0], [1.0], [0.0])
    with pytest.raises(PathError):
        joint_move([0.0], [np.nan], [1.0])
    with pytest.raises(PathError):
        joint_move([0.0], [1.0], [1.0], scaling="linear")
    assert issubclass(PathError, ValueError)


def test_concatenate_shifts_times_and_checks_continuity():
    a = joint_move([0.0], [1.0], [1.0], dt=0.1)
    b = joint_move([1.0], [0.5], [1.0], dt=0.1)
    both = concatenate([a, b])
    assert len(both) == len(a) + len(b) - 1
    assert both.duration == pytest.approx(a.duration + b.duration)
    assert np.all(np.diff(both.times) > 0)
    assert both.positions[-1, 0] == 0.5
    with pytest.raises(PathError, match="starts"):
        concatenate([a, joint_move([0.0], [1.0], [1.0])])
    with pytest.raises(PathError):
        concatenate([])


def test_joint_path_validates_its_arrays():
    with pytest.raises(PathError):
        JointPath(np.array([0.0, 0.0]), np.zeros((2, 1)), np.zeros((2, 1)))
    with pytest.raises(PathError):
        JointPath(np.array([0.0, 1.0]), np.zeros((3, 1)), np.zeros((3, 1)))


# ----------------------------------------------------------------------------------------------- Cartesian lines


def test_cartesian_approach_and_lift_stay_on_the_line(robot):
    description, kin = robot
    home = np.array(description.home)
    grasp = Pose.from_rotation([0.55, 0.1, 0.03], TOP_DOWN) @ rotation_about_z(0.6)
    pre_grasp = Pose(grasp.position + np.array([0.0, 0.0, 0.12]), grasp.quaternion)
    q_pre = kin.ik(pre_grasp, home).q
    approach = cartesian_line(kin, q_pre, pre_grasp, grasp, speed=0.05, step=0.005)
    lift = cartesian_line(kin, approach.end, grasp, pre_grasp, speed=0.1)
    for path, a, b in ((approach, pre_grasp, grasp), (lift, grasp, pre_grasp)):
        assert len(path) >= 0.12 / 0.005
        samples = [kin.fk(q) for q in path.positions]
        positions = np.array([pose.position for pose in samples])
        assert np.max(distance_to_segment(positions, a.position, b.position)) < 1e-3
        assert max(pose.distance(a)[1] for pose in samples) < math.radians(0.5)  # constant orientation
        # between samples (what a joint-space interpolation plays) the TCP stays on the line as well
        midpoints = np.array([kin.fk(q).position for q in 0.5 * (path.positions[1:] + path.positions[:-1])])
        assert np.max(distance_to_segment(midpoints, a.position, b.position)) < 1e-3
        assert np.linalg.norm(positions[0] - a.position) < 1e-3 and np.linalg.norm(positions[-1] - b.position) < 1e-3
        assert np.max(np.abs(np.diff(path.positions, axis=0))) <= 0.1
        assert np.all(np.abs(path.velocities) <= kin.velocity_limits)
        assert np.all(path.velocities[0] == 0.0) and np.all(path.velocities[-1] == 0.0)
    # peak TCP speed ~ the requested speed (quintic profile along 0.12 m)
    assert approach.duration == pytest.approx(15 / 8 * 0.12 / 0.05, rel=1e-6)
    tcp = np.array([kin.fk(q).position for q in approach.positions])
    speeds = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / np.diff(approach.times)
    assert 0.04 < np.max(speeds) < 0.055
    full = concatenate([approach, lift])
    assert full.duration == pytest.approx(approach.duration + lift.duration)


def test_cartesian_line_rejects_unreachable_lines(robot):
    description, kin = robot
    home = np.array(description.home)
    start = kin.fk(home)
    far = Pose(start.position + np.array([1.5, 0.0, 0.0]), start.quaternion)
    with pytest.raises(PathError, match="IK failed|jumps"):  # near the reach limit the arm may jump first
        cartesian_line(kin, home, start, far)


def test_cartesian_line_rejects_joint_jumps(robot):
    description, kin = robot
    home = np.array(description.home)
    start = kin.fk(home)
    end = Pose(start.position + np.array([0.0, 0.0, -0.1]), start.quaternion)
    # a start configuration far from the line's start pose: the first IK sample jumps
    with pytest.raises(PathError, match="jumps"):
        cartesian_line(kin, home + 0.3, start, end)
    with pytest.raises(PathError, match="jumps"):
        cartesian_line(kin, home, start, end, step=0.05, max_joint_step=1e-3)


class _LineKinematics:
    """A one-joint stand-in: the IK solution of a pose is a function of its x (the line runs x = 0 -> 0.1 m)."""

    arm_joints = ("j",)
    dof = 1
    velocity_limits = np.array([10.0])

    def __init__(self, q_of_x):
        self.q_of_x = q_of_x

    def ik(self, target, seed, frame=None, **options):
        from types import SimpleNamespace

        return SimpleNamespace(success=True, q=np.array([self.q_of_x(float(target.position[0]))]), message="")


def test_a_fast_but_continuous_joint_motion_is_sampled_finer_and_a_branch_flip_still_fails():
    start, end = Pose(np.zeros(3), np.array([0, 0, 0, 1.0])), Pose(np.array([0.1, 0, 0]), np.array([0, 0, 0, 1.0]))
    steep = _LineKinematics(lambda x: 30.0 * max(x - 0.05, 0.0))  # 0.15 rad per 5 mm step past the middle
    path = cartesian_line(steep, [0.0], start, end, step=0.005, max_joint_step=0.1)
    assert np.max(np.abs(np.diff(path.positions[:, 0]))) <= 0.1 + 1e-9
    assert path.positions[-1, 0] == pytest.approx(1.5)
    flip = _LineKinematics(lambda x: 0.0 if x < 0.05 else 1.0)  # another IK branch: no step is small enough
    with pytest.raises(PathError, match="jumps"):
        cartesian_line(flip, [0.0], start, end, step=0.005, max_joint_step=0.1)


def test_no_segment_of_a_line_is_faster_than_the_velocity_limit():
    # the joint turns 0.09 rad within one 5 mm sample and not at all elsewhere: the central differences at the two
    # samples around it see half that segment's speed, a controller that checks each segment sees all of it
    start, end = Pose(np.zeros(3), np.array([0, 0, 0, 1.0])), Pose(np.array([0.1, 0, 0]), np.array([0, 0, 0, 1.0]))
    kink = _LineKinematics(lambda x: 0.09 * min(max((x - 0.05) / 0.005, 0.0), 1.0))
    kink.velocity_limits = np.array([0.5])
    path = cartesian_line(kink, [0.0], start, end, step=0.005, max_joint_step=0.1, velocity_scale=0.8)
    segment_speeds = np.abs(np.diff(path.positions[:, 0])) / np.diff(path.times)
    assert np.max(segment_speeds) <= 0.8 * 0.5 + 1e-9
    assert np.max(segment_speeds) == pytest.approx(0.8 * 0.5)  # stretched just enough


def test_a_line_stretches_uniformly_up_to_tenfold_and_beyond_slows_only_where_its_joints_race():
    # one 5 mm segment in the middle turns the joint 0.09 rad; everywhere else the joint stands still
    start, end = Pose(np.zeros(3), np.array([0, 0, 0, 1.0])), Pose(np.array([0.1, 0, 0]), np.array([0, 0, 0, 1.0]))
    kink = _LineKinematics(lambda x: 0.09 * min(max((x - 0.05) / 0.005, 0.0), 1.0))
    nominal = cartesian_line(_LineKinematics(lambda x: 0.0), [0.0], start, end, speed=0.25, step=0.005)
    nominal_durations = np.diff(nominal.times)
    for limit, uniform in ((2.0, True), (0.05, False)):  # that segment needs 2.8 and 112 times its nominal time
        kink.velocity_limits = np.array([limit])
        path = cartesian_line(kink, [0.0], start, end, speed=0.25, step=0.005, velocity_scale=0.8)
        assert path.times.size == nominal.times.size
        durations = np.diff(path.times)
        segment_speeds = np.abs(np.diff(path.positions[:, 0])) / durations
        assert np.max(segment_speeds) == pytest.approx(0.8 * limit)  # just within the limit
        assert np.all(np.abs(path.velocities[:, 0]) <= 0.8 * limit + 1e-9)
        slowdown = durations / nominal_durations
        if uniform:
            assert np.allclose(slowdown, slowdown[0]) and slowdown[0] > 2.0
            continue
        stretched_all_along = nominal.duration * np.max(slowdown)  # what a uniform stretch would take: 84 s
        assert path.duration < 0.2 * stretched_all_along
        assert np.all(slowdown >= 10.0 - 1e-9)
        assert np.allclose(slowdown[:3], 10.0) and np.allclose(slowdown[-3:], 10.0)  # the ends keep the tenfold pace
        assert np.all(np.abs(np.diff(np.log(slowdown))) <= math.log(1.5) + 1e-9)  # the slowdown fades in and out


def test_a_lift_the_straight_line_cannot_follow_becomes_a_slow_joint_move(robot, monkeypatch):
    from graspseg_ros.arm import pick_planning

    description, kin = robot
    q = kin.ik(Pose.from_rotation([0.5, 0.1, 0.05], TOP_DOWN), np.array(description.home)).q
    config = pick_planning.PickConfig()
    assert pick_planning.plan_lift(kin, q, config).ok  # the straight line, here

    def no_line(*args, **kwargs):
        raise PathError("IK failed at 0.183 of the line")

    monkeypatch.setattr(pick_planning, "cartesian_line", no_line)
    lift = pick_planning.plan_lift(kin, q, config)
    assert lift.ok and lift.name == "lift"
    start, end = kin.fk(q), kin.fk(lift.path.positions[-1])
    np.testing.assert_allclose(end.position - start.position, [0.0, 0.0, config.lift_height_m], atol=1e-3)
    assert start.distance(end)[1] < math.radians(0.5)
    assert lift.path.duration >= 15 / 8 * config.lift_height_m / config.lift_speed_mps - 1e-9
    high = pick_planning.PickConfig(lift_height_m=2.0)  # out of reach: the line's own failure stays
    refused = pick_planning.plan_lift(kin, q, high)
    assert not refused.ok and "0.183 of the line" in refused.message


def test_a_lift_past_the_reach_stops_at_half_the_height(robot, monkeypatch):
    from graspseg_ros.arm import pick_planning

    description, kin = robot
    q = kin.ik(Pose.from_rotation([0.5, 0.1, 0.05], TOP_DOWN), np.array(description.home)).q
    config = pick_planning.PickConfig()
    line, ik = pick_planning.cartesian_line, kin.ik
    ceiling = kin.fk(q).position[2] + 0.1  # the arm cannot get higher than this, on a line or not

    def capped_line(kin_, q0, start, end, **kw):
        if end.position[2] > ceiling:
            raise PathError("IK failed at 0.633 of the line")
        return line(kin_, q0, start, end, **kw)

    def capped_ik(target, seed, *args, **kw):
        result = ik(target, seed, *args, **kw)
        return dataclasses.replace(result, success=False) if target.position[2] > ceiling else result

    monkeypatch.setattr(pick_planning, "cartesian_line", capped_line)
    monkeypatch.setattr(kin, "ik", capped_ik)
    lift = pick_planning.plan_lift(kin, q, config)
    assert lift.ok
    rise = kin.fk(lift.path.positions[-1]).position - kin.fk(q).position
    np.testing.assert_allclose(rise, [0.0, 0.0, pick_planning.SHORT_LIFT_FRACTION * config.lift_height_m], atol=1e-3)
    assert not pick_planning.plan_lift(kin, q, pick_planning.PickConfig(lift_height_m=0.3)).ok  # half is too high
