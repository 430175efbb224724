"""`graspseg_ros.arm.arm_io.ArmIO` over ROS topics: ``/joint_states``, ``/gripper/state`` and
``/sim/ground_truth/objects`` in, ``/arm/joint_trajectory`` and ``/gripper/command`` out; in a dry run neither
command topic gets a publisher and the plans go out on ``/arm/planned_trajectory`` (`RosArmIO.display_path`).

Waits are wall-clock sleeps while the callbacks (another executor thread) keep the joint history fresh. A stage
without a fresh joint state waits ``state_timeout_s`` of wall time for one (``first_state_timeout_s`` in a node that
has had none yet) and then fails with ``timeout`` instead of hanging.
"""
from __future__ import annotations

import time
from typing import Sequence

import numpy as np
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from graspseg_interfaces.msg import GripperCommand, GripperState, SimObjectArray
from graspseg_nodes.arm_messages import gripper_reading, object_boxes, trajectory_msg
from graspseg_nodes.conversions import time_seconds
from graspseg_ros import contract
from graspseg_ros.arm.arm_io import GripperReading, ObjectBox
from graspseg_ros.arm.contact_log import ContactLog
from graspseg_ros.arm.failures import REASON_TIMEOUT, StageFailure
from graspseg_ros.arm.joint_history import JointHistory
from graspseg_ros.arm.trajectories import JointPath


GRIPPER_QUEUE = 200  # gripper states kept for the callbacks: 4 s at 50 Hz
STATE_POLL_S = 0.02


class RosArmIO:
    """The arm's topics on ``node``; ``arm_joints`` in the kinematics' order."""

    def __init__(self, node: Node, arm_joints: Sequence[str], stamp_tolerance_s: float, state_timeout_s: float,
                 group: CallbackGroup, dry_run: bool = False, first_state_timeout_s: float = 20.0) -> None:
        self.arm_joints = list(arm_joints)
        self.history = JointHistory(stamp_tolerance_s)
        self.state_timeout_s = float(state_timeout_s)
        self.first_state_timeout_s = float(first_state_timeout_s)
        self._state_wall = 0.0
        self._gripper: GripperReading | None = None
        self.contacts = ContactLog()
        self._objects: SimObjectArray | None = None
        # a short joint queue keeps the newest state fresh when a sim runs ahead (older ones may drop: the history
        # interpolates); every gripper reading counts (the contact log), so its queue holds a burst
        node.create_subscription(JointState, contract.JOINT_STATES, self._on_joints, 20, callback_group=group)
        node.create_subscription(GripperState, contract.GRIPPER_STATE, self._on_gripper, GRIPPER_QUEUE,
                                 callback_group=group)
        node.create_subscription(SimObjectArray, contract.GT_OBJECTS, self._on_objects, 5, callback_group=group)
        # a dry run has no publisher on the command topics at all, so a controller cannot receive anything
        self.pub_trajectory = None if dry_run else node.create_publisher(JointTrajectory, contract.ARM_TRAJECTORY, 10)
        self.pub_gripper = None if dry_run else node.create_publisher(GripperCommand, contract.GRIPPER_COMMAND, 10)
        self.pub_planned = node.create_publisher(JointTrajectory, contract.ARM_PLANNED_TRAJECTORY, 10)

    def _on_joints(self, msg: JointState) -> None:
        index = {name: i for i, name in enumerate(msg.name)}
        if not all(j in index for j in self.arm_joints):
            return
        self.history.add(time_seconds(msg.header.stamp), np.array([msg.position[index[j]] for j in self.arm_joints]))
        self._state_wall = time.monotonic()

    def _on_gripper(self, msg: GripperState) -> None:
        self.contacts.add(time_seconds(msg.header.stamp), bool(msg.contact))
        self._gripper = gripper_reading(msg)

    def _on_objects(self, msg: SimObjectArray) -> None:
        self._objects = msg

    def joint_state(self) -> tuple[float, np.ndarray]:
        """The newest joint state, waited for where none is fresh: a node respawned mid-task is asked at once."""
        first = self.history.latest() is None
        wait_s = self.first_state_timeout_s if first else self.state_timeout_s
        deadline = time.monotonic() + wait_s
        while True:
            latest, now = self.history.latest(), time.monotonic()
            if latest is not None and now - self._state_wall <= self.state_timeout_s:
                return latest
            if now >= deadline:
                raise StageFailure(REASON_TIMEOUT, f"no /joint_states within {wait_s:.0f} s" if first
                                   else "no recent /joint_states")
            time.sleep(STATE_POLL_S)

    def joint_positions_at(self, stamp: float) -> np.ndarray:
        return self.history.q_at(stamp)

    def send_path(self, path: JointPath) -> None:
        if self.pub_trajectory is None:
            raise RuntimeError("dry run: no trajectory is sent")
        self.pub_trajectory.publish(trajectory_msg(self.arm_joints, path))

    def display_path(self, path: JointPath) -> None:
        """A dry run's plan, for display: published on /arm/planned_trajectory, never followed."""
        self.pub_planned.publish(trajectory_msg(self.arm_joints, path))

    def command_gripper(self, width_m: float, effort_n: float) -> None:
        if self.pub_gripper is None:
            raise RuntimeError("dry run: no gripper command is sent")
        self.pub_gripper.publish(GripperCommand(width=float(width_m), max_effort=float(effort_n)))

    def gripper_state(self) -> GripperReading | None:
        return self._gripper

    def first_contact_since(self, stamp: float) -> float | None:
        return self.contacts.first_since(stamp)

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def objects(self) -> dict[int, ObjectBox]:
        return object_boxes(self._objects)
