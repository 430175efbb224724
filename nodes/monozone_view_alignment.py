"""ROS 2 node ``monozone_view_alignment``: MCIGP's monozone view alignment and instance-specific grasp detection.

On ``/monozone/align_and_detect`` (std_srvs/Trigger) it runs one `graspseg_ros.mcigp.aligner.MonozoneAligner`
request through the camera I/O of `graspseg_nodes.monozone_io` and publishes ``/grasps/per_object`` (the target with
its grasps; empty when nothing is on the table), ``/grasps/selected`` and ``/grasps/selected_pose`` with the final
capture's header (the topics of ``object_grasp_matching``, so the declutter task can use either: never run both) and
``/monozone/debug``. The response lists every move and ends with the final capture's stamp (``... stamp <s>``).
Topics and services: docs/topics.md; the method: docs/monozone.md.
"""
from __future__ import annotations

import math
import time
from typing import Any

from geometry_msgs.msg import Point, PoseStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Image, RegionOfInterest
from std_srvs.srv import Trigger

from graspseg_interfaces.msg import Grasp, ObjectGrasps, ObjectGraspsArray
from graspseg_nodes.conversions import grasp_msg, image_msg
from graspseg_nodes.monozone_io import MonozoneIOConfig, RosCameraIO
from graspseg_nodes.runner import declare_settings, run_node
from graspseg_ros import contract
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.mcigp.aligner import AlignmentError, AlignmentOutcome
from graspseg_ros.mcigp.methods import build_aligner
from graspseg_ros.node_settings import NodeSettings
from graspseg_ros.settings import describe

# ISGD's detector: the chord must fit the opening less the arm's open margin; no chord search and no width refinement
# of its own (ISGD searches and fits itself: GCO's rotated inputs and turns, the opening refined on the target's mask).
SETTINGS = NodeSettings(stages=("view_alignment", "grasp_detection"),
                        configs={"": MonozoneIOConfig, "gripper.": GripperSpec},
                        defaults={"view_alignment.method": "depth", "grasp_detection.width_margin_m": 0.02,
                                  "grasp_detection.search_when_blocked": False,
                                  "grasp_detection.refine_width": False})


class MonozoneViewAlignmentNode(Node):
    def __init__(self) -> None:
        super().__init__("monozone_view_alignment")
        v = declare_settings(self, SETTINGS.infos())
        alignment, detection = SETTINGS.choice("view_alignment", v), SETTINGS.choice("grasp_detection", v)
        if alignment.method == "none":
            raise ValueError("view_alignment.method none runs no MCIGP: run grasp_detection + object_grasp_matching "
                             "instead, or choose depth, quality or fixed")
        group = ReentrantCallbackGroup()
        self.io = RosCameraIO(self, SETTINGS.config("", v), group)
        self.aligner = build_aligner(v, self.io, SETTINGS.config("gripper.", v))
        self.pub_objects = self.create_publisher(ObjectGraspsArray, contract.GRASPS_PER_OBJECT, 5)
        self.pub_selected = self.create_publisher(Grasp, contract.GRASP_SELECTED, 5)
        self.pub_selected_pose = self.create_publisher(PoseStamped, contract.GRASP_SELECTED_POSE, 5)
        self.pub_debug = self.create_publisher(Image, contract.MONOZONE_DEBUG, 2)
        self.create_service(Trigger, contract.MONOZONE_ALIGN, self._serve, callback_group=group)
        self.create_service(Trigger, contract.MONOZONE_RESET, self._reset_memory, callback_group=group)
        self.create_service(Trigger, contract.MONOZONE_AVOID_LAST, self._avoid_last, callback_group=group)
        self.get_logger().info(f"monozone_view_alignment ready: {describe(alignment.method, alignment.config)} "
                               f"alignment, {describe(detection.method, detection.config)} grasps")

    def _reset_memory(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = True, f"forgot {self.aligner.reset_memory()} target(s)"
        return response

    def _avoid_last(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.aligner.avoid_last_target()
        response.message = ("the last target is avoided until reset_memory" if response.success
                            else "no target handed out since the last reset")
        return response

    def publish(self, header: Any, outcome: AlignmentOutcome) -> None:
        out = ObjectGraspsArray(header=header)
        target = outcome.target()
        if target is not None:
            x, y, w, h = target.bbox
            entry = ObjectGrasps(instance_id=target.instance_id, pixel_count=target.pixel_count,
                                 bbox=RegionOfInterest(x_offset=x, y_offset=y, width=w, height=h))
            if math.isfinite(target.centroid_m[0]):
                entry.centroid = Point(x=target.centroid_m[0], y=target.centroid_m[1], z=target.centroid_m[2])
            for g in target.candidates:
                entry.grasps.append(self._grasp_msg(g, header, entry.instance_id))
            out.objects.append(entry)
        self.pub_objects.publish(out)
        if outcome.grasp is not None:
            msg = self._grasp_msg(outcome.grasp, header, out.objects[0].instance_id)
            self.pub_selected.publish(msg)
            self.pub_selected_pose.publish(PoseStamped(header=header, pose=msg.pose))
        self.pub_debug.publish(image_msg(outcome.debug_image(), "rgb8", header))

    @staticmethod
    def _grasp_msg(g: Any, header: Any, instance_id: int) -> Grasp:
        return grasp_msg(g.rectangle, g.position, g.quaternion, g.width_m, g.quality, instance_id, header)

    def _serve(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        started = time.monotonic()
        try:
            outcome = self.aligner.align_and_detect()
            self.publish(self.io.header(outcome.frame.stamp), outcome)
            response.success, response.message = True, outcome.message(time.monotonic() - started)
        except AlignmentError as exc:
            response.success, response.message = False, str(exc)
        except Exception as exc:  # a request must never take the node down
            response.success, response.message = False, f"{type(exc).__name__}: {exc}"
        # two call sites: rclpy refuses one call site logging at two severities ("Logger severity cannot be changed
        # between calls"), which would leave this request without a response
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().error(response.message)
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(MonozoneViewAlignmentNode, "monozone_view_alignment", argv, threads=4)


if __name__ == "__main__":
    import sys

    sys.exit(main())
