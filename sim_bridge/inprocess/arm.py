"""`graspseg_ros.arm.arm_io.ArmIO` over a pybullet `Simulation`, where waiting steps the physics.

    sim = Simulation(SimConfig(...))
    arm = in_process_arm(sim)    # the arm_execution node's defaults, the sim's robot and mount
    result = arm.execute_grasp(StampedPose(position, quaternion_xyzw, "world"), width_m=0.04)
    arm.move_camera(StampedPose(camera_position, camera_quaternion, "world")); arm.go_home()

Everything runs on the caller's thread (pybullet is not thread-safe); the sim advances only inside the arm's waits,
so a pick is deterministic. Stamps are `Simulation.time` in whole nanoseconds, as over ROS. The joint history
(camera-frame grasps) holds the states the arm saw: step the sim with ``arm.io.sleep`` rather than `Simulation.step`
between a capture and its grasp, or call ``arm.io.record()`` after stepping it.
"""
from __future__ import annotations

import logging
import math
from typing import Any, Mapping

import numpy as np

from graspseg_ros.arm.arm_io import GripperReading, ObjectBox
from graspseg_ros.arm.config import ArmConfig, HandEye
from graspseg_ros.arm.contact_log import ContactLog
from graspseg_ros.arm.joint_history import JointHistory
from graspseg_ros.arm.pick import Arm, load_robot
from graspseg_ros.arm.pick_planning import PickConfig
from graspseg_ros.arm.trajectories import JointPath
from graspseg_ros.gripper import PANDA_HAND, GripperSpec
from sim_bridge.simulation import PHYSICS_RATE_HZ, Simulation
from sim_bridge.trajectory import JointTrajectorySpec, TrajectoryPoint

LOG = logging.getLogger(__name__)


def nanosecond_time(t: float) -> float:
    """``t`` (s) in whole nanoseconds, as a ROS message carries it: in-process stamps and path times are what the
    arm node and the sim node see over ROS, so a pick takes the same steps either way."""
    seconds, nanoseconds = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
    return seconds + nanoseconds * 1e-9


class InProcessArmIO:
    """The arm of ``sim`` as an `ArmIO`: joint states, trajectories and gripper commands straight to the sim."""

    def __init__(self, sim: Simulation, arm_joints: tuple[str, ...] | None = None,
                 stamp_tolerance_s: float = ArmConfig.stamp_tolerance_s, log: Any = LOG) -> None:
        self.sim = sim
        self.arm_joints = tuple(arm_joints) if arm_joints is not None else tuple(sim.description.arm_joints)
        self.history = JointHistory(stamp_tolerance_s)
        self.contacts = ContactLog()
        self.log = log

    def record(self) -> tuple[float, np.ndarray]:
        """Add the arm's current joint positions to the history; returns (stamp, q)."""
        names, positions, _, _ = self.sim.joint_state()
        index = {name: i for i, name in enumerate(names)}
        sample = (nanosecond_time(self.sim.time), np.array([positions[index[j]] for j in self.arm_joints]))
        self.history.add(*sample)
        self.contacts.add(sample[0], self.sim.gripper_status().contact)
        return sample

    def joint_state(self) -> tuple[float, np.ndarray]:
        return self.record()

    def joint_positions_at(self, stamp: float) -> np.ndarray:
        self.record()
        return self.history.q_at(stamp)

    def send_path(self, path: JointPath) -> None:
        points = tuple(TrajectoryPoint(nanosecond_time(max(float(t), 1e-3)), tuple(q.tolist()), tuple(dq.tolist()))
                       for t, q, dq in zip(path.times, path.positions, path.velocities))
        try:
            self.sim.start_trajectory(JointTrajectorySpec(self.arm_joints, points))
        except ValueError as exc:  # as the sim node does: the motion is refused and the stage times out
            self.log.error(f"rejected trajectory: {exc}")

    def command_gripper(self, width_m: float, effort_n: float) -> None:
        try:
            self.sim.set_gripper(float(width_m), float(effort_n))
        except ValueError as exc:
            self.log.error(f"rejected gripper command: {exc}")

    def gripper_state(self) -> GripperReading:
        s = self.sim.gripper_status()
        return GripperReading(width=s.width, target_width=s.target_width, contact=s.contact, moving=s.moving)

    def first_contact_since(self, stamp: float) -> float | None:
        self.record()
        return self.contacts.first_since(stamp)

    def sleep(self, seconds: float) -> None:
        """Step the physics by ``seconds`` (at least one step)."""
        self.sim.step(max(1, int(math.floor(float(seconds) * PHYSICS_RATE_HZ + 1e-9))))

    def objects(self) -> Mapping[int, ObjectBox]:
        return {s.label: ObjectBox(s.position, s.quaternion_xyzw, s.local_aabb_min, s.local_aabb_max)
                for s in self.sim.object_states()}


def in_process_arm(sim: Simulation, config: ArmConfig | None = None, pick: PickConfig = PickConfig(),
                   gripper: GripperSpec = PANDA_HAND, log: Any = LOG) -> Arm:
    """An `Arm` over ``sim`` (its I/O is ``arm.io``, an `InProcessArmIO`). ``config`` defaults to the node's with the
    sim's robot and eye-in-hand mount; configs as the node has them: `graspseg_ros.arm.config.arm_configs`."""
    if config is None:
        mount = sim.config.eye_in_hand
        config = ArmConfig(robot=sim.config.robot, hand_eye=HandEye(tuple(mount.xyz), tuple(mount.rpy)))
    if not config.urdf_path and config.robot != sim.config.robot:
        raise ValueError(f"the arm config is for robot {config.robot!r}, the sim has {sim.config.robot!r}")
    robot = load_robot(config)
    io = InProcessArmIO(sim, robot.kin.arm_joints, config.stamp_tolerance_s, log)
    return Arm(io, robot, config, pick, gripper, log)
