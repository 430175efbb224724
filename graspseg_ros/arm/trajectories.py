"""Joint-space and straight-line Cartesian trajectories for the arm (numpy + :mod:`graspseg_ros.arm.kinematics`).

A :class:`JointPath` is a list of timed samples in the order of the arm joints of the
:class:`~graspseg_ros.arm.kinematics.RobotKinematics` that made it. It maps directly onto a
``trajectory_msgs/JointTrajectory`` (one point per sample, ``time_from_start = times[k]``); between samples the
sim's follower interpolates with cubic Hermite splines, which hit every sample's position and velocity. Paths:
:func:`joint_move` (rest-to-rest), :func:`cartesian_line` (IK along a line; :class:`PathError` when an IK fails or a
joint jumps), :func:`concatenate`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from graspseg_ros.arm.kinematics import Pose, RobotKinematics, interpolate_pose

SCALINGS = ("quintic", "cubic")
# Peak of ds/dtau and |d2s/dtau2| of the time scalings s(tau), tau in [0, 1].
_PEAK_VELOCITY = {"quintic": 15.0 / 8.0, "cubic": 1.5}
_PEAK_ACCELERATION = {"quintic": 10.0 / math.sqrt(3.0), "cubic": 6.0}
_CONNECT_TOLERANCE = 1e-6  # rad: the end of one path and the start of the next must agree this well


class PathError(ValueError):
    """A trajectory cannot be built (IK failure, joint jump, limits) or is malformed."""


@dataclass(frozen=True, eq=False)
class JointPath:
    """Timed joint samples: ``times`` (K,) s from the start, strictly increasing from 0; ``positions`` and
    ``velocities`` (K, N) in rad and rad/s, columns in arm-joint order. PathError when malformed."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=float)
        positions = np.array(self.positions, dtype=float)
        velocities = np.array(self.velocities, dtype=float)
        if times.ndim != 1 or times.size < 1:
            raise PathError(f"times must be a non-empty 1-D array, got shape {times.shape}")
        if positions.ndim != 2 or positions.shape[0] != times.size or positions.shape != velocities.shape:
            raise PathError(f"positions {positions.shape} and velocities {velocities.shape} must be "
                            f"(K={times.size}, N)")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
            raise PathError("JointPath contains non-finite values")
        if abs(times[0]) > 1e-12 or np.any(np.diff(times) <= 0.0):
            raise PathError("times must start at 0 and increase strictly")
        for array in (times, positions, velocities):
            array.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "velocities", velocities)

    @property
    def duration(self) -> float:
        """Time of the last sample (s)."""
        return float(self.times[-1])

    @property
    def start(self) -> np.ndarray:
        return self.positions[0]

    @property
    def end(self) -> np.ndarray:
        return self.positions[-1]

    def __len__(self) -> int:
        return int(self.times.size)


# ----------------------------------------------------------------------------------------------------------------
# Joint-space moves
# ----------------------------------------------------------------------------------------------------------------


