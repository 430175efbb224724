"""The declutter task's world, arm, perception source and view aligner over the graph's interfaces (rclpy).

`RosDeclutterIO` implements the protocols of `graspseg_ros.tasks.declutter.io` for the task node: the world over
``/sim/reset_scene`` and the ground truth, the arm over ``/arm/go_home`` and the ``/arm/move_camera`` and
``/arm/execute_grasp`` actions, perception as a capture and the chain's answer for its stamp (`RosDeclutterIO.observe`),
the view alignment over ``/monozone/*``. Topics and services: docs/topics.md.
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.srv import GetParameters
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGraspsArray, SimObjectArray
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.conversions import depth_image_metres, image_array, match_stamp, pose_arrays, pose_msg, \
    printed_stamp, remember
from graspseg_nodes.declutter_messages import grasp_outcome, observation, world_objects
from graspseg_ros import contract
from graspseg_ros.settings import setting
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.io import (RECORDED_FIELDS, CameraPose, Capture, GraspOutcome, NodeFailure,
                                             Observation, TaskGrasp, WorldObject)
from graspseg_ros.tasks.declutter.rules import Scenario

GRAPH_NODES = ("sim_bridge", "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution")


@dataclass(frozen=True)
class DeclutterNodeConfig(DeclutterConfig):
    """The task's settings and those of its ROS I/O."""

    trigger_capture: bool = setting(True, "call /sim/capture; false = use the camera driver's next depth image")
    settle_time_s: float = setting(0.5, "after going home before using a free-running camera's image")
    align_timeout_s: float = setting(120.0, "for one alignment + detection")
    move_timeout_s: float = setting(60.0, "for one MoveCamera goal (extra and object views)")
    perception_timeout_s: float = setting(30.0, "from a capture to /grasps/per_object (then: node failure)")
    recapture_after_s: float = setting(6.0, "without an answer before the capture is repeated (a lost frame)")
    selection_timeout_s: float = setting(2.0, "from /grasps/per_object to /grasps/selected")
    execution_timeout_s: float = setting(180.0, "for one ExecuteGrasp goal")
    service_timeout_s: float = setting(30.0, "for go-home and capture")
    reset_timeout_s: float = setting(300.0, "for a scene reset (a 100-object pile settles slowly)")
    startup_timeout_s: float = setting(90.0, "to wait for expected_nodes before the first episode")
    expected_nodes: tuple[str, ...] = setting(GRAPH_NODES, "nodes the task needs (named when one is gone)")
    exit_when_done: bool = setting(True, "exit when every episode is done (code 0; 1 after a node failure)")


class _Stamped:
    """Messages of one topic keyed by header stamp, with their arrival times (time.monotonic)."""

    def __init__(self, keep: int = 6) -> None:
        self.messages: OrderedDict[float, Any] = OrderedDict()
        self.arrival: dict[float, float] = {}
        self.keep = keep

    def add(self, msg: Any) -> float:
        stamp = remember(self.messages, msg, self.keep)
        self.arrival[stamp] = time.monotonic()
        for old in [s for s in self.arrival if s not in self.messages]:
            del self.arrival[old]
        return stamp

    def newest_after(self, after: float) -> float | None:
        later = [s for s in self.messages if s > after]
        return max(later) if later else None


