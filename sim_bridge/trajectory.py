"""Joint trajectory validation and interpolation for the simulated robots (pure python/numpy).

Interpolation follows the ros2_control joint_trajectory_controller convention (`TrajectoryFollower`). Times are
seconds (``time_from_start`` relative to the trajectory start, ``start``/``sample`` times absolute simulation time);
positions rad (or m for prismatic joints), velocities rad/s (m/s).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_POSITION_TOLERANCE = 1e-4  # rad (m): allowed excursion beyond a joint limit
_VELOCITY_RELATIVE_TOLERANCE = 1e-3
_VELOCITY_ABSOLUTE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TrajectoryPoint:
    """One waypoint: ``time_from_start`` (s), ``positions`` and optional ``velocities``, order = joint_names."""

    time_from_start: float
    positions: tuple[float, ...]
    velocities: tuple[float, ...] | None = None


@dataclass(frozen=True)
class JointTrajectorySpec:
    """A joint-space trajectory: waypoints for the named joints (a subset of the robot's joints)."""

    joint_names: tuple[str, ...]
    points: tuple[TrajectoryPoint, ...]


class TrajectoryError(ValueError):
    """A trajectory is malformed or violates the robot's limits."""


# --------------------------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------------------------


def _check_names(names: Sequence[str]) -> None:
    if len(names) == 0:
        raise TrajectoryError("trajectory has no joint names")
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise TrajectoryError(f"duplicate joint {name!r} in trajectory joint names")
        seen.add(name)


def _check_point(index: int, point: TrajectoryPoint, names: Sequence[str], previous_time: float | None) -> None:
    time = float(point.time_from_start)
    if not math.isfinite(time):
        raise TrajectoryError(f"point {index}: time_from_start is not finite ({time})")
    if time < 0.0:
        raise TrajectoryError(f"point {index}: negative time_from_start {time}")
    if previous_time is not None and time <= previous_time:
        raise TrajectoryError(
            f"point {index}: time_from_start {time} is not increasing (previous point at {previous_time})"
        )
    _check_values(index, "position", "positions", point.positions, names)
    if point.velocities is not None:
        _check_values(index, "velocity", "velocities", point.velocities, names)


def _check_values(index: int, what: str, plural: str, values: Sequence[float], names: Sequence[str]) -> None:
    """One finite value per joint name."""
    if len(values) != len(names):
        raise TrajectoryError(f"point {index}: {len(values)} {plural} for {len(names)} joint names")
    for name, value in zip(names, values):
        if not math.isfinite(float(value)):
            raise TrajectoryError(f"point {index}: {what} of joint {name!r} is not finite ({value})")


def check_trajectory_structure(traj: JointTrajectorySpec) -> None:
    """Check names, point sizes, finiteness and time ordering (no robot limits). Raises TrajectoryError."""
    _check_names(traj.joint_names)
    if len(traj.points) == 0:
        raise TrajectoryError("trajectory has no points")
    previous: float | None = None
    for index, point in enumerate(traj.points):
        _check_point(index, point, traj.joint_names, previous)
        previous = float(point.time_from_start)


def _check_limits(traj: JointTrajectorySpec, lower: Mapping[str, float], upper: Mapping[str, float],
                  tolerance: float) -> None:
    for index, point in enumerate(traj.points):
        for name, value in zip(traj.joint_names, point.positions):
            low, high = lower.get(name, -math.inf), upper.get(name, math.inf)
            if value < low - tolerance or value > high + tolerance:
                raise TrajectoryError(
                    f"point {index}: position {value:.6g} of joint {name!r} is outside its limits "
                    f"[{low:.6g}, {high:.6g}]"
                )


def _exceeds(speed: float, limit: float) -> bool:
    return abs(speed) > limit * (1.0 + _VELOCITY_RELATIVE_TOLERANCE) + _VELOCITY_ABSOLUTE_TOLERANCE


def _check_velocities(traj: JointTrajectorySpec, max_velocity: Mapping[str, float]) -> None:
    points = traj.points
    for index, point in enumerate(points):
        for j, name in enumerate(traj.joint_names):
            limit = max_velocity.get(name, math.inf)
            if point.velocities is not None and _exceeds(point.velocities[j], limit):
                raise TrajectoryError(
                    f"point {index}: velocity {point.velocities[j]:.6g} of joint {name!r} exceeds its limit "
                    f"{limit:.6g}"
                )
            if index > 0:
                dt = point.time_from_start - points[index - 1].time_from_start
                speed = (point.positions[j] - points[index - 1].positions[j]) / dt
                if _exceeds(speed, limit):
                    raise TrajectoryError(
                        f"points {index - 1}->{index}: mean speed {abs(speed):.6g} of joint {name!r} exceeds "
                        f"its velocity limit {limit:.6g}"
                    )


def validate_trajectory(
    traj: JointTrajectorySpec,
    known_joints: Sequence[str],
    lower: Mapping[str, float],
    upper: Mapping[str, float],
    max_velocity: Mapping[str, float] | None = None,
    position_tolerance: float = DEFAULT_POSITION_TOLERANCE,
) -> None:
    """Raise TrajectoryError (naming the joint and point index) if ``traj`` is unusable.

    Checked: joint names present, unique and in ``known_joints``; at least one point; per point the number of
    positions (and velocities, if given) equals the number of names, all values finite, ``time_from_start``
    >= 0 and strictly increasing; positions inside ``[lower, upper]`` +/- ``position_tolerance`` (joints missing
    from ``lower``/``upper`` are unbounded). With ``max_velocity``: given velocities and the mean speed between
    consecutive points must not exceed the limit (0.1 % slack). The segment from the current state to the first
    point is not checked here (the current state is unknown).
    """
    _check_names(traj.joint_names)
    known = set(known_joints)
    for name in traj.joint_names:
        if name not in known:
            raise TrajectoryError(f"unknown joint {name!r}; known joints: {list(known_joints)}")
    check_trajectory_structure(traj)
    _check_limits(traj, lower, upper, position_tolerance)
    if max_velocity is not None:
        _check_velocities(traj, max_velocity)


# --------------------------------------------------------------------------------------------------------------
# Interpolation
# --------------------------------------------------------------------------------------------------------------


def _hermite(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, h: float,
             s: float) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite position and velocity at normalised time ``s`` in [0, 1] of a segment of duration ``h``."""
    s2, s3 = s * s, s * s * s
    position = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * p1 \
        + (s3 - s2) * h * v1
    velocity = ((6 * s2 - 6 * s) * p0 + (-6 * s2 + 6 * s) * p1) / h + (3 * s2 - 4 * s + 1) * v0 \
        + (3 * s2 - 2 * s) * v1
    return position, velocity


def _vector_for(names: Sequence[str], values: Mapping[str, float], what: str) -> np.ndarray:
    missing = [name for name in names if name not in values]
    if missing:
        raise TrajectoryError(f"{what} lacks joints {missing}")
    vector = np.array([float(values[name]) for name in names])
    if not np.all(np.isfinite(vector)):
        raise TrajectoryError(f"{what} contains non-finite values: {dict(zip(names, vector))}")
    return vector


class TrajectoryFollower:
    """Samples a joint trajectory at absolute simulation times.

    As ros2_control's joint_trajectory_controller: a segment whose two end points both carry velocities is a cubic
    Hermite spline (positions and velocities match at both ends); any other segment is linear in time. Every
    waypoint is hit exactly at its time and the path is continuous in position; linear segments never leave the box
    spanned by their end points (so they stay inside joint limits), Hermite segments may overshoot between
    waypoints, like on the real controller.

    ``start`` loads a trajectory; ``sample``/``sample_state`` give targets; before the start time the start
    positions are returned, after the last point the last point's positions (velocity 0). ``active`` is True
    from ``start`` until ``cancel`` (it stays True after the end so the last point keeps being held);
    ``done(t)`` tells whether the motion is finished at time ``t``.
    """

    def __init__(self) -> None:
        self._names: tuple[str, ...] = ()
        self._times: list[float] = []
        self._positions: list[np.ndarray] = []
        self._velocities: list[np.ndarray | None] = []
        self._active = False

    @property
    def active(self) -> bool:
        """True while a trajectory is loaded (from ``start`` until ``cancel``)."""
        return self._active

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joints of the loaded trajectory (empty when idle)."""
        return self._names if self._active else ()

    @property
    def end_time(self) -> float | None:
        """Absolute time (s) of the last point, None when idle."""
        return self._times[-1] if self._active else None

    def start(self, traj: JointTrajectorySpec, start_time: float, current_positions: Mapping[str, float],
              current_velocities: Mapping[str, float] | None = None) -> None:
        """Load ``traj`` (already validated against the robot limits) starting at ``start_time`` (s).

        If the first point has ``time_from_start > 0`` the motion starts from ``current_positions`` (and
        ``current_velocities``, default zero, used only when the first point has velocities) at ``start_time``.
        Replaces any trajectory in progress. TrajectoryError for a malformed trajectory or missing currents.
        """
        check_trajectory_structure(traj)
        if not math.isfinite(start_time):
            raise TrajectoryError(f"start_time must be finite, got {start_time}")
        names = tuple(traj.joint_names)
        times = [start_time + float(pt.time_from_start) for pt in traj.points]
        positions = [np.array(pt.positions, dtype=float) for pt in traj.points]
        velocities = [None if pt.velocities is None else np.array(pt.velocities, dtype=float)
                      for pt in traj.points]
        if traj.points[0].time_from_start > 0.0:
            current = _vector_for(names, current_positions, "current_positions")
            if velocities[0] is None:
                current_velocity = None
            elif current_velocities is None:
                current_velocity = np.zeros(len(names))
            else:
                current_velocity = _vector_for(names, current_velocities, "current_velocities")
            times.insert(0, float(start_time))
            positions.insert(0, current)
            velocities.insert(0, current_velocity)
        self._names, self._times, self._positions, self._velocities = names, times, positions, velocities
        self._active = True

    def sample_state(self, t: float) -> tuple[dict[str, float], dict[str, float]] | None:
        """Interpolated target positions and velocities at time ``t`` (s); None when idle."""
        if not self._active:
            return None
        position, velocity = self._evaluate(float(t))
        return dict(zip(self._names, position.tolist())), dict(zip(self._names, velocity.tolist()))

    def sample(self, t: float) -> dict[str, float] | None:
        """Interpolated target positions at time ``t`` (s); None when idle."""
        state = self.sample_state(t)
        return None if state is None else state[0]

    def _evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        times = self._times
        zeros = np.zeros(len(self._names))
        if t < times[0]:
            return self._positions[0].copy(), zeros
        if t >= times[-1]:
            return self._positions[-1].copy(), zeros
        k = bisect.bisect_right(times, t) - 1
        h = times[k + 1] - times[k]
        s = (t - times[k]) / h
        p0, p1 = self._positions[k], self._positions[k + 1]
        v0, v1 = self._velocities[k], self._velocities[k + 1]
        if v0 is not None and v1 is not None:
            return _hermite(p0, v0, p1, v1, h, s)
        return p0 + s * (p1 - p0), (p1 - p0) / h

    def done(self, t: float) -> bool:
        """True when idle or when ``t`` (s) is at or after the time of the last point."""
        return not self._active or t >= self._times[-1]

    def cancel(self) -> None:
        """Drop the loaded trajectory; the follower becomes idle."""
        self._names, self._times, self._positions, self._velocities = (), [], [], []
        self._active = False
