"""monozone_view_alignment through topics in the sim: D-MVA (and Q-MVA, on the default grasp net's quality map) moves
the camera onto an object and the instance-specific grasp lands on the object at the aligned view's centre."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from graspseg_interfaces.msg import Grasp, ObjectGraspsArray
from graspseg_nodes.capture_client import SimClient, spin_until
from graspseg_nodes.conversions import image_array, time_seconds
from graspseg_ros import contract

pytestmark = pytest.mark.integration

OVERRIDES = {"sim_bridge": {"scene": {"num_objects": 1}, "camera": {"width_px": 320, "height_px": 240}}}


@pytest.mark.parametrize("alignment", ["depth", "quality"])
def test_alignment_moves_the_camera_and_grasps_the_centre_object(alignment, domain_id, tmp_path, launch_graph):
    overrides = {**OVERRIDES, "monozone_view_alignment": {"view_alignment": {"monozone_size_px": 112,
                                                                             "method": alignment}}}
    with launch_graph("monozone", domain_id, overrides, tmp_path / "logs", "mva_test") as s:
        got: dict[str, list] = {"selected": [], "objects": [], "pose": [], "gt": []}
        best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        s.node.create_subscription(Grasp, contract.GRASP_SELECTED, got["selected"].append, 5)
        s.node.create_subscription(ObjectGraspsArray, contract.GRASPS_PER_OBJECT, got["objects"].append, 5)
        s.node.create_subscription(PoseStamped, contract.CAMERA_POSE, got["pose"].append, 20)
        s.node.create_subscription(Image, contract.GT_INSTANCES, got["gt"].append, best_effort)
        sim = SimClient(s.node, s.executor)
        s.graph.wait_for_output("monozone_view_alignment ready", node="monozone_view_alignment", timeout=120)
        # three boxes side by side, off the view's centre; the tallest is the target
        assert sim.reset(scene_type="packed", num_objects=3, seed=2, object_source="primitives", split="train").success
        start = sim.capture()
        client = s.node.create_client(Trigger, contract.MONOZONE_ALIGN)
        assert client.wait_for_service(timeout_sec=60)
        response = sim.call(client, Trigger.Request(), 120)
        assert response.success, response.message
        stamp = float(response.message.rsplit(" ", 1)[-1])
        assert "global move 1" in response.message
        assert alignment == "depth" or "quality" in response.message  # Q-MVA's move on the quality map

        def of_stamp(key: str) -> list:
            return [m for m in got[key] if math.isclose(time_seconds(m.header.stamp), stamp, abs_tol=2e-6)]

        assert spin_until(s.node, lambda: of_stamp("objects") and of_stamp("pose") and of_stamp("gt"), 20,
                          s.executor)
        (objects,) = of_stamp("objects")
        assert len(objects.objects) == 1
        moved = np.array([of_stamp("pose")[0].pose.position.x, of_stamp("pose")[0].pose.position.y])
        home = np.array([start.messages["pose"].pose.position.x, start.messages["pose"].pose.position.y])
        assert np.linalg.norm(moved - home) > 0.01  # the camera moved parallel to the table
        assert "grasp;" in response.message or response.message.startswith("grasp")
        assert spin_until(s.node, lambda: of_stamp("selected"), 5, s.executor)
        grasp = of_stamp("selected")[0]
        gt = np.asarray(image_array(of_stamp("gt")[0]))
        h, w = gt.shape
        centre_label = int(np.bincount(gt[h // 2 - 3:h // 2 + 4, w // 2 - 3:w // 2 + 4].ravel()).argmax())
        assert centre_label > 0  # the aligned view looks at an object
        u, v = int(round(grasp.center_u)), int(round(grasp.center_v))
        assert gt[v, u] == centre_label  # and the grasp is on it
        assert 0.0 < grasp.width <= 0.08 and grasp.header.frame_id == contract.CAMERA_OPTICAL_FRAME
