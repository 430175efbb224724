"""The pick sequence and the camera / home moves, over an `graspseg_ros.arm.arm_io.ArmIO`.

`Arm.execute_grasp`: open, pre-grasp, straight approach that stops on finger contact (contact well before the grasp
is a collision), close, lift, check the jaws, then carry to the bin and let go (with remedies while the object stays
on the fingers) or put it back where it was grasped (OS / OE from the ground truth), and go home. Every stage is
planned from the measured joint state (`graspseg_ros.arm.pick_planning`) and checked against it; waits run on the
joint states' stamps, so in-process (where waiting steps the physics) a pick is deterministic.

With ``ArmConfig.dry_run`` nothing is sent to the robot: every goal is planned from the measured joint state, each
stage from where the one before it ends, and the whole plan goes to ``display`` (the node publishes it on
``/arm/planned_trajectory``) instead of the controller; the results say "dry run" and ``success`` stays False.
"""
from __future__ import annotations

import logging
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, TypeVar

import numpy as np

from graspseg_ros import contract
from graspseg_ros.arm import failures
from graspseg_ros.arm.arm_io import ArmIO, GripperReading, ObjectBox
from graspseg_ros.arm.config import ArmConfig
from graspseg_ros.arm.failures import StageFailure
from graspseg_ros.arm.grasp_scores import box_grid_points, footprint_scores
from graspseg_ros.arm.kinematics import Pose, RobotKinematics
from graspseg_ros.arm.pick_planning import (PickConfig, StagePlan, check_grasp, lifted, plan_approach,
                                            plan_camera_move, plan_home, plan_lift, plan_line, plan_reachable_pregrasp,
                                            plan_tilts, plan_to_bin, release_object)
from graspseg_ros.arm.robot_models import build_robot_description
from graspseg_ros.arm.trajectories import JointPath, concatenate
from graspseg_ros.gripper import PANDA_HAND, GripperSpec

LOG = logging.getLogger(__name__)
POLL_S = 0.005  # between two looks at the joint and gripper states while waiting
DEFAULT_CAMERA_TOLERANCE_M = 0.005
JOINT_LAG_POLLS = 100  # polls to wait for joint states as new as a gripper reading
Feedback = Callable[[str], None]
Cancelled = Callable[[], bool]  # polled while the arm waits; True stops the motion (`Arm.execute_grasp`)
Display = Callable[[JointPath], None]  # takes a dry run's whole planned motion (the node publishes it)
DRY_RUN = "dry run"  # how a dry run's result messages begin
_Plan = TypeVar("_Plan")


@dataclass(frozen=True)
class StampedPose:
    """A pose as a goal gives it: position (m), quaternion xyzw (not yet checked), frame and stamp (s)."""

    position: np.ndarray
    quaternion_xyzw: np.ndarray
    frame_id: str
    stamp: float = 0.0


@dataclass
class PickResult:
    """The outcome of `Arm.execute_grasp`; ``failure_reason`` is one of `graspseg_ros.arm.failures.REASONS`."""

    success: bool = False
    failure_reason: str = failures.REASON_NONE
    message: str = ""
    os_score: float = -1.0  # -1: not measured
    oe_score: float = -1.0
    planning_time_s: float = 0.0
    execution_time_s: float = 0.0
    dry_run: bool = False  # nothing was sent to the robot (success stays False)
    planned: bool = False  # dry run: every stage was planned and the plan went to the display
    stages: tuple[str, ...] = ()  # dry run: the planned stages in order


@dataclass
class CameraMoveResult:
    """The outcome of `Arm.move_camera`: the camera pose reached (base frame ``reached_frame``) and its errors."""

    success: bool = False
    message: str = ""
    reached: Pose | None = None
    reached_frame: str = ""
    reached_stamp: float = 0.0
    position_error_m: float = 0.0
    orientation_error_rad: float = 0.0
    canceled: bool = False
    dry_run: bool = False  # nothing was sent to the robot (success stays False)
    planned: bool = False  # dry run: the move was planned and the plan went to the display


