"""ROS 2 node ``grasp_detection``: pixelwise grasp maps on instance-masked depth (GG-CNN / GR-ConvNet style).

Subscribes the depth image, its CameraInfo and ``/segmentation/instances``; a depth frame is processed when the
instance image with the same stamp arrives (both are kept for a few frames). In ``instances`` mode each instance
is cut out (everything else set to the fitted table, as the Fast UOIS robot experiment does) and its grasp maps
come from the ``method``: ``net`` (the grasp net on the crop) or ``mask_geometry`` (model-free, from the instance
mask: `graspseg_ros.grasping.geometric`); ``scene`` mode (net only) runs the net on the whole image. Publishes
``/grasps/candidates`` (GraspArray with instance ids, camera optical frame), ``/grasps/candidate_poses``
(PoseArray), ``/grasps/markers`` (MarkerArray) and ``/grasps/overlay`` (rgb8 with the rectangles).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

import cv2
import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from visualization_msgs.msg import Marker, MarkerArray

from graspseg_interfaces.msg import GraspArray
from graspseg_nodes.conversions import (InputError, depth_frame, grasp_msg, image_array, image_msg, pose_msg,
                                        remember)
from graspseg_nodes.runner import ThrottledWarnings, declare_parameters, run_node
from graspseg_ros import contract
from graspseg_ros.grasping.methods import DEFAULT_WEIGHTS, detector_settings, make_instance_detector
from graspseg_ros.instances import instance_boxes
from graspseg_ros.runtime.precision import precision_name
from graspseg_ros.visualization import colourise_depth, instance_overlay

PARAMETERS: dict[str, Any] = {
    "method": "mask_geometry",  # net (grasp net) | mask_geometry (model-free, from the instance masks)
    "weights": "",  # net only; '' = the shipped weights/grasp_net_lite_context.pt
    "mode": "instances",  # instances (per segmented instance) | scene (whole image, net only)
    "instance_order": "isolated_first",  # isolated_first | closest_to_camera: order of the instances processed
    "max_instances": 12,  # at most this many instances per frame (in instance_order)
    "crop_size": 224,
    "quality_threshold": 0.3,
    "top_k": 5,  # grasps per instance (scene mode: per frame)
    "nms_distance_px": 10,
    "grasp_depth_offset": 0.015,  # m below the surface the TCP goes
    "max_width": 0.08,  # m, the gripper's largest opening (wider grasps are capped / not proposed)
    "width_margin": 0.015,  # m, mask_geometry only: objects wider than max_width - width_margin get no grasp
    "top_band": 0.03,  # m, mask_geometry only: too wide as a whole, the mask within this of its top is tried (0: off)
    "collision_check": True,  # drop grasps whose open fingers / palm would meet a surface (depth image check)
    "search_when_blocked": True,  # then give an instance left without a grasp the best fitting chord of its mask
    "refine_width": True,  # net only, instances: a grasp wider than its mask's chord under it gets the chord's width
    "open_margin": 0.02,  # m the arm opens beyond the grasp width (arm.yaml pick.open_margin)
    "finger_length": 0.036,  # m from the TCP up to the palm's underside
    "finger_thickness": 0.020,  # m, a finger along the closing axis at its tip (the Panda finger flares upwards)
    "finger_base_thickness": 0.027,  # m, the same where the finger meets the palm
    "finger_width": 0.024,  # m, a finger across the closing axis
    "palm_length": 0.20,  # m, the palm along the closing axis
    "palm_width": 0.048,  # m, the palm across it
    "test_time_flips": 1,  # net only: 1 | 2 (also the crops mirrored left-right, maps averaged) | 4 (+ top-bottom)
    "threads": 2,
    "precision": "auto",  # auto (bf16 only where the CPU has native bf16) | bf16 | fp32
    "network_graph": "auto",  # net only: auto (float32: crop by crop, the encoder a oneDNN-fused graph) | fused | eager
    "max_image_pixels": 4096 * 3072,
    "publish_overlay": True,
}


class GraspDetectionNode(Node):
    def __init__(self) -> None:
        super().__init__("grasp_detection")
        v = declare_parameters(self, PARAMETERS)
        if v["mode"] not in ("instances", "scene"):
            raise ValueError(f"mode must be 'instances' or 'scene', got {v['mode']!r}")
        self.mode = v["mode"]
        if v["method"] == "mask_geometry" and self.mode == "scene":
            self.get_logger().error("method 'mask_geometry' needs the segmented instances and cannot run in mode "
                                    "'scene': using mode 'instances' (set method:=net for scene detection)")
            self.mode = "instances"
        self.detector = make_instance_detector(v["method"], v["weights"] or None, **detector_settings(v))
        self.order, self.max_instances = v["instance_order"], int(v["max_instances"])
        self.max_pixels = int(v["max_image_pixels"])
        self.publish_overlay = bool(v["publish_overlay"])
        self._info: CameraInfo | None = None
        self._depth: OrderedDict[float, Image] = OrderedDict()
        self._labels: OrderedDict[float, Image] = OrderedDict()
        self._warn = ThrottledWarnings(self)
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Image, contract.DEPTH_IMAGE, self._on_depth, sensor)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, sensor)
        self.create_subscription(Image, contract.SEG_INSTANCES, self._on_instances, 5)
        self.pub_grasps = self.create_publisher(GraspArray, contract.GRASP_CANDIDATES, 5)
        self.pub_poses = self.create_publisher(PoseArray, contract.GRASP_CANDIDATE_POSES, 5)
        self.pub_markers = self.create_publisher(MarkerArray, contract.GRASP_MARKERS, 5)
        self.pub_overlay = self.create_publisher(Image, contract.GRASP_OVERLAY, 5)
        if v["method"] == "net" and self.detector.network_graph_note:
            self.get_logger().warning(self.detector.network_graph_note)
        source = (f" ({v['weights'] or 'shipped ' + DEFAULT_WEIGHTS}, {precision_name(self.detector.bf16)}, "
                  f"{self.detector.network_graph_used} graph)" if v["method"] == "net" else "")
        self.get_logger().info(f"grasp_detection ready: method {v['method']}{source}, {self.mode} mode")

    # --------------------------------------------------------------------------------------------- input
    def _on_info(self, msg: CameraInfo) -> None:
        first = self._info is None
        self._info = msg
        if first:  # pairs that were complete before the first camera_info
            for stamp in [t for t in self._depth if t in self._labels]:
                self._process(self._depth.pop(stamp), self._labels.pop(stamp))

    def _on_depth(self, msg: Image) -> None:
        stamp = remember(self._depth, msg)
        if self.mode == "scene":
            self._process(msg, None)
        elif stamp in self._labels:
            self._process(msg, self._labels.pop(stamp))

    def _on_instances(self, msg: Image) -> None:
        stamp = remember(self._labels, msg)
        if self.mode == "instances" and stamp in self._depth:
            self._process(self._depth.pop(stamp), self._labels.pop(stamp))

    # --------------------------------------------------------------------------------------------- work
    def detect(self, depth: Image, labels_msg: Image | None) -> tuple[list, np.ndarray, np.ndarray | None]:
        """Grasps of one frame (library objects), the depth in metres and the labels; raises InputError."""
        metres, intr = depth_frame(depth, self._info, self.max_pixels)
        if labels_msg is None:
            return self.detector.detect_scene(metres, intr), metres, None
        try:
            labels = np.array(image_array(labels_msg)).astype(np.int32)
        except ValueError as exc:
            raise InputError(f"instance image: {exc}") from None
        if labels.shape != metres.shape:
            raise InputError(f"instances {labels.shape[::-1]} do not match the depth {metres.shape[::-1]}")
        boxes = instance_boxes(labels)
        order = self.detector.choose_instances(labels, metres, self.order, boxes=boxes)[:self.max_instances]
        if not order:
            return [], metres, labels
        per_instance = self.detector.detect_instances(metres, labels, intr, instance_ids=order, boxes=boxes)
        grasps = [g for i in order for g in per_instance.get(i, [])]
        return grasps, metres, labels

    def _process(self, depth: Image, labels_msg: Image | None) -> None:
        if self._info is None:  # keep the pair until the intrinsics arrive (topics race at start-up)
            remember(self._depth, depth)
            if labels_msg is not None:
                remember(self._labels, labels_msg)
            self._warn("waiting for camera_info")
            return
        try:
            grasps, metres, labels = self.detect(depth, labels_msg)
        except InputError as exc:
            self._warn(f"frame skipped: {exc}")
            return
        except Exception as exc:  # a frame must never take the node down
            self.get_logger().error(f"frame failed: {type(exc).__name__}: {exc}")
            return
        hdr = depth.header
        array = GraspArray(header=hdr)
        poses = PoseArray(header=hdr)
        for g in sorted(grasps, key=lambda g: -g.quality):
            array.grasps.append(grasp_msg(g.rectangle, g.position, g.quaternion, g.width_m, g.quality,
                                          g.instance_id, hdr))
            poses.poses.append(pose_msg(g.position, g.quaternion))
        self.pub_grasps.publish(array)
        self.pub_poses.publish(poses)
        self.pub_markers.publish(self._markers(array))
        if self.publish_overlay and self.pub_overlay.get_subscription_count() > 0:
            self.pub_overlay.publish(image_msg(draw_grasps(metres, labels, array.grasps), contract.COLOR_ENCODING,
                                               hdr))

    @staticmethod
    def _markers(array: GraspArray) -> MarkerArray:
        markers = MarkerArray(markers=[Marker(header=array.header, action=Marker.DELETEALL)])
        for i, g in enumerate(array.grasps):
            m = Marker(header=array.header, ns="grasps", id=i, type=Marker.ARROW, action=Marker.ADD, pose=g.pose)
            m.scale.x, m.scale.y, m.scale.z = 0.05, 0.005, max(float(g.width), 0.005)
            m.color.r, m.color.g, m.color.a = 1.0 - float(g.quality), float(g.quality), 0.9
            markers.markers.append(m)
        return markers


def draw_grasps(depth_m: np.ndarray, labels: np.ndarray | None, grasps: list) -> np.ndarray:
    """Grasp rectangles (jaws red, opening green, best thickest) over the coloured depth and instances."""
    image = colourise_depth(depth_m)
    if labels is not None:
        image = instance_overlay(image, labels, alpha=0.35)
    image = np.ascontiguousarray(image)
    for rank, g in enumerate(grasps):
        c, s = math.cos(g.angle), math.sin(g.angle)
        w, h = g.rect_width / 2.0, g.rect_height / 2.0
        corners = [(g.center_u + dx * c - dy * s, g.center_v + dx * s + dy * c)
                   for dx, dy in ((-w, -h), (w, -h), (w, h), (-w, h))]
        pts = np.round(np.array(corners)).astype(np.int32)
        thickness = 2 if rank == 0 else 1
        for a, b, colour in ((0, 1, (0, 255, 0)), (1, 2, (255, 0, 0)), (2, 3, (0, 255, 0)), (3, 0, (255, 0, 0))):
            cv2.line(image, tuple(int(x) for x in pts[a]), tuple(int(x) for x in pts[b]), colour, thickness)
    return image


def main(argv: list[str] | None = None) -> int:
    return run_node(GraspDetectionNode, "grasp_detection", argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
