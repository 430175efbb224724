"""ROS 2 node ``arm_execution``: pick-and-place and camera moves with Pinocchio IK.

Serves the ``ExecuteGrasp`` action (``/arm/execute_grasp``), the ``MoveCamera`` action (``/arm/move_camera``) and a
go-home service (``/arm/go_home``); drives the arm through ``/arm/joint_trajectory`` and the gripper through
``/gripper/command``, watching ``/joint_states`` and ``/gripper/state``. The geometry lives in
:mod:`graspseg_ros.arm.pick_planning` / :mod:`graspseg_ros.arm.kinematics`; this node sequences the stages, checks each
against the measured state and reports.

Time: waits are measured on the stamps of ``/joint_states`` (simulation time in the sim, wall time on a robot), with a
wall-clock watchdog when the joint states stop coming.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, TypeVar

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import GripperCommand, GripperState, SimObjectArray
from graspseg_nodes.runner import declare_parameters, run_node
from graspseg_nodes.conversions import header, pose_arrays, pose_stamped_msg, time_seconds
from graspseg_ros import contract
from graspseg_ros.arm.grasp_scores import footprint_scores
from graspseg_ros.arm.kinematics import Pose, RobotKinematics
from graspseg_ros.arm.pick_planning import (PickConfig, StagePlan, Workspace, check_grasp, lifted, plan_approach, plan_camera_move, plan_home, plan_lift, plan_line,
                                        plan_reachable_pregrasp, plan_tilts, plan_to_bin, release_object)
from graspseg_ros.arm.trajectories import JointPath

R = ExecuteGrasp.Result

PARAMETERS: dict[str, Any] = {
    "robot": "panda",  # panda | ur5: URDF, joints, TCP and home from the sim bridge's robot descriptions
    "urdf_path": "",  # a real robot's URDF instead (then arm_joints, flange_frame and home are needed too)
    "arm_joints": [""],
    "flange_frame": "",
    "home": [0.0],
    "hand_eye.xyz": [0.065, 0.0, 0.04],
    "hand_eye.rpy": [0.0, 0.0, math.pi / 2],
    "base_frame": "",  # '' = the URDF's root link; 'world' is accepted as the same frame (robot base at the origin)
    "camera_frame": contract.CAMERA_OPTICAL_FRAME,
    "stamp_tolerance": 30.0,  # s: grasps in the camera frame older than this (by joint-state time) are stale
    "joint_tolerance": 0.01,  # rad: a stage is reached when every joint is this close
    "stage_timeout": 15.0,  # s beyond a path's own duration
    "state_timeout": 3.0,  # s of wall time without /joint_states -> the stage fails
    "gripper_timeout": 3.0,  # s for the gripper to settle
    "pick.pregrasp_distance": 0.10,
    "pick.lift_height": 0.15,
    "pick.approach_speed": 0.08,
    "pick.lift_speed": 0.15,
    "pick.open_margin": 0.02,
    "pick.grip_effort": 40.0,
    "pick.empty_width": 0.004,
    "pick.max_opening": 0.08,
    "pick.early_contact_distance": 0.03,  # contact further than this before the grasp = collision on approach
    "pick.release_tries": 3,  # openings over the bin while something touches a finger: after moving up, after
    # closing the jaws again (release_tries - 2 times), after tilting the hand; then stuck_in_hand
    "pick.bin_position": [-0.06, 0.55, 0.25],
    "pick.reach_tilts": [15.0, 30.0],  # deg: a grasp the arm has no IK for is tried tilted by these, the hand
    # leaning back towards the base (pick_planning.reach_tilts); [0.0] = never
    "workspace.lower": [0.05, -0.7, -0.05],
    "workspace.upper": [1.0, 0.7, 0.6],
}


class StageFailure(Exception):
    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


_Plan = TypeVar("_Plan")


@dataclass
class Measurements:
    planning_time: float = 0.0
    started: float = field(default_factory=time.monotonic)

    def plan(self, planner: Callable[[], _Plan]) -> _Plan:
        t0 = time.perf_counter()
        try:
            return planner()
        finally:
            self.planning_time += time.perf_counter() - t0


def box_points(lower: np.ndarray, upper: np.ndarray, per_axis: int = 8) -> np.ndarray:
    """A grid of points filling an object's local bounding box (for its top-down footprint)."""
    axes = [np.linspace(lo, hi, per_axis) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


class ArmExecutionNode(Node):
    def __init__(self) -> None:
        super().__init__("arm_execution")
        v = declare_parameters(self, PARAMETERS)
        self.kin, self.home, base_link = self._load_robot(v)
        self.base_frames = {v["base_frame"] or base_link, base_link, contract.WORLD_FRAME}
        self.camera_frame = v["camera_frame"]
        self.joint_tolerance = float(v["joint_tolerance"])
        self.stage_timeout = float(v["stage_timeout"])
        self.state_timeout = float(v["state_timeout"])
        self.gripper_timeout = float(v["gripper_timeout"])
        self.stamp_tolerance = float(v["stamp_tolerance"])
        self.max_opening = float(v["pick.max_opening"])
        self.early_contact = float(v["pick.early_contact_distance"])
        self.release_tries = max(int(v["pick.release_tries"]), 1)
        self.pick = PickConfig(
            pregrasp_distance=v["pick.pregrasp_distance"], lift_height=v["pick.lift_height"],
            approach_speed=v["pick.approach_speed"], lift_speed=v["pick.lift_speed"],
            open_margin=v["pick.open_margin"], grip_effort=v["pick.grip_effort"], empty_width=v["pick.empty_width"],
            bin_position=tuple(v["pick.bin_position"]),
            reach_tilts_deg=tuple(float(a) for a in v["pick.reach_tilts"]),
            workspace=Workspace(tuple(v["workspace.lower"]), tuple(v["workspace.upper"])))

        self._lock = threading.Lock()  # one motion at a time
        self._state_lock = threading.Lock()
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._state_wall = 0.0
        self._gripper: GripperState | None = None
        self._objects: SimObjectArray | None = None

        group = ReentrantCallbackGroup()
        self.create_subscription(JointState, contract.JOINT_STATES, self._on_joints, 20, callback_group=group)
        self.create_subscription(GripperState, contract.GRIPPER_STATE, self._on_gripper, 10, callback_group=group)
        self.create_subscription(SimObjectArray, contract.GT_OBJECTS, self._on_objects, 5, callback_group=group)
        self.pub_trajectory = self.create_publisher(JointTrajectory, contract.ARM_TRAJECTORY, 10)
        self.pub_gripper = self.create_publisher(GripperCommand, contract.GRIPPER_COMMAND, 10)
        ActionServer(self, ExecuteGrasp, contract.EXECUTE_GRASP, self._execute_grasp, callback_group=group,
                     goal_callback=self._accept_if_idle, cancel_callback=lambda _: CancelResponse.ACCEPT)
        ActionServer(self, MoveCamera, contract.MOVE_CAMERA, self._move_camera, callback_group=group,
                     goal_callback=self._accept_if_idle, cancel_callback=lambda _: CancelResponse.ACCEPT)
        self.create_service(Trigger, contract.GO_HOME, self._go_home, callback_group=group)
        self.get_logger().info(f"arm_execution ready: {len(self.kin.arm_joints)} joints, base frames "
                               f"{sorted(self.base_frames)}")

    # ------------------------------------------------------------------------------------------ set-up
    def _load_robot(self, v: dict[str, Any]) -> tuple[RobotKinematics, np.ndarray, str]:
        hand_eye = Pose.from_xyz_rpy(v["hand_eye.xyz"], v["hand_eye.rpy"])
        if v["urdf_path"]:
            joints = [j for j in v["arm_joints"] if j]
            if not joints or not v["flange_frame"] or len(v["home"]) != len(joints):
                raise ValueError("with urdf_path, arm_joints, flange_frame and a home of the same length are needed")
            kin = RobotKinematics(v["urdf_path"], joints, flange_frame=v["flange_frame"], hand_eye=hand_eye)
            return kin, np.asarray(v["home"], float), kin.model.frames[1].name
        from sim_bridge.robots import build_robot_description

        desc = build_robot_description(v["robot"])
        kin = RobotKinematics(desc.urdf_path, desc.arm_joints, tcp_frame=desc.tcp_link, flange_frame=desc.flange_link,
                              hand_eye=hand_eye)
        return kin, np.asarray(desc.home, float), desc.base_link

    # ------------------------------------------------------------------------------------------ state
    def _on_joints(self, msg: JointState) -> None:
        index = {name: i for i, name in enumerate(msg.name)}
        if not all(j in index for j in self.kin.arm_joints):
            return
        q = np.array([msg.position[index[j]] for j in self.kin.arm_joints])
        stamp = time_seconds(msg.header.stamp)
        with self._state_lock:
            if self._history and stamp < self._history[-1][0]:
                self._history.clear()  # time went backwards (a restarted sim): forget the old history
            self._history.append((stamp, q))
            while self._history and self._history[0][0] < stamp - max(self.stamp_tolerance, 5.0) - 1.0:
                self._history.popleft()
            self._state_wall = time.monotonic()

    def _on_gripper(self, msg: GripperState) -> None:
        self._gripper = msg

    def _on_objects(self, msg: SimObjectArray) -> None:
        self._objects = msg

    def current(self) -> tuple[float, np.ndarray]:
        with self._state_lock:
            if not self._history or time.monotonic() - self._state_wall > self.state_timeout:
                raise StageFailure(R.REASON_TIMEOUT, "no recent /joint_states")
            return self._history[-1]

    def q_at(self, stamp: float) -> np.ndarray:
        """Joint positions at ``stamp`` (linear between the nearest samples); StageFailure when not known."""
        with self._state_lock:
            if not self._history:
                raise StageFailure(R.REASON_INVALID_GOAL, "no joint states received yet")
            stamps = np.array([s for s, _ in self._history])
            latest = stamps[-1]
        if stamp > latest + 0.5:
            raise StageFailure(R.REASON_INVALID_GOAL, f"grasp stamp {stamp:.3f} is in the future (now {latest:.3f})")
        if stamp < stamps[0] or latest - stamp > self.stamp_tolerance:
            raise StageFailure(R.REASON_INVALID_GOAL, f"grasp stamp {stamp:.3f} is stale (joint history "
                               f"{stamps[0]:.3f}..{latest:.3f}, tolerance {self.stamp_tolerance:g} s)")
        with self._state_lock:
            qs = np.array([q for _, q in self._history])
        i = int(np.clip(np.searchsorted(stamps, stamp), 1, len(stamps) - 1))
        span = stamps[i] - stamps[i - 1]
        w = 0.0 if span <= 0 else float(np.clip((stamp - stamps[i - 1]) / span, 0.0, 1.0))
        return (1 - w) * qs[i - 1] + w * qs[i]

    def pose_in_base(self, msg: PoseStamped) -> Pose:
        """A stamped pose in the robot base frame; StageFailure(invalid_goal) for NaN or unknown frames."""
        position, quaternion = pose_arrays(msg.pose)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise StageFailure(R.REASON_INVALID_GOAL, "pose has NaN or infinite values")
        if abs(np.linalg.norm(quaternion) - 1.0) > 1e-3:
            raise StageFailure(R.REASON_INVALID_GOAL, f"orientation is not a unit quaternion (|q| = "
                               f"{np.linalg.norm(quaternion):.4f})")
        pose = Pose(position, quaternion / np.linalg.norm(quaternion))
        frame = msg.header.frame_id
        if frame in self.base_frames:
            return pose
        if frame == self.camera_frame:
            return self.kin.grasp_in_base(pose, self.q_at(time_seconds(msg.header.stamp)))
        raise StageFailure(R.REASON_INVALID_GOAL, f"unknown frame {frame!r} (known: {sorted(self.base_frames)} and "
                           f"{self.camera_frame!r})")

    # ------------------------------------------------------------------------------------------ motion
    def _accept_if_idle(self, goal: Any) -> GoalResponse:
        if self._lock.locked():
            self.get_logger().warn("goal rejected: the arm is busy with another goal")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def send_path(self, path: JointPath) -> None:
        msg = JointTrajectory(joint_names=list(self.kin.arm_joints))
        for t, q, dq in zip(path.times, path.positions, path.velocities):
            point = JointTrajectoryPoint(positions=q.tolist(), velocities=dq.tolist())
            nanoseconds = int(round(max(float(t), 1e-3) * 1e9))
            point.time_from_start.sec, point.time_from_start.nanosec = divmod(nanoseconds, 1_000_000_000)
            msg.points.append(point)
        self.pub_trajectory.publish(msg)

    def hold(self) -> None:
        """Replace the motion in progress with 'stay where you are'."""
        _, q = self.current()
        self.send_path(JointPath(np.array([0.0, 0.05]), np.stack([q, q]), np.zeros((2, q.size))))

    def run_path(self, plan: StagePlan, feedback: Callable[[str], None],
                 stop_when: Callable[[], bool] | None = None) -> bool:
        """Execute a planned stage; True when it reached its end, False when ``stop_when`` fired first."""
        if not plan.ok:
            raise StageFailure(plan.reason, plan.message)
        feedback(plan.name)
        path = plan.path
        start, _ = self.current()
        self.send_path(path)
        goal = path.positions[-1]
        deadline = float(path.times[-1]) + self.stage_timeout
        while True:
            stamp, q = self.current()
            if stop_when is not None and stop_when():
                self.hold()
                return False
            if stamp - start >= float(path.times[-1]) and np.max(np.abs(q - goal)) < self.joint_tolerance:
                return True
            if stamp - start > deadline:
                raise StageFailure(R.REASON_TIMEOUT, f"{plan.name}: not reached within {deadline:.1f} s "
                                   f"(max joint error {np.max(np.abs(q - goal)):.3f} rad)")
            time.sleep(0.005)

    def gripper(self, width: float, effort: float) -> GripperState:
        """Command the jaws and wait until they stop moving; returns the final gripper state."""
        self.pub_gripper.publish(GripperCommand(width=float(width), max_effort=float(effort)))
        start, _ = self.current()
        time.sleep(0.05)
        settled_since = None
        while True:
            stamp, _ = self.current()
            state = self._gripper
            if state is not None and abs(state.target_width - width) < 1e-6 and not state.moving:
                settled_since = stamp if settled_since is None else settled_since
                if stamp - settled_since > 0.2:
                    return state
            else:
                settled_since = None
            if stamp - start > self.gripper_timeout:
                if state is None:
                    raise StageFailure(R.REASON_TIMEOUT, "no /gripper/state")
                return state
            time.sleep(0.005)

    # ------------------------------------------------------------------------------------------ pick
    def _execute_grasp(self, goal_handle: Any) -> ExecuteGrasp.Result:
        result = ExecuteGrasp.Result(os_score=-1.0, oe_score=-1.0)
        if not self._lock.acquire(blocking=False):
            goal_handle.abort()
            result.failure_reason, result.message = R.REASON_INVALID_GOAL, "arm busy"
            return result
        measure = Measurements()
        fb = ExecuteGrasp.Feedback()

        def feedback(state: str) -> None:
            fb.state, fb.elapsed = state, float(time.monotonic() - measure.started)
            goal_handle.publish_feedback(fb)
            self.get_logger().info(f"pick: {state}")

        try:
            grasp = goal_handle.request.grasp
            stamped = PoseStamped(header=grasp.header, pose=grasp.pose)
            self._pick(self.pose_in_base(stamped), float(grasp.width), goal_handle.request.place_back, measure,
                       feedback, result)
            result.success = True
            goal_handle.succeed()
        except StageFailure as exc:
            result.success, result.failure_reason, result.message = False, exc.reason, str(exc)
            self.get_logger().warn(f"pick failed ({exc.reason}): {exc}")
            goal_handle.abort()
        except Exception as exc:  # never leave the action hanging on a bug
            result.success, result.failure_reason, result.message = False, R.REASON_TIMEOUT, f"internal error: {exc}"
            self.get_logger().error(f"pick crashed: {type(exc).__name__}: {exc}")
            goal_handle.abort()
        finally:
            result.planning_time = float(measure.planning_time)
            result.execution_time = float(time.monotonic() - measure.started)
            self._lock.release()
        return result

    def _object_snapshot(self) -> dict[int, Any]:
        objects = self._objects
        return {} if objects is None else {o.label: o for o in objects.objects}

    def _pick(self, grasp: Pose, width: float, place_back: bool, measure: Measurements,
              feedback: Callable[[str], None], result: ExecuteGrasp.Result) -> None:
        reason = check_grasp(grasp, self.pick)
        if reason is not None:
            raise StageFailure(R.REASON_UNREACHABLE if "workspace" in reason else R.REASON_INVALID_GOAL, reason)
        if not math.isfinite(width) or width < 0:
            raise StageFailure(R.REASON_INVALID_GOAL, f"grasp width {width} is not a finite width >= 0")
        _, q = self.current()
        # past the reach as given (no IK, or no straight approach): leaning back (pick_planning.reach_tilts)
        grasp, pregrasp, tilt = measure.plan(lambda: plan_reachable_pregrasp(self.kin, q, grasp, self.pick))
        if tilt > 0:
            self.get_logger().info(f"grasp out of reach as given: tilting the hand {tilt:.0f} deg back")
        if not pregrasp.ok:  # refused before anything moved
            raise StageFailure(pregrasp.reason, pregrasp.message)
        before = self._object_snapshot()
        feedback("open")
        self.gripper(min(width + self.pick.open_margin, self.max_opening), self.pick.grip_effort)
        self.run_path(pregrasp, feedback)

        _, q = self.current()
        approach = measure.plan(lambda: plan_approach(self.kin, q, grasp, self.pick))
        touched = lambda: bool(self._gripper is not None and self._gripper.contact)
        reached = self.run_path(approach, feedback, stop_when=touched)
        _, q = self.current()
        tcp = self.kin.fk(q)
        shortfall = float(np.dot(grasp.position - tcp.position, grasp.rotation()[:, 2]))
        if not reached and shortfall > self.early_contact:
            self._retreat(measure, feedback)
            raise StageFailure(R.REASON_COLLISION, f"contact {shortfall * 100:.1f} cm before the grasp pose")

        feedback("close")
        closed = self.gripper(0.0, self.pick.grip_effort)
        grasped_at = self.kin.fk(self.current()[1])  # where the object sits in the hand: place-back returns here
        if closed.width < self.pick.empty_width:
            self._retreat(measure, feedback)
            raise StageFailure(R.REASON_EMPTY_GRASP, f"jaws closed to {closed.width * 1000:.1f} mm: nothing grasped")
        _, q = self.current()
        self.run_path(measure.plan(lambda: plan_lift(self.kin, q, self.pick)), feedback)
        held = self.gripper(0.0, self.pick.grip_effort)
        if held.width < self.pick.empty_width:
            self._go_home_path(measure, feedback)
            raise StageFailure(R.REASON_EMPTY_GRASP, "object lost during the lift")
        lifted_objects = self._object_snapshot()

        if place_back:
            self._place_back(grasped_at, measure, feedback)
            after = self._object_snapshot()
            scores = self._footprint_scores(before, lifted_objects, after)
            if scores is not None:
                result.os_score, result.oe_score = scores
        else:
            _, q = self.current()
            self.run_path(measure.plan(lambda: plan_to_bin(self.kin, q, self.pick)), feedback)
            if self.gripper(0.0, self.pick.grip_effort).width < self.pick.empty_width:
                self._go_home_path(measure, feedback)
                raise StageFailure(R.REASON_SLIP, "object slipped out while carrying it to the bin")
            feedback("release")
            opening = lambda: self.gripper(self.max_opening, self.pick.grip_effort).contact  # noqa: E731
            cycles = max(self.release_tries - 2, 0)
            remedies = [lambda: self._lift_away(measure, feedback)]
            remedies += [lambda: self.gripper(0.0, self.pick.grip_effort)] * cycles
            remedies.append(lambda: self._tilt_shake(measure, feedback))
            names = ["moving up"] + ["closing and opening the jaws again"] * cycles + ["tilting the hand"]
            used = release_object(opening, remedies)
            if used is None:
                # the way home shakes the hand too: only an object still on the fingers there is stuck
                self._go_home_path(measure, feedback)
                if self.gripper(self.max_opening, self.pick.grip_effort).contact:
                    raise StageFailure(R.REASON_STUCK_IN_HAND, "the object still touches the fingers after moving "
                                       "up, closing and opening the jaws again, tilting the hand and going home")
                self.get_logger().warn("the object stayed on the open fingers over the bin and let go on the way home")
            elif used:
                self.get_logger().warn(f"the object stayed on the open fingers over the bin; it let go after "
                                       f"{names[used - 1]}")
        self._go_home_path(measure, feedback)
        result.message = "object placed back" if place_back else "object dropped in the bin"

    def _place_back(self, grasped_at: Pose, measure: Measurements, feedback: Callable[[str], None]) -> None:
        """Lower the object to 2 mm above where it was grasped and let go."""
        _, q = self.current()
        down = measure.plan(lambda: plan_line("place_back", self.kin, q, lifted(grasped_at, 0.002),
                                              self.pick.lift_speed))
        self.run_path(down, feedback)
        feedback("release")
        self.gripper(self.max_opening, self.pick.grip_effort)
        self._retreat(measure, feedback)

    def _tilt_shake(self, measure: Measurements, feedback: Callable[[str], None]) -> None:
        """Tilt the hand by 45 degrees either way about two axes and back (best effort; `plan_tilts`)."""
        _, q = self.current()
        for plan in measure.plan(lambda: plan_tilts(self.kin, q, math.radians(45.0))):
            self.run_path(plan, feedback)

    def _lift_away(self, measure: Measurements, feedback: Callable[[str], None]) -> None:
        """Move the open hand away from the bin, straight up (a release remedy)."""
        self.get_logger().warn("something still touches the open fingers over the bin: moving up")
        self._move_up(measure, feedback, "lift_away")

    def _retreat(self, measure: Measurements, feedback: Callable[[str], None]) -> None:
        """Open the jaws and move straight up by the lift height (best effort)."""
        self.gripper(self.max_opening, self.pick.grip_effort)
        self._move_up(measure, feedback, "retreat")

    def _move_up(self, measure: Measurements, feedback: Callable[[str], None], stage: str) -> None:
        """Straight up by the lift height, as stage ``stage`` (best effort: nothing when no path is found)."""
        _, q = self.current()
        lift = measure.plan(lambda: plan_lift(self.kin, q, self.pick))
        if lift.ok:
            self.run_path(StagePlan(stage, lift.path), feedback)

    def _go_home_path(self, measure: Measurements, feedback: Callable[[str], None]) -> None:
        _, q = self.current()
        self.run_path(measure.plan(lambda: plan_home(self.kin, q, self.home)), feedback)

    @staticmethod
    def _footprint_scores(before: dict[int, Any], lifted: dict[int, Any],
                          after: dict[int, Any]) -> tuple[float, float] | None:
        """OS/OE of the object that was lifted (the one whose height rose most), from the sim's ground truth."""
        rises = {label: lifted[label].pose.position.z - obj.pose.position.z
                 for label, obj in before.items() if label in lifted and label in after}
        if not rises or max(rises.values()) < 0.05:
            return None
        label = max(rises, key=rises.get)
        o = before[label]
        local = box_points(np.array([o.local_aabb_min.x, o.local_aabb_min.y, o.local_aabb_min.z]),
                           np.array([o.local_aabb_max.x, o.local_aabb_max.y, o.local_aabb_max.z]))
        pose_before = Pose(*pose_arrays(o.pose))
        pose_after = Pose(*pose_arrays(after[label].pose))
        return footprint_scores(pose_before.transform_points(local), pose_after.transform_points(local))

    # ------------------------------------------------------------------------------------------ camera + home
    def _move_camera(self, goal_handle: Any) -> MoveCamera.Result:
        result = MoveCamera.Result()
        if not self._lock.acquire(blocking=False):
            goal_handle.abort()
            result.message = "arm busy"
            return result
        fb = MoveCamera.Feedback()

        def feedback(state: str) -> None:
            fb.state = state
            goal_handle.publish_feedback(fb)

        try:
            target = self.pose_in_base(goal_handle.request.target)
            _, q = self.current()
            plan = plan_camera_move(self.kin, q, target)
            self.run_path(plan, feedback)
            _, q = self.current()
            reached = self.kin.camera_pose(q)
            result.position_error, result.orientation_error = (float(e) for e in reached.distance(target))
            tolerance = goal_handle.request.position_tolerance or 0.005
            result.success = result.position_error <= tolerance
            result.message = f"camera {result.position_error * 1000:.1f} mm from the target"
            result.reached = pose_stamped_msg(reached.position, reached.quaternion,
                                              header(sorted(self.base_frames - {contract.WORLD_FRAME})[0],
                                                     self.current()[0]))
            (goal_handle.succeed if result.success else goal_handle.abort)()
        except StageFailure as exc:
            result.success, result.message = False, f"{exc.reason}: {exc}"
            goal_handle.abort()
        finally:
            self._lock.release()
        return result

    def _go_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._lock.acquire(blocking=False):
            response.success, response.message = False, "arm busy"
            return response
        try:
            self._go_home_path(Measurements(), lambda state: None)
            response.success, response.message = True, "home"
        except StageFailure as exc:
            response.success, response.message = False, f"{exc.reason}: {exc}"
        finally:
            self._lock.release()
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(ArmExecutionNode, "arm_execution", argv, threads=4)


if __name__ == "__main__":
    sys.exit(main())
