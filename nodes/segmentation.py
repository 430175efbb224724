"""ROS 2 node ``segmentation``: unseen-object instance segmentation (the registered method; Fast UOIS by default).

Subscribes a depth image (32FC1 metres or 16UC1 millimetres), its CameraInfo and, optionally, the colour image
(rgb8 / bgr8 registered to the depth; the newest one) for the methods that use colour and for the overlay; publishes ``/segmentation/instances`` (mono16, 0 = not an object, 1..K, header copied from the depth)
and ``/segmentation/overlay`` (rgb8). ``/segmentation/segment`` (graspseg_interfaces/SegmentDepth) segments one
depth image on request. Subscriptions are best-effort so they connect to reliable and best-effort drivers alike;
only the newest frame is kept, so a slow CPU drops frames instead of queueing them. A depth image is paired with the
CameraInfo of its stamp (`camera_info_store`).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from graspseg_interfaces.srv import SegmentDepth
from graspseg_nodes.camera_info_store import CameraInfoStore, camera_info_qos
from graspseg_nodes.conversions import InputError, depth_frame, image_array, image_msg
from graspseg_nodes.io_settings import ImageNodeConfig
from graspseg_nodes.runner import ThrottledWarnings, declare_settings, frame_or_none, run_node
from graspseg_ros import contract
from graspseg_ros.node_settings import NodeSettings
from graspseg_ros.perception.frame import Frame
from graspseg_ros.segmentation.segmenter import SegmentationResult
from graspseg_ros.settings import describe
from graspseg_ros.visualization import colourise_depth, instance_overlay


SETTINGS = NodeSettings(stages=("segmentation",), configs={"": ImageNodeConfig})


class SegmentationNode(Node):
    def __init__(self) -> None:
        super().__init__("segmentation")
        v = declare_settings(self, SETTINGS.infos())
        choice, io = SETTINGS.choice("segmentation", v), SETTINGS.config("", v)
        started = time.monotonic()
        self.segmenter = choice.build()
        for note in getattr(self.segmenter, "notes", ()):
            self.get_logger().warning(note)
        self.max_pixels, self.publish_overlay = io.max_image_pixels, io.publish_overlay
        self._color: Image | None = None
        self._warn = ThrottledWarnings(self)
        self._infos = CameraInfoStore(self._warn)
        latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Image, contract.DEPTH_IMAGE, self._on_depth, latest)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, camera_info_qos())
        self.create_subscription(Image, contract.COLOR_IMAGE, self._on_color, latest)
        self.pub_instances = self.create_publisher(Image, contract.SEG_INSTANCES, 5)
        self.pub_overlay = self.create_publisher(Image, contract.SEG_OVERLAY, 5)
        self.create_service(SegmentDepth, contract.SEGMENT_SERVICE, self._on_request)
        self.get_logger().info(f"segmentation ready: {describe(choice.method, choice.config)}; "
                               f"{getattr(self.segmenter, 'summary', '')} "
                               f"(loaded in {time.monotonic() - started:.1f} s)")

    def _on_info(self, msg: CameraInfo) -> None:
        ready = self._infos.add(msg)
        if ready is not None:  # a depth image that came before its camera_info
            self._on_depth(ready)

    def _on_color(self, msg: Image) -> None:
        self._color = msg

    def segment(self, depth: Image, info: CameraInfo | None) -> tuple[Image, SegmentationResult, np.ndarray]:
        """Instances of one depth frame as a mono16 image with the depth's header; raises InputError."""
        metres, intr = depth_frame(depth, info, self.max_pixels)
        rgb = self._colour()
        rgb = rgb if rgb is not None and rgb.shape[:2] == metres.shape else None  # colour not registered to depth
        result = self.segmenter.segment_frame(Frame(metres, intr, rgb))
        return image_msg(result.labels, contract.INSTANCE_ENCODING, depth.header), result, metres

    def _on_depth(self, msg: Image) -> None:
        info = self._infos.find(msg)
        if info is None:  # keep the newest frame until its intrinsics arrive (the topics race)
            self._infos.hold(msg)
            return
        done = frame_or_none(self, self._warn, lambda: self.segment(msg, info))
        if done is None:
            return
        instances, result, metres = done
        self.pub_instances.publish(instances)
        t = result.timings
        self.get_logger().debug(f"{result.num_instances} instances; network {t['network']:.0f} ms, clustering "
                                f"{t['clustering']:.0f} ms, post {t['postprocess']:.0f} ms")
        if self.publish_overlay and self.pub_overlay.get_subscription_count() > 0:
            self.pub_overlay.publish(image_msg(self._overlay(result.labels, metres), contract.COLOR_ENCODING,
                                               msg.header))

    def _colour(self) -> np.ndarray | None:
        """The newest colour image as rgb [H, W, 3] uint8, or None (none yet, another encoding, a broken one)."""
        if self._color is None or self._color.encoding not in ("rgb8", "bgr8"):
            return None
        try:
            rgb = np.array(image_array(self._color))
        except ValueError:
            return None
        return np.ascontiguousarray(rgb[..., ::-1]) if self._color.encoding == "bgr8" else rgb

    def _overlay(self, labels: np.ndarray, metres: np.ndarray) -> np.ndarray:
        background = self._colour()
        if background is None or background.shape[:2] != labels.shape:
            background = colourise_depth(metres)
        return instance_overlay(background, labels)

    def _on_request(self, request: SegmentDepth.Request, response: SegmentDepth.Response) -> SegmentDepth.Response:
        try:
            info = request.camera_info if request.camera_info.width else self._infos.for_image(request.depth)
            response.instances, result, _ = self.segment(request.depth, info)
        except InputError as exc:
            response.success, response.message = False, f"not segmented: {exc}"
            return response
        response.success, response.num_instances = True, int(result.num_instances)
        response.message = f"{result.num_instances} instances"
        response.network_ms = float(result.timings["network"])
        response.clustering_ms = float(result.timings["clustering"])
        response.postprocess_ms = float(result.timings["postprocess"])
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(SegmentationNode, "segmentation", argv)


if __name__ == "__main__":
    sys.exit(main())