class RosDeclutterIO:
    """World, arm, perception source and view aligner of `graspseg_ros.tasks.declutter.episode.DeclutterTask`
    over ``node``: ``/sim/reset_scene``, ground truth ``/sim/ground_truth/objects`` and
    ``/sim/ground_truth/instances``; ``/arm/go_home``, the ``/arm/move_camera`` and ``/arm/execute_grasp`` actions;
    the perception chain's topics, ``/camera/pose`` and the nodes' parameter services (the stage methods, read back);
    ``/monozone/align_and_detect``, ``/monozone/reset_memory``, ``/monozone/avoid_last_target``."""

    def __init__(self, node: Node, config: DeclutterNodeConfig) -> None:
        self.node, self.cfg = node, config
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.stores: dict[str, _Stamped] = {k: _Stamped() for k in (
            "depth", "instances", "seg_overlay", "candidates", "grasp_overlay", "per_object", "selected",
            "gt_instances", "mva_debug")}
        topics: dict[str, tuple[str, type, QoSProfile]] = {
            "depth": (contract.DEPTH_IMAGE, Image, sensor),
            "instances": (contract.SEG_INSTANCES, Image, sensor),
            "seg_overlay": (contract.SEG_OVERLAY, Image, sensor),
            "candidates": (contract.GRASP_CANDIDATES, GraspArray, reliable),
            "grasp_overlay": (contract.GRASP_OVERLAY, Image, sensor),
            "per_object": (contract.GRASPS_PER_OBJECT, ObjectGraspsArray, reliable),
            "selected": (contract.GRASP_SELECTED, Grasp, reliable),
            "gt_instances": (contract.GT_INSTANCES, Image, sensor),
            "mva_debug": (contract.MONOZONE_DEBUG, Image, sensor),
        }
        if not config.save_images or not config.view_alignment:
            topics.pop("mva_debug")
        if not config.save_images:
            for key in ("seg_overlay", "grasp_overlay"):
                topics.pop(key)
        if not config.use_ground_truth:
            topics.pop("gt_instances")
        for key, (topic, msg_type, qos) in topics.items():
            node.create_subscription(msg_type, topic, self._store(key), qos)
        self.gt_objects: SimObjectArray | None = None
        self.gt_objects_at = -math.inf
        if config.use_ground_truth:
            node.create_subscription(SimObjectArray, contract.GT_OBJECTS, self._on_gt_objects, reliable)
        self.reset_client = node.create_client(ResetScene, contract.RESET_SCENE)
        self.capture_client = node.create_client(Trigger, contract.CAPTURE)
        self.home_client = node.create_client(Trigger, contract.GO_HOME)
        self.align_client = node.create_client(Trigger, contract.MONOZONE_ALIGN)
        self.align_reset_client = node.create_client(Trigger, contract.MONOZONE_RESET)
        self.align_avoid_client = node.create_client(Trigger, contract.MONOZONE_AVOID_LAST)
        self.move_client = ActionClient(node, MoveCamera, contract.MOVE_CAMERA)
        self.execute_client = ActionClient(node, ExecuteGrasp, contract.EXECUTE_GRASP)
        self.camera_poses = _Stamped(keep=12)
        node.create_subscription(PoseStamped, contract.CAMERA_POSE, self.camera_poses.add, reliable)
        self.log = node.get_logger()

    # ------------------------------------------------------------------------------------------------ plumbing
    def _store(self, key: str) -> Callable[[Any], None]:
        return lambda msg: self.stores[key].add(msg)

    def _on_gt_objects(self, msg: SimObjectArray) -> None:
        self.gt_objects, self.gt_objects_at = msg, time.monotonic()

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            rclpy.spin_once(self.node, timeout_sec=min(0.05, remaining))
        return True

    def missing_nodes(self) -> list[str]:
        running = set(self.node.get_node_names())
        return [n for n in self.cfg.expected_nodes if n and n not in running]

    def wait_for_nodes(self) -> None:
        """Wait up to ``startup_timeout_s`` for the expected nodes (a warning names those not seen)."""
        if not self.spin_until(lambda: not self.missing_nodes(), self.cfg.startup_timeout_s):
            self.log.warning(f"starting without {', '.join(self.missing_nodes())} (not seen within "
                             f"{self.cfg.startup_timeout_s:.0f} s)")

    def _failure(self, what: str) -> NodeFailure:
        missing = self.missing_nodes()
        suffix = f" (not running: {', '.join(missing)})" if missing else ""
        return NodeFailure(f"{what}{suffix}")

    def call(self, client: Any, request: Any, timeout: float) -> Any:
        if not client.wait_for_service(timeout_sec=min(timeout, 10.0)):
            raise self._failure(f"service {client.srv_name} is not available")
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise self._failure(f"service {client.srv_name} did not answer within {timeout:.0f} s")
        return future.result()

    # ------------------------------------------------------------------------------------------------ world
    def reset_scene(self, scenario: Scenario, seed: int) -> None:
        request = ResetScene.Request(scene_type=scenario.scene_type, num_objects=scenario.num_objects, seed=seed,
                                     object_source=scenario.object_source, objects_dir=scenario.objects_dir,
                                     split=scenario.split, max_rest_width=float(scenario.max_rest_width))
        response = self.call(self.reset_client, request, self.cfg.reset_timeout_s)
        if not response.success:
            raise RuntimeError(f"scene reset refused: {response.message}")

    def objects(self, after_s: float | None = None) -> list[WorldObject] | None:
        if not self.cfg.use_ground_truth:
            return None
        if after_s is not None:
            self.spin_until(lambda: self.gt_objects_at > after_s, 5.0)
        return None if self.gt_objects is None else world_objects(self.gt_objects)

    def instance_labels(self, capture: Capture) -> np.ndarray | None:
        msg = self.stores["gt_instances"].messages.get(capture.stamp)
        return None if msg is None else np.asarray(image_array(msg))

    # ------------------------------------------------------------------------------------------------ arm
    def go_home(self) -> None:
        self.call(self.home_client, Trigger.Request(), self.cfg.service_timeout_s)

    def move_camera(self, position: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[bool, str]:
        target = PoseStamped(pose=pose_msg(position, quaternion_xyzw))
        target.header.frame_id = contract.WORLD_FRAME
        if not self.move_client.wait_for_server(timeout_sec=10.0):
            raise self._failure(f"action {contract.MOVE_CAMERA} is not available")
        for _ in range(5):  # the arm takes one motion at a time: a goal right after the last one may be refused
            send = self.move_client.send_goal_async(MoveCamera.Goal(target=target, position_tolerance=0.01))
            if not self.spin_until(send.done, 10.0) or send.result() is None:
                raise self._failure("the arm did not answer the camera move")
            if send.result().accepted:
                break
            self.spin_until(lambda: False, 0.3)
        else:
            raise self._failure("the arm did not accept the camera move")
        result = send.result().get_result_async()
        if not self.spin_until(result.done, self.cfg.move_timeout_s):
            raise self._failure(f"MoveCamera: no result within {self.cfg.move_timeout_s:.0f} s")
        outcome = result.result().result
        return bool(outcome.success), outcome.message

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        """The grasp's message (stamped with its capture) as an ExecuteGrasp goal."""
        if not self.execute_client.wait_for_server(timeout_sec=10.0):
            raise self._failure(f"action {contract.EXECUTE_GRASP} is not available")
        send = self.execute_client.send_goal_async(ExecuteGrasp.Goal(grasp=grasp.source, place_back=place_back))
        timeout = self.cfg.execution_timeout_s
        if not self.spin_until(send.done, 10.0) or send.result() is None:
            raise self._failure("the arm did not accept the grasp goal")
        handle = send.result()
        if not handle.accepted:
            raise NodeFailure("the arm rejected the grasp goal")
        result = handle.get_result_async()
        gone_since: list[float] = []

        def finished_or_gone() -> bool:  # a dead arm node never answers: notice it instead of waiting it out
            if result.done():
                return True
            if self.execute_client.server_is_ready():
                gone_since.clear()
            elif not gone_since:
                gone_since.append(time.monotonic())
            return bool(gone_since) and time.monotonic() - gone_since[0] > 3.0

        if not self.spin_until(finished_or_gone, timeout) or not result.done():
            handle.cancel_goal_async()
            what = "the arm action server went away" if gone_since else f"no result within {timeout:.0f} s"
            raise self._failure(f"ExecuteGrasp: {what}")
        return grasp_outcome(result.result().result)

    # ------------------------------------------------------------------------------------------------ perception
    def capture(self) -> float:
        """Take a capture; returns its stamp (s)."""
        timeout = self.cfg.service_timeout_s
        if self.cfg.trigger_capture:
            response = self.call(self.capture_client, Trigger.Request(), timeout)
            if not response.success:
                raise NodeFailure(f"capture failed: {response.message}")
            return self.exact_stamp(printed_stamp(response.message))
        newest = self.stores["depth"].newest_after(-math.inf)
        after = -math.inf if newest is None else newest
        time.sleep(self.cfg.settle_time_s)
        found: list[float] = []

        def arrived() -> bool:
            s = self.stores["depth"].newest_after(after)
            if s is not None:
                found.append(s)
            return bool(found)

        if not self.spin_until(arrived, timeout):
            raise self._failure(f"no depth image on {contract.DEPTH_IMAGE} within {timeout:.0f} s")
        return found[0]

    def exact_stamp(self, printed: float, key: str = "depth", timeout: float | None = None) -> float:
        """The header stamp of the ``key`` message whose stamp a service printed (`conversions.match_stamp`);
        ``printed`` if none arrives within ``timeout`` (default: ``recapture_after_s``, at most 5 s: the frame was
        lost, and the perception wait then captures again)."""
        store = self.stores[key].messages
        wait = min(self.cfg.recapture_after_s, 5.0) if timeout is None else timeout
        self.spin_until(lambda: match_stamp(store, printed) is not None, wait)
        found = match_stamp(store, printed)
        return round(printed, 9) if found is None else found

    def observe(self) -> Observation:
        """A capture (``/sim/capture``, or the camera driver's next depth image when ``trigger_capture`` is false) and
        the chain's answer for its stamp (``/segmentation/instances`` -> ``/grasps/candidates`` ->
        ``/grasps/per_object``, ``/grasps/selected``) with the capture's ``/camera/pose``. Images travel best-effort,
        so a frame can be lost: without an answer within ``recapture_after_s`` the capture is repeated, up to
        ``perception_timeout_s`` in all; then `NodeFailure` names the stage that did not answer and any node gone
        from the graph."""
        deadline = time.monotonic() + self.cfg.perception_timeout_s
        stamps: list[float] = []
        while True:
            stamps.append(self.capture())
            wait = min(self.cfg.recapture_after_s, max(deadline - time.monotonic(), 0.0))
            found: list[float] = []

            def answered() -> bool:
                found.extend(s for s in stamps if s in self.stores["per_object"].messages)
                return bool(found)

            if self.spin_until(answered, wait):
                return self.answer(found[0])
            if time.monotonic() >= deadline:
                chain = [("depth", "sim_bridge / camera"), ("instances", "segmentation"),
                         ("candidates", "grasp_detection"), ("per_object", "object_grasp_matching")]
                last = stamps[-1]
                stuck = next((who for key, who in chain if last not in self.stores[key].messages), "?")
                raise self._failure(f"no /grasps/per_object for {len(stamps)} capture(s) within "
                                    f"{self.cfg.perception_timeout_s:.0f} s (stuck at {stuck})")
            self.log.warning(f"no answer to the capture at {stamps[-1]:.3f} within {wait:.0f} s: capturing again")

    def answer(self, stamp: float) -> Observation:
        """/grasps/per_object of ``stamp`` and, when an object has grasps, /grasps/selected."""
        per_object = self.stores["per_object"].messages[stamp]
        selected = None
        if any(len(o.grasps) for o in per_object.objects):
            store = self.stores["selected"]
            self.spin_until(lambda: stamp in store.messages, self.cfg.selection_timeout_s)
            selected = store.messages.get(stamp)
        return observation(stamp, per_object, selected)

    def camera_pose(self, capture: Capture) -> CameraPose | None:
        msg = self.camera_poses.messages.get(capture.stamp)
        return None if msg is None else pose_arrays(msg.pose)

    def current_camera_pose(self) -> CameraPose | None:
        """The camera pose of a capture taken now (the arm stands still)."""
        try:
            stamp = self.capture()
        except NodeFailure as exc:
            self.log.warning(f"observation camera pose unknown ({exc}): no extra views this episode")
            return None
        if not self.spin_until(lambda: stamp in self.camera_poses.messages, 5.0):
            self.log.warning(f"no {contract.CAMERA_POSE} for the capture at {stamp:.3f}: no extra views")
            return None
        return self.camera_pose(Capture(stamp))

    def images(self, capture: Capture) -> dict[str, np.ndarray]:
        images: dict[str, np.ndarray] = {}
        depth = self.stores["depth"].messages.get(capture.stamp)
        if depth is not None:
            images["depth"] = np.array(depth_image_metres(depth))
        for key in ("seg_overlay", "grasp_overlay", "mva_debug"):
            msg = self.stores[key].messages.get(capture.stamp)
            if msg is not None:
                images[key] = np.array(image_array(msg))
        return images

    def stage_ends(self, capture: Capture) -> dict[str, float]:
        """Arrival of each stage's message for the capture; with view alignment the moves, captures and detection
        all happen inside the alignment node: one stage."""
        keys = {"alignment": "per_object"} if self.cfg.view_alignment else {
            "capture": "depth", "segmentation": "instances", "detection": "candidates", "matching": "per_object"}
        ends = {name: self.stores[key].arrival.get(capture.stamp) for name, key in keys.items()}
        return {name: at for name, at in ends.items() if at is not None}

    def methods(self) -> dict[str, str]:
        """``STAGE.method`` and `RECORDED_FIELDS` of every running node that runs a stage (its parameter service)."""
        methods: dict[str, str] = {}
        running = set(self.node.get_node_names())
        for node, stages in contract.NODE_STAGES.items():
            if node not in running:
                continue
            names = [f"{stage}.{name}" for stage in stages for name in ("method",) + RECORDED_FIELDS.get(stage, ())]
            client = self.node.create_client(GetParameters, f"/{node}/get_parameters")
            if client.wait_for_service(timeout_sec=2.0):
                future = client.call_async(GetParameters.Request(names=names))
                if self.spin_until(future.done, 3.0) and future.result() is not None:
                    for name, value in zip(names, future.result().values):
                        python = parameter_value_to_python(value)
                        if python is not None:
                            methods.setdefault(name, str(python).lower() if isinstance(python, bool) else str(python))
            self.node.destroy_client(client)
        if not self.cfg.view_alignment:  # the registry's name of the task's own fixed and object views
            methods.setdefault("view_alignment.method", "none")
        return methods

    # ------------------------------------------------------------------------------------------------ alignment
    def align_and_observe(self) -> Observation:
        """The alignment node moves the camera, captures and detects; its answer comes on the matching node's topics
        with the final capture's stamp, which its response names."""
        response = self.call(self.align_client, Trigger.Request(), self.cfg.align_timeout_s)
        if not response.success:
            raise NodeFailure(f"view alignment failed: {response.message}")
        self.log.info(f"view alignment: {response.message}")
        stamp = self.exact_stamp(printed_stamp(response.message), "per_object", self.cfg.selection_timeout_s + 3.0)
        if stamp not in self.stores["per_object"].messages:
            raise self._failure(f"no /grasps/per_object for the aligned capture at {stamp:.3f}")
        return self.answer(stamp)

    def reset(self) -> None:
        self.call(self.align_reset_client, Trigger.Request(), self.cfg.service_timeout_s)

    def avoid_last_target(self) -> None:
        self.call(self.align_avoid_client, Trigger.Request(), self.cfg.service_timeout_s)
