"""ROS 2 node ``grasp_detection``: grasp candidates on each segmented instance (or the scene) of a depth frame.

Subscribes the depth image, its CameraInfo and ``/segmentation/instances``; a depth frame is processed when the
instance image with the same stamp arrives (both are kept for a few frames; one that ages out unpaired is logged),
with the CameraInfo of its stamp (`camera_info_store`). Runs the ``grasp_detection`` stage
(`graspseg_ros.grasping.methods`: ``mask_geometry`` from the instance masks, or ``net``, the grasp net; with
``grasp_detection.mode: scene``, net only, on the whole image without waiting for instances). Publishes
``/grasps/candidates`` (GraspArray with instance ids, camera optical frame, best first), ``/grasps/candidate_poses``
(PoseArray), ``/grasps/markers`` (MarkerArray) and ``/grasps/overlay`` (rgb8 with the rectangles).
"""
from __future__ import annotations

import sys
from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from visualization_msgs.msg import MarkerArray

from graspseg_interfaces.msg import GraspArray
from graspseg_nodes.camera_info_store import CameraInfoStore, camera_info_qos
from graspseg_nodes.conversions import depth_frame, image_msg, instance_labels, remember, unpaired_warning
from graspseg_nodes.grasp_messages import grasp_arrays, grasp_markers
from graspseg_nodes.io_settings import ImageNodeConfig
from graspseg_nodes.runner import ThrottledWarnings, declare_settings, frame_or_none, run_node
from graspseg_ros import contract
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.node_settings import NodeSettings
from graspseg_ros.perception.frame import Frame
from graspseg_ros.settings import describe
from graspseg_ros.visualization import grasp_overlay

SETTINGS = NodeSettings(stages=("grasp_detection",), configs={"": ImageNodeConfig, "gripper.": GripperSpec})


class GraspDetectionNode(Node):
    def __init__(self) -> None:
        super().__init__("grasp_detection")
        v = declare_settings(self, SETTINGS.infos())
        choice = SETTINGS.choice("grasp_detection", v)
        io = SETTINGS.config("", v)
        if v["grasp_detection.mode"] == "scene" and choice.method != "net":
            self.get_logger().error(f"method '{choice.method}' needs the segmented instances and cannot run in mode "
                                    "'scene': using mode 'instances' (set grasp_detection.method:=net for scene "
                                    "detection)")
        self.detector = choice.build(gripper=SETTINGS.config("gripper.", v))
        for note in self.detector.notes:
            self.get_logger().warning(note)
        self.scene = self.detector.mode == "scene"
        self.max_pixels, self.publish_overlay = io.max_image_pixels, io.publish_overlay
        self._depth: OrderedDict[float, Image] = OrderedDict()
        self._labels: OrderedDict[float, Image] = OrderedDict()
        self._warn = ThrottledWarnings(self)
        self._infos = CameraInfoStore(self._warn)
        self._unpaired = {"depth": unpaired_warning(self._warn, contract.DEPTH_IMAGE, contract.SEG_INSTANCES),
                          "labels": unpaired_warning(self._warn, contract.SEG_INSTANCES, contract.DEPTH_IMAGE)}
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Image, contract.DEPTH_IMAGE, self._on_depth, sensor)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, camera_info_qos())
        self.create_subscription(Image, contract.SEG_INSTANCES, self._on_instances, 5)
        self.pub_grasps = self.create_publisher(GraspArray, contract.GRASP_CANDIDATES, 5)
        self.pub_poses = self.create_publisher(PoseArray, contract.GRASP_CANDIDATE_POSES, 5)
        self.pub_markers = self.create_publisher(MarkerArray, contract.GRASP_MARKERS, 5)
        self.pub_overlay = self.create_publisher(Image, contract.GRASP_OVERLAY, 5)
        self.get_logger().info(f"grasp_detection ready: {describe(choice.method, choice.config)}; "
                               f"{self.detector.summary}; {self.detector.mode} mode")

    def _on_info(self, msg: CameraInfo) -> None:
        first = not self._infos
        ready = self._infos.add(msg)
        if ready is not None:  # scene mode: a depth image that came before its camera_info
            self._process(ready, None)
        if first:  # pairs that were complete before the first camera_info
            for stamp in [t for t in self._depth if t in self._labels]:
                self._process(self._depth.pop(stamp), self._labels.pop(stamp))

    def _on_depth(self, msg: Image) -> None:
        if self.scene:  # processed as it comes, once its camera_info is in
            if self._infos.find(msg) is None:
                self._infos.hold(msg)
            else:
                self._process(msg, None)
            return
        stamp = remember(self._depth, msg, dropped=self._unpaired["depth"])
        if stamp in self._labels:
            self._process(self._depth.pop(stamp), self._labels.pop(stamp))

    def _on_instances(self, msg: Image) -> None:
        stamp = remember(self._labels, msg, dropped=self._unpaired["labels"])
        if not self.scene and stamp in self._depth:
            self._process(self._depth.pop(stamp), self._labels.pop(stamp))

    def detect(self, depth: Image, labels_msg: Image | None) -> tuple[list, np.ndarray, np.ndarray | None]:
        """Grasps of one frame (library objects), the depth in metres and the labels; raises InputError."""
        metres, intr = depth_frame(depth, self._infos.for_image(depth), self.max_pixels)
        labels = None if labels_msg is None else instance_labels(labels_msg, metres.shape)
        return self.detector.detect(Frame(metres, intr), labels), metres, labels

    def _process(self, depth: Image, labels_msg: Image | None) -> None:
        if not self._infos:  # keep the pair until the intrinsics arrive (topics race at start-up)
            remember(self._depth, depth, dropped=self._unpaired["depth"])
            if labels_msg is not None:
                remember(self._labels, labels_msg, dropped=self._unpaired["labels"])
            self._warn("waiting for camera_info")
            return
        done = frame_or_none(self, self._warn, lambda: self.detect(depth, labels_msg))
        if done is None:
            return
        grasps, metres, labels = done
        best_first = sorted(grasps, key=lambda g: -g.quality)
        array, poses = grasp_arrays(best_first, depth.header)
        self.pub_grasps.publish(array)
        self.pub_poses.publish(poses)
        self.pub_markers.publish(grasp_markers(array))
        if self.publish_overlay and self.pub_overlay.get_subscription_count() > 0:
            overlay = grasp_overlay(metres, labels, [g.rectangle for g in best_first])
            self.pub_overlay.publish(image_msg(overlay, contract.COLOR_ENCODING, depth.header))


def main(argv: list[str] | None = None) -> int:
    return run_node(GraspDetectionNode, "grasp_detection", argv)


if __name__ == "__main__":
    sys.exit(main())
