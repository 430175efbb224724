"""The three-object scene of the matching node tests and a grasp candidate on it (a helper module, not a test)."""
from __future__ import annotations

import numpy as np

from sensor_msgs.msg import CameraInfo, Image

from graspseg_interfaces.msg import Grasp, GraspArray
from graspseg_nodes.capture_client import spin_until
from graspseg_nodes.conversions import grasp_msg
from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.rectangles import GraspRectangle

INTR = CameraIntrinsics.realsense_d435(160, 120)


def scene() -> tuple[np.ndarray, np.ndarray]:
    """Table at 0.6 m; object 1 alone on the left, objects 2 and 3 side by side on the right (3 is nearer)."""
    depth = np.full((120, 160), 0.6, np.float32)
    labels = np.zeros((120, 160), np.uint16)
    for label, (r0, r1, c0, c1), z in ((1, (40, 70, 20, 40), 0.55), (2, (40, 70, 90, 110), 0.56),
                                       (3, (40, 70, 111, 131), 0.54)):
        labels[r0:r1, c0:c1] = label
        depth[r0:r1, c0:c1] = z
    return depth, labels


def grasp(u: float, v: float, angle: float, width: float, quality: float, hdr) -> Grasp:
    """A candidate with rectangle (u, v, angle, width px), 8 px jaws, 3 cm wide, 0.55 m down, of ``quality``."""
    return grasp_msg(GraspRectangle(u, v, angle, width, 8.0, quality), (0.0, 0.0, 0.55), (1.0, 0.0, 0.0, 0.0),
                     0.03, quality, -1, hdr)


def matching_inputs(node, executor) -> dict:
    """Publishers of the matching node's four inputs on ``node``, once the node has subscribed to all of them."""
    pubs = {"grasps": node.create_publisher(GraspArray, contract.GRASP_CANDIDATES, 5),
            "labels": node.create_publisher(Image, contract.SEG_INSTANCES, 10),
            "depth": node.create_publisher(Image, contract.DEPTH_IMAGE, 5),
            "info": node.create_publisher(CameraInfo, contract.DEPTH_INFO, 5)}
    assert spin_until(None, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60.0, executor), \
        "matching node did not come up"
    return pubs
