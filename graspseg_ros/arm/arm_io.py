"""What the pick sequence needs from a robot: the `ArmIO` protocol and the small types it speaks.

Implemented over ROS topics (``graspseg_nodes.arm_io``) and in-process over the pybullet sim
(``sim_bridge.inprocess.arm``). Stamps are the joint states' clock: simulation time in the sim, robot time on a robot.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Protocol

import numpy as np

from graspseg_ros.arm.trajectories import JointPath


@dataclass(frozen=True)
class GripperReading:
    """The jaws as last measured: opening and commanded opening (m), finger contact, still moving."""

    width: float
    target_width: float
    contact: bool
    moving: bool


@dataclass(frozen=True)
class ObjectBox:
    """A ground-truth object: world pose (position m, quaternion xyzw) and its bounding box in its own frame (m)."""

    position: np.ndarray
    quaternion_xyzw: np.ndarray
    local_aabb_min: np.ndarray
    local_aabb_max: np.ndarray


class ArmIO(Protocol):
    """The arm, its gripper and (optionally) the world's ground truth, as the pick sequence sees them.

    Methods raise `graspseg_ros.arm.failures.StageFailure` where the robot cannot answer (no recent joint state:
    ``timeout``; a stamp outside the joint history: ``invalid_goal``).
    """

    def joint_state(self) -> tuple[float, np.ndarray]:
        """The newest (stamp s, arm joint positions rad in the kinematics' joint order)."""

    def joint_positions_at(self, stamp: float) -> np.ndarray:
        """The arm joint positions at a past ``stamp`` (`graspseg_ros.arm.joint_history.JointHistory.q_at`)."""

    def send_path(self, path: JointPath) -> None:
        """Start following ``path`` now, replacing the motion in progress."""

    def command_gripper(self, width_m: float, effort_n: float) -> None:
        """Command the jaw opening with a force limit per finger."""

    def gripper_state(self) -> GripperReading | None:
        """The newest gripper reading, None before the first."""

    def first_contact_since(self, stamp: float) -> float | None:
        """The stamp of the first finger contact at or after ``stamp``, None if none
        (`graspseg_ros.arm.contact_log.ContactLog.first_since`)."""

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass (wall time on a robot; physics steps in-process)."""

    def objects(self) -> Mapping[int, ObjectBox]:
        """The world's objects by label (ground truth; empty where there is none, e.g. on a real robot)."""
