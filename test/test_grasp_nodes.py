"""grasp_detection (the net method, with the committed weights) + object_grasp_matching in the launched perception
graph; the default mask_geometry method runs through the whole graph in test_declutter.py."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from visualization_msgs.msg import MarkerArray

from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGraspsArray
from graspseg_nodes.capture_client import SimClient, spin_until
from graspseg_nodes.conversions import pose_arrays, time_seconds
from graspseg_ros import contract
from graspseg_ros.arm.kinematics import Pose

OVERRIDES = {"sim_bridge": {"capture_rate_hz": 0.0, "scene.num_objects": 4, "scene.type": "packed",
                            "scene.split": "test", "scene.source": "primitives", "scene.settle_time_s": 1.0},
             # this test checks the plumbing and geometry of the nodes, not the net's quality (the benchmark does):
             # a low threshold makes sure every instance yields candidates
             "grasp_detection": {"grasp_detection.method": "net", "grasp_detection.quality_threshold": 0.01}}

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def perception(module_domain_id, tmp_path_factory, launch_graph):
    with launch_graph("grasping", module_domain_id, OVERRIDES, tmp_path_factory.mktemp("grasp_logs"),
                      "grasp_test") as s:
        got: dict[str, list] = {"candidates": [], "poses": [], "markers": [], "objects": [], "selected": []}
        for key, topic, kind in (("candidates", contract.GRASP_CANDIDATES, GraspArray),
                                 ("poses", contract.GRASP_CANDIDATE_POSES, PoseArray),
                                 ("markers", contract.GRASP_MARKERS, MarkerArray),
                                 ("objects", contract.GRASPS_PER_OBJECT, ObjectGraspsArray),
                                 ("selected", contract.GRASP_SELECTED, Grasp)):
            s.node.create_subscription(kind, topic, got[key].append, 5)
        sim = SimClient(s.node, s.executor)
        assert sim.reset_client.wait_for_service(timeout_sec=60.0)
        for name in ("segmentation", "grasp_detection", "object_grasp_matching"):
            s.graph.wait_for_output(f"{name} ready", node=name, timeout=90.0)
        yield s, sim, got


def of_stamp(messages: list, stamp: float):
    return [m for m in messages if math.isclose(time_seconds(m.header.stamp), stamp, abs_tol=1e-9)]


def test_a_capture_yields_candidates_per_object_lists_and_a_selected_grasp_on_an_object(perception):
    s, sim, got = perception
    assert sim.reset(seed=5).success
    # capture again until the whole chain has answered one capture (a frame published while the perception
    # nodes are still discovering the sim is lost, as with any camera stream)
    for _ in range(10):
        cap = sim.capture()
        stamp = cap.stamp
        done = lambda: all(of_stamp(got[k], stamp) for k in ("candidates", "poses", "objects"))
        if spin_until(None, done, 6.0, s.executor):
            break
    assert done(), {k: len(v) for k, v in got.items()}
    candidates = of_stamp(got["candidates"], stamp)[-1]
    assert candidates.header.frame_id == contract.CAMERA_OPTICAL_FRAME and len(candidates.grasps) > 0
    assert len(of_stamp(got["poses"], stamp)[-1].poses) == len(candidates.grasps)
    assert [g.quality for g in candidates.grasps] == sorted((g.quality for g in candidates.grasps), reverse=True)
    camera = Pose(*pose_arrays(cap.messages["pose"].pose))
    objects = [np.array([o.pose.position.x, o.pose.position.y]) for o in cap.messages["objects"].objects]
    for g in candidates.grasps:
        position, quaternion = pose_arrays(g.pose)
        world = camera @ Pose(position, quaternion)
        assert -0.01 < world.position[2] < 0.15, world.position  # between the table top and the objects' tops
        assert min(np.linalg.norm(world.position[:2] - o) for o in objects) < 0.06
        assert world.rotation()[:, 2] @ np.array([0, 0, -1.0]) > math.cos(math.radians(30))  # approach downwards
        assert 0.0 < g.width <= 0.08 and 0.0 <= g.quality <= 1.0
    per_object = of_stamp(got["objects"], stamp)[-1]
    assert len(per_object.objects) >= 3
    with_grasps = {o.instance_id for o in per_object.objects if o.grasps}
    spin_until(None, lambda: bool(of_stamp(got["selected"], stamp)), 2.0, s.executor)
    selected = of_stamp(got["selected"], stamp)
    # a selection exists exactly when some object kept a grasp after mask matching, and it is on such an object
    # (selection rules themselves: test_matching_node.py)
    assert bool(selected) == bool(with_grasps)
    if selected:
        assert selected[-1].instance_id in with_grasps
