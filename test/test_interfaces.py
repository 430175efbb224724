"""Tests for the graspseg_interfaces ROS 2 interface package (msg_defs/).

The package must have been built and installed into the venv running pytest:

    bash scripts/build_interfaces.sh /tmp/probe-venv

These tests never skip: without the built package they fail and say so.
The ROS part runs two nodes in one process on a private domain id (100..200)
with discovery limited to localhost.
"""

from __future__ import annotations

import importlib
import math
import os
import time
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import pytest

BUILD_HINT = (
    "graspseg_interfaces is not built/installed in this Python ({exc}). "
    "Run: bash scripts/build_interfaces.sh <venv-dir> (e.g. /tmp/probe-venv), "
    "then rerun the tests with <venv-dir>/bin/python -m pytest."
)

MSG_NAMES = (
    "Grasp", "GraspArray", "ObjectGrasps", "ObjectGraspsArray",
    "GripperCommand", "GripperState", "SimObject", "SimObjectArray",
)
SRV_NAMES = ("ResetScene", "SegmentDepth")
ACTION_NAMES = ("ExecuteGrasp", "MoveCamera")

# Expected field name -> ROS type, in declaration order: the interface contract.
EXPECTED_FIELDS: dict[str, dict[str, str]] = {
    "msg.Grasp": {
        "header": "std_msgs/Header", "pose": "geometry_msgs/Pose",
        "width": "float", "quality": "float", "instance_id": "int32",
        "center_u": "float", "center_v": "float", "angle": "float",
        "rect_width": "float", "rect_height": "float",
    },
    "msg.GraspArray": {
        "header": "std_msgs/Header",
        "grasps": "sequence<graspseg_interfaces/Grasp>",
    },
    "msg.ObjectGrasps": {
        "instance_id": "int32", "bbox": "sensor_msgs/RegionOfInterest",
        "centroid": "geometry_msgs/Point", "pixel_count": "uint32",
        "grasps": "sequence<graspseg_interfaces/Grasp>",
    },
    "msg.ObjectGraspsArray": {
        "header": "std_msgs/Header",
        "objects": "sequence<graspseg_interfaces/ObjectGrasps>",
    },
    "msg.GripperCommand": {"width": "double", "max_effort": "double"},
    "msg.GripperState": {
        "header": "std_msgs/Header", "width": "double", "target_width": "double",
        "contact": "boolean", "moving": "boolean",
    },
    "msg.SimObject": {
        "body_id": "int32", "label": "uint16", "name": "string", "source": "string",
        "split": "string", "pose": "geometry_msgs/Pose",
        "local_aabb_min": "geometry_msgs/Point", "local_aabb_max": "geometry_msgs/Point",
    },
    "msg.SimObjectArray": {
        "header": "std_msgs/Header",
        "objects": "sequence<graspseg_interfaces/SimObject>",
    },
    "srv.ResetScene.Request": {
        "scene_type": "string", "num_objects": "uint32", "seed": "int64",
        "object_source": "string", "objects_dir": "string", "split": "string", "max_rest_width": "double",
    },
    "srv.ResetScene.Response": {
        "success": "boolean", "message": "string",
        "objects": "sequence<graspseg_interfaces/SimObject>",
    },
    "srv.SegmentDepth.Request": {
        "depth": "sensor_msgs/Image", "camera_info": "sensor_msgs/CameraInfo",
    },
    "srv.SegmentDepth.Response": {
        "success": "boolean", "message": "string", "instances": "sensor_msgs/Image", "num_instances": "uint32",
        "network_ms": "float", "clustering_ms": "float", "postprocess_ms": "float",
    },
    "action.ExecuteGrasp.Goal": {
        "grasp": "graspseg_interfaces/Grasp", "place_back": "boolean", "plan_only": "boolean",
    },
    "action.ExecuteGrasp.Result": {
        "success": "boolean", "failure_reason": "string", "message": "string",
        "os_score": "float", "oe_score": "float",
        "planning_time": "float", "execution_time": "float",
    },
    "action.ExecuteGrasp.Feedback": {"state": "string", "elapsed": "float"},
    "action.MoveCamera.Goal": {
        "target": "geometry_msgs/PoseStamped", "position_tolerance": "float",
    },
    "action.MoveCamera.Result": {
        "success": "boolean", "message": "string",
        "reached": "geometry_msgs/PoseStamped",
        "position_error": "float", "orientation_error": "float",
    },
    "action.MoveCamera.Feedback": {"state": "string"},
}

