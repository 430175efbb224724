"""Client side of the sim bridge: collect one complete capture (all images of one stamp), reset, trigger.

Used by the snapshot demo, the benchmarks and the topic-level tests; a perception node does not need it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from graspseg_interfaces.msg import SimObjectArray
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.conversions import (depth_image_metres, image_array, intrinsics_from_camera_info, match_stamp,
                                       printed_stamp, time_seconds)
from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics

_TOPICS: dict[str, tuple[str, type]] = {
    "color": (contract.COLOR_IMAGE, Image),
    "depth": (contract.DEPTH_IMAGE, Image),
    "color_info": (contract.COLOR_INFO, CameraInfo),
    "depth_info": (contract.DEPTH_INFO, CameraInfo),
    "pose": (contract.CAMERA_POSE, PoseStamped),
    "instances": (contract.GT_INSTANCES, Image),
    "objects": (contract.GT_OBJECTS, SimObjectArray),
}


@dataclass
class CaptureMessages:
    """Every message of one capture, keyed as in ``_TOPICS``; all share ``stamp`` (s)."""

    stamp: float
    messages: dict[str, Any]

    @property
    def rgb(self) -> np.ndarray:
        return np.array(image_array(self.messages["color"]))

    @property
    def depth(self) -> np.ndarray:
        return np.array(depth_image_metres(self.messages["depth"]))

    @property
    def instances(self) -> np.ndarray:
        return np.array(image_array(self.messages["instances"]))

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return intrinsics_from_camera_info(self.messages["depth_info"])


def spin_until(node: Node, done: Callable[[], bool], timeout: float, executor: Any = None) -> bool:
    """Spin ``node`` until ``done()`` or ``timeout`` seconds of wall time; True when done."""
    import rclpy

    deadline = time.monotonic() + timeout
    while not done():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        if executor is None:
            rclpy.spin_once(node, timeout_sec=min(0.05, remaining))
        else:
            executor.spin_once(timeout_sec=min(0.05, remaining))
    return True


class SimClient:
    """Subscribes to every capture topic of the sim bridge and calls its services."""

    def __init__(self, node: Node, executor: Any = None, keep: int = 32) -> None:
        self.node = node
        self.executor = executor  # spin through this executor when the node lives in a non-default context
        self._keep = keep
        self._by_stamp: dict[float, dict[str, Any]] = {}
        self._wanted: float | None = None  # the stamp capture() waits for: never dropped to make room
        # deep queues: a burst of another graph's captures must not push this capture's messages out before a spin
        qos = QoSProfile(depth=max(keep, 5), reliability=ReliabilityPolicy.RELIABLE)
        for key, (topic, msg_type) in _TOPICS.items():
            node.create_subscription(msg_type, topic, self._callback(key), qos)
        self.reset_client = node.create_client(ResetScene, contract.RESET_SCENE)
        self.capture_client = node.create_client(Trigger, contract.CAPTURE)

    def _callback(self, key: str) -> Callable[[Any], None]:
        def store(msg: Any) -> None:
            stamp = round(time_seconds(msg.header.stamp), 9)
            self._by_stamp.setdefault(stamp, {})[key] = msg
            kept = None if self._wanted is None else match_stamp(self._by_stamp, self._wanted)
            spare = [s for s in sorted(self._by_stamp) if s != kept]
            for old in spare[:max(len(self._by_stamp) - self._keep, 0)]:
                del self._by_stamp[old]
        return store

    def complete(self, after: float = -1.0) -> CaptureMessages | None:
        """The newest capture with every topic present and a stamp later than ``after``, if any."""
        for stamp in sorted(self._by_stamp, reverse=True):
            msgs = self._by_stamp[stamp]
            if stamp > after and len(msgs) == len(_TOPICS):
                return CaptureMessages(stamp, dict(msgs))
        return None

    def of_stamp(self, stamp: float) -> CaptureMessages | None:
        """The capture printed as ``stamp`` (conversions.match_stamp) once every topic is in."""
        have = match_stamp(self._by_stamp, stamp)
        if have is None or len(self._by_stamp[have]) != len(_TOPICS):
            return None
        return CaptureMessages(have, dict(self._by_stamp[have]))

    def _wait(self, find: Callable[[], CaptureMessages | None], timeout: float, what: str) -> CaptureMessages:
        found: list[CaptureMessages] = []

        def done() -> bool:
            cap = find()
            if cap is not None:
                found.append(cap)
            return bool(found)

        if not spin_until(self.node, done, timeout, self.executor):
            raise TimeoutError(f"{what} within {timeout:.0f} s (have stamps {sorted(self._by_stamp)[:12]})")
        return found[0]

    def wait_for_capture(self, timeout: float = 20.0, after: float = -1.0) -> CaptureMessages:
        """The newest complete capture later than ``after`` (s), waiting up to ``timeout`` s for one."""
        return self._wait(lambda: self.complete(after), timeout, "no complete capture")

    def call(self, client: Any, request: Any, timeout: float) -> Any:
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available within {timeout:.0f} s")
        future = client.call_async(request)
        if not spin_until(self.node, future.done, timeout, self.executor):
            raise TimeoutError(f"service {client.srv_name} did not answer within {timeout:.0f} s")
        return future.result()

    def reset(self, timeout: float = 120.0, **fields: Any) -> ResetScene.Response:
        """Call /sim/reset_scene with the given request fields (scene_type, num_objects, seed, ...)."""
        request = ResetScene.Request()
        request.seed = -1
        for key, value in fields.items():
            setattr(request, key, value)
        return self.call(self.reset_client, request, timeout)

    def missing(self, stamp: float) -> list[str]:
        """The topics (keys of ``_TOPICS``) of the capture printed as ``stamp`` that have not arrived."""
        have = match_stamp(self._by_stamp, stamp)
        got = {} if have is None else self._by_stamp[have]
        return [key for key in _TOPICS if key not in got]

    def capture(self, timeout: float = 30.0, tries: int = 2) -> CaptureMessages:
        """Trigger a capture and wait for all of its messages; a capture that stays incomplete for ``timeout`` s
        (a message lost under load) is triggered again, up to ``tries`` (>= 1) captures in all."""
        if tries < 1:
            raise ValueError(f"tries must be >= 1, got {tries}")
        for attempt in range(1, tries + 1):
            response = self.call(self.capture_client, Trigger.Request(), timeout)
            if not response.success:
                raise RuntimeError(f"capture failed: {response.message}")
            # Wait for that very capture, not merely a newer one: messages of another graph (seen on a shared CI
            # machine despite separate ROS domains) must neither be taken for it nor crowd it out of the store.
            stamp = printed_stamp(response.message)
            self._wanted = stamp
            try:
                return self._wait(lambda: self.of_stamp(stamp), timeout, f"capture {stamp:.6f} not complete")
            except TimeoutError as error:
                lost = TimeoutError(f"{error}; missing {', '.join(self.missing(stamp))}")
                if attempt == tries:
                    raise lost from None
                self.node.get_logger().warning(f"{lost}; capturing again")
            finally:
                self._wanted = None
        raise AssertionError("unreachable")