@dataclass(frozen=True)
class MoveResult:
    success: bool
    message: str


@dataclass(frozen=True)
class RobotModel:
    """The arm's kinematics, its home (observation) configuration and the URDF root link."""

    kin: RobotKinematics
    home: np.ndarray
    base_link: str


def load_robot(config: ArmConfig) -> RobotModel:
    """The robot of ``config``: a generated description (``robot``) or a real robot's URDF (``urdf_path``)."""
    hand_eye = Pose.from_xyz_rpy(config.hand_eye.xyz_m, config.hand_eye.rpy_rad)
    if config.urdf_path:
        joints = [j for j in config.arm_joints if j]
        if not joints or not config.flange_frame or len(config.home_rad) != len(joints):
            raise ValueError("with urdf_path, arm_joints, flange_frame and a home of the same length are needed")
        kin = RobotKinematics(config.urdf_path, joints, flange_frame=config.flange_frame, hand_eye=hand_eye)
        return RobotModel(kin, np.asarray(config.home_rad, float), kin.model.frames[1].name)
    desc = build_robot_description(config.robot)
    kin = RobotKinematics(desc.urdf_path, desc.arm_joints, tcp_frame=desc.tcp_link, flange_frame=desc.flange_link,
                          hand_eye=hand_eye)
    return RobotModel(kin, np.asarray(desc.home, float), desc.base_link)


@dataclass
class _Measurements:
    planning_time: float = 0.0
    started: float = field(default_factory=time.monotonic)

    def plan(self, planner: Callable[[], _Plan]) -> _Plan:
        t0 = time.perf_counter()
        try:
            return planner()
        finally:
            self.planning_time += time.perf_counter() - t0


def _no_feedback(state: str) -> None:
    pass


def _never() -> bool:
    return False


def _check_clock(stamp: float, start: float, stage: str) -> None:
    """A stage times itself on the joint states' clock; one that went backwards (a restarted sim or robot driver)
    would never end it, so the stage fails at once."""
    if stamp < start:
        raise StageFailure(failures.REASON_TIMEOUT, f"{stage}: the joint states' clock went back from {start:.3f} to "
                           f"{stamp:.3f} s (a restarted robot or sim); the motion was lost")


def lifted_object_scores(before: Mapping[int, ObjectBox], lifted_objects: Mapping[int, ObjectBox],
                         after: Mapping[int, ObjectBox]) -> tuple[float, float] | None:
    """OS/OE of the object that was lifted (the one whose height rose most, at least 5 cm), from ground-truth
    snapshots before the pick, after the lift and after the place-back; None when no object rose."""
    rises = {label: lifted_objects[label].position[2] - obj.position[2]
             for label, obj in before.items() if label in lifted_objects and label in after}
    if not rises or max(rises.values()) < 0.05:
        return None
    label = max(rises, key=rises.get)
    o = before[label]
    local = box_grid_points(np.asarray(o.local_aabb_min, float), np.asarray(o.local_aabb_max, float))
    pose_before = Pose(o.position, o.quaternion_xyzw)
    pose_after = Pose(after[label].position, after[label].quaternion_xyzw)
    return footprint_scores(pose_before.transform_points(local), pose_after.transform_points(local))


