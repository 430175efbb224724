"""ROS 2 node ``segmentation``: unseen-object instance segmentation from depth (Fast UOIS).

Subscribes a depth image (32FC1 metres or 16UC1 millimetres), its CameraInfo and, optionally, the colour image for
the overlay; publishes ``/segmentation/instances`` (mono16, 0 = not an object, 1..K, header copied from the depth)
and ``/segmentation/overlay`` (rgb8). ``/segmentation/segment`` (graspseg_interfaces/SegmentDepth) segments one
depth image on request. Subscriptions are best-effort so they connect to reliable and best-effort drivers alike;
only the newest frame is kept, so a slow CPU drops frames instead of queueing them.
"""
from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from graspseg_interfaces.srv import SegmentDepth
from graspseg_nodes.runner import ThrottledWarnings, declare_parameters, run_node
from graspseg_nodes.conversions import InputError, depth_frame, image_array, image_msg
from graspseg_ros import contract
from graspseg_ros.camera_model import backproject
from graspseg_ros.paths import resolve_weights
from graspseg_ros.precision import precision_name
from graspseg_ros.segmentation.clustering import TUNED_CLUSTERING
from graspseg_ros.segmentation.segmenter import (DEFAULT_WEIGHTS, FastUOISSegmenter, SegmentationResult,
                                                 segmenter_settings)
from graspseg_ros.segmentation.table_plane import TablePlaneConfig
from graspseg_ros.visualization import colourise_depth, instance_overlay


PARAMETERS: dict[str, Any] = {
    "weights": "",  # '' = the shipped weights/fast_uois_lowres.pt; a bare shipped name (fast_uois.pt) or a path
    "inference_width": 0,  # px; 0 = the checkpoint's size (metadata inference_size, else input_size)
    "inference_height": 0,
    "kernel_size": 13,  # k of the adaptive seeding's max-pooling
    # clustering: TUNED_CLUSTERING (chosen on validation views; the paper's values in docs/segmentation.md)
    "sigma": TUNED_CLUSTERING.sigma,  # m, mean-shift bandwidth (the paper: 0.02)
    "merge_radius": TUNED_CLUSTERING.merge_radius,  # m: modes closer than this are one instance (the paper: 0.05)
    "seeding": "adaptive",  # adaptive | distance | random (the baselines)
    "seed_spacing": TUNED_CLUSTERING.seed_spacing,  # m: seeds closer than this in vote space are dropped (paper: 0)
    "density_spread": TUNED_CLUSTERING.density_spread,  # m: unsteady votes leave the density (the paper: 0)
    "unsteady_weight": TUNED_CLUSTERING.unsteady_weight,  # weight of unsteady votes in the density (0 = left out)
    "min_cluster_fraction": 500.0 / (640 * 480),  # clusters smaller than this share of the image are dropped
    "label_upsampling": "depth",  # depth (near label borders: the nearest working pixel in 3D) | nearest
    # object pixels within table_margin_m of the table plane (RANSAC on the net's table pixels) become background
    "table_margin_m": TablePlaneConfig.margin_m,  # m; 0 = off (the paper has no such step)
    "table_inlier_m": TablePlaneConfig.inlier_m,  # m, RANSAC inlier threshold
    "table_ransac_iterations": TablePlaneConfig.iterations,
    "threads": 2,
    "precision": "auto",  # auto (bf16 only where the CPU has native bf16) | bf16 | fp32
    "network_graph": "auto",  # auto (oneDNN-fused graph in float32, else eager) | fused | eager
    "max_image_pixels": 4096 * 3072,
    "publish_overlay": True,
}