def _time_scaling(tau: np.ndarray, scaling: str) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and ds/dtau for tau in [0, 1]."""
    if scaling == "quintic":
        return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2), 30.0 * tau ** 2 * (1.0 - tau) ** 2
    return tau ** 2 * (3.0 - 2.0 * tau), 6.0 * tau * (1.0 - tau)


def _vector(values: object, what: str, size: int | None = None) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PathError(f"{what} must be numeric: {exc}") from None
    if size is not None and array.size != size:
        raise PathError(f"{what} needs {size} values, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise PathError(f"{what} contains non-finite values: {array}")
    return array


def move_duration(q0: Sequence[float], q1: Sequence[float], velocity_limits: Sequence[float],
                  acceleration_limits: Sequence[float] | None = None, *, min_duration: float = 0.5,
                  scaling: str = "quintic", safety_factor: float = 0.8) -> float:
    """Shortest duration (s, >= ``min_duration``) of a rest-to-rest ``scaling`` move from ``q0`` to ``q1`` whose
    peak joint velocities (accelerations) stay within ``safety_factor`` times the limits (rad/s, rad/s^2)."""
    start = _vector(q0, "q0")
    delta = np.abs(_vector(q1, "q1", start.size) - start)
    vmax = _vector(velocity_limits, "velocity_limits", start.size)
    if np.any(vmax <= 0.0):
        raise PathError(f"velocity limits must be > 0, got {vmax}")
    if scaling not in SCALINGS:
        raise PathError(f"unknown time scaling {scaling!r}; expected one of {SCALINGS}")
    if not 0.0 < safety_factor <= 1.0:
        raise PathError(f"safety_factor must be in (0, 1], got {safety_factor}")
    if not (math.isfinite(min_duration) and min_duration > 0.0):
        raise PathError(f"min_duration must be > 0 s, got {min_duration}")
    duration = max(float(min_duration), float(np.max(_PEAK_VELOCITY[scaling] * delta / (safety_factor * vmax))))
    if acceleration_limits is not None:
        amax = _vector(acceleration_limits, "acceleration_limits", start.size)
        if np.any(amax <= 0.0):
            raise PathError(f"acceleration limits must be > 0, got {amax}")
        needed = np.sqrt(_PEAK_ACCELERATION[scaling] * delta / (safety_factor * amax))
        duration = max(duration, float(np.max(needed)))
    return duration


def joint_move(q0: Sequence[float], q1: Sequence[float], velocity_limits: Sequence[float], *,
               acceleration_limits: Sequence[float] | None = None, min_duration: float = 0.5, dt: float = 0.05,
               scaling: str = "quintic", safety_factor: float = 0.8) -> JointPath:
    """Rest-to-rest joint-space move ``q0`` -> ``q1`` (rad) with smooth time scaling.

    The duration is :func:`move_duration`; samples every ``dt`` seconds (the last interval may be shorter), the
    first exactly ``q0`` and the last exactly ``q1``, both with zero velocity. ``scaling``: 'quintic'
    (minimum-jerk, zero acceleration at both ends) or 'cubic'. PathError for bad input.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise PathError(f"dt must be > 0 s, got {dt}")
    start = _vector(q0, "q0")
    goal = _vector(q1, "q1", start.size)
    duration = move_duration(start, goal, velocity_limits, acceleration_limits, min_duration=min_duration,
                             scaling=scaling, safety_factor=safety_factor)
    count = max(1, int(math.ceil(duration / dt - 1e-9)))
    times = np.minimum(np.arange(count + 1) * dt, duration)
    times[-1] = duration
    s, ds = _time_scaling(times / duration, scaling)
    delta = goal - start
    positions = start + s[:, None] * delta
    velocities = (ds / duration)[:, None] * delta
    positions[0], positions[-1] = start, goal
    velocities[0], velocities[-1] = 0.0, 0.0
    return JointPath(times, positions, velocities)


# ----------------------------------------------------------------------------------------------------------------
# Cartesian straight lines
# ----------------------------------------------------------------------------------------------------------------


MAX_UNIFORM_STRETCH = 10.0  # a line is stretched uniformly up to this factor to keep its joints within their limits
MAX_SLOWDOWN_CHANGE = 1.5  # beyond it, the local slowdown changes by at most this factor a segment


def line_duration(length: float, speed: float, angle: float = 0.0, angular_speed: float = math.inf) -> float:
    """Seconds of a rest-to-rest quintic move along ``length`` m (and ``angle`` rad) with peak speeds ``speed``
    (m/s) and ``angular_speed`` (rad/s), before any stretch for the joints' velocity limits."""
    peak = _PEAK_VELOCITY["quintic"]
    return max(peak * length / speed, peak * angle / angular_speed, 1e-3)


def _line_fractions(length: float, angle: float, step: float, angle_step: float) -> np.ndarray:
    count = max(1, int(math.ceil(max(length / step, angle / angle_step) - 1e-9)))
    return np.linspace(0.0, 1.0, count + 1)


