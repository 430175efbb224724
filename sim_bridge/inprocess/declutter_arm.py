"""The declutter task's `Arm` in-process: the library's pick sequence (`graspseg_ros.arm.pick.Arm`, e.g. from
`sim_bridge.inprocess.arm.in_process_arm`) with the goals and results the arm_execution node converts."""
from __future__ import annotations

import math

import numpy as np

from graspseg_ros import contract
from graspseg_ros.arm.pick import Arm, PickResult, StampedPose
from graspseg_ros.tasks.declutter.io import Capture, GraspOutcome, TaskGrasp

CAMERA_MOVE_TOLERANCE_M = 0.01  # the position tolerance the task's MoveCamera goals carry


class SimTaskArm:
    """`graspseg_ros.tasks.declutter.io.Arm` over ``arm``: camera moves in the world frame, grasps in the camera
    frame of their capture (resolved with the joint state at its stamp)."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm

    def go_home(self) -> None:
        self.arm.go_home()

    def move_camera(self, position: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[bool, str]:
        goal = StampedPose(np.asarray(position, float), np.asarray(quaternion_xyzw, float), contract.WORLD_FRAME)
        result = self.arm.move_camera(goal, CAMERA_MOVE_TOLERANCE_M)
        return bool(result.success), result.message

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        return outcome(self.arm.execute_grasp(goal_pose(grasp, capture), float(grasp.width_m), bool(place_back)))

    def plan_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        return outcome(self.arm.check_pick(goal_pose(grasp, capture), float(grasp.width_m), bool(place_back)))


def goal_pose(grasp: TaskGrasp, capture: Capture) -> StampedPose:
    return StampedPose(np.asarray(grasp.position_m, float), np.asarray(grasp.quaternion_xyzw, float),
                       contract.CAMERA_OPTICAL_FRAME, capture.stamp)


def outcome(r: PickResult) -> GraspOutcome:
    return GraspOutcome(bool(r.success), r.failure_reason, r.message,
                        float(r.os_score) if r.os_score >= 0 else math.nan,
                        float(r.oe_score) if r.oe_score >= 0 else math.nan,
                        float(r.planning_time_s), float(r.execution_time_s))
