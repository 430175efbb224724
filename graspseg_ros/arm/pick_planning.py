"""The geometry of a pick: grasp checks, pre-grasp / approach / lift / bin poses and their joint paths.

`graspseg_ros.arm.pick.Arm` executes these paths stage by stage and re-plans from the measured joint state after each
stage (an approach that stopped on contact lifts from where it stopped).

Grasp frame (docs/interfaces.md): origin between the finger pads, +z the approach direction, +y the jaws' closing
axis. All poses here are in the robot base frame unless a name says otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from graspseg_ros.arm.failures import REASON_INVALID_GOAL, REASON_NO_IK, REASON_UNREACHABLE
from graspseg_ros.arm.kinematics import IKResult, Pose, RobotKinematics
from graspseg_ros.arm.trajectories import JointPath, PathError, cartesian_line, joint_move, line_duration
from graspseg_ros.settings import setting

@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box (base frame) a grasp's TCP must lie in."""

    lower_m: tuple[float, ...] = setting((0.05, -0.7, -0.05), "lower corner (x, y, z) in the base frame")
    upper_m: tuple[float, ...] = setting((1.0, 0.7, 0.6), "upper corner (x, y, z) in the base frame")

    def contains(self, position: np.ndarray) -> bool:
        return bool(np.all(position >= np.asarray(self.lower_m)) and np.all(position <= np.asarray(self.upper_m)))


@dataclass(frozen=True)
class PickConfig:
    """Distances, speeds, widths and forces of the pick sequence (the ``arm_execution`` node's ``pick.*``)."""

    pregrasp_distance_m: float = setting(0.10, "the pre-grasp pose lies this far back along the approach axis")
    approach_overshoot_m: float = setting(0.01, "the straight approach aims this far past the grasp (it stops on "
                                                "finger contact)")
    lift_height_m: float = setting(0.15, "straight up in the base frame after closing")
    approach_speed_mps: float = setting(0.08, "peak TCP speed of the straight approach")
    lift_speed_mps: float = setting(0.15, "peak TCP speed of the lift and the place-back")
    grip_effort_n: float = setting(40.0, "force limit per finger when closing")
    empty_width_m: float = setting(0.004, "jaws closed further than this hold nothing")
    early_contact_distance_m: float = setting(0.03, "finger contact further than this before the grasp pose is a "
                                                    "collision on approach")
    release_tries: int = setting(3, "openings over the bin while something touches a finger: after moving up, "
                                    "after closing the jaws again (release_tries - 2 times), after tilting the hand; "
                                    "then stuck_in_hand")
    max_approach_tilt_deg: float = setting(90.0, "approach directions further than this from straight down are "
                                                 "refused")
    bin_position_m: tuple[float, ...] = setting((-0.06, 0.55, 0.25), "TCP above the bin (base frame), jaws down")
    workspace: Workspace = field(default_factory=Workspace)
    reach_tilts_deg: tuple[float, ...] = setting((15.0, 30.0), "a grasp the arm cannot reach as given is tried "
                                                               "tilted by these, in order, the hand leaning back "
                                                               "towards the base (pick_planning.reach_tilts); [] = "
                                                               "never")


@dataclass(frozen=True)
class StagePlan:
    """One stage's joint path, or why there is none."""

    name: str
    path: JointPath | None
    reason: str = ""
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.path is not None


def check_grasp(grasp_base: Pose, config: PickConfig) -> str | None:
    """A reason string when a grasp must be refused before any planning, else None."""
    if not np.all(np.isfinite(grasp_base.position)) or not np.all(np.isfinite(grasp_base.quaternion)):
        return "grasp pose is not finite"
    if not config.workspace.contains(grasp_base.position):
        return (f"grasp position {np.round(grasp_base.position, 3).tolist()} is outside the workspace "
                f"{config.workspace.lower_m}..{config.workspace.upper_m}")
    approach = grasp_base.rotation()[:, 2]
    tilt = math.degrees(math.acos(float(np.clip(-approach[2], -1.0, 1.0))))
    if tilt > config.max_approach_tilt_deg:
        return f"approach direction is {tilt:.0f} deg from straight down (limit {config.max_approach_tilt_deg:.0f})"
    return None


def offset_along_approach(grasp: Pose, distance: float) -> Pose:
    """The grasp pose moved ``distance`` m along its own +z (negative: backwards, away from the object)."""
    return Pose(grasp.position + distance * grasp.rotation()[:, 2], grasp.quaternion)


def lifted(pose: Pose, height: float) -> Pose:
    return Pose(pose.position + np.array([0.0, 0.0, height]), pose.quaternion)


def top_down_pose(position: Sequence[float], yaw: float = 0.0) -> Pose:
    """TCP pose at ``position`` with the approach straight down and the jaws closing along rotated base y."""
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    return Pose.from_rotation(position, rotation)


