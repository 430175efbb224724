"""ROS 2 node ``sim_bridge``: the pybullet world (robot, eye-in-hand RGB-D camera, table, bin, objects) on topics.

An adapter: parameters (`sim_bridge.config.SimBridgeConfig`) -> `sim_bridge.simulation.Simulation`, paced against
the wall clock by `sim_bridge.pacing.Pacing`, messages built by `sim_bridge.ros_messages`. The topic contract is
:mod:`graspseg_ros.contract` (docs/topics.md).
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from graspseg_interfaces.msg import GripperCommand
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.runner import declare_settings, run_node
from graspseg_ros import contract
from graspseg_ros.node_settings import NodeSettings
from sim_bridge.config import SimBridgeConfig, sim_config
from sim_bridge.pacing import Pacing
from sim_bridge.ros_messages import SimPublishers, objects_msg, trajectory_spec
from sim_bridge.simulation import Simulation, scene_config_with

SETTINGS = NodeSettings(configs={"": SimBridgeConfig})


class SimBridgeNode(Node):
    """The simulated robot cell as a ROS node."""

    def __init__(self) -> None:
        super().__init__("sim_bridge")
        config: SimBridgeConfig = SETTINGS.config("", declare_settings(self, SETTINGS.infos()))
        started = time.monotonic()
        self.sim = Simulation(sim_config(config))
        self.pacing = Pacing(self.sim, config.real_time_factor, config.capture_rate_hz, config.state_rate_hz,
                             config.ground_truth_rate_hz)
        self.get_logger().info(
            f"{self.sim.config.robot} world with {len(self.sim.objects)} objects ready in "
            f"{time.monotonic() - started:.1f} s (rtf {config.real_time_factor:g}, capture every "
            f"{self.pacing.capture_period:g} s sim time)")
        self.out = SimPublishers(self, overhead=self.sim.config.overhead is not None, publish_tf=config.publish_tf)
        self.out.publish_description(self.sim)  # latched: RViz's RobotModel gets it whenever it joins
        self.create_subscription(JointTrajectory, contract.ARM_TRAJECTORY, self._on_trajectory, 10)
        self.create_subscription(GripperCommand, contract.GRIPPER_COMMAND, self._on_gripper, 10)
        self.create_service(ResetScene, contract.RESET_SCENE, self._on_reset)
        self.create_service(Trigger, contract.CAPTURE, self._on_capture)
        self.create_service(Trigger, contract.CLEAR_HAND, self._on_clear_hand)
        self.pacing.reanchor()
        self.create_timer(self.pacing.timer_period_s, self._tick)

    def _tick(self) -> None:
        due = self.pacing.tick()
        if due.lagging:
            self.get_logger().warn("physics is slower than real_time_factor; dropping the backlog",
                                   throttle_duration_sec=10.0)
        self.out.publish_clock(self.sim)
        if due.state:
            self.out.publish_state(self.sim)
        if due.ground_truth:
            self.out.publish_objects(self.sim, self.sim.time)
        if due.capture:
            self._capture()
            self.pacing.reanchor()  # rendering took wall time the physics must not burst to catch up

    def _capture(self) -> float:
        stamp = self.pacing.capture_stamp()
        self.out.publish_capture(self.sim, stamp)
        return stamp

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        start = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        try:
            self.sim.start_trajectory(trajectory_spec(msg), start_time=start if start > 0 else None)
        except ValueError as exc:
            self.get_logger().error(f"rejected trajectory on {contract.ARM_TRAJECTORY}: {exc}")
            return
        self.get_logger().debug(f"following a trajectory of {len(msg.points)} points")

    def _on_gripper(self, msg: GripperCommand) -> None:
        try:
            target = self.sim.set_gripper(float(msg.width), float(msg.max_effort))
        except ValueError as exc:
            self.get_logger().error(f"rejected gripper command on {contract.GRIPPER_COMMAND}: {exc}")
            return
        if not math.isclose(target, msg.width, abs_tol=1e-9):
            self.get_logger().warn(f"gripper width {msg.width:.4f} m clamped to {target:.4f} m")

    def _on_reset(self, request: ResetScene.Request, response: ResetScene.Response) -> ResetScene.Response:
        try:
            scene = scene_config_with(self.sim.scene_config, {
                "scene_type": request.scene_type, "num_objects": int(request.num_objects), "seed": int(request.seed),
                "source": request.object_source, "split": request.split, "objects_dir": request.objects_dir,
                "max_rest_width": float(request.max_rest_width)})
            started = time.monotonic()
            self.sim.reset(scene)
        except (ValueError, FileNotFoundError, NotADirectoryError) as exc:
            response.success, response.message = False, f"reset refused, scene unchanged: {exc}"
            self.get_logger().error(response.message)
            return response
        except Exception as exc:  # a broken object file mid-build: rebuild the last good scene
            self.get_logger().error(f"reset failed ({type(exc).__name__}: {exc}); restoring the previous scene")
            response.success, response.message = False, f"reset failed: {exc}"
            self.sim.reset(self.sim.scene_config)
            return response
        self.pacing.capture_next_tick()
        response.success = True
        response.message = (f"{scene.scene_type} scene with {len(self.sim.objects)} of {scene.num_objects} objects "
                            f"(source {scene.source}, split {scene.split}, seed {scene.seed}) in "
                            f"{time.monotonic() - started:.1f} s")
        response.objects = objects_msg(self.sim, self.sim.time).objects
        self.get_logger().info(response.message)
        return response

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            stamp = self._capture()
        except Exception as exc:  # rendering must never take the node down
            response.success, response.message = False, f"capture failed: {exc}"
            self.get_logger().error(response.message)
            return response
        self.pacing.reanchor()
        response.success, response.message = True, f"capture published with stamp {stamp:.6f}"
        return response

    def _on_clear_hand(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        taken = self.sim.clear_hand()
        response.success, response.message = True, ", ".join(taken)
        if taken:
            self.get_logger().warn(f"taken off the robot: {response.message}")
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(SimBridgeNode, "sim_bridge", argv, cleanup=lambda node: node.sim.close())


if __name__ == "__main__":
    sys.exit(main())
