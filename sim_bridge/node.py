"""ROS 2 node ``sim_bridge``: the pybullet world (robot, eye-in-hand RGB-D camera, table, bin, objects) on topics.

Thin by design: parameters -> :class:`sim_bridge.simulation.SimConfig`, messages <-> library types, and a timer that
paces physics against the wall clock (``real_time_factor``; 0 runs as fast as the CPU allows). The topic contract is
:mod:`graspseg_ros.contract` (docs/topics.md).
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from graspseg_interfaces.msg import GripperCommand, GripperState, SimObject, SimObjectArray
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.runner import declare_parameters, run_node
from graspseg_nodes.conversions import camera_info_msg, header, image_msg, pose_msg, pose_stamped_msg, time_msg
from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.depth_noise import DepthNoiseParams
from sim_bridge.rendering import Capture
from sim_bridge.scene import SceneConfig, TableConfig
from sim_bridge.simulation import CameraMount, SimConfig, Simulation, scene_config_with
from sim_bridge.trajectory import JointTrajectorySpec, TrajectoryPoint

OVERHEAD_FRAME = "overhead_camera_optical_frame"

# Every parameter of the node with its default (config/sim.yaml carries the same values, documented).
PARAMETERS: dict[str, Any] = {
    "robot": "panda",
    "gui": False,
    "real_time_factor": 1.0,
    "capture_rate": 1.0,
    "state_rate": 50.0,
    "ground_truth_rate": 5.0,
    "renderer": "tiny",
    "publish_tf": True,
    "camera.width": 640,
    "camera.height": 480,
    "camera.fx": 0.0,
    "camera.fy": 0.0,
    "camera.cx": 0.0,
    "camera.cy": 0.0,
    "camera.min_depth": 0.1,
    "camera.max_depth": 3.0,
    "hand_eye.xyz": [0.065, 0.0, 0.04],
    "hand_eye.rpy": [0.0, 0.0, math.pi / 2],
    "noise.enabled": False,
    "noise.seed": 0,
    "overhead.enabled": False,
    "overhead.xyz": [0.5, 0.0, 1.0],
    "overhead.rpy": [math.pi, 0.0, -math.pi / 2],
    "table.size_x": 0.8,
    "table.size_y": 1.2,
    "scene.type": "pile",
    "scene.num_objects": 10,
    "scene.seed": 0,
    "scene.source": "mixed",
    "scene.split": "train",
    "scene.objects_dir": "",
    "scene.random_urdf_scale": 0.6,
    "scene.settle_time": 2.0,
    "scene.max_rest_width": 0.0,
}

MAX_CATCH_UP_S = 0.25  # wall-clock lag after which the pacing re-anchors instead of bursting physics


def intrinsics_from_params(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> CameraIntrinsics:
    """D435-like intrinsics for the size, with any of fx, fy, cx, cy given (> 0) taking their place."""
    if width <= 0 or height <= 0 or width * height > 4096 * 4096:
        raise ValueError(f"camera size {width}x{height} is not sensible")
    base = CameraIntrinsics.realsense_d435(width, height)
    return CameraIntrinsics(width=width, height=height, fx=fx if fx > 0 else base.fx, fy=fy if fy > 0 else base.fy,
                            cx=cx if cx > 0 else base.cx, cy=cy if cy > 0 else base.cy)


def sim_config_from_params(v: dict[str, Any]) -> SimConfig:
    """Build the simulation configuration from the node's parameter values; ValueError on nonsense."""
    for key in ("hand_eye.xyz", "hand_eye.rpy", "overhead.xyz", "overhead.rpy"):
        if len(v[key]) != 3 or not all(math.isfinite(float(x)) for x in v[key]):
            raise ValueError(f"parameter {key} must be 3 finite numbers, got {list(v[key])}")
    if v["renderer"] not in ("tiny", "opengl"):
        raise ValueError(f"renderer must be 'tiny' or 'opengl', got {v['renderer']!r}")
    intr = intrinsics_from_params(int(v["camera.width"]), int(v["camera.height"]), float(v["camera.fx"]),
                                  float(v["camera.fy"]), float(v["camera.cx"]), float(v["camera.cy"]))
    depth_range = dict(min_depth=float(v["camera.min_depth"]), max_depth=float(v["camera.max_depth"]))
    if not 0.0 < depth_range["min_depth"] < depth_range["max_depth"]:
        raise ValueError(f"need 0 < camera.min_depth < camera.max_depth, got {depth_range}")
    eye = CameraMount(intrinsics=intr, xyz=tuple(map(float, v["hand_eye.xyz"])),
                      rpy=tuple(map(float, v["hand_eye.rpy"])), **depth_range)
    overhead = (CameraMount(intrinsics=intr, xyz=tuple(map(float, v["overhead.xyz"])),
                            rpy=tuple(map(float, v["overhead.rpy"])), **depth_range)
                if v["overhead.enabled"] else None)
    scene = SceneConfig(scene_type=v["scene.type"], num_objects=int(v["scene.num_objects"]), seed=int(v["scene.seed"]),
                        source=v["scene.source"], split=v["scene.split"], objects_dir=v["scene.objects_dir"] or None,
                        random_urdf_scale=float(v["scene.random_urdf_scale"]),
                        settle_time=float(v["scene.settle_time"]),
                        max_rest_width=float(v["scene.max_rest_width"]))
    return SimConfig(robot=v["robot"], gui=bool(v["gui"]), eye_in_hand=eye, overhead=overhead,
                     noise=DepthNoiseParams() if v["noise.enabled"] else None, noise_seed=int(v["noise.seed"]),
                     table=TableConfig(size_x=float(v["table.size_x"]), size_y=float(v["table.size_y"])),
                     scene=scene, renderer=v["renderer"])