def solve(kin: RobotKinematics, target: Pose, q_seed: np.ndarray) -> IKResult:
    """IK modulo the parallel gripper's 180-degree symmetry about the approach axis."""
    return kin.ik_top_down(target, q_seed)


def plan_joint_move(name: str, kin: RobotKinematics, q_now: np.ndarray, target: Pose) -> StagePlan:
    result = solve(kin, target, q_now)
    if not result.success:
        return StagePlan(name, None, REASON_NO_IK, f"{name}: no IK solution ({result.message})")
    return StagePlan(name, joint_move(q_now, result.q, kin.velocity_limits))


def plan_line(name: str, kin: RobotKinematics, q_now: np.ndarray, end: Pose, speed: float) -> StagePlan:
    start = kin.fk(q_now)
    # keep the orientation of the start (the approach was solved modulo symmetry; do not rotate the wrist mid-line)
    end = Pose(end.position, _closest_symmetric(end, start).quaternion)
    try:
        return StagePlan(name, cartesian_line(kin, q_now, start, end, speed=speed))
    except PathError as exc:
        return StagePlan(name, None, REASON_UNREACHABLE, f"{name}: {exc}")


def _closest_symmetric(target: Pose, reference: Pose) -> Pose:
    """``target`` or ``target`` turned 180 deg about its z, whichever is closer in orientation to ``reference``."""
    flipped = target @ Pose.from_xyz_rpy((0.0, 0.0, 0.0), (0.0, 0.0, math.pi))
    return min((target, flipped), key=lambda pose: reference.distance(pose)[1])


def plan_to_pregrasp(kin: RobotKinematics, q_now: np.ndarray, grasp: Pose, config: PickConfig) -> StagePlan:
    """Joint move to the pre-grasp pose, after checking the grasp pose itself is solvable too."""
    if not solve(kin, grasp, q_now).success:
        return StagePlan("pregrasp", None, REASON_NO_IK, "grasp pose has no IK solution")
    return plan_joint_move("pregrasp", kin, q_now, offset_along_approach(grasp, -config.pregrasp_distance_m))


def reach_tilts(grasp: Pose, angles_deg: Sequence[float]) -> list[tuple[float, Pose]]:
    """The grasp turned about its TCP so that the hand leans back towards the base (the base frame's origin): for
    each angle, turned about the closing axis (the grasp frame's y: the jaws still close on the same line) and about
    the jaw axis (x), each the way that tilts the approach (z) away from the base; an axis whose turn moves the
    approach less than a quarter of the angle away from the base is left out, and the one that leans more comes
    first. A grasp past the arm's top-down reach (the wrist must stay above the object) may be reachable so.
    Returns (angle deg, pose) pairs. Angles <= 0 are skipped; a grasp straight above the base has no way back and
    gets none."""
    radial = np.array([grasp.position[0], grasp.position[1]], float)
    if np.linalg.norm(radial) < 1e-6:
        return []
    radial /= np.linalg.norm(radial)
    out: list[tuple[int, float, float, Pose]] = []
    for order, angle in enumerate(angles_deg):
        a = math.radians(float(angle))
        if not (math.isfinite(a) and a > 0):
            continue
        for rpy in ((0.0, a, 0.0), (0.0, -a, 0.0), (a, 0.0, 0.0), (-a, 0.0, 0.0)):
            turned = grasp @ Pose.from_xyz_rpy((0.0, 0.0, 0.0), rpy)
            lean = float(turned.rotation()[:2, 2] @ radial)  # > 0: the approach points away from the base
            if lean >= 0.25 * math.sin(a):  # at least a quarter of the tilt away from the base
                out.append((order, -lean, float(angle), turned))
    out.sort(key=lambda item: (item[0], item[1]))
    return [(angle, pose) for _, _, angle, pose in out]


def plan_reachable_pregrasp(kin: RobotKinematics, q_now: np.ndarray, grasp: Pose,
                            config: PickConfig) -> tuple[Pose, StagePlan, float]:
    """`plan_to_pregrasp` of ``grasp``; where that fails with no IK, or the straight approach from the pre-grasp
    cannot be planned, the first of `reach_tilts` (``config.reach_tilts_deg``) for which both can. Returns (the grasp
    to execute, its pre-grasp plan, the tilt in degrees, 0 for the grasp as given); with no tilt that works, the
    grasp as given and its plan (which then fails as it would have)."""
    plan = plan_to_pregrasp(kin, q_now, grasp, config)
    if not (plan.ok or plan.reason == REASON_NO_IK):
        return grasp, plan, 0.0
    tilts = reach_tilts(grasp, config.reach_tilts_deg)
    # the approach is checked only when a tilt could replace the grasp (the arm plans it again from where it stops)
    if not tilts or (plan.ok and plan_approach(kin, plan.path.positions[-1], grasp, config).ok):
        return grasp, plan, 0.0
    for angle, tilted in tilts:
        tilted_plan = plan_to_pregrasp(kin, q_now, tilted, config)
        if tilted_plan.ok and plan_approach(kin, tilted_plan.path.positions[-1], tilted, config).ok:
            return tilted, tilted_plan, angle
    return grasp, plan, 0.0


