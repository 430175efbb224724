"""object_grasp_matching through topics, fed hand-made frames (no sim, no weights needed)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGraspsArray
from graspseg_nodes.capture_client import spin_until
from graspseg_nodes.conversions import camera_info_msg, header, image_msg
from graspseg_ros import contract
from graspseg_ros.launch import graph_from_dict
from matching_scenes import INTR, grasp, matching_inputs, scene

pytestmark = pytest.mark.integration



@pytest.fixture(scope="module")
def matcher(module_domain_id, launch_graph, request):
    graph = graph_from_dict({"nodes": [{"name": "object_grasp_matching", "executable": "object_grasp_matching",
                                        "params": ["object_grasp_matching.yaml"], "required": True}]})
    with launch_graph(graph, module_domain_id, None, None, "matching_test") as s:
        objects: list[ObjectGraspsArray] = []
        selected: list[Grasp] = []
        poses: list[PoseStamped] = []
        s.node.create_subscription(ObjectGraspsArray, contract.GRASPS_PER_OBJECT, objects.append, 5)
        s.node.create_subscription(Grasp, contract.GRASP_SELECTED, selected.append, 5)
        s.node.create_subscription(PoseStamped, contract.GRASP_SELECTED_POSE, poses.append, 5)
        pubs = matching_inputs(s.node, s.executor)
        yield s, pubs, objects, selected, poses


def publish_frame(pubs, stamp: float, grasps: list, depth: np.ndarray, labels: np.ndarray) -> None:
    hdr = header(contract.CAMERA_OPTICAL_FRAME, stamp)
    pubs["info"].publish(camera_info_msg(INTR, hdr))
    pubs["depth"].publish(image_msg(depth, "32FC1", hdr))
    pubs["labels"].publish(image_msg(labels, "mono16", hdr))
    pubs["grasps"].publish(GraspArray(header=hdr, grasps=grasps))


def stream_until(s, pubs, frame: tuple, done, timeout: float = 20.0) -> bool:
    """Publish the frame every 0.3 s (a camera streams; best-effort subscribers may drop one) until ``done()``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        publish_frame(pubs, *frame)
        if spin_until(None, done, 0.3, s.executor):
            return True
    return False


def stamped(messages: list, sec: int) -> list:
    """The messages whose header carries stamp ``sec``: a frame streamed by an earlier test may still be in flight."""
    return [m for m in messages if m.header.stamp.sec == sec]


def test_grasps_are_assigned_by_mask_and_the_isolated_object_is_selected(matcher):
    s, pubs, objects, selected, poses = matcher
    depth, labels = scene()
    hdr = header(contract.CAMERA_OPTICAL_FRAME, 5.0)
    candidates = [
        grasp(30, 55, 0.0, 26, 0.6, hdr),      # across object 1 (isolated): jaws beside it on the table
        grasp(100, 55, 0.0, 26, 0.9, hdr),     # across object 2, but the right jaw lands on object 3: rejected
        grasp(121, 55, math.pi / 2, 36, 0.8, hdr),  # along object 3's column, jaws above and below it: object 3
    ]
    assert stream_until(s, pubs, (5.0, candidates, depth, labels),
                        lambda: bool(objects) and bool(selected) and bool(poses))
    assert stamped(objects, 5) == objects and stamped(selected, 5) == selected  # only this frame was published
    per_object = {o.instance_id: o for o in objects[-1].objects}
    assert sorted(per_object) == [1, 2, 3]
    assert [g.center_u for g in per_object[1].grasps] == [30]
    assert per_object[2].grasps == []
    assert [g.center_u for g in per_object[3].grasps] == [121]
    box = per_object[1].bbox
    assert (box.x_offset, box.y_offset, box.width, box.height) == (20, 40, 20, 30)
    assert per_object[1].pixel_count == 600 and per_object[1].centroid.z == pytest.approx(0.55, abs=1e-3)
    assert selected[-1].instance_id == 1 and selected[-1].center_u == 30  # isolated first, although quality 0.6
    assert poses[-1].header.frame_id == contract.CAMERA_OPTICAL_FRAME


def test_empty_scene_gives_an_empty_well_formed_result_and_no_selection(matcher):
    s, pubs, objects, selected, poses = matcher
    depth = np.full((120, 160), 0.6, np.float32)
    labels = np.zeros((120, 160), np.uint16)
    assert stream_until(s, pubs, (6.0, [], depth, labels), lambda: bool(stamped(objects, 6)))
    assert all(o.objects == [] for o in stamped(objects, 6))
    spin_until(None, lambda: bool(stamped(selected, 6)), 1.0, s.executor)
    assert stamped(selected, 6) == []


def test_mismatched_frames_are_skipped_and_the_node_keeps_going(matcher):
    s, pubs, objects, selected, poses = matcher
    depth, labels = scene()
    publish_frame(pubs, 7.0, [], depth, labels[:60])  # labels of the wrong size: skipped with a warning
    spin_until(None, lambda: bool(stamped(objects, 7)), 2.0, s.executor)
    assert stamped(objects, 7) == []
    assert stream_until(s, pubs, (8.0, [], depth, labels), lambda: bool(stamped(objects, 8)))
    assert s.graph.is_running()
