"""The declutter task's world, arm, perception source and view aligner over the graph's interfaces (rclpy).

`RosDeclutterIO` implements the protocols of `graspseg_ros.tasks.declutter.io` for the task node: the world over
``/sim/reset_scene`` and the ground truth, the arm over ``/arm/go_home`` and the ``/arm/move_camera`` and
``/arm/execute_grasp`` actions, perception as a capture and the chain's answer for its stamp (`RosDeclutterIO.observe`),
the view alignment over ``/monozone/*``. Topics and services: docs/topics.md.

A node that dies is respawned by the launcher; `graspseg_nodes.node_watch.NodeWatch` tells which process runs each node, so a call lost with
a dead node is made again once its new process serves it, and a restarted sim ends the episode (docs/declutter.md,
"When a node dies").
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.srv import GetParameters
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGraspsArray, SimObjectArray
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.camera_info_store import camera_info_qos
from graspseg_nodes.conversions import depth_image_metres, image_array, intrinsics_from_camera_info, match_stamp, \
    pose_arrays, pose_msg, printed_stamp, remember, stamp_of
from graspseg_nodes.declutter_messages import grasp_outcome, observation, world_objects
from graspseg_nodes.node_watch import NodeWatch
from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.settings import setting
from graspseg_ros.tasks.declutter.config import DeclutterConfig
from graspseg_ros.tasks.declutter.io import (RECORDED_FIELDS, RESTARTED, CameraPose, Capture, GoalLost,
                                             GraspOutcome, NodeFailure, NodeRestarted, Observation, TaskGrasp,
                                             WorldLost, WorldObject, describe_changes)
from graspseg_ros.tasks.declutter.rules import Scenario

GRAPH_NODES = ("sim_bridge", "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution")
SIM, ARM, ALIGNER = "sim_bridge", "arm_execution", "monozone_view_alignment"
CHAIN = ("segmentation", "grasp_detection", "object_grasp_matching")  # the nodes that answer a capture


def action_services(action: str) -> tuple[str, str]:
    """The services behind an action that a client of it calls."""
    return f"{action}/_action/send_goal", f"{action}/_action/get_result"


# What the task calls on each node: a node that came back is ready once its new process serves all of these.
TASK_SERVICES: dict[str, tuple[str, ...]] = {
    SIM: (contract.RESET_SCENE, contract.CAPTURE),
    ARM: (contract.GO_HOME, *action_services(contract.EXECUTE_GRASP), *action_services(contract.MOVE_CAMERA)),
    ALIGNER: (contract.MONOZONE_ALIGN, contract.MONOZONE_RESET, contract.MONOZONE_AVOID_LAST),
}
RETRIES = 3  # calls of one step lost with a node that died (each death uses up one of the node's respawns)
SETTLE_S = 1.0  # after a node is back: for the discovery of its endpoints to finish on both sides
CANCEL_WAIT_S = 10.0  # for the arm to end a goal the task canceled
LEASE_S = 25.0  # a dead process is gone from the graph by then (Fast DDS' participant lease: 20 s)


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
    service_timeout_s: float = setting(30.0, "for go-home, capture and a plan-only grasp goal")
    reset_timeout_s: float = setting(300.0, "for a scene reset (a 100-object pile settles slowly)")
    startup_timeout_s: float = setting(90.0, "to wait for expected_nodes before the first episode")
    node_restart_timeout_s: float = setting(60.0, "for a node that died to come back (the launcher respawns it) "
                                                  "before the task gives up on it (node failure)")
    expected_nodes: tuple[str, ...] = setting(GRAPH_NODES, "nodes the task needs (named when one is gone)")
    exit_when_done: bool = setting(True, "exit when every episode is done (code 0; 1 after a node failure)")


class _Stamped:
    """Messages of one topic keyed by header stamp, with their arrival times (time.monotonic)."""

    def __init__(self, keep: int = 6) -> None:
        self.messages: OrderedDict[float, Any] = OrderedDict()
        self.arrival: dict[float, float] = {}
        self.keep = keep

    def clear(self) -> None:
        self.messages.clear()
        self.arrival.clear()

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
        self.gt_objects_at = self.gt_stamp = -math.inf
        if config.use_ground_truth:
            node.create_subscription(SimObjectArray, contract.GT_OBJECTS, self._on_gt_objects, reliable)
        self.reset_client = node.create_client(ResetScene, contract.RESET_SCENE)
        self.capture_client = node.create_client(Trigger, contract.CAPTURE)
        self.home_client = node.create_client(Trigger, contract.GO_HOME)
        self.clear_hand_client = node.create_client(Trigger, contract.CLEAR_HAND)
        self.align_client = node.create_client(Trigger, contract.MONOZONE_ALIGN)
        self.align_reset_client = node.create_client(Trigger, contract.MONOZONE_RESET)
        self.align_avoid_client = node.create_client(Trigger, contract.MONOZONE_AVOID_LAST)
        self.move_client = ActionClient(node, MoveCamera, contract.MOVE_CAMERA)
        self.execute_client = ActionClient(node, ExecuteGrasp, contract.EXECUTE_GRASP)
        self.camera_poses = _Stamped(keep=12)
        node.create_subscription(PoseStamped, contract.CAMERA_POSE, self._store("camera_pose"), reliable)
        self.intrinsics: CameraIntrinsics | None = None
        node.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_camera_info, camera_info_qos())
        self.log = node.get_logger()
        self.watch = NodeWatch(node, config.expected_nodes)
        # the sim restarted since the scene was made: the episode's scene is gone until a reset makes a new one;
        # what the new sim sends meanwhile is not kept (its clock, hence its stamps, start again from 0)
        self.world_lost = False
        self.resetting = False

    # ------------------------------------------------------------------------------------------------ plumbing
    def _store(self, key: str) -> Callable[[Any], None]:
        store = self.camera_poses if key == "camera_pose" else self.stores[key]
        return lambda msg: None if self.world_lost else store.add(msg)

    def _on_gt_objects(self, msg: SimObjectArray) -> None:
        # The end of a lost episode is counted on the last state of its own world. A sim's clock never goes back, so
        # an earlier stamp is another sim's (one that restarted, before the watch names it): not this world's.
        stamp = stamp_of(msg)
        if self.world_lost or stamp < self.gt_stamp:
            return
        self.gt_objects, self.gt_objects_at, self.gt_stamp = msg, time.monotonic(), stamp

    def spin_until(self, done: Callable[[], bool], timeout: float, watch: Sequence[str] = (),
                   world: bool = True) -> bool:
        """Spin until ``done()`` (True); False after ``timeout`` s, or as soon as a node of ``watch`` restarted or
        is gone. `WorldLost` when the sim restarted meanwhile (``world``)."""
        deadline = time.monotonic() + timeout
        while True:
            if world:
                self.check_world()
            if done():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0 or (watch and self.watch.changes(watch)):
                return False
            rclpy.spin_once(self.node, timeout_sec=min(0.05, remaining))

    def check_world(self) -> None:
        """`WorldLost` once the sim restarted since the scene was made, until a reset makes a new one."""
        if self.resetting:
            return
        if not self.world_lost and self.watch.changes([SIM]).get(SIM) == RESTARTED:
            self.world_lost = True
            self.log.error(f"{SIM} restarted: the episode's scene is gone (the new sim built its own)")
        if self.world_lost:
            raise WorldLost(f"{SIM} restarted: the episode's scene is gone")

    def forget_world(self) -> None:
        """A new scene after a lost one: drop what the lost world sent (the new sim's stamps start again)."""
        for store in (*self.stores.values(), self.camera_poses):
            store.clear()
        self.gt_objects, self.gt_objects_at, self.gt_stamp = None, -math.inf, -math.inf
        self.world_lost = False

    def ready(self, names: Iterable[str], doing: str) -> None:
        """Before ``doing``: wait for any of ``names`` that restarted (or is gone) since it was known to work."""
        self.check_world()
        changes = self.watch.changes(names)
        if changes:
            self.wait_for(sorted(changes), f"{describe_changes(changes)} ({doing})")

    def wait_for(self, names: Sequence[str], why: str) -> None:
        """Wait, at most ``node_restart_timeout_s`` (one log line names the nodes and the time), until each of
        ``names`` runs in a new process that serves what the task calls on it (`TASK_SERVICES`); NodeFailure names
        those that did not come back."""
        timeout = self.cfg.node_restart_timeout_s
        before = {n: self.watch.known.get(n, frozenset()) for n in names}
        started = time.monotonic()
        self.log.warning(f"{why}: waiting up to {timeout:.0f} s for {', '.join(names)} to come back")

        def back(name: str) -> bool:
            new = self.watch.now().get(name, frozenset()) - before[name]
            return bool(new) and self.watch.serves(new, TASK_SERVICES.get(name, ()))

        if not self.spin_until(lambda: all(back(n) for n in names), timeout):
            late = [n for n in names if not back(n)]
            raise NodeFailure(f"{why}; {', '.join(late)} did not come back within {timeout:.0f} s")
        self.spin_until(lambda: False, SETTLE_S)
        self.watch.accept(names)
        self.log.info(f"{', '.join(names)} back after {time.monotonic() - started:.1f} s")

    def missing_nodes(self) -> list[str]:
        running = set(self.node.get_node_names())
        return [n for n in self.cfg.expected_nodes if n and n not in running]

    def wait_for_nodes(self) -> None:
        """Wait up to ``startup_timeout_s`` for the expected nodes (a warning names those not seen); the processes
        running them then are the known ones."""
        if not self.spin_until(lambda: not self.missing_nodes(), self.cfg.startup_timeout_s):
            self.log.warning(f"starting without {', '.join(self.missing_nodes())} (not seen within "
                             f"{self.cfg.startup_timeout_s:.0f} s)")
        self.watch.accept()

    def _failure(self, what: str) -> NodeFailure:
        changes = self.watch.changes()
        missing = [n for n in self.missing_nodes() if n not in changes]
        notes = ([describe_changes(changes)] if changes else []) + ([f"not running: {', '.join(missing)}"]
                                                                     if missing else [])
        return NodeFailure(f"{what} ({'; '.join(notes)})" if notes else what)

    def call(self, client: Any, request: Any, timeout: float, server: str) -> Any:
        """Call a service of the node ``server``; a call lost with a server that died is made again once the server
        is back (`ready`), up to ``RETRIES`` times."""
        for _ in range(RETRIES):
            self.ready([server], f"calling {client.srv_name}")
            if not client.wait_for_service(timeout_sec=min(timeout, 10.0)):
                raise self._failure(f"service {client.srv_name} is not available")
            future = client.call_async(request)
            if self.spin_until(future.done, timeout, (server,)):
                return future.result()
            client.remove_pending_request(future)
            if not self.watch.changes([server]):
                raise self._failure(f"service {client.srv_name} did not answer within {timeout:.0f} s")
        raise self._failure(f"service {client.srv_name}: {server} kept dying")

    # ------------------------------------------------------------------------------------------------ world
    def reset_scene(self, scenario: Scenario, seed: int) -> None:
        request = ResetScene.Request(scene_type=scenario.scene_type, num_objects=scenario.num_objects, seed=seed,
                                     object_source=scenario.object_source, objects_dir=scenario.objects_dir,
                                     split=scenario.split, max_rest_width=float(scenario.max_rest_width))
        self.resetting = True  # a sim that restarts meanwhile is simply asked again: the scene is being made anew
        try:
            response = self.call(self.reset_client, request, self.cfg.reset_timeout_s, SIM)
        finally:
            self.resetting = False
        if not response.success:
            raise RuntimeError(f"scene reset refused: {response.message}")
        self.watch.accept([SIM])  # the scene is this process's
        if self.world_lost:
            self.forget_world()

    def objects(self, after_s: float | None = None) -> list[WorldObject] | None:
        """Never `WorldLost`: an attempt that ended as its world was lost is still counted (on the last state)."""
        if not self.cfg.use_ground_truth:
            return None
        if after_s is not None:
            self.spin_until(lambda: self.gt_objects_at > after_s, 5.0, world=False)
        return None if self.gt_objects is None else world_objects(self.gt_objects)

    def instance_labels(self, capture: Capture) -> np.ndarray | None:
        msg = self.stores["gt_instances"].messages.get(capture.stamp)
        return None if msg is None else np.asarray(image_array(msg))

    def clear_hand(self) -> list[str] | None:
        """``/sim/clear_hand``; None where no node offers it (a real robot's cell) or the call fails."""
        if not self.clear_hand_client.wait_for_service(timeout_sec=2.0):
            self.log.warning(f"{contract.CLEAR_HAND} is not offered: what stays on the fingers stays there")
            return None
        try:
            response = self.call(self.clear_hand_client, Trigger.Request(), self.cfg.service_timeout_s, SIM)
        except WorldLost:
            raise
        except NodeFailure as exc:
            self.log.warning(f"{contract.CLEAR_HAND} failed: {exc}")
            return None
        return [key for key in response.message.split(", ") if key] if response.success else None

    # ------------------------------------------------------------------------------------------------ arm
    def go_home(self) -> None:
        response = self.call(self.home_client, Trigger.Request(), self.cfg.service_timeout_s, ARM)
        if not response.success:
            self.log.warning(f"go home: {response.message}")

    def move_camera(self, position: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[bool, str]:
        """A MoveCamera goal; one lost with the arm is sent again once the arm is back."""
        target = PoseStamped(pose=pose_msg(position, quaternion_xyzw))
        target.header.frame_id = contract.WORLD_FRAME
        goal = MoveCamera.Goal(target=target, position_tolerance=0.01)
        for _ in range(RETRIES):
            self.ready([ARM], "before a camera move")
            try:
                handle = self.send_goal(self.move_client, goal, "MoveCamera")
                outcome = self.goal_result(handle, self.cfg.move_timeout_s, "MoveCamera")
            except _ArmRestarted:
                continue
            return bool(outcome.success), outcome.message
        raise self._failure(f"MoveCamera: {ARM} kept dying")

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        """The grasp's message (stamped with its capture) as an ExecuteGrasp goal. An arm that restarted since the
        capture has no joint history of its time and one that died before taking the goal never started it: both
        `NodeRestarted` (capture again). An arm that died during the goal: `GoalLost`, once it is back."""
        goal = ExecuteGrasp.Goal(grasp=grasp.source, place_back=place_back)
        handle = self.grasp_goal_taken(goal, "ExecuteGrasp", "before it took the grasp goal")
        try:
            return grasp_outcome(self.goal_result(handle, self.cfg.execution_timeout_s, "ExecuteGrasp"))
        except _ArmRestarted:
            self.ready([ARM], "ExecuteGrasp lost")  # NodeFailure (no_result) when the arm does not come back
            raise GoalLost(f"ExecuteGrasp: {ARM} died during the grasp, so its outcome is unknown") from None

    def plan_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        """The grasp as an ExecuteGrasp goal with ``plan_only``: nothing moves. An arm that died before or while
        it planned: `NodeRestarted` (nothing was attempted; capture again)."""
        what = "ExecuteGrasp (plan only)"
        goal = ExecuteGrasp.Goal(grasp=grasp.source, place_back=place_back, plan_only=True)
        handle = self.grasp_goal_taken(goal, what, "before it planned a grasp")
        try:
            return grasp_outcome(self.goal_result(handle, self.cfg.service_timeout_s, what))
        except _ArmRestarted:
            self.ready([ARM], "before a grasp")
            raise NodeRestarted(f"{ARM} restarted while it planned a grasp") from None

    def grasp_goal_taken(self, goal: Any, what: str, when: str) -> Any:
        """The handle of an ExecuteGrasp ``goal`` the arm accepted; an arm that restarted since the last check or
        died before taking the goal: `NodeRestarted` once it is back (``when`` says at what point)."""
        try:
            if self.watch.changes([ARM]):
                raise _ArmRestarted()
            return self.send_goal(self.execute_client, goal, what)
        except _ArmRestarted:
            self.ready([ARM], "before a grasp")
            raise NodeRestarted(f"{ARM} restarted {when}") from None

    def send_goal(self, client: ActionClient, goal: Any, what: str) -> Any:
        """The handle of ``goal`` once the arm accepted it; `_ArmRestarted` when the arm died before answering."""
        if not client.wait_for_server(timeout_sec=10.0):
            raise self._failure(f"action {what} is not available")
        for _ in range(5):  # the arm takes one motion at a time: a goal right after the last one may be refused
            send = client.send_goal_async(goal)
            if not self.spin_until(send.done, 10.0, (ARM,)) or send.result() is None:
                # a dead arm shows as restarted once its new process runs, or as gone when its lease ends
                if self.spin_until(lambda: bool(self.watch.changes([ARM])), LEASE_S):
                    raise _ArmRestarted()
                raise self._failure(f"the arm did not answer the {what} goal")
            if send.result().accepted:
                return send.result()
            self.spin_until(lambda: False, 0.3)
        raise self._failure(f"the arm did not accept the {what} goal")

    def goal_result(self, handle: Any, timeout: float, what: str) -> Any:
        """The result of an accepted goal; `_ArmRestarted` when the arm died meanwhile (the goal died with it). A
        goal the task gives up on (no result in time, the world restarted) is canceled and its end awaited: no goal
        is left open on the arm."""
        result = handle.get_result_async()
        try:
            if self.spin_until(result.done, timeout, (ARM,)):
                return result.result().result
        except WorldLost:
            self.cancel(handle, result, what)
            raise
        if self.watch.changes([ARM]):
            raise _ArmRestarted()
        self.cancel(handle, result, what)
        raise self._failure(f"{what}: no result within {timeout:.0f} s")

    def cancel(self, handle: Any, result: Any, what: str) -> None:
        handle.cancel_goal_async()
        if not self.spin_until(result.done, CANCEL_WAIT_S, (ARM,), world=False):
            self.log.warning(f"{what}: the arm did not end the canceled goal within {CANCEL_WAIT_S:.0f} s")

    # ------------------------------------------------------------------------------------------------ perception
    def capture(self) -> float:
        """Take a capture; returns its stamp (s)."""
        timeout = self.cfg.service_timeout_s
        if self.cfg.trigger_capture:
            response = self.call(self.capture_client, Trigger.Request(), timeout, SIM)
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
        from the graph. A node of the chain that restarted meanwhile is waited for, capturing again, up to
        ``node_restart_timeout_s`` more."""
        started = time.monotonic()
        deadline = started + self.cfg.perception_timeout_s
        stamps: list[float] = []
        chain = [n for n in CHAIN if n in self.watch.names]
        waited: set[str] = set()
        while True:
            stamps.append(self.capture())
            wait = min(self.cfg.recapture_after_s, max(deadline - time.monotonic(), 0.0))
            found: list[float] = []

            def answered() -> bool:
                found.extend(s for s in stamps if s in self.stores["per_object"].messages)
                return bool(found)

            if self.spin_until(answered, wait):
                self.watch.accept(chain)  # whichever processes run the chain now, they answer
                return self.answer(found[0])
            changes = {n: c for n, c in self.watch.changes(chain).items() if n not in waited}
            if changes:
                waited |= set(changes)
                deadline = max(deadline, time.monotonic() + self.cfg.node_restart_timeout_s)
                self.log.warning(f"no answer to the capture at {stamps[-1]:.3f}: {describe_changes(changes)}; "
                                 f"waiting up to {self.cfg.node_restart_timeout_s:.0f} s for "
                                 f"{', '.join(sorted(changes))}, capturing again every "
                                 f"{self.cfg.recapture_after_s:g} s")
                continue
            stuck = self.stuck_at(stamps[-1])
            if time.monotonic() >= deadline:
                raise self._failure(f"no /grasps/per_object for {len(stamps)} capture(s) within "
                                    f"{time.monotonic() - started:.0f} s (stuck at {stuck})")
            self.log.warning(f"no answer to the capture at {stamps[-1]:.3f} within {wait:.0f} s (stuck at {stuck}): "
                             f"capturing again, for up to {deadline - time.monotonic():.0f} s more")

    def stuck_at(self, stamp: float) -> str:
        """The first stage of the chain whose message for ``stamp`` did not come."""
        chain = [("depth", "sim_bridge / camera"), ("instances", "segmentation"), ("candidates", "grasp_detection"),
                 ("per_object", "object_grasp_matching")]
        return next((who for key, who in chain if stamp not in self.stores[key].messages), "?")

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

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.intrinsics = intrinsics_from_camera_info(msg)
        except ValueError as exc:
            self.log.warning(f"{contract.DEPTH_INFO} ignored: {exc}", throttle_duration_sec=10.0)

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        return self.intrinsics

    def current_camera_pose(self) -> CameraPose | None:
        """The camera pose of a capture taken now (the arm stands still)."""
        try:
            stamp = self.capture()
        except WorldLost:
            raise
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
        with the final capture's stamp, which its response names. An alignment that failed because a node it needs
        (the arm, segmentation) died is made again once that node is back."""
        for _ in range(RETRIES):
            response = self.call(self.align_client, Trigger.Request(), self.cfg.align_timeout_s, ALIGNER)
            changes = self.watch.changes()
            if response.success or not changes:
                break
            self.ready(list(changes), f"view alignment failed: {response.message}")
        if not response.success:
            raise self._failure(f"view alignment failed: {response.message}")
        self.watch.accept([n for n in CHAIN if n in self.watch.names])  # the segmentation it used answered
        self.log.info(f"view alignment: {response.message}")
        stamp = self.exact_stamp(printed_stamp(response.message), "per_object", self.cfg.selection_timeout_s + 3.0)
        if stamp not in self.stores["per_object"].messages:
            raise self._failure(f"no /grasps/per_object for the aligned capture at {stamp:.3f}")
        return self.answer(stamp)

    def reset(self) -> None:
        self.call(self.align_reset_client, Trigger.Request(), self.cfg.service_timeout_s, ALIGNER)

    def avoid_last_target(self) -> None:
        self.call(self.align_avoid_client, Trigger.Request(), self.cfg.service_timeout_s, ALIGNER)


class _ArmRestarted(Exception):
    """Inside `RosDeclutterIO`: the arm died (a new process runs it) while the task waited on one of its goals."""