class Arm:
    """Picks, camera moves and going home with one robot through ``io``; one motion at a time (the caller makes
    sure). ``log`` takes ``info`` / ``warning`` / ``error`` lines (a `logging.Logger` or a ROS node's logger).
    With ``config.dry_run`` the arm never sends a path or a gripper command; ``display`` gets each plan instead."""

    def __init__(self, io: ArmIO, robot: RobotModel, config: ArmConfig = ArmConfig(),
                 pick: PickConfig = PickConfig(), gripper: GripperSpec = PANDA_HAND, log: Any = LOG,
                 display: Display | None = None) -> None:
        self.io, self.kin, self.home = io, robot.kin, robot.home
        self.config, self.pick, self.log = config, pick, log
        self.gripper, self.max_opening = gripper, gripper.max_opening_m
        self.release_tries = max(int(pick.release_tries), 1)
        self.base_frames = {config.base_frame or robot.base_link, robot.base_link, contract.WORLD_FRAME}
        self.camera_frame = config.camera_frame
        self.dry_run, self.display = bool(config.dry_run), display
        self._cancelled: Cancelled = _never

    # ------------------------------------------------------------------------------------------ frames
    def pose_in_base(self, pose: StampedPose) -> Pose:
        """A goal pose in the robot base frame; StageFailure(invalid_goal) for NaN or unknown frames."""
        position = np.asarray(pose.position, float)
        quaternion = np.asarray(pose.quaternion_xyzw, float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise StageFailure(failures.REASON_INVALID_GOAL, "pose has NaN or infinite values")
        if abs(np.linalg.norm(quaternion) - 1.0) > 1e-3:
            raise StageFailure(failures.REASON_INVALID_GOAL, f"orientation is not a unit quaternion (|q| = "
                               f"{np.linalg.norm(quaternion):.4f})")
        base_pose = Pose(position, quaternion / np.linalg.norm(quaternion))
        if pose.frame_id in self.base_frames:
            return base_pose
        if pose.frame_id == self.camera_frame:
            return self.kin.grasp_in_base(base_pose, self.io.joint_positions_at(pose.stamp))
        raise StageFailure(failures.REASON_INVALID_GOAL, f"unknown frame {pose.frame_id!r} (known: "
                           f"{sorted(self.base_frames)} and {self.camera_frame!r})")

    @property
    def reached_frame(self) -> str:
        """The base frame name poses are reported in."""
        return sorted(self.base_frames - {contract.WORLD_FRAME})[0]

    # ------------------------------------------------------------------------------------------ motion
    def hold(self) -> None:
        """Replace the motion in progress with 'stay where you are'."""
        self._refuse_in_dry_run("hold")
        _, q = self.io.joint_state()
        self.io.send_path(JointPath(np.array([0.0, 0.05]), np.stack([q, q]), np.zeros((2, q.size))))

    def run_path(self, plan: StagePlan, feedback: Feedback, stop_when: Callable[[], bool] | None = None) -> bool:
        """Execute a planned stage; True when it reached its end, False when ``stop_when`` fired first."""
        if not plan.ok:
            raise StageFailure(plan.reason, plan.message)
        self._refuse_in_dry_run(plan.name)
        feedback(plan.name)
        path = plan.path
        start, _ = self.io.joint_state()
        self.io.send_path(path)
        goal = path.positions[-1]
        deadline = float(path.times[-1]) + self.config.stage_timeout_s
        while True:
            stamp, q = self.io.joint_state()
            self._stop_if_cancelled(plan.name)
            _check_clock(stamp, start, plan.name)
            if stop_when is not None and stop_when():
                self.hold()
                return False
            if stamp - start >= float(path.times[-1]) and np.max(np.abs(q - goal)) < self.config.joint_tolerance_rad:
                return True
            if stamp - start > deadline:
                raise StageFailure(failures.REASON_TIMEOUT, f"{plan.name}: not reached within {deadline:.1f} s "
                                   f"(max joint error {np.max(np.abs(q - goal)):.3f} rad)")
            self.io.sleep(POLL_S)

    def _contact_shortfall(self, grasp: Pose, onset: float | None, reached: bool) -> float:
        """How far before the grasp pose (m, along the approach) the fingers first touched something, at stamp
        ``onset`` (None: no contact; 0 then unless the approach stopped short). Read at the first touch's stamp, so a
        contact seen late still counts where it began; where the joint history no longer holds that stamp, at the
        stop (a stopped approach) or 0."""
        def depth(q: np.ndarray) -> float:
            return float(np.dot(grasp.position - self.kin.fk(q).position, grasp.rotation()[:, 2]))

        if onset is not None:  # the joint states can lag the gripper's (another topic): let them reach the onset
            for _ in range(JOINT_LAG_POLLS):
                if self.io.joint_state()[0] >= onset:
                    break
                self.io.sleep(POLL_S)
        at_stop = 0.0 if reached else depth(self.io.joint_state()[1])
        if onset is None:
            return at_stop
        try:
            return max(at_stop, depth(self.io.joint_positions_at(onset)))
        except StageFailure:
            return at_stop

    @contextmanager
    def _cancellable(self, cancelled: Cancelled | None) -> Iterator[None]:
        self._cancelled = cancelled or _never
        try:
            self._stop_if_cancelled("start")
            yield
        finally:
            self._cancelled = _never

    def _stop_if_cancelled(self, stage: str) -> None:
        """On cancel: stop the arm where it is, stop jaws that are still moving (an object held stays held)."""
        if not self._cancelled():
            return
        if not self.dry_run:  # a dry run moves nothing: there is nothing to stop
            self.hold()
            state = self.io.gripper_state()
            if state is not None and state.moving:
                self.io.command_gripper(state.width, self.pick.grip_effort_n)
        raise StageFailure(failures.REASON_CANCELED, f"canceled during {stage}")

    def grip(self, width: float, effort: float) -> GripperReading:
        """Command the jaws and wait until they stop moving; returns the final gripper state."""
        self._refuse_in_dry_run("gripper")
        self.io.command_gripper(float(width), float(effort))
        start, _ = self.io.joint_state()
        self.io.sleep(0.05)
        settled_since = None
        while True:
            stamp, _ = self.io.joint_state()
            self._stop_if_cancelled("gripper")
            _check_clock(stamp, start, "gripper")
            state = self.io.gripper_state()
            if state is not None and abs(state.target_width - width) < 1e-6 and not state.moving:
                settled_since = stamp if settled_since is None else settled_since
                if stamp - settled_since > 0.2:
                    return state
            else:
                settled_since = None
            if stamp - start > self.config.gripper_timeout_s:
                if state is None:
                    raise StageFailure(failures.REASON_TIMEOUT, "no /gripper/state")
                return state
            self.io.sleep(POLL_S)

    # ------------------------------------------------------------------------------------------ pick
    def execute_grasp(self, grasp: StampedPose, width_m: float, place_back: bool = False,
                      feedback: Feedback = _no_feedback, cancelled: Cancelled | None = None) -> PickResult:
        """Pick the object at ``grasp`` (grasp frame: +z approach, +y closing axis) with the jaws ``width_m`` apart
        into the bin, or put it back (``place_back``). Never raises: failures are in the result; ``cancelled``
        returning True ends it with reason ``canceled`` (the arm stopped within one poll). In a dry run
        (`_dry_run_pick`) the plan goes to the display and nothing moves."""
        result = PickResult(dry_run=self.dry_run)
        measure = _Measurements()

        def stage(state: str) -> None:
            self.log.info(f"pick: {state}")
            feedback(state)

        try:
            with self._cancellable(cancelled):
                pick = self._dry_run_pick if self.dry_run else self._pick
                pick(self.pose_in_base(grasp), float(width_m), place_back, measure, stage, result)
            result.success = not self.dry_run
        except StageFailure as exc:
            result.success, result.failure_reason, result.message = False, exc.reason, self._said(str(exc))
            self.log.warning(f"pick failed ({exc.reason}): {result.message}")
        except Exception as exc:  # never leave the caller hanging on a bug
            result.success, result.failure_reason = False, failures.REASON_TIMEOUT
            result.message = f"internal error: {exc}"
            self.log.error(f"pick crashed: {type(exc).__name__}: {exc}")
        finally:
            result.planning_time_s = float(measure.planning_time)
            result.execution_time_s = 0.0 if self.dry_run else float(time.monotonic() - measure.started)
        return result

    def check_pick(self, grasp: StampedPose, width_m: float, place_back: bool = False) -> PickResult:
        """Whether `execute_grasp` could plan ``grasp``: every stage planned as `plan_pick` plans it, nothing sent to
        the robot. ``success`` True with ``planned`` and the stages when it could; else the failure reason and
        message `execute_grasp` would have refused it with. Never raises."""
        result = PickResult(dry_run=self.dry_run)
        measure = _Measurements()
        try:
            plans = self.plan_pick(self.pose_in_base(grasp), float(width_m), place_back, measure)
            result.success, result.planned, result.stages = True, True, tuple(p.name for p in plans)
            result.message = f"plannable: {', '.join(result.stages)}"
        except StageFailure as exc:
            result.failure_reason, result.message = exc.reason, str(exc)
        except Exception as exc:  # a bug must not pass for a plan
            result.failure_reason, result.message = failures.REASON_TIMEOUT, f"internal error: {exc}"
            self.log.error(f"pick check crashed: {type(exc).__name__}: {exc}")
        result.planning_time_s = float(measure.planning_time)
        return result

    def _check_pick_goal(self, grasp: Pose, width: float) -> None:
        """The checks before any planning (`pick_planning.check_grasp`, the width); StageFailure when refused."""
        reason = check_grasp(grasp, self.pick)
        if reason is not None:
            raise StageFailure(failures.REASON_UNREACHABLE if "workspace" in reason else failures.REASON_INVALID_GOAL,
                               reason)
        if not math.isfinite(width) or width < 0:
            raise StageFailure(failures.REASON_INVALID_GOAL, f"grasp width {width} is not a finite width >= 0")

    def _pick(self, grasp: Pose, width: float, place_back: bool, measure: _Measurements, feedback: Feedback,
              result: PickResult) -> None:
        cfg = self.pick
        self._check_pick_goal(grasp, width)
        _, q = self.io.joint_state()
        # past the reach as given (no IK, or no straight approach): leaning back (pick_planning.reach_tilts)
        grasp, pregrasp, tilt = measure.plan(lambda: plan_reachable_pregrasp(self.kin, q, grasp, cfg))
        if tilt > 0:
            self.log.info(f"grasp out of reach as given: tilting the hand {tilt:.0f} deg back")
        if not pregrasp.ok:  # refused before anything moved
            raise StageFailure(pregrasp.reason, pregrasp.message)
        before = self.io.objects()
        feedback("open")
        self.grip(self.gripper.opening_for(width), cfg.grip_effort_n)
        self.run_path(pregrasp, feedback)

        approach_start, q = self.io.joint_state()
        approach = measure.plan(lambda: plan_approach(self.kin, q, grasp, cfg))

        def touched() -> bool:
            state = self.io.gripper_state()
            return bool(state is not None and state.contact)

        try:
            reached = self.run_path(approach, feedback, stop_when=touched)
        except StageFailure as exc:  # held up short of the grasp: by what the fingers ran into, if they touched
            if exc.reason != failures.REASON_TIMEOUT or self.io.first_contact_since(approach_start) is None:
                raise
            reached = False
        onset = self.io.first_contact_since(approach_start)
        shortfall = self._contact_shortfall(grasp, onset, reached)
        if not reached or onset is not None:
            self.log.info(f"approach: {'stopped' if not reached else 'reached the grasp'}, first contact "
                          f"{shortfall * 100:.1f} cm before the grasp pose")
        if shortfall > cfg.early_contact_distance_m:
            self._retreat(measure, feedback)
            raise StageFailure(failures.REASON_COLLISION, f"contact {shortfall * 100:.1f} cm before the grasp pose")

        feedback("close")
        closed = self.grip(0.0, cfg.grip_effort_n)
        grasped_at = self.kin.fk(self.io.joint_state()[1])  # where the object sits in the hand: place-back returns here
        if closed.width < cfg.empty_width_m:
            self._retreat(measure, feedback)
            raise StageFailure(failures.REASON_EMPTY_GRASP,
                               f"jaws closed to {closed.width * 1000:.1f} mm: nothing grasped")
        _, q = self.io.joint_state()
        lift = measure.plan(lambda: plan_lift(self.kin, q, cfg))
        if not lift.ok:  # let go where it lies: jaws left closed pin the hand to the table, and every move after
            self._retreat(measure, feedback)
            raise StageFailure(lift.reason, f"{lift.message}; the jaws opened again")
        self.run_path(lift, feedback)
        held = self.grip(0.0, cfg.grip_effort_n)
        if held.width < cfg.empty_width_m:
            self._go_home_path(measure, feedback)
            raise StageFailure(failures.REASON_EMPTY_GRASP, "object lost during the lift")
        lifted_objects = self.io.objects()

        if place_back:
            self._place_back(grasped_at, measure, feedback)
            scores = lifted_object_scores(before, lifted_objects, self.io.objects())
            if scores is not None:
                result.os_score, result.oe_score = scores
        else:
            self._to_bin(measure, feedback)
        self._go_home_path(measure, feedback)
        result.message = "object placed back" if place_back else "object dropped in the bin"

    # ------------------------------------------------------------------------------------------ dry run
    def plan_pick(self, grasp: Pose, width: float, place_back: bool = False,
                  measure: _Measurements | None = None) -> list[StagePlan]:
        """The stages `execute_grasp` runs for ``grasp`` (base frame), planned as it plans them (the same checks,
        the same reach tilts) from the measured joint state, each stage from where the one before it ends: pregrasp,
        approach, lift, then to_bin or place_back and retreat, and home. What only the robot can tell is assumed: the
        approach runs its whole length (no early finger contact), the jaws hold the object, and no release remedy
        is needed over the bin. StageFailure (nothing planned past it) where `execute_grasp` would fail to plan."""
        cfg, measure = self.pick, measure or _Measurements()
        self._check_pick_goal(grasp, width)
        _, q = self.io.joint_state()
        grasp, pregrasp, tilt = measure.plan(lambda: plan_reachable_pregrasp(self.kin, q, grasp, cfg))
        if tilt > 0:
            self.log.info(f"grasp out of reach as given: tilting the hand {tilt:.0f} deg back")
        if not pregrasp.ok:
            raise StageFailure(pregrasp.reason, pregrasp.message)
        plans = [pregrasp]

        def then(planner: Callable[[np.ndarray], StagePlan], optional: bool = False) -> np.ndarray:
            plan = measure.plan(lambda: planner(plans[-1].path.end))
            if plan.ok:
                plans.append(plan)
            elif not optional:
                raise StageFailure(plan.reason, plan.message)
            return plans[-1].path.end

        q_grasp = then(lambda q: plan_approach(self.kin, q, grasp, cfg))
        then(lambda q: plan_lift(self.kin, q, cfg))
        if place_back:
            down = lifted(self.kin.fk(q_grasp), 0.002)
            then(lambda q: plan_line("place_back", self.kin, q, down, cfg.lift_speed_mps))
            then(lambda q: StagePlan("retreat", plan_lift(self.kin, q, cfg).path), optional=True)  # best effort
        else:
            then(lambda q: plan_to_bin(self.kin, q, cfg))
        then(lambda q: plan_home(self.kin, q, self.home))
        return plans

    def _dry_run_pick(self, grasp: Pose, width: float, place_back: bool, measure: _Measurements,
                      feedback: Feedback, result: PickResult) -> None:
        feedback("plan")
        plans = self.plan_pick(grasp, width, place_back, measure)
        duration = self._show(plans)
        result.planned, result.stages = True, tuple(p.name for p in plans)
        result.message = (f"{DRY_RUN}: planned {', '.join(result.stages)} ({duration:.1f} s of motion) and published "
                          f"it on {contract.ARM_PLANNED_TRAJECTORY}; nothing was sent to the arm or the gripper")
        feedback("dry_run")

    def _show(self, plans: list[StagePlan]) -> float:
        """A dry run's plans, played one after the other, to the display; returns their duration (s)."""
        path = concatenate([p.path for p in plans])
        if self.display is not None:
            self.display(path)
        self.log.info(f"{DRY_RUN}: {' -> '.join(p.name for p in plans)}, {path.duration:.2f} s, not sent")
        return path.duration

    def _refuse_in_dry_run(self, what: str) -> None:
        """The guard of every command to the robot: a dry run sends none (a bug if one gets here)."""
        if self.dry_run:
            raise RuntimeError(f"{DRY_RUN}: {what} would have been sent to the robot")

    def _said(self, message: str) -> str:
        """``message``, marked as a dry run's where it is one."""
        return f"{DRY_RUN}: {message}" if self.dry_run else message

    def _to_bin(self, measure: _Measurements, feedback: Feedback) -> None:
        """Carry the object to the bin and let go of it (`pick_planning.release_object` with the remedies)."""
        cfg = self.pick
        _, q = self.io.joint_state()
        self.run_path(measure.plan(lambda: plan_to_bin(self.kin, q, cfg)), feedback)
        if self.grip(0.0, cfg.grip_effort_n).width < cfg.empty_width_m:
            self._go_home_path(measure, feedback)
            raise StageFailure(failures.REASON_SLIP, "object slipped out while carrying it to the bin")
        feedback("release")
        cycles = max(self.release_tries - 2, 0)
        remedies: list[Callable[[], object]] = [lambda: self._lift_away(measure, feedback)]
        remedies += [lambda: self.grip(0.0, cfg.grip_effort_n)] * cycles
        remedies.append(lambda: self._tilt_shake(measure, feedback))
        names = ["moving up"] + ["closing and opening the jaws again"] * cycles + ["tilting the hand"]
        used = release_object(lambda: self.grip(self.max_opening, cfg.grip_effort_n).contact, remedies)
        if used is None:
            # the way home shakes the hand too: only an object still on the fingers there is stuck
            self._go_home_path(measure, feedback)
            if self.grip(self.max_opening, cfg.grip_effort_n).contact:
                raise StageFailure(failures.REASON_STUCK_IN_HAND, "the object still touches the fingers after moving "
                                   "up, closing and opening the jaws again, tilting the hand and going home")
            self.log.warning("the object stayed on the open fingers over the bin and let go on the way home")
        elif used:
            self.log.warning(f"the object stayed on the open fingers over the bin; it let go after "
                             f"{names[used - 1]}")

    def _place_back(self, grasped_at: Pose, measure: _Measurements, feedback: Feedback) -> None:
        """Lower the object to 2 mm above where it was grasped and let go."""
        _, q = self.io.joint_state()
        down = measure.plan(lambda: plan_line("place_back", self.kin, q, lifted(grasped_at, 0.002),
                                              self.pick.lift_speed_mps))
        self.run_path(down, feedback)
        feedback("release")
        self.grip(self.max_opening, self.pick.grip_effort_n)
        self._retreat(measure, feedback)

    def _tilt_shake(self, measure: _Measurements, feedback: Feedback) -> None:
        """Tilt the hand by 45 degrees either way about two axes and back (best effort; `plan_tilts`)."""
        _, q = self.io.joint_state()
        for plan in measure.plan(lambda: plan_tilts(self.kin, q, math.radians(45.0))):
            self.run_path(plan, feedback)

    def _lift_away(self, measure: _Measurements, feedback: Feedback) -> None:
        """Move the open hand away from the bin, straight up (a release remedy)."""
        self.log.warning("something still touches the open fingers over the bin: moving up")
        self._move_up(measure, feedback, "lift_away")

    def _retreat(self, measure: _Measurements, feedback: Feedback) -> None:
        """Open the jaws and move straight up by the lift height (best effort)."""
        self.grip(self.max_opening, self.pick.grip_effort_n)
        self._move_up(measure, feedback, "retreat")

    def _move_up(self, measure: _Measurements, feedback: Feedback, stage: str) -> None:
        """Straight up by the lift height, as stage ``stage`` (best effort: nothing when no path is found)."""
        _, q = self.io.joint_state()
        lift = measure.plan(lambda: plan_lift(self.kin, q, self.pick))
        if lift.ok:
            self.run_path(StagePlan(stage, lift.path), feedback)

    def _go_home_path(self, measure: _Measurements, feedback: Feedback) -> None:
        _, q = self.io.joint_state()
        self.run_path(measure.plan(lambda: plan_home(self.kin, q, self.home)), feedback)

    # ------------------------------------------------------------------------------------------ camera + home
    def move_camera(self, target: StampedPose, position_tolerance_m: float = 0.0,
                    feedback: Feedback = _no_feedback, cancelled: Cancelled | None = None) -> CameraMoveResult:
        """Put the eye-in-hand camera's optical frame at ``target``; success when within the tolerance (0: 5 mm;
        a negative or non-finite one is refused before anything moves). Only stage failures are caught."""
        result = CameraMoveResult()
        try:
            if not (math.isfinite(position_tolerance_m) and position_tolerance_m >= 0):
                raise StageFailure(failures.REASON_INVALID_GOAL, f"position tolerance {position_tolerance_m} is not "
                                   "a finite distance >= 0")
            goal = self.pose_in_base(target)
            _, q = self.io.joint_state()
            with self._cancellable(cancelled):
                plan = plan_camera_move(self.kin, q, goal)
                if self.dry_run:
                    return self._dry_run_camera_move(plan, result)
                self.run_path(plan, feedback)
            _, q = self.io.joint_state()
            reached = self.kin.camera_pose(q)
            result.position_error_m, result.orientation_error_rad = (float(e) for e in reached.distance(goal))
            result.success = result.position_error_m <= (position_tolerance_m or DEFAULT_CAMERA_TOLERANCE_M)
            result.message = f"camera {result.position_error_m * 1000:.1f} mm from the target"
            result.reached, result.reached_frame = reached, self.reached_frame
            result.reached_stamp = self.io.joint_state()[0]
        except StageFailure as exc:
            result.success, result.message = False, self._said(f"{exc.reason}: {exc}")
            result.canceled = exc.reason == failures.REASON_CANCELED
            result.dry_run = self.dry_run
            self.log.warning(f"camera move failed: {result.message}")
        return result

    def _dry_run_camera_move(self, plan: StagePlan, result: CameraMoveResult) -> CameraMoveResult:
        if not plan.ok:
            raise StageFailure(plan.reason, plan.message)
        duration = self._show([plan])
        result.dry_run = result.planned = True
        result.message = (f"{DRY_RUN}: camera move planned ({duration:.1f} s) and published on "
                          f"{contract.ARM_PLANNED_TRAJECTORY}; nothing was sent to the arm")
        return result

    def go_home(self, feedback: Feedback = _no_feedback) -> MoveResult:
        """Back to the observation pose (a dry run: planned and shown, not sent; success False)."""
        try:
            if self.dry_run:
                _, q = self.io.joint_state()
                duration = self._show([plan_home(self.kin, q, self.home)])
                return MoveResult(False, f"{DRY_RUN}: the way home planned ({duration:.1f} s) and published on "
                                         f"{contract.ARM_PLANNED_TRAJECTORY}; nothing was sent to the arm")
            self._go_home_path(_Measurements(), feedback)
            return MoveResult(True, "home")
        except StageFailure as exc:
            return MoveResult(False, self._said(f"{exc.reason}: {exc}"))
