"""ROS 2 node ``arm_execution``: pick-and-place and camera moves with Pinocchio IK.

Serves the ``ExecuteGrasp`` action (``/arm/execute_grasp``), the ``MoveCamera`` action (``/arm/move_camera``) and a
go-home service (``/arm/go_home``), one goal at a time. The sequence is :class:`graspseg_ros.arm.pick.Arm`, driving
the robot through :class:`graspseg_nodes.arm_io.RosArmIO` (``/arm/joint_trajectory``, ``/gripper/command``,
``/joint_states``, ``/gripper/state``); this node declares the parameters and converts the goals and results.
With ``dry_run: true`` every goal is planned and published on ``/arm/planned_trajectory``, nothing is sent.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_srvs.srv import Trigger

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_nodes.arm_io import RosArmIO
from graspseg_nodes.arm_messages import camera_result_msg, pick_result_msg, stamped_pose
from graspseg_nodes.runner import declare_settings, run_node
from graspseg_ros import contract
from graspseg_ros.arm.config import ARM_CONFIGS
from graspseg_ros.arm.failures import REASON_CANCELED
from graspseg_ros.arm.pick import Arm, load_robot
from graspseg_ros.node_settings import NodeSettings

SETTINGS = NodeSettings(configs=ARM_CONFIGS)
GOAL_QUEUE = 1000  # goal and cancel requests the action services keep


class ArmExecutionNode(Node):
    def __init__(self) -> None:
        super().__init__("arm_execution")
        v = declare_settings(self, SETTINGS.infos())
        config, pick, gripper = (SETTINGS.config(prefix, v) for prefix in ARM_CONFIGS)
        robot = load_robot(config)
        self._lock = threading.Lock()  # one motion at a time
        group = ReentrantCallbackGroup()
        self.io = RosArmIO(self, robot.kin.arm_joints, config.stamp_tolerance_s, config.state_timeout_s, group,
                           config.dry_run, first_state_timeout_s=config.first_state_timeout_s)
        self.arm = Arm(self.io, robot, config, pick, gripper, log=self.get_logger(), display=self.io.display_path)
        queue = QoSProfile(depth=GOAL_QUEUE)  # a burst of goals is answered (rejected), not dropped by DDS
        for action, name, execute in ((ExecuteGrasp, contract.EXECUTE_GRASP, self._execute_grasp),
                                      (MoveCamera, contract.MOVE_CAMERA, self._move_camera)):
            ActionServer(self, action, name, execute, callback_group=group, goal_callback=self._reserve,
                         cancel_callback=lambda _: CancelResponse.ACCEPT, goal_service_qos_profile=queue,
                         cancel_service_qos_profile=queue)
        self.create_service(Trigger, contract.GO_HOME, self._go_home, callback_group=group)
        self.get_logger().info(f"arm_execution ready: {len(robot.kin.arm_joints)} joints, base frames "
                               f"{sorted(self.arm.base_frames)}" + (f"; DRY RUN: plans go to "
                               f"{contract.ARM_PLANNED_TRAJECTORY}, nothing is sent" if config.dry_run else ""))

    def _reserve(self, goal: Any) -> GoalResponse:
        """Accept a goal only while idle; the arm stays reserved for it until its execute callback ends."""
        if not self._lock.acquire(blocking=False):
            self.get_logger().warn("goal rejected: the arm is busy with another goal", throttle_duration_sec=1.0)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _execute_grasp(self, goal_handle: Any) -> ExecuteGrasp.Result:
        started = time.monotonic()
        fb = ExecuteGrasp.Feedback()

        def feedback(state: str) -> None:
            fb.state, fb.elapsed = state, float(time.monotonic() - started)
            goal_handle.publish_feedback(fb)

        try:
            request = goal_handle.request
            grasp = request.grasp
            if request.plan_only:
                result = self.arm.check_pick(stamped_pose(grasp), float(grasp.width), request.place_back)
            else:
                result = self.arm.execute_grasp(stamped_pose(grasp), float(grasp.width), request.place_back,
                                                feedback, lambda: goal_handle.is_cancel_requested)
            finish(goal_handle, result.success or result.planned, result.failure_reason == REASON_CANCELED)
        finally:
            self._lock.release()
        return pick_result_msg(result)

    def _move_camera(self, goal_handle: Any) -> MoveCamera.Result:
        fb = MoveCamera.Feedback()

        def feedback(state: str) -> None:
            fb.state = state
            goal_handle.publish_feedback(fb)

        try:
            request = goal_handle.request
            result = self.arm.move_camera(stamped_pose(request.target), request.position_tolerance, feedback,
                                          lambda: goal_handle.is_cancel_requested)
            finish(goal_handle, result.success or result.planned, result.canceled)
        finally:
            self._lock.release()
        return camera_result_msg(result)

    def _go_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._lock.acquire(blocking=False):
            response.success, response.message = False, "arm busy"
            return response
        try:
            result = self.arm.go_home()
        finally:
            self._lock.release()
        response.success, response.message = result.success, result.message
        return response


def finish(goal_handle: Any, success: bool, canceled: bool) -> None:
    """Succeeded (done, or a dry run's complete plan), canceled or aborted."""
    (goal_handle.succeed if success else goal_handle.canceled if canceled else goal_handle.abort)()


def main(argv: list[str] | None = None) -> int:
    return run_node(ArmExecutionNode, "arm_execution", argv, threads=4)


if __name__ == "__main__":
    sys.exit(main())
