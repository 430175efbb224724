"""Tests for sim_bridge.trajectory: validation messages and interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.trajectory import (
    JointTrajectorySpec,
    TrajectoryError,
    TrajectoryFollower,
    TrajectoryPoint,
    validate_trajectory,
)

JOINTS = ("a", "b", "c")
LOWER = {"a": -1.0, "b": -2.0, "c": 0.0}
UPPER = {"a": 1.0, "b": 2.0, "c": 3.0}
VMAX = {"a": 1.0, "b": 1.0, "c": 1.0}


def spec(names, *points) -> JointTrajectorySpec:
    return JointTrajectorySpec(tuple(names), tuple(points))


def pt(t, positions, velocities=None) -> TrajectoryPoint:
    return TrajectoryPoint(t, tuple(positions), None if velocities is None else tuple(velocities))


def check(traj, max_velocity=None) -> None:
    validate_trajectory(traj, JOINTS, LOWER, UPPER, max_velocity)


def test_valid_trajectory_passes() -> None:
    check(spec(("a", "c"), pt(0.5, (0.1, 1.0)), pt(1.0, (0.2, 1.2), (0.0, 0.0))), VMAX)


def test_limit_tolerance_accepts_tiny_excursion() -> None:
    check(spec(("a",), pt(1.0, (1.0 + 5e-5,))))


@pytest.mark.parametrize(
    ("traj", "fragments"),
    [
        (spec((), pt(1.0, ())), ["no joint names"]),
        (spec(("a", "x"), pt(1.0, (0.0, 0.0))), ["unknown joint", "'x'"]),
        (spec(("a", "a"), pt(1.0, (0.0, 0.0))), ["duplicate joint", "'a'"]),
        (spec(("a",)), ["no points"]),
        (spec(("a", "b"), pt(1.0, (0.0, 0.0)), pt(2.0, (0.0,))), ["point 1", "1 positions for 2"]),
        (spec(("a", "b"), pt(1.0, (0.0, math.nan))), ["point 0", "'b'", "not finite"]),
        (spec(("a",), pt(1.0, (0.0,)), pt(2.0, (math.inf,))), ["point 1", "'a'", "not finite"]),
        (spec(("a",), pt(math.nan, (0.0,))), ["point 0", "time_from_start", "not finite"]),
        (spec(("a",), pt(-0.1, (0.0,))), ["point 0", "negative time_from_start"]),
        (spec(("a",), pt(1.0, (0.0,)), pt(1.0, (0.1,))), ["point 1", "not increasing"]),
        (spec(("a",), pt(1.0, (0.0,)), pt(0.5, (0.1,))), ["point 1", "not increasing"]),
        (spec(("a", "b"), pt(1.0, (0.0, 2.1))), ["point 0", "'b'", "outside its limits"]),
        (spec(("c",), pt(1.0, (1.0,)), pt(2.0, (-0.01,))), ["point 1", "'c'", "outside its limits"]),
        (spec(("a", "b"), pt(1.0, (0.0, 0.0), (0.0,))), ["point 0", "1 velocities for 2"]),
        (spec(("a",), pt(1.0, (0.0,), (math.inf,))), ["point 0", "velocity of joint 'a'", "not finite"]),
    ],
)
def test_validation_errors_name_the_problem(traj, fragments) -> None:
    with pytest.raises(TrajectoryError) as info:
        check(traj)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_velocity_limit_errors() -> None:
    with pytest.raises(TrajectoryError, match=r"point 0: velocity 1\.5 of joint 'b' exceeds"):
        check(spec(("b",), pt(1.0, (0.0,), (1.5,))), VMAX)
    with pytest.raises(TrajectoryError, match=r"points 0->1: mean speed 2 of joint 'a' exceeds"):
        check(spec(("a",), pt(1.0, (-1.0,)), pt(2.0, (1.0,))), VMAX)
    check(spec(("a",), pt(1.0, (-1.0,)), pt(2.0, (1.0,))))  # fine without velocity limits


def test_trajectory_error_is_value_error() -> None:
    assert issubclass(TrajectoryError, ValueError)


def test_idle_follower() -> None:
    follower = TrajectoryFollower()
    assert not follower.active
    assert follower.sample(0.0) is None
    assert follower.done(0.0)


def test_linear_hits_waypoints_and_starts_from_current() -> None:
    follower = TrajectoryFollower()
    traj = spec(("a", "b"), pt(1.0, (1.0, -1.0)), pt(3.0, (0.0, 1.0)))
    follower.start(traj, start_time=10.0, current_positions={"a": 0.0, "b": 0.0, "other": 5.0})
    assert follower.active
    assert follower.sample(9.0) == {"a": 0.0, "b": 0.0}
    assert follower.sample(10.0) == {"a": 0.0, "b": 0.0}
    assert follower.sample(10.5) == pytest.approx({"a": 0.5, "b": -0.5})
    assert follower.sample(11.0) == pytest.approx({"a": 1.0, "b": -1.0})
    assert follower.sample(12.0) == pytest.approx({"a": 0.5, "b": 0.0})
    assert follower.sample(13.0) == pytest.approx({"a": 0.0, "b": 1.0})
    assert not follower.done(12.999)
    assert follower.done(13.0)
    assert follower.sample(20.0) == {"a": 0.0, "b": 1.0}
    positions, velocities = follower.sample_state(12.0)
    assert velocities == pytest.approx({"a": -0.5, "b": 1.0})
    assert follower.sample_state(20.0)[1] == {"a": 0.0, "b": 0.0}


def test_first_point_at_zero_does_not_need_current() -> None:
    follower = TrajectoryFollower()
    follower.start(spec(("a",), pt(0.0, (0.3,)), pt(1.0, (0.5,))), start_time=2.0, current_positions={})
    assert follower.sample(2.0) == {"a": 0.3}
    assert follower.sample(2.5) == pytest.approx({"a": 0.4})


def test_missing_current_position_is_an_error() -> None:
    follower = TrajectoryFollower()
    with pytest.raises(TrajectoryError, match="current_positions lacks joints \\['b'\\]"):
        follower.start(spec(("a", "b"), pt(1.0, (0.0, 0.0))), 0.0, {"a": 0.0})


def test_start_rejects_malformed_trajectory() -> None:
    with pytest.raises(TrajectoryError, match="no points"):
        TrajectoryFollower().start(spec(("a",)), 0.0, {"a": 0.0})


def test_hermite_matches_positions_and_velocities() -> None:
    follower = TrajectoryFollower()
    traj = spec(("a",), pt(1.0, (1.0,), (0.5,)), pt(2.0, (2.0,), (0.0,)))
    follower.start(traj, start_time=0.0, current_positions={"a": 0.0})  # starts at rest
    for t, position, velocity in [(0.0, 0.0, 0.0), (1.0, 1.0, 0.5), (2.0, 2.0, 0.0)]:
        got_p, got_v = follower.sample_state(t)
        assert got_p["a"] == pytest.approx(position, abs=1e-12)
        assert got_v["a"] == pytest.approx(velocity, abs=1e-12)
    # velocity returned agrees with the derivative of the position
    eps = 1e-6
    for t in (0.3, 1.4, 1.9):
        numeric = (follower.sample(t + eps)["a"] - follower.sample(t - eps)["a"]) / (2 * eps)
        assert follower.sample_state(t)[1]["a"] == pytest.approx(numeric, rel=1e-5, abs=1e-8)


def test_hermite_uses_given_current_velocity() -> None:
    follower = TrajectoryFollower()
    follower.start(spec(("a",), pt(1.0, (1.0,), (0.0,))), 0.0, {"a": 0.0}, current_velocities={"a": 2.0})
    assert follower.sample_state(0.0)[1]["a"] == pytest.approx(2.0)
    assert follower.sample_state(1e-9)[1]["a"] == pytest.approx(2.0, rel=1e-6)


def test_interpolation_is_continuous() -> None:
    follower = TrajectoryFollower()
    traj = spec(
        ("a", "b"),
        pt(0.4, (0.5, -0.2)),
        pt(0.9, (0.1, 0.4), (0.2, 0.0)),
        pt(1.5, (0.7, 0.1), (0.0, -0.3)),
        pt(2.0, (0.0, 0.0)),
    )
    follower.start(traj, 1.0, {"a": 0.0, "b": 0.0})
    times = np.linspace(0.5, 3.5, 30001)  # 0.1 ms steps
    samples = np.array([[follower.sample(t)[n] for n in ("a", "b")] for t in times])
    jumps = np.abs(np.diff(samples, axis=0)).max()
    assert jumps < 2e-4  # max speed here is < 2 rad/s -> < 2e-4 rad per 0.1 ms
    for point in traj.points:
        got = follower.sample(1.0 + point.time_from_start)
        assert [got["a"], got["b"]] == pytest.approx(list(point.positions), abs=1e-12)


def test_cancel_and_restart() -> None:
    follower = TrajectoryFollower()
    follower.start(spec(("a",), pt(1.0, (1.0,))), 0.0, {"a": 0.0})
    assert follower.end_time == 1.0
    follower.cancel()
    assert not follower.active
    assert follower.sample(0.5) is None
    assert follower.done(0.5)
    follower.start(spec(("b",), pt(1.0, (2.0,))), 5.0, {"b": 0.0})
    assert follower.joint_names == ("b",)
    assert follower.sample(5.5) == pytest.approx({"b": 1.0})
