"""ROS 2 node ``object_grasp_matching``: grasp candidates -> objects, and the one grasp to execute.

Subscribes ``/grasps/candidates``, ``/segmentation/instances`` and the depth + CameraInfo (for 3D centroids);
frames are paired by stamp (CameraInfo: `camera_info_store`; a message that ages out unpaired is logged). Invalid
candidates (`graspseg_ros.matching.validity`) and instances under ``instances.min_pixels`` are left out with a
warning. Runs the ``matching`` stage (``matching.method``: the object each grasp is on) and the ``selection`` stage
(``selection.method``: the grasp to execute) of `graspseg_ros.perception.pipeline`. Publishes
``/grasps/per_object`` (ObjectGraspsArray, best grasp first per object), ``/grasps/selected`` (Grasp) and
``/grasps/selected_pose`` (PoseStamped). An empty scene gives an empty, well-formed ObjectGraspsArray and no
selection.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, RegionOfInterest

from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGrasps, ObjectGraspsArray
from graspseg_nodes.camera_info_store import CameraInfoStore, camera_info_qos
from graspseg_nodes.conversions import depth_frame, grasp_candidates, instance_labels, remember, unpaired_warning
from graspseg_nodes.io_settings import ImageInputConfig
from graspseg_nodes.runner import ThrottledWarnings, declare_settings, frame_or_none, run_node
from graspseg_ros import contract
from graspseg_ros.matching.validity import InstanceFilterConfig, describe_problems, drop_small_instances
from graspseg_ros.node_settings import NodeSettings
from graspseg_ros.perception.frame import Frame
from graspseg_ros.perception.pipeline import PerceptionPipeline
from graspseg_ros.settings import describe

SETTINGS = NodeSettings(stages=("matching", "selection"),
                        configs={"": ImageInputConfig, "instances.": InstanceFilterConfig})
TOPICS = {"grasps": contract.GRASP_CANDIDATES, "labels": contract.SEG_INSTANCES, "depth": contract.DEPTH_IMAGE}


class ObjectGraspMatchingNode(Node):
    def __init__(self) -> None:
        super().__init__("object_grasp_matching")
        v = declare_settings(self, SETTINGS.infos())
        matching, selection = SETTINGS.choice("matching", v), SETTINGS.choice("selection", v)
        self.pipeline = PerceptionPipeline(None, None, matching.build(), selection.build())
        self.max_pixels = SETTINGS.config("", v).max_image_pixels
        self.min_instance_pixels = SETTINGS.config("instances.", v).min_pixels
        self._stores: dict[str, OrderedDict[float, Any]] = {k: OrderedDict() for k in TOPICS}
        self._warn = ThrottledWarnings(self)
        self._infos = CameraInfoStore(self._warn)
        self._unpaired = {k: unpaired_warning(self._warn, t, " and ".join(o for o in TOPICS.values() if o != t))
                          for k, t in TOPICS.items()}
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(GraspArray, contract.GRASP_CANDIDATES, lambda m: self._on("grasps", m), 5)
        self.create_subscription(Image, contract.SEG_INSTANCES, lambda m: self._on("labels", m), 5)
        self.create_subscription(Image, contract.DEPTH_IMAGE, lambda m: self._on("depth", m), sensor)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, camera_info_qos())
        self.pub_objects = self.create_publisher(ObjectGraspsArray, contract.GRASPS_PER_OBJECT, 5)
        self.pub_selected = self.create_publisher(Grasp, contract.GRASP_SELECTED, 5)
        self.pub_selected_pose = self.create_publisher(PoseStamped, contract.GRASP_SELECTED_POSE, 5)
        self.get_logger().info(f"object_grasp_matching ready: {describe(matching.method, matching.config)} matching, "
                               f"{describe(selection.method, selection.config)} selection")

    def _on_info(self, msg: CameraInfo) -> None:
        first = not self._infos
        self._infos.add(msg)
        if first:  # frames that came before the first camera_info are still waiting
            for stamp in list(self._stores["grasps"]):
                self._try(stamp)

    def _on(self, key: str, msg: Any) -> None:
        self._try(remember(self._stores[key], msg, dropped=self._unpaired[key]))

    def _try(self, stamp: float) -> None:
        """Process the frame of ``stamp`` once its candidates, instances, depth and a camera_info are all in."""
        if not all(stamp in s for s in self._stores.values()):
            return
        if not self._infos:
            self._warn("waiting for camera_info")
            return
        grasps, labels, depth = (self._stores[k].pop(stamp) for k in ("grasps", "labels", "depth"))
        frame_or_none(self, self._warn, lambda: self.process(grasps, labels, depth))

    def process(self, grasps: GraspArray, labels_msg: Image, depth: Image) -> ObjectGraspsArray:
        """Match, summarise, select and publish one frame; returns the per-object message."""
        metres, intr = depth_frame(depth, self._infos.for_image(depth), self.max_pixels)
        labels, small = drop_small_instances(instance_labels(labels_msg, metres.shape), self.min_instance_pixels)
        if small:
            self._warn(f"{small} instances of fewer than {self.min_instance_pixels} px ignored: too small to be "
                       "objects (instances.min_pixels)", key="small instances")
        candidates, problems = grasp_candidates(grasps.grasps)
        if problems:  # each left out on its own: the valid candidates of the frame are matched as before
            self._warn(describe_problems(problems, len(grasps.grasps)), key="invalid candidates")
        objects = self.pipeline.match(Frame(metres, intr), labels, candidates)
        out = ObjectGraspsArray(header=grasps.header)
        for obj in objects:
            x, y, w, h = obj.bbox
            entry = ObjectGrasps(instance_id=int(obj.instance_id), pixel_count=int(obj.pixel_count),
                                 bbox=RegionOfInterest(x_offset=int(x), y_offset=int(y), width=int(w), height=int(h)))
            if np.all(np.isfinite(obj.centroid_m)):
                entry.centroid = Point(x=float(obj.centroid_m[0]), y=float(obj.centroid_m[1]),
                                       z=float(obj.centroid_m[2]))
            for c in obj.grasps:
                c.msg.instance_id = int(obj.instance_id)
                entry.grasps.append(c.msg)
            out.objects.append(entry)
        self.pub_objects.publish(out)
        choice = self.pipeline.select(objects)
        if choice is not None:
            msg = choice.grasp.msg
            self.pub_selected.publish(msg)
            self.pub_selected_pose.publish(PoseStamped(header=msg.header, pose=msg.pose))
        return out


def main(argv: list[str] | None = None) -> int:
    return run_node(ObjectGraspMatchingNode, "object_grasp_matching", argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