class SegmentationNode(Node):
    def __init__(self) -> None:
        super().__init__("segmentation")
        v = declare_parameters(self, PARAMETERS)
        path = str(resolve_weights(v["weights"], DEFAULT_WEIGHTS))
        started = time.monotonic()
        self.segmenter = FastUOISSegmenter(path, **segmenter_settings(v))
        if self.segmenter.network_graph_note:
            self.get_logger().warning(self.segmenter.network_graph_note)
        if self.segmenter.padded:
            width, height = self.segmenter.inference_size
            self.get_logger().warning(
                f"inference size {width}x{height} is not a multiple of {self.segmenter.model.config.multiple}: the "
                f"network pads it, which costs accuracy at the border (docs/segmentation.md)")
        self.max_pixels = int(v["max_image_pixels"])
        self.publish_overlay = bool(v["publish_overlay"])
        self._info: CameraInfo | None = None
        self._color: Image | None = None
        self._warn = ThrottledWarnings(self)
        self._waiting: Image | None = None
        latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Image, contract.DEPTH_IMAGE, self._on_depth, latest)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, latest)
        self.create_subscription(Image, contract.COLOR_IMAGE, self._on_color, latest)
        self.pub_instances = self.create_publisher(Image, contract.SEG_INSTANCES, 5)
        self.pub_overlay = self.create_publisher(Image, contract.SEG_OVERLAY, 5)
        self.create_service(SegmentDepth, contract.SEGMENT_SERVICE, self._on_request)
        self.get_logger().info(f"segmentation ready: {path} at {self.segmenter.inference_size[0]}x"
                               f"{self.segmenter.inference_size[1]} in {precision_name(self.segmenter.bf16)}, "
                               f"{v['seeding']} seeding, k={v['kernel_size']}, table margin "
                               f"{1e3 * float(v['table_margin_m']):.1f} mm, {self.segmenter.network_graph_used} graph "
                               f"(loaded in {time.monotonic() - started:.1f} s)")

    def _on_info(self, msg: CameraInfo) -> None:
        first = self._info is None
        self._info = msg
        if first and self._waiting is not None:  # a frame that came before the first camera_info
            waiting, self._waiting = self._waiting, None
            self._on_depth(waiting)

    def _on_color(self, msg: Image) -> None:
        self._color = msg

    def segment(self, depth: Image, info: CameraInfo | None) -> tuple[Image, SegmentationResult, np.ndarray]:
        """Instances of one depth frame as a mono16 image with the depth's header; raises InputError."""
        metres, intr = depth_frame(depth, info, self.max_pixels)
        result = self.segmenter.segment(backproject(metres, intr))
        return image_msg(result.labels, contract.INSTANCE_ENCODING, depth.header), result, metres

    def _on_depth(self, msg: Image) -> None:
        if self._info is None:  # keep the newest frame until the intrinsics arrive (topics race at start-up)
            self._waiting = msg
            self._warn("waiting for camera_info")
            return
        try:
            instances, result, metres = self.segment(msg, self._info)
        except InputError as exc:
            self._warn(f"frame skipped: {exc}")
            return
        except Exception as exc:  # a frame must never take the node down
            self.get_logger().error(f"frame failed: {type(exc).__name__}: {exc}")
            return
        self.pub_instances.publish(instances)
        t = result.timings
        self.get_logger().debug(f"{result.num_instances} instances; network {t['network']:.0f} ms, clustering "
                                f"{t['clustering']:.0f} ms, post {t['postprocess']:.0f} ms")
        if self.publish_overlay and self.pub_overlay.get_subscription_count() > 0:
            self.pub_overlay.publish(image_msg(self._overlay(result.labels, metres), contract.COLOR_ENCODING,
                                               msg.header))

    def _overlay(self, labels: np.ndarray, metres: np.ndarray) -> np.ndarray:
        background = None
        if self._color is not None and self._color.encoding in ("rgb8", "bgr8"):
            try:
                background = np.array(image_array(self._color))
                if self._color.encoding == "bgr8":
                    background = background[..., ::-1]
            except ValueError:
                background = None
        if background is None:
            background = colourise_depth(metres)
        return instance_overlay(background, labels)

    def _on_request(self, request: SegmentDepth.Request, response: SegmentDepth.Response) -> SegmentDepth.Response:
        info = request.camera_info if request.camera_info.width else self._info
        try:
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