EXPECTED_REASONS = {
    "REASON_NONE": "",
    "REASON_NO_IK": "no_ik",
    "REASON_UNREACHABLE": "unreachable",
    "REASON_COLLISION": "collision_on_approach",
    "REASON_EMPTY_GRASP": "empty_grasp",
    "REASON_SLIP": "slip_while_carrying",
    "REASON_TIMEOUT": "timeout",
    "REASON_INVALID_GOAL": "invalid_goal",
    "REASON_STUCK_IN_HAND": "stuck_in_hand",
    "REASON_CANCELED": "canceled",
}


def _import_or_fail(name: str) -> ModuleType:
    """Import module `name`, failing the test with the build hint if it is absent."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        reason = str(exc)
    pytest.fail(BUILD_HINT.format(exc=reason), pytrace=False)


@pytest.fixture(scope="module")
def gi() -> dict[str, ModuleType]:
    """The graspseg_interfaces msg/srv/action modules."""
    return {kind: _import_or_fail(f"graspseg_interfaces.{kind}")
            for kind in ("msg", "srv", "action")}


def _resolve(gi: dict[str, ModuleType], dotted: str) -> Any:
    """'msg.Grasp' / 'action.ExecuteGrasp.Goal' -> the class."""
    kind, *names = dotted.split(".")
    obj: Any = gi[kind]
    for name in names:
        obj = getattr(obj, name)
    return obj


def _make_grasp(gi: dict[str, ModuleType], k: int = 0) -> Any:
    """A fully filled Grasp; values depend on k so different grasps differ."""
    g = gi["msg"].Grasp()
    g.header.frame_id = "camera_color_optical_frame"
    g.header.stamp.sec = 12
    g.header.stamp.nanosec = 345_000_000
    g.pose.position.x = 0.1 + k
    g.pose.position.y = -0.2
    g.pose.position.z = 0.55
    # Unit quaternion, 180 deg about x.
    g.pose.orientation.x = 1.0
    g.pose.orientation.w = 0.0
    g.width = 0.045
    g.quality = 0.875
    g.instance_id = 3 + k
    g.center_u = 320.5
    g.center_v = 240.25
    g.angle = math.pi / 6
    g.rect_width = 42.0
    g.rect_height = 12.5
    return g


# --------------------------------------------------------------------------- static


def test_every_interface_imports_with_type_support(gi: dict[str, ModuleType]) -> None:
    from rclpy.type_support import check_for_type_support

    classes = [getattr(gi["msg"], n) for n in MSG_NAMES]
    for n in SRV_NAMES:
        srv = getattr(gi["srv"], n)
        classes += [srv, srv.Request, srv.Response]
    for n in ACTION_NAMES:
        act = getattr(gi["action"], n)
        classes += [act, act.Goal, act.Result, act.Feedback]
    for cls in classes:
        check_for_type_support(cls)  # loads the C type support; raises if missing
        assert cls._TYPE_SUPPORT is not None, cls
    assert len(classes) == len(MSG_NAMES) + 3 * len(SRV_NAMES) + 4 * len(ACTION_NAMES)


@pytest.mark.parametrize("dotted", sorted(EXPECTED_FIELDS))
def test_fields_and_types_match_contract(gi: dict[str, ModuleType], dotted: str) -> None:
    fields = _resolve(gi, dotted).get_fields_and_field_types()
    assert list(fields.items()) == list(EXPECTED_FIELDS[dotted].items())


def test_grasp_filled_and_field_types(gi: dict[str, ModuleType]) -> None:
    g = _make_grasp(gi)
    assert g.header.frame_id == "camera_color_optical_frame"
    assert (g.pose.position.x, g.width, g.instance_id) == (0.1, 0.045, 3)
    assert isinstance(g.instance_id, int) and isinstance(g.quality, float)
    # float32 fields reject values outside float32 range, int32 outside int32 range.
    checked = gi["msg"].Grasp(check_fields=True)
    with pytest.raises(AssertionError):
        checked.width = 1e39
    with pytest.raises(AssertionError):
        checked.instance_id = 2**31
    with pytest.raises(AssertionError):
        checked.quality = "high"
    checked.instance_id = -(2**31)


def test_defaults_mean_not_assigned(gi: dict[str, ModuleType]) -> None:
    assert gi["msg"].Grasp().instance_id == -1
    req = gi["srv"].ResetScene.Request()
    assert (req.scene_type, req.num_objects, req.seed, req.object_source, req.split) == \
        ("", 0, -1, "", "")
    res = gi["action"].ExecuteGrasp.Result()
    assert (res.os_score, res.oe_score, res.failure_reason) == (-1.0, -1.0, "")


def test_execute_grasp_reason_constants(gi: dict[str, ModuleType]) -> None:
    result_cls = gi["action"].ExecuteGrasp.Result
    for name, value in EXPECTED_REASONS.items():
        assert getattr(result_cls, name) == value, name
    declared = {k for k in dir(result_cls) if k.startswith("REASON_")}
    assert declared == set(EXPECTED_REASONS)


def test_serialization_round_trip(gi: dict[str, ModuleType]) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    msg = gi["msg"].ObjectGraspsArray()
    msg.header.frame_id = "world"
    obj = gi["msg"].ObjectGrasps(instance_id=7, pixel_count=1234)
    obj.bbox.x_offset, obj.bbox.width = 10, 30
    obj.centroid.z = 0.02
    obj.grasps = [_make_grasp(gi, 0), _make_grasp(gi, 1)]
    msg.objects = [obj]
    back = deserialize_message(serialize_message(msg), gi["msg"].ObjectGraspsArray)
    got = back.objects[0]
    assert (got.instance_id, got.pixel_count, got.bbox.width) == (7, 1234, 30)
    assert [g.instance_id for g in got.grasps] == [3, 4]
    assert got.grasps[1].angle == pytest.approx(math.pi / 6, abs=1e-6)  # float32


# --------------------------------------------------------------------------- live ROS


@pytest.fixture(scope="module")
def ros(gi: dict[str, ModuleType]) -> Iterator[tuple[Any, Any, Any, Callable]]:
    """(context, node_a, node_b, spin_until) on a private domain, localhost discovery."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy = _import_or_fail("rclpy")
    from rclpy.executors import SingleThreadedExecutor

    domain_id = 100 + os.getpid() % 101  # 100..200, differs between concurrent runs
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    tag = f"p{os.getpid()}"
    node_a = rclpy.create_node(f"iface_test_a_{tag}", context=context)
    node_b = rclpy.create_node(f"iface_test_b_{tag}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node_a)
    executor.add_node(node_b)

    def spin_until(done: Callable[[], bool], timeout_s: float = 10.0,
                   each: Callable[[], None] | None = None) -> bool:
        """Spin both nodes until done() or timeout_s (s); call each() per turn."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            if each is not None:
                each()
            executor.spin_once(timeout_sec=0.05)
        return done()

    try:
        yield context, node_a, node_b, spin_until
    finally:
        executor.shutdown()
        node_a.destroy_node()
        node_b.destroy_node()
        rclpy.shutdown(context=context)


def test_grasp_array_publish_subscribe(gi: dict[str, ModuleType], ros: tuple) -> None:
    _, node_a, node_b, spin_until = ros
    topic = f"grasps_{os.getpid()}"
    received: list[Any] = []
    node_b.create_subscription(gi["msg"].GraspArray, topic, received.append, 10)
    pub = node_a.create_publisher(gi["msg"].GraspArray, topic, 10)

    out = gi["msg"].GraspArray()
    out.header.frame_id = "camera_color_optical_frame"
    out.header.stamp.sec = 99
    out.grasps = [_make_grasp(gi, k) for k in range(3)]

    assert spin_until(lambda: pub.get_subscription_count() > 0), "subscriber never matched"
    assert spin_until(lambda: bool(received), each=lambda: pub.publish(out)), \
        "no GraspArray received within 10 s"
    got = received[0]
    assert type(got) is gi["msg"].GraspArray
    assert (got.header.frame_id, got.header.stamp.sec) == ("camera_color_optical_frame", 99)
    assert [g.instance_id for g in got.grasps] == [3, 4, 5]
    g = got.grasps[2]
    assert g.pose.position.x == pytest.approx(2.1)
    assert g.pose.orientation.x == 1.0
    assert g.header.stamp.nanosec == 345_000_000
    assert (g.width, g.quality) == (pytest.approx(0.045, abs=1e-7), 0.875)
    assert (g.center_u, g.center_v, g.rect_width, g.rect_height) == (320.5, 240.25, 42.0, 12.5)


def test_reset_scene_service_call(gi: dict[str, ModuleType], ros: tuple) -> None:
    _, node_a, node_b, spin_until = ros
    srv_type = gi["srv"].ResetScene
    name = f"reset_scene_{os.getpid()}"

    def handle(request: Any, response: Any) -> Any:
        response.success = True
        response.message = f"{request.scene_type}:{request.num_objects}:{request.seed}"
        response.objects = [gi["msg"].SimObject(body_id=5, label=1, name="cube",
                                                source="primitives", split="test")]
        return response

    node_a.create_service(srv_type, name, handle)
    client = node_b.create_client(srv_type, name)
    assert spin_until(client.service_is_ready), "service never became ready"
    future = client.call_async(srv_type.Request(scene_type="pile", num_objects=4))
    assert spin_until(future.done), "no ResetScene response within 10 s"
    resp = future.result()
    assert resp.success and resp.message == "pile:4:-1"
    assert [(o.body_id, o.label, o.name) for o in resp.objects] == [(5, 1, "cube")]


def test_execute_grasp_action_round_trip(gi: dict[str, ModuleType], ros: tuple) -> None:
    from rclpy.action import ActionClient, ActionServer

    _, node_a, node_b, spin_until = ros
    action_type = gi["action"].ExecuteGrasp
    name = f"execute_grasp_{os.getpid()}"

    def execute(goal_handle: Any) -> Any:
        goal_handle.publish_feedback(action_type.Feedback(state="closing", elapsed=0.5))
        goal_handle.abort()
        result = action_type.Result()
        result.failure_reason = action_type.Result.REASON_EMPTY_GRASP
        result.message = f"width {goal_handle.request.grasp.width:.3f}"
        return result

    server = ActionServer(node_a, action_type, name, execute)
    client = ActionClient(node_b, action_type, name)
    try:
        assert spin_until(client.server_is_ready), "action server never became ready"
        goal = action_type.Goal(grasp=_make_grasp(gi), place_back=True)
        send = client.send_goal_async(goal)
        assert spin_until(send.done), "goal not answered within 10 s"
        assert send.result().accepted
        result_future = send.result().get_result_async()
        assert spin_until(result_future.done), "no result within 10 s"
        result = result_future.result().result
        assert (result.success, result.failure_reason) == (False, "empty_grasp")
        assert result.message == "width 0.045"
        assert result.os_score == -1.0
    finally:
        client.destroy()
        server.destroy()