def _quintic_times(fractions: np.ndarray, duration: float) -> np.ndarray:
    """Times at which a quintic rest-to-rest profile of length ``duration`` reaches each path fraction."""
    grid = np.linspace(0.0, 1.0, 4001)
    s, _ = _time_scaling(grid, "quintic")
    times = np.interp(fractions, s, grid) * duration
    times[0], times[-1] = 0.0, duration
    return times


def _finite_differences(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    velocities = np.gradient(positions, times, axis=0) if times.size > 2 else np.zeros_like(positions)
    velocities[0] = 0.0
    velocities[-1] = 0.0
    return velocities


def cartesian_line(kin: RobotKinematics, q0: Sequence[float], start: Pose, end: Pose, *, speed: float = 0.05,
                   step: float = 0.005, max_joint_step: float = 0.1, frame: str | None = None,
                   angular_speed: float = 0.5, angle_step: float = 0.05, velocity_scale: float = 0.8,
                   **ik_options: object) -> JointPath:
    """Joint path that moves ``frame`` (default: the TCP) along the straight line ``start`` -> ``end`` (base frame).

    The line is sampled every ``step`` m of translation (and at most every ``angle_step`` rad of the orientation
    slerp); each sample is solved by IK seeded with the previous solution (the first with ``q0``, which should be
    the configuration at ``start``) without random restarts, so the arm keeps its branch. A sample whose joints
    move more than ``max_joint_step`` rad from the previous one is approached in halved steps (up to 3 times: fast
    but continuous motion near a singularity passes); PathError when any IK fails or a joint still jumps (another
    IK branch), including from ``q0`` to the first sample.

    Timing: rest-to-rest quintic profile along the line with peak linear speed ``speed`` (m/s) and peak angular
    speed ``angular_speed`` (rad/s), stretched where a joint's velocity at a sample or its mean speed between two
    would exceed ``velocity_scale`` times its velocity limit: uniformly up to `MAX_UNIFORM_STRETCH`, beyond that only
    where the joints race (`_within_limits`).
    Velocities are finite differences (zero at both ends). Extra keyword arguments go to :meth:`RobotKinematics.ik`.
    """
    for name, value in (("speed", speed), ("step", step), ("max_joint_step", max_joint_step),
                        ("angular_speed", angular_speed), ("angle_step", angle_step)):
        if not (math.isfinite(value) and value > 0.0):
            raise PathError(f"{name} must be > 0, got {value}")
    if not 0.0 < velocity_scale <= 1.0:
        raise PathError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
    q_start = _vector(q0, "q0", kin.dof)
    length, angle = start.distance(end)
    fractions = _line_fractions(length, angle, step, angle_step)
    fractions, positions = _solve_line(kin, q_start, start, end, fractions, max_joint_step, frame, ik_options)
    times = _quintic_times(fractions, line_duration(length, speed, angle, angular_speed))
    return _within_limits(times, positions, velocity_scale * kin.velocity_limits)


def _within_limits(times: np.ndarray, positions: np.ndarray, limits: np.ndarray) -> JointPath:
    """The path with ``times`` stretched so that no joint passes its ``limits``: uniformly (the profile keeps its
    shape) up to `MAX_UNIFORM_STRETCH`; a line that needs more passes near a singularity, and beyond that stretch only
    its fast segments slow down, each by the factor it needs, their neighbours by factors that fade back by at most
    `MAX_SLOWDOWN_CHANGE` a segment (stretched uniformly, a 15 cm lift past a singularity took 275 s). Each segment's
    mean joint speed stays within ``limits``, and so do the central differences, which average the two segments
    beside a sample."""
    velocities = _finite_differences(times, positions)
    # the samples' velocities and each segment's mean speed (what a controller checks: a fast segment between two
    # slow ones, near a singularity, hides from the central differences)
    segment_speeds = np.abs(np.diff(positions, axis=0)) / np.maximum(np.diff(times), 1e-12)[:, None]
    ratio = float(max(np.max(np.abs(velocities) / limits), np.max(segment_speeds / limits, initial=0.0)))
    if ratio <= 1.0:
        return JointPath(times, positions, velocities)
    if ratio <= MAX_UNIFORM_STRETCH:  # velocities scale by 1 / ratio
        return JointPath(times * ratio, positions, velocities / ratio)
    durations = np.diff(times) * MAX_UNIFORM_STRETCH
    needed = np.max(np.abs(np.diff(positions, axis=0)) / limits, axis=1)  # the least time each segment needs
    factor = np.minimum(1.0, durations / np.maximum(needed, 1e-12))  # the pace kept: 1 = the stretched profile's
    for k in range(1, factor.size):  # the slowdown fades out over the neighbours, forwards then backwards
        factor[k] = min(factor[k], factor[k - 1] * MAX_SLOWDOWN_CHANGE)
    for k in range(factor.size - 2, -1, -1):
        factor[k] = min(factor[k], factor[k + 1] * MAX_SLOWDOWN_CHANGE)
    times = np.concatenate([[times[0]], times[0] + np.cumsum(durations / factor)])
    return JointPath(times, positions, _finite_differences(times, positions))


def _solve_line(kin: RobotKinematics, q0: np.ndarray, start: Pose, end: Pose, fractions: np.ndarray,
                max_joint_step: float, frame: str | None, ik_options: dict[str, object],
                max_splits: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """IK along the line: (fractions, positions). A sample whose solution jumps more than ``max_joint_step`` from
    the previous one is approached by halving the step (at most ``max_splits`` times): a continuous but fast joint
    motion (near a singularity) shrinks with the step and passes, a jump to another IK branch does not and fails."""
    options: dict[str, object] = {"restarts": 0}
    options.update(ik_options)
    out_fractions: list[float] = []
    out_positions: list[np.ndarray] = []
    previous, previous_fraction = q0, None

    def solve(fraction: float, seed: np.ndarray, k: int) -> np.ndarray:
        result = kin.ik(interpolate_pose(start, end, fraction), seed, frame, **options)  # type: ignore[arg-type]
        if not result.success:
            raise PathError(f"IK failed at {fraction:.3f} of the line ({k}/{fractions.size - 1}): {result.message}")
        return result.q

    for k, fraction in enumerate(fractions):
        fraction = float(fraction)
        pending = [(fraction, 0)]
        while pending:
            target, depth = pending[-1]
            q = solve(target, previous, k)
            jump = float(np.max(np.abs(q - previous)))
            if jump <= max_joint_step:
                out_fractions.append(target)
                out_positions.append(q)
                previous, previous_fraction = q, target
                pending.pop()
                continue
            if previous_fraction is None or depth >= max_splits:
                joint = kin.arm_joints[int(np.argmax(np.abs(q - previous)))]
                raise PathError(f"joint {joint} jumps {jump:.3f} rad (> {max_joint_step}) at {target:.3f} of the line")
            pending.append((0.5 * (previous_fraction + target), depth + 1))
    return np.asarray(out_fractions), np.asarray(out_positions)


def concatenate(paths: Sequence[JointPath]) -> JointPath:
    """Paths played one after the other; each must start where the previous one ends (within 1e-6 rad).

    The shared sample is kept once (with the later path's velocity, zero for rest-to-rest paths).
    """
    if len(paths) == 0:
        raise PathError("concatenate needs at least one path")
    times, positions, velocities = [paths[0].times], [paths[0].positions], [paths[0].velocities]
    offset = paths[0].duration
    for index, path in enumerate(paths[1:], start=1):
        if path.positions.shape[1] != positions[0].shape[1]:
            raise PathError(f"path {index} has {path.positions.shape[1]} joints, path 0 has {positions[0].shape[1]}")
        gap = float(np.max(np.abs(path.start - positions[-1][-1])))
        if gap > _CONNECT_TOLERANCE:
            raise PathError(f"path {index} starts {gap:.2e} rad away from where path {index - 1} ends")
        velocities[-1] = velocities[-1].copy()
        velocities[-1][-1] = path.velocities[0]
        times.append(path.times[1:] + offset)
        positions.append(path.positions[1:])
        velocities.append(path.velocities[1:])
        offset += path.duration
    return JointPath(np.concatenate(times), np.concatenate(positions), np.concatenate(velocities))