def plan_approach(kin: RobotKinematics, q_now: np.ndarray, grasp: Pose, config: PickConfig) -> StagePlan:
    return plan_line("approach", kin, q_now, offset_along_approach(grasp, config.approach_overshoot_m),
                     config.approach_speed_mps)


MAX_LIFT_JOINT_CHANGE = 1.0  # rad: a joint-space lift that turns a joint further than this is refused (a swing)


SHORT_LIFT_FRACTION = 0.5  # of lift_height_m: the lift where the whole height is past the arm's reach


def plan_lift(kin: RobotKinematics, q_now: np.ndarray, config: PickConfig) -> StagePlan:
    """Straight up by ``lift_height_m``; where the straight line cannot be followed (near the base a sample runs into
    a joint limit), the same lift as a joint move to the pose above, as slow as the line would be, unless it turns a
    joint by more than `MAX_LIFT_JOINT_CHANGE`; where neither can (at the edge of the reach, the arm stretched out),
    both again up to `SHORT_LIFT_FRACTION` of the height, clear of the pile, from where the carry goes on. The full
    height's failure when nothing works."""
    start = kin.fk(q_now)
    first: StagePlan | None = None
    for height in (config.lift_height_m, SHORT_LIFT_FRACTION * config.lift_height_m):
        above = lifted(start, height)
        line = plan_line("lift", kin, q_now, above, config.lift_speed_mps)
        if line.ok:
            return line
        first = first or line
        result = kin.ik(above, q_now)
        if result.success and float(np.max(np.abs(result.q - q_now))) <= MAX_LIFT_JOINT_CHANGE:
            slowest = line_duration(height, config.lift_speed_mps)
            return StagePlan("lift", joint_move(q_now, result.q, kin.velocity_limits, min_duration=slowest))
    assert first is not None
    return first


def plan_to_bin(kin: RobotKinematics, q_now: np.ndarray, config: PickConfig) -> StagePlan:
    yaw = math.atan2(config.bin_position_m[1], config.bin_position_m[0])
    return plan_joint_move("to_bin", kin, q_now, top_down_pose(config.bin_position_m, yaw))


def plan_home(kin: RobotKinematics, q_now: np.ndarray, q_home: np.ndarray) -> StagePlan:
    return StagePlan("home", joint_move(q_now, np.asarray(q_home, float), kin.velocity_limits))


def plan_camera_move(kin: RobotKinematics, q_now: np.ndarray, camera_target: Pose) -> StagePlan:
    """Joint move that puts the eye-in-hand camera's optical frame at ``camera_target`` (no symmetry to exploit)."""
    if kin.camera_frame is None:
        return StagePlan("move_camera", None, REASON_INVALID_GOAL, "the kinematics have no hand-eye camera frame")
    result = kin.ik(camera_target, q_now, frame=kin.camera_frame)
    if not result.success:
        return StagePlan("move_camera", None, REASON_NO_IK, f"camera pose has no IK solution ({result.message})")
    return StagePlan("move_camera", joint_move(q_now, result.q, kin.velocity_limits))


def release_object(open_jaws: Callable[[], bool], remedies: Sequence[Callable[[], object]]) -> int | None:
    """Let go of the object over the bin. ``open_jaws`` opens the jaws fully, waits until they stop and returns
    whether anything still touches a finger. While something does, the next of ``remedies`` is applied and the jaws
    opened again (the arm's, in order: move the open hand straight up, since a long object that reached the bin floor
    before the jaws opened stands there leaning on a finger; close the jaws, so that an object wedged between the open
    fingers moves; tilt the hand back and forth). Returns how many remedies it took (0: the first opening freed the
    hand), or None when something still touches the fingers after the last."""
    if not open_jaws():
        return 0
    for k, remedy in enumerate(remedies, start=1):
        remedy()
        if not open_jaws():
            return k
    return None


def plan_tilts(kin: RobotKinematics, q_now: np.ndarray, angle: float) -> list[StagePlan]:
    """Joint moves that tilt the hand about its TCP by +``angle`` and -``angle`` (rad) about the jaws' closing axis,
    then about the axis across it, and back to ``q_now`` after each: a shake that lets an object hanging on a finger
    slide off. Moves without an IK solution are left out."""
    here = kin.fk(q_now)
    plans: list[StagePlan] = []
    for axis in (np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):  # the grasp frame's closing axis, then x
        for sign in (1.0, -1.0):
            target = here @ Pose.from_xyz_rpy([0.0, 0.0, 0.0], sign * angle * axis)  # a turn about that one axis
            out = plan_joint_move("tilt", kin, q_now, target)
            if out.ok:
                plans.append(out)
                plans.append(StagePlan("tilt_back", joint_move(out.path.positions[-1], q_now, kin.velocity_limits)))
    return plans
