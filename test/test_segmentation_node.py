"""The segmentation node through topics in the sim, with the committed weights."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rcl_interfaces.msg import Log
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from graspseg_interfaces.srv import SegmentDepth
from graspseg_nodes.capture_client import SimClient, spin_until
from graspseg_nodes.conversions import header, image_array, image_msg, time_seconds
from graspseg_ros import contract
from graspseg_ros.camera_model import metres_to_16uc1
from graspseg_ros.segmentation.metrics import evaluate

pytestmark = pytest.mark.integration

# An uncluttered 5-object scene of held-out (test split) objects, seen from the home pose.
OVERRIDES = {"sim_bridge": {"capture_rate_hz": 0.0, "scene.num_objects": 5, "scene.type": "packed",
                            "scene.split": "test", "scene.source": "mixed", "scene.settle_time_s": 1.0},
             # a 'huge' frame must still fit through the transport to reach the node: lower the node's limit
             "segmentation": {"max_image_pixels": 1_000_000}}
# Floor for one uncluttered scene. The benchmark's mean over held-out clutter is the real measure (docs/results.md);
# one scene may lose an object to an occluded fragment or a bad split, which costs ~0.2 of F on 5 objects.
MIN_OVERLAP_F = 0.75


@pytest.fixture(scope="module")
def graph(module_domain_id, tmp_path_factory, launch_graph):
    with launch_graph("segmentation", module_domain_id, OVERRIDES, tmp_path_factory.mktemp("seg_logs"),
                      "seg_test") as s:
        sim = SimClient(s.node, s.executor)
        instances: list[Image] = []
        s.node.create_subscription(Image, contract.SEG_INSTANCES, instances.append,
                                   QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
        logs: list[Log] = []
        s.node.create_subscription(Log, "/rosout", logs.append, 50)
        segment = s.node.create_client(SegmentDepth, contract.SEGMENT_SERVICE)
        assert segment.wait_for_service(timeout_sec=90.0), "segmentation did not come up"
        yield s.graph, s.node, s.executor, sim, instances, logs, segment


def test_segments_a_sim_scene_through_topics(graph):
    g, node, executor, sim, instances, logs, segment = graph
    assert sim.reset(seed=3).success
    # capture again until the node answers one (a frame published before the node's subscription has matched the
    # sim's publisher is lost, as with any camera stream)
    for _ in range(10):
        cap = sim.capture()
        got = lambda: any(math.isclose(time_seconds(m.header.stamp), cap.stamp, abs_tol=1e-9) for m in instances)
        if spin_until(None, got, 5.0, executor):
            break
    assert got(), "no instances for any of 10 captures"
    msg = next(m for m in instances if math.isclose(time_seconds(m.header.stamp), cap.stamp, abs_tol=1e-9))
    assert msg.encoding == "mono16" and msg.header.frame_id == contract.CAMERA_OPTICAL_FRAME
    assert (msg.width, msg.height) == (640, 480)
    labels = np.array(image_array(msg)).astype(np.int64)
    truth = cap.instances.astype(np.int64)
    visible = len(np.unique(truth[truth > 0]))
    found = len(np.unique(labels[labels > 0]))
    assert abs(found - visible) <= 1, (found, visible)
    scores = evaluate(labels, truth)
    assert scores["overlap_F"] >= MIN_OVERLAP_F, scores


def test_service_accepts_16uc1_millimetres_and_agrees_with_32fc1(graph):
    g, node, executor, sim, instances, logs, segment = graph
    cap = sim.capture()
    request = SegmentDepth.Request(depth=cap.messages["depth"], camera_info=cap.messages["depth_info"])
    metres = sim.call(segment, request, 30.0)
    millimetres = image_msg(metres_to_16uc1(cap.depth), "16UC1", cap.messages["depth"].header)
    mm = sim.call(segment, SegmentDepth.Request(depth=millimetres, camera_info=cap.messages["depth_info"]), 30.0)
    assert metres.success and mm.success, (metres.message, mm.message)
    a = np.array(image_array(metres.instances)).astype(np.int64)
    b = np.array(image_array(mm.instances)).astype(np.int64)
    assert abs(int(metres.num_instances) - int(mm.num_instances)) <= 1
    assert evaluate(b, a)["overlap_F"] > 0.9
    assert metres.network_ms > 0 and metres.clustering_ms > 0


@pytest.mark.parametrize("case", ["encoding", "size", "all_nan", "huge"])
def test_bad_frames_are_skipped_with_a_warning_and_the_node_keeps_running(graph, case):
    g, node, executor, sim, instances, logs, segment = graph
    info = sim.capture().messages["depth_info"]
    if case == "encoding":
        bad = image_msg(np.zeros((480, 640, 3), np.uint8), "rgb8", header("x", 1.0))
    elif case == "size":
        bad = image_msg(np.full((240, 320), 0.5, np.float32), "32FC1", header("x", 1.0))
    elif case == "all_nan":
        bad = image_msg(np.full((480, 640), np.nan, np.float32), "32FC1", header("x", 1.0))
    else:
        bad = image_msg(np.full((1024, 1280), 0.5, np.float32), "32FC1", header("x", 1.0))
    response = sim.call(segment, SegmentDepth.Request(depth=bad, camera_info=info), 30.0)
    assert not response.success and response.message
    pub = node.create_publisher(Image, contract.DEPTH_IMAGE, 5)
    assert spin_until(None, lambda: pub.get_subscription_count() > 0, 10.0, executor)
    logs.clear()
    skipped = lambda: any(l.name == "segmentation" and "frame skipped" in l.msg for l in logs)
    for _ in range(20):  # a stream: a best-effort subscriber that has not matched yet drops the first frames
        pub.publish(bad)
        if spin_until(None, skipped, 0.75, executor):
            break
    assert skipped(), [l.msg for l in logs]
    node.destroy_publisher(pub)
    before = len(instances)
    sim.capture()
    assert spin_until(None, lambda: len(instances) > before, 30.0, executor), "no output after a bad frame"
    assert g.is_running()
