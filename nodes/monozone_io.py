"""The MCIGP alignment's camera I/O over ROS (`graspseg_ros.mcigp.aligner.CameraIO`) and the node's I/O settings.

A capture triggers ``/sim/capture`` (``trigger_capture``) or waits for the camera's next depth image, then pairs the
depth, its CameraInfo, the camera pose (``/camera/pose``) and, when asked for, ``/segmentation/instances`` by stamp;
images travel best-effort, so a capture whose messages are not all in after ``recapture_after_s`` is taken again, up
to ``capture_timeout_s`` in all. A move sends a ``/arm/move_camera`` goal (the arm takes one motion at a time: a goal
sent as the last one ends may be refused, so it is sent up to 5 times).
"""
from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionClient
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from graspseg_interfaces.action import MoveCamera
from graspseg_nodes.camera_info_store import CameraInfoStore, camera_info_qos
from graspseg_nodes.conversions import (InputError, depth_frame, image_array, match_stamp, pose_arrays, pose_msg,
                                        printed_stamp, remember)
from graspseg_nodes.io_settings import ImageInputConfig
from graspseg_nodes.runner import ThrottledWarnings
from graspseg_ros import contract
from graspseg_ros.mcigp.aligner import CameraIOError
from graspseg_ros.perception.frame import Frame
from graspseg_ros.settings import setting

GOAL_SENDS = 5  # a refused MoveCamera goal is sent again this many times in all
GOAL_ANSWER_S = 10.0  # s for the arm to accept or refuse a goal
KEEP_MESSAGES = 6


@dataclass(frozen=True)
class MonozoneIOConfig(ImageInputConfig):
    trigger_capture: bool = setting(True, "call /sim/capture for each view; false: take the camera's next frame")
    capture_timeout_s: float = setting(20.0, "for one capture's depth, pose and instances, retries included")
    recapture_after_s: float = setting(6.0, "without all of a capture's messages, it is taken again after this "
                                            "(a lost frame)")
    move_timeout_s: float = setting(60.0, "for one MoveCamera goal")
    position_tolerance_m: float = setting(0.01, "MoveCamera's position tolerance (a move that ends short only costs "
                                                "alignment accuracy)")


