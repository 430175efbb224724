"""The grasp_detection node's messages: grasp candidates as the GraspArray, PoseArray and MarkerArray it publishes."""
from __future__ import annotations

from typing import Any, Sequence

from geometry_msgs.msg import PoseArray
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from graspseg_interfaces.msg import GraspArray
from graspseg_nodes.conversions import grasp_msg, pose_msg


def grasp_arrays(grasps: Sequence[Any], hdr: Header) -> tuple[GraspArray, PoseArray]:
    """The candidates (`graspseg_ros.grasping.placement.Grasp2D3D`, in the order given) as a GraspArray and the
    PoseArray of their poses, both with ``hdr``."""
    array, poses = GraspArray(header=hdr), PoseArray(header=hdr)
    for g in grasps:
        array.grasps.append(grasp_msg(g.rectangle, g.position, g.quaternion, g.width_m, g.quality, g.instance_id,
                                      hdr))
        poses.poses.append(pose_msg(g.position, g.quaternion))
    return array, poses


def grasp_markers(array: GraspArray) -> MarkerArray:
    """An arrow per grasp of ``array`` (length 5 cm, as wide as the opening, green for quality 1, red for 0), after a
    DELETEALL of the previous frame's."""
    markers = MarkerArray(markers=[Marker(header=array.header, action=Marker.DELETEALL)])
    for i, g in enumerate(array.grasps):
        m = Marker(header=array.header, ns="grasps", id=i, type=Marker.ARROW, action=Marker.ADD, pose=g.pose)
        m.scale.x, m.scale.y, m.scale.z = 0.05, 0.005, max(float(g.width), 0.005)
        m.color.r, m.color.g, m.color.a = 1.0 - float(g.quality), float(g.quality), 0.9
        markers.markers.append(m)
    return markers