def trajectory_spec(msg: JointTrajectory) -> JointTrajectorySpec:
    """Library form of a JointTrajectory message (validation happens in the simulation)."""
    points = []
    for pt in msg.points:
        t = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
        velocities = tuple(float(x) for x in pt.velocities) if len(pt.velocities) else None
        points.append(TrajectoryPoint(time_from_start=t, positions=tuple(float(x) for x in pt.positions),
                                      velocities=velocities))
    return JointTrajectorySpec(joint_names=tuple(msg.joint_names), points=tuple(points))


class SimBridgeNode(Node):
    """The simulated robot cell as a ROS node."""

    def __init__(self) -> None:
        super().__init__("sim_bridge")
        values = declare_parameters(self, PARAMETERS)
        self.real_time_factor = float(values["real_time_factor"])
        self.capture_period = 1.0 / values["capture_rate"] if values["capture_rate"] > 0 else math.inf
        self.state_period = 1.0 / max(float(values["state_rate"]), 1e-3)
        gt_rate = float(values["ground_truth_rate"])
        self.ground_truth_period = 1.0 / gt_rate if gt_rate > 0 else math.inf
        if self.real_time_factor < 0:
            raise ValueError(f"real_time_factor must be >= 0 (0 = as fast as possible), got {self.real_time_factor}")
        started = time.monotonic()
        self.sim = Simulation(sim_config_from_params(values))
        self.get_logger().info(
            f"{self.sim.config.robot} world with {len(self.sim.objects)} objects ready in "
            f"{time.monotonic() - started:.1f} s (rtf {self.real_time_factor:g}, capture every "
            f"{self.capture_period:g} s sim time)")

        reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.pub_color = self.create_publisher(Image, contract.COLOR_IMAGE, reliable)
        self.pub_depth = self.create_publisher(Image, contract.DEPTH_IMAGE, reliable)
        self.pub_color_info = self.create_publisher(CameraInfo, contract.COLOR_INFO, reliable)
        self.pub_depth_info = self.create_publisher(CameraInfo, contract.DEPTH_INFO, reliable)
        self.pub_pose = self.create_publisher(PoseStamped, contract.CAMERA_POSE, reliable)
        self.pub_gt = self.create_publisher(Image, contract.GT_INSTANCES, reliable)
        self.pub_objects = self.create_publisher(SimObjectArray, contract.GT_OBJECTS, reliable)
        self.pub_joints = self.create_publisher(JointState, contract.JOINT_STATES, 10)
        self.pub_gripper = self.create_publisher(GripperState, contract.GRIPPER_STATE, 10)
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK, 10)
        self.overhead_pubs: tuple[Any, ...] | None = None
        if self.sim.config.overhead is not None:
            self.overhead_pubs = (self.create_publisher(Image, "/overhead_camera/color/image_raw", reliable),
                                  self.create_publisher(Image, "/overhead_camera/depth/image_raw", reliable),
                                  self.create_publisher(CameraInfo, "/overhead_camera/color/camera_info", reliable))
        self.tf_pub, self._tf_types = self._make_tf_publisher(bool(values["publish_tf"]))

        self.create_subscription(JointTrajectory, contract.ARM_TRAJECTORY, self._on_trajectory, 10)
        self.create_subscription(GripperCommand, contract.GRIPPER_COMMAND, self._on_gripper, 10)
        self.create_service(ResetScene, contract.RESET_SCENE, self._on_reset)
        self.create_service(Trigger, contract.CAPTURE, self._on_capture)

        self._anchor_wall = time.monotonic()
        self._anchor_sim = self.sim.time
        self._next_state = self.sim.time
        self._next_capture = self.sim.time
        self._next_ground_truth = self.sim.time
        self._last_capture_stamp = -1.0
        self.create_timer(0.005 if self.real_time_factor > 0 else 0.0, self._tick)

    # ------------------------------------------------------------------------------------------------ pacing
    def _reanchor(self) -> None:
        self._anchor_wall = time.monotonic()
        self._anchor_sim = self.sim.time

    def _tick(self) -> None:
        if self.real_time_factor > 0:
            target = self._anchor_sim + (time.monotonic() - self._anchor_wall) * self.real_time_factor
            if target - self.sim.time > MAX_CATCH_UP_S * self.real_time_factor:
                self.get_logger().warn("physics is slower than real_time_factor; dropping the backlog",
                                       throttle_duration_sec=10.0)
                self._reanchor()
                target = self.sim.time + 1.0 / 240.0
            self.sim.advance_to(target)
        else:
            self.sim.step(12)
        self.pub_clock.publish(Clock(clock=time_msg(self.sim.time)))
        if self.sim.time >= self._next_state:
            self._next_state = self.sim.time + self.state_period
            self._publish_state()
        if self.sim.time >= self._next_ground_truth:
            self._next_ground_truth = self.sim.time + self.ground_truth_period
            self.pub_objects.publish(self._objects_msg(self.sim.time))
        if self.sim.time >= self._next_capture:
            self._next_capture = self.sim.time + self.capture_period
            self._publish_capture()
            self._reanchor()  # rendering took wall time the physics must not burst to catch up

    # ------------------------------------------------------------------------------------------------ output
    def _publish_state(self) -> None:
        names, positions, velocities, efforts = self.sim.joint_state()
        msg = JointState(header=header(self.sim.description.base_link, self.sim.time))
        msg.name = list(names)
        msg.position, msg.velocity, msg.effort = positions.tolist(), velocities.tolist(), efforts.tolist()
        self.pub_joints.publish(msg)
        status = self.sim.gripper_status()
        self.pub_gripper.publish(GripperState(header=header(self.sim.description.base_link, self.sim.time),
                                              width=status.width, target_width=status.target_width,
                                              contact=status.contact, moving=status.moving))

    def _publish_capture(self) -> float:
        """Render the cameras and publish one capture; every message of it shares one stamp. Returns the stamp."""
        if self.sim.time <= self._last_capture_stamp:
            self.sim.step(1)  # every capture gets its own stamp, even two requested back to back
        stamp = self._last_capture_stamp = self.sim.time
        cap = self.sim.capture("eye_in_hand")
        self._publish_images(cap, stamp, contract.CAMERA_OPTICAL_FRAME,
                             (self.pub_color, self.pub_depth, self.pub_color_info), self.pub_depth_info)
        self.pub_pose.publish(pose_stamped_msg(cap.position, cap.quaternion_xyzw, header(contract.WORLD_FRAME, stamp)))
        self.pub_gt.publish(image_msg(cap.instances, contract.INSTANCE_ENCODING,
                                      header(contract.CAMERA_OPTICAL_FRAME, stamp)))
        self.pub_objects.publish(self._objects_msg(stamp))
        if self.overhead_pubs is not None:
            self._publish_images(self.sim.capture("overhead"), stamp, OVERHEAD_FRAME, self.overhead_pubs, None)
        if self.tf_pub is not None:
            self._publish_tf(cap, stamp)
        return stamp

    def _publish_images(self, cap: Capture, stamp: float, frame: str, pubs: tuple[Any, ...], depth_info: Any) -> None:
        hdr = header(frame, stamp)
        pubs[0].publish(image_msg(cap.rgb, contract.COLOR_ENCODING, hdr))
        pubs[1].publish(image_msg(cap.depth, contract.DEPTH_ENCODING, hdr))
        info = camera_info_msg(cap.intrinsics, hdr)
        pubs[2].publish(info)
        if depth_info is not None:
            depth_info.publish(info)

    def _objects_msg(self, stamp: float) -> SimObjectArray:
        msg = SimObjectArray(header=header(contract.WORLD_FRAME, stamp))
        for s in self.sim.object_states():
            obj = SimObject(body_id=s.body_id, label=s.label, name=s.name, source=s.source, split=s.split,
                            pose=pose_msg(s.position, s.quaternion_xyzw))
            obj.local_aabb_min.x, obj.local_aabb_min.y, obj.local_aabb_min.z = map(float, s.local_aabb_min)
            obj.local_aabb_max.x, obj.local_aabb_max.y, obj.local_aabb_max.z = map(float, s.local_aabb_max)
            msg.objects.append(obj)
        return msg

    def _make_tf_publisher(self, wanted: bool) -> tuple[Any, Any]:
        """A /tf publisher when tf2_msgs exists (a full ROS install); the wheels have none, so this is optional."""
        if not wanted:
            return None, None
        try:
            from geometry_msgs.msg import TransformStamped
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info("tf2_msgs not available: /camera/pose and /joint_states carry the frames")
            return None, None
        return self.create_publisher(TFMessage, "/tf", 10), (TFMessage, TransformStamped)

    def _publish_tf(self, cap: Capture, stamp: float) -> None:
        tf_message, transform_stamped = self._tf_types
        t = transform_stamped(header=header(contract.WORLD_FRAME, stamp), child_frame_id=contract.CAMERA_OPTICAL_FRAME)
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = map(float, cap.position)
        q = cap.quaternion_xyzw
        t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w = map(float, q)
        self.tf_pub.publish(tf_message(transforms=[t]))

    # ------------------------------------------------------------------------------------------------- input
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
        self._reanchor()
        self._next_capture = self.sim.time
        response.success = True
        response.message = (f"{scene.scene_type} scene with {len(self.sim.objects)} of {scene.num_objects} objects "
                            f"(source {scene.source}, split {scene.split}, seed {scene.seed}) in "
                            f"{time.monotonic() - started:.1f} s")
        response.objects = self._objects_msg(self.sim.time).objects
        self.get_logger().info(response.message)
        return response

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            stamp = self._publish_capture()
        except Exception as exc:  # rendering must never take the node down
            response.success, response.message = False, f"capture failed: {exc}"
            self.get_logger().error(response.message)
            return response
        self._reanchor()
        response.success, response.message = True, f"capture published with stamp {stamp:.6f}"
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(SimBridgeNode, "sim_bridge", argv, cleanup=lambda node: node.sim.close())


if __name__ == "__main__":
    sys.exit(main())