def _wait(done: Callable[[], Any], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


class RosCameraIO:
    """`CameraIO` through ``node``'s subscriptions and clients (module docstring); callbacks in ``group``."""

    def __init__(self, node: Node, config: MonozoneIOConfig, group: CallbackGroup) -> None:
        self.node, self.config = node, config
        self._lock = threading.Lock()
        self._infos = CameraInfoStore(ThrottledWarnings(node))
        self._stores: dict[str, OrderedDict[float, Any]] = {k: OrderedDict() for k in ("depth", "pose", "instances")}
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        node.create_subscription(Image, contract.DEPTH_IMAGE, lambda m: self._keep("depth", m), sensor,
                                 callback_group=group)
        node.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, camera_info_qos(),
                                 callback_group=group)
        node.create_subscription(PoseStamped, contract.CAMERA_POSE, lambda m: self._keep("pose", m), 5,
                                 callback_group=group)
        node.create_subscription(Image, contract.SEG_INSTANCES, lambda m: self._keep("instances", m), sensor,
                                 callback_group=group)
        self.capture_client = node.create_client(Trigger, contract.CAPTURE, callback_group=group)
        self.move_client = ActionClient(node, MoveCamera, contract.MOVE_CAMERA, callback_group=group)

    def _on_info(self, msg: CameraInfo) -> None:
        with self._lock:
            self._infos.add(msg)

    def _complete(self, stamp: float, keys: tuple[str, ...]) -> bool:
        """Whether the capture of ``stamp`` has all its messages and a CameraInfo of its stamp or size."""
        with self._lock:
            return all(stamp in self._stores[k] for k in keys) and self._infos.find(self._stores["depth"][stamp]) \
                is not None

    def _keep(self, key: str, msg: Any) -> None:
        with self._lock:
            remember(self._stores[key], msg, keep=KEEP_MESSAGES)

    def header(self, stamp: float) -> Any:
        """The depth image's header of the capture of ``stamp``."""
        with self._lock:
            return self._stores["depth"][stamp].header

    def capture(self, with_labels: bool) -> tuple[Frame, np.ndarray | None]:
        cfg = self.config
        deadline = time.monotonic() + cfg.capture_timeout_s
        keys = ("depth", "pose") + (("instances",) if with_labels else ())
        while True:
            stamp = self._take()
            wait = min(cfg.recapture_after_s, max(deadline - time.monotonic(), 0.1))
            if _wait(lambda: self._complete(stamp, keys), wait):
                break
            if time.monotonic() >= deadline:
                missing = [k for k in keys if stamp not in self._stores[k]] or ["a camera_info of its stamp or size"]
                raise CameraIOError(f"capture {stamp:.3f} incomplete after {cfg.capture_timeout_s:.0f} s (missing "
                                    f"{missing})")
            self.node.get_logger().warn(f"capture {stamp:.3f} incomplete after {wait:.0f} s: capturing again")
        with self._lock:
            depth_msg, pose = self._stores["depth"][stamp], self._stores["pose"][stamp]
            labels_msg = self._stores["instances"].get(stamp) if with_labels else None
            info = self._infos.find(depth_msg)
        try:
            metres, intr = depth_frame(depth_msg, info, cfg.max_image_pixels)
        except InputError as exc:
            raise CameraIOError(f"depth frame: {exc}") from None
        labels = None if labels_msg is None else np.array(image_array(labels_msg)).astype(np.int32)
        return Frame(metres, intr, stamp=stamp, frame_id=depth_msg.header.frame_id,
                     camera_pose=pose_arrays(pose.pose)), labels

    def _take(self) -> float:
        """Trigger a capture (or wait for the camera's next depth image); its header stamp."""
        timeout = self.config.capture_timeout_s
        if self.config.trigger_capture:
            if not self.capture_client.wait_for_service(timeout_sec=5.0):
                raise CameraIOError(f"{contract.CAPTURE} is not available")
            future = self.capture_client.call_async(Trigger.Request())
            if not _wait(future.done, timeout) or not future.result().success:
                raise CameraIOError("capture failed or timed out")
            printed = printed_stamp(future.result().message)

            def exact() -> float | None:
                with self._lock:
                    return match_stamp(list(self._stores["depth"]), printed)

            _wait(lambda: exact() is not None, min(timeout, self.config.recapture_after_s))
            return exact() or round(printed, 9)
        with self._lock:
            before = max(self._stores["depth"], default=-math.inf)
        if not _wait(lambda: max(self._stores["depth"], default=-math.inf) > before, timeout):
            raise CameraIOError("no new depth image")
        return max(self._stores["depth"])

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        log = self.node.get_logger()
        if not self.move_client.wait_for_server(timeout_sec=5.0):
            raise CameraIOError(f"{contract.MOVE_CAMERA} is not available")
        target = PoseStamped(pose=pose_msg(position, quaternion))
        target.header.frame_id = contract.WORLD_FRAME
        goal = MoveCamera.Goal(target=target, position_tolerance=self.config.position_tolerance_m)
        for _ in range(GOAL_SENDS):
            send = self.move_client.send_goal_async(goal)
            if not _wait(send.done, GOAL_ANSWER_S):
                log.warn("camera move: the arm did not answer the goal; going on from here")
                return
            if send.result().accepted:
                break
            time.sleep(0.3)
        else:
            log.warn(f"camera move: the arm refused the goal {GOAL_SENDS} times; going on from here")
            return
        result = send.result().get_result_async()
        if not _wait(result.done, self.config.move_timeout_s):
            raise CameraIOError("camera move timed out")
