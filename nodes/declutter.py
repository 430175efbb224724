"""ROS 2 node ``declutter``: the task loop of the papers' robot experiments, over the graph's topics and actions.

Per episode: ``/sim/reset_scene`` (sim only, ``reset_scene``), then repeated attempts: ``/arm/go_home``, a capture
(``/sim/capture`` when ``trigger_capture``, else the next depth image of the camera driver), the perception chain's
answer for that capture's stamp (``/segmentation/instances`` -> ``/grasps/candidates`` -> ``/grasps/per_object`` and
``/grasps/selected``), and ``/arm/execute_grasp`` with the selected grasp. The node holds no perception or
kinematics code: the methods are the other nodes' parameters (``segmentation.seeding``, ``grasp_detection.method``,
``object_grasp_matching.strategy`` / ``policy``), read back through their parameter services and recorded.

Stop conditions and regions: `graspseg_ros.tasks.declutter.rules`. The sim's ground truth (``/sim/ground_truth/objects`` and
``/sim/ground_truth/instances``, evaluation only, ``use_ground_truth``) counts objects on the table / in the bin and
names the object each grasp was aimed at; it never steers the loop.

Output: one run folder (``output_dir``/``run_name``) written by `graspseg_ros.tasks.declutter.report` after every episode:
summary.json, attempts.csv, summary.md, per-attempt images, a contact sheet and plots. The node exits when all
episodes are done (``exit_when_done``): code 0, or 1 when an episode ended because a node stopped answering.
"""
from __future__ import annotations

import math
import sys
import time
from collections import OrderedDict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import numpy as np
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.action import ActionClient
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import Grasp, GraspArray, ObjectGraspsArray, SimObjectArray
from graspseg_interfaces.srv import ResetScene
from graspseg_nodes.conversions import (depth_image_metres, image_array, match_stamp, pose_arrays, pose_msg,
                                       printed_stamp, remember)
from graspseg_nodes.runner import SPIN_PERIOD_S, InterruptOnStop, declare_parameters
from graspseg_ros import contract
from graspseg_ros.camera_model import transform_points
from graspseg_ros.tasks.declutter.rules import (DEFAULT_BIN_REGION, DEFAULT_TABLE_REGION, GRASPABLE_WIDTH, NO_RETRY_FAILURES,
                                    PLANNING_FAILURES, STOP_ERROR, STOP_NO_GRASP,
                                    STOP_NODE_FAILURE, STOP_TABLE_CLEAR,
                                    EpisodeLimits, EpisodeTracker, Scenario, WorldBox, avoid_failed, census,
                                    footprint_width, object_view_targets, perception_stop_reason, pulled_back,
                                    scenario_from, still_ruled_out)
from graspseg_ros.tasks.declutter.report import (AttemptRecord, EpisodeRecord, draw_grasp,
                                           save_attempt_images, write_run_folder)

PARAMETERS: dict[str, Any] = {
    "scenario": "mid",            # mid | high | dense | packed | pile (graspseg_ros.tasks.declutter.rules.SCENARIOS)
    "scene_type": "",             # '' = the scenario's
    "num_objects": 0,             # 0 = the scenario's
    "split": "",                  # '' = the scenario's (test)
    "object_source": "",          # '' = the scenario's (mixed)
    "objects_dir": "",
    "robot": "panda",             # recorded with the results; the sim bridge's and arm's own parameter decide
    "seed": 0,                    # episode i uses seed + i
    "max_rest_width": 0.0,        # m; > 0 = only objects whose narrower side lying flat is at most this wide
    "episodes": 1,
    "reset_scene": True,          # call /sim/reset_scene before each episode (sim only)
    "trigger_capture": True,      # call /sim/capture; false = wait for the camera driver's next depth image
    "view_alignment": False,      # true: each attempt asks monozone_view_alignment (/monozone/align_and_detect) to move the
                                  # camera and detect, instead of one capture at the observation pose
    "align_timeout": 120.0,       # s for one alignment + detection
    "extra_views": [0.15, 0.0, -0.15, 0.0, 0.0, 0.2, 0.0, -0.2],  # m: (dx, dy) world offsets of the camera from
                                  # its observation pose, looked from in turn when that view shows nothing to
                                  # grasp; [] = the observation pose only
    "object_views": 4,            # then up to this many views from straight above objects that showed no grasp
                                  # (an object cut by a view's border, or seen at its edge, is whole and in the
                                  # middle there); 0 = none
    "object_view_pullbacks": [0.05, 0.1, 0.15],  # m: an object view the arm cannot reach is tried this much
                                  # nearer the base, in turn
    "object_view_spacing": 0.08,  # m: an object this close to where the camera already looked gets no view of its own
    "move_timeout": 60.0,         # s for one MoveCamera goal (extra views)
    "settle_time": 0.5,           # s to wait after going home before a capture without trigger
    "place_back": False,          # put each object back after the lift (OS / OE measurement mode)
    "max_consecutive_failures": 3,  # as in the Fast UOIS robot experiment (2 in VGN)
    "planning_failures_end_episode": False,  # true: no_ik / unreachable count towards max_consecutive_failures
    "retry_exclusion_radius": 0.03,  # m: a grasp this close to one that failed in the episode is not tried again
    "collision_retry_radius": 0.1,  # m: a grasp that met something on the way down may be tried again after a
                                  # success within this of it (the neighbour it met may be gone); 0 = never (v6),
                                  # a huge value = after any success (v7)
    "max_attempts": 0,            # 0 = 2 x objects + 5
    "max_episode_time": 1800.0,   # s of wall time
    "perception_timeout": 30.0,   # s from the capture to /grasps/per_object (node failure after that)
    "recapture_after": 6.0,       # s without an answer before the capture is repeated (a lost frame)
    "startup_timeout": 90.0,      # s to wait for expected_nodes before the first episode
    "selection_timeout": 2.0,     # s from /grasps/per_object to /grasps/selected
    "execution_timeout": 180.0,   # s for one ExecuteGrasp goal
    "service_timeout": 30.0,      # s for go-home and capture
    "reset_timeout": 300.0,       # s for a scene reset (a 100-object pile settles slowly)
    "use_ground_truth": True,
    "graspable_width": GRASPABLE_WIDTH,  # m: objects left with a narrower footprint count as graspable
    "table_region.lower": list(DEFAULT_TABLE_REGION.lower),
    "table_region.upper": list(DEFAULT_TABLE_REGION.upper),
    "bin_region.lower": list(DEFAULT_BIN_REGION.lower),
    "bin_region.upper": list(DEFAULT_BIN_REGION.upper),
    "output_dir": "runs",
    "run_name": "",               # '' = declutter-<UTC time>
    "save_images": True,
    "exit_when_done": True,
    "expected_nodes": ["sim_bridge", "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution"],
}

# Parameters of other nodes that name the method of a stage (recorded in every episode's summary).
METHOD_PARAMETERS: tuple[tuple[str, str], ...] = (
    ("segmentation", "seeding"), ("grasp_detection", "method"), ("grasp_detection", "mode"),
    ("object_grasp_matching", "strategy"), ("object_grasp_matching", "policy"),
    ("monozone_view_alignment", "alignment"), ("monozone_view_alignment", "method"),
)


def _position(grasp: Grasp) -> tuple[float, float, float]:
    p = grasp.pose.position
    return (p.x, p.y, p.z)


class NodeFailure(RuntimeError):
    """A stage did not answer in time."""


class _Stamped:
    """Messages of one topic keyed by header stamp, with their wall arrival times."""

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


class DeclutterNode(Node):
    def __init__(self) -> None:
        super().__init__("declutter")
        v = declare_parameters(self, PARAMETERS)
        self.v = v
        self.scenario: Scenario = scenario_from(
            v["scenario"], scene_type=v["scene_type"] or None, num_objects=v["num_objects"] or None,
            split=v["split"] or None, object_source=v["object_source"] or None, objects_dir=v["objects_dir"] or None,
            robot=v["robot"], seed=int(v["seed"]), max_rest_width=float(v["max_rest_width"]))
        if int(v["episodes"]) < 1:
            raise ValueError(f"episodes must be >= 1, got {v['episodes']}")
        self.limits = EpisodeLimits(int(v["max_consecutive_failures"]), int(v["max_attempts"]),
                                    float(v["max_episode_time"]), bool(v["planning_failures_end_episode"]))
        self.table = WorldBox(tuple(v["table_region.lower"]), tuple(v["table_region.upper"]))
        self.bin = WorldBox(tuple(v["bin_region.lower"]), tuple(v["bin_region.upper"]))
        name = v["run_name"] or datetime.now(timezone.utc).strftime("declutter-%Y%m%d-%H%M%S")
        self.run_dir = Path(v["output_dir"]) / name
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
        if not v["save_images"] or not v["view_alignment"]:
            topics.pop("mva_debug")
        if not v["save_images"]:
            for key in ("seg_overlay", "grasp_overlay"):
                topics.pop(key)
        if not v["use_ground_truth"]:
            topics.pop("gt_instances")
        for key, (topic, msg_type, qos) in topics.items():
            self.create_subscription(msg_type, topic, self._store(key), qos)
        self.gt_objects: SimObjectArray | None = None
        self.gt_objects_at = -math.inf
        if v["use_ground_truth"]:
            self.create_subscription(SimObjectArray, contract.GT_OBJECTS, self._on_gt_objects, reliable)
        self.reset_client = self.create_client(ResetScene, contract.RESET_SCENE)
        self.capture_client = self.create_client(Trigger, contract.CAPTURE)
        self.home_client = self.create_client(Trigger, contract.GO_HOME)
        self.align_client = self.create_client(Trigger, contract.MONOZONE_ALIGN)
        self.align_reset_client = self.create_client(Trigger, contract.MONOZONE_RESET)
        self.align_avoid_client = self.create_client(Trigger, contract.MONOZONE_AVOID_LAST)
        self.move_client = ActionClient(self, MoveCamera, contract.MOVE_CAMERA)
        self.camera_poses = _Stamped(keep=12)
        self.create_subscription(PoseStamped, contract.CAMERA_POSE, self.camera_poses.add, reliable)
        offsets = [float(x) for x in v["extra_views"]]
        if len(offsets) % 2:
            raise ValueError(f"extra_views must hold (dx, dy) pairs, got {len(offsets)} values")
        self.extra_views = [(offsets[i], offsets[i + 1]) for i in range(0, len(offsets), 2)]
        self.home_camera: tuple[np.ndarray, np.ndarray] | None = None
        self.execute_client = ActionClient(self, ExecuteGrasp, contract.EXECUTE_GRASP)
        self.episodes: list[EpisodeRecord] = []
        self.attempts: list[AttemptRecord] = []
        # failed grasps of the episode: (view, position in that view's camera frame, world position or None when the
        # capture's camera pose is unknown, whether a retry is hopeless, the failure reason)
        self.failed_positions: list[tuple[Any, tuple[float, float, float], Any, bool, str]] = []
        self.get_logger().info(f"declutter ready: scenario {self.scenario.name} ({self.scenario.num_objects} "
                               f"{self.scenario.scene_type}, {self.scenario.split} split), {v['episodes']} "
                               f"episode(s), run folder {self.run_dir}")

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
            rclpy.spin_once(self, timeout_sec=min(0.05, remaining))
        return True

    def missing_nodes(self) -> list[str]:
        running = set(self.get_node_names())
        return [n for n in self.v["expected_nodes"] if n and n not in running]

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

    def read_methods(self) -> dict[str, str]:
        """The stage methods in effect, read from the other nodes' parameter services ('' when not answering)."""
        methods: dict[str, str] = {}
        by_node: dict[str, list[str]] = {}
        for node, param in METHOD_PARAMETERS:
            by_node.setdefault(node, []).append(param)
        for node, params in by_node.items():
            client = self.create_client(GetParameters, f"/{node}/get_parameters")
            values: list[str] = [""] * len(params)
            if client.wait_for_service(timeout_sec=2.0):
                future = client.call_async(GetParameters.Request(names=params))
                if self.spin_until(future.done, 3.0) and future.result() is not None:
                    values = [p.string_value for p in future.result().values] + values[len(future.result().values):]
            self.destroy_client(client)
            methods.update({f"{node}.{p}": val for p, val in zip(params, values)})
        return methods

    # ------------------------------------------------------------------------------------------------ ground truth
    def fresh_census(self, after: float) -> Any:
        """Census of the ground-truth objects from a message newer than the wall time ``after`` (None without
        ground truth)."""
        if not self.v["use_ground_truth"]:
            return None
        self.spin_until(lambda: self.gt_objects_at > after, 5.0)
        if self.gt_objects is None:
            return None
        objs = self.gt_objects.objects
        positions = np.array([[o.pose.position.x, o.pose.position.y, o.pose.position.z] for o in objs], float)
        return census([o.label for o in objs], positions.reshape(-1, 3), self.table, self.bin)

    def objects_left(self, end: Any) -> list[dict[str, Any]] | None:
        """Name, horizontal footprint width (m) and world x, y (m) of each object still on the table (ground truth;
        None: not known)."""
        if self.gt_objects is None:
            return None
        on_table = set(end.on_table)
        left = []
        for o in self.gt_objects.objects:
            if int(o.label) not in on_table:
                continue
            lo = (o.local_aabb_min.x, o.local_aabb_min.y, o.local_aabb_min.z)
            hi = (o.local_aabb_max.x, o.local_aabb_max.y, o.local_aabb_max.z)
            position, quaternion = pose_arrays(o.pose)
            left.append({"name": o.name or f"label {int(o.label)}", "x": float(position[0]), "y": float(position[1]),
                         "footprint_width_m": float(footprint_width(lo, hi, position, quaternion))})
        return left

    def object_name(self, stamp: float, u: float, v: float) -> str:
        """Name of the ground-truth object under pixel (u, v) of the capture ``stamp`` ('' unknown)."""
        msg = self.stores["gt_instances"].messages.get(stamp)
        if msg is None or self.gt_objects is None:
            return ""
        labels = np.asarray(image_array(msg))
        r, c = int(round(v)), int(round(u))
        if not (0 <= r < labels.shape[0] and 0 <= c < labels.shape[1]):
            return ""
        window = labels[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
        values = window[window > 0]
        if values.size == 0:
            return ""
        label = int(np.bincount(values.astype(np.int64)).argmax())
        return next((o.name for o in self.gt_objects.objects if int(o.label) == label), "")

    # ------------------------------------------------------------------------------------------------ stages
    def capture(self) -> float:
        """Take a capture; returns its stamp (s)."""
        timeout = float(self.v["service_timeout"])
        if self.v["trigger_capture"]:
            response = self.call(self.capture_client, Trigger.Request(), timeout)
            if not response.success:
                raise NodeFailure(f"capture failed: {response.message}")
            return self.exact_stamp(printed_stamp(response.message))
        newest = self.stores["depth"].newest_after(-math.inf)
        after = -math.inf if newest is None else newest
        time.sleep(float(self.v["settle_time"]))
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
        ``printed`` if none arrives within ``timeout`` (default: ``recapture_after``, at most 5 s: the frame was
        lost, and the perception wait then captures again)."""
        store = self.stores[key].messages
        wait = min(float(self.v["recapture_after"]), 5.0) if timeout is None else timeout
        self.spin_until(lambda: match_stamp(store, printed) is not None, wait)
        found = match_stamp(store, printed)
        return round(printed, 9) if found is None else found

    def wait_for(self, key: str, stamp: float, timeout: float) -> Any | None:
        store = self.stores[key]
        self.spin_until(lambda: stamp in store.messages, timeout)
        return store.messages.get(stamp)

    def observe(self, episode: int, attempt: int) -> tuple[float, ObjectGraspsArray, Grasp | None, Any, str]:
        """Look for a grasp from the observation pose, then from each extra view in turn, then (``object_views``)
        from straight above objects those views showed without a grasp: (stamp, objects, grasp, view, '') for the
        first view with a grasp (view: the extra view's index, 0 = the observation pose, or the world (x, y) an
        object view looked down on), else a stop reason: 'no_grasp' if any view showed an object, 'table_clear' if
        none did. The images of a view that shows objects but no grasp are kept under the number ``attempt`` would
        have had (keys ``nograsp_view<i>_*``, i counting the views looked from): they show why the episode
        stopped."""
        seen_any = False
        unresolved: list[tuple[float, float]] = []  # world (x, y) of objects seen without a grasp to try
        looked_at: list[tuple[float, float]] = []  # world (x, y) of the camera at each view
        views: list[Any] = list(range(len(self.extra_views) + 1))
        fixed = len(views)
        k = 0
        while k < len(views):
            view = views[k]
            k += 1
            if isinstance(view, tuple):
                if not self.move_camera_above(view):
                    continue
            elif view > 0 and not self.go_to_view(view):
                continue
            if self.v["view_alignment"]:
                stamp, per_object, grasp = self.align_and_perceive()
            else:
                stamp, per_object, grasp = self.capture_and_perceive()
            if grasp is not None:
                grasp, switched = self.avoid_repeats(grasp, per_object, view, stamp)
                if switched:
                    self.get_logger().info(f"episode {episode}: the selected grasp failed before; trying instance "
                                           f"{grasp.instance_id} instead")
                elif grasp is None:
                    self.get_logger().info(f"episode {episode}: the only grasps from {self.view_name(view)} are "
                                           "ones the arm found no way to before")
            with_grasps = sum(1 for o in per_object.objects if len(o.grasps))
            reason = perception_stop_reason(len(per_object.objects), with_grasps if grasp is not None else 0)
            seen_any |= len(per_object.objects) > 0
            if not reason:
                return stamp, per_object, grasp, view, ""
            if per_object.objects and stamp >= 0:
                self.save_images(episode, attempt, stamp, None, prefix=f"nograsp_view{k - 1}_")
            self.get_logger().info(f"episode {episode}: {len(per_object.objects)} object(s) seen from "
                                   f"{self.view_name(view)}, {with_grasps} with grasps")
            camera, objects = self.world_xy(stamp, per_object)
            if camera is not None:
                looked_at.append(camera)
            unresolved.extend(objects)
            if k == len(views) and not self.v["view_alignment"] and self.home_camera is not None:
                # the fixed views are used up: look from above the objects they showed without a grasp
                left = int(self.v["object_views"]) - (len(views) - fixed)
                views.extend(object_view_targets(unresolved, looked_at, float(self.v["object_view_spacing"]), left,
                                                 self.table))
        reason = STOP_NO_GRASP if seen_any else STOP_TABLE_CLEAR
        self.get_logger().info(f"episode {episode}: stopping ({reason})")
        return -1.0, ObjectGraspsArray(), None, -1, reason

    @staticmethod
    def view_name(view: Any) -> str:
        if isinstance(view, tuple):
            return f"above ({view[0]:+.2f}, {view[1]:+.2f}) m"
        return "the observation pose" if view == 0 else f"view {view}"

    def world_xy(self, stamp: float,
                 per_object: ObjectGraspsArray) -> tuple[tuple[float, float] | None, list[tuple[float, float]]]:
        """The world (x, y) of the camera at the capture ``stamp`` and of the objects it showed without grasps (from
        their centroids); (None, []) when the capture's camera pose is not known."""
        pose = self.camera_pose_at(stamp)
        if pose is None:
            return None, []
        centroids = [(o.centroid.x, o.centroid.y, o.centroid.z) for o in per_object.objects if not len(o.grasps)]
        world = transform_points(np.array(centroids, float).reshape(-1, 3), *pose)
        return (float(pose[0][0]), float(pose[0][1])), [(float(x), float(y)) for x, y, _ in world]

    def observation_camera_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The camera's world pose at the observation pose (the arm is there): from a capture's /camera/pose."""
        try:
            stamp = self.capture()
        except NodeFailure as exc:
            self.get_logger().warn(f"observation camera pose unknown ({exc}): no extra views this episode")
            return None
        if not self.spin_until(lambda: stamp in self.camera_poses.messages, 5.0):
            self.get_logger().warn(f"no {contract.CAMERA_POSE} for the capture at {stamp:.3f}: no extra views")
            return None
        return self.camera_pose_at(stamp)

    def go_to_view(self, view: int) -> bool:
        """Move the camera to extra view ``view`` (1-based): the observation pose's camera shifted by its (dx, dy)
        in world, same height and orientation. False (logged) when the observation camera pose is not known yet or
        the move fails; NodeFailure when the arm does not answer."""
        if self.home_camera is None:
            self.get_logger().warn("extra view skipped: the observation pose's camera pose is not known yet")
            return False
        dx, dy = self.extra_views[view - 1]
        position, quaternion = self.home_camera
        self.move_camera(position + np.array([dx, dy, 0.0]), quaternion, f"extra view {view} ({dx:+.2f}, {dy:+.2f}) m")
        return True  # a move that ended short still gives a view

    def move_camera_above(self, xy: tuple[float, float]) -> bool:
        """Move the camera straight above the world point ``xy`` at the observation pose's height and orientation
        (an object view); where the arm cannot get there, as close as it can of the points `object_view_pullbacks`
        towards the base (`pulled_back`), the object then off the image centre."""
        if self.home_camera is None:
            return False
        position, quaternion = self.home_camera
        candidates = pulled_back(xy, [float(d) for d in self.v["object_view_pullbacks"]])
        for k, (x, y) in enumerate(candidates):
            what = f"the view above ({xy[0]:+.2f}, {xy[1]:+.2f}) m" + (
                f", {math.hypot(xy[0] - x, xy[1] - y):.2f} m back towards the base" if k else "")
            if self.move_camera(np.array([x, y, position[2]]), quaternion, what, quiet=k + 1 < len(candidates)):
                return True
        return True  # as go_to_view: the view is used from wherever the arm stopped

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray, what: str, quiet: bool = False) -> bool:
        """A MoveCamera goal to the camera pose (world): whether the arm reached it (a move that ends short is
        logged unless ``quiet``; `go_to_view` uses the view all the same), NodeFailure when it does not answer."""
        target = PoseStamped(pose=pose_msg(position, quaternion))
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
        if not self.spin_until(result.done, float(self.v["move_timeout"])):
            raise self._failure(f"MoveCamera: no result within {self.v['move_timeout']:.0f} s")
        outcome = result.result().result
        if not outcome.success and not quiet:
            self.get_logger().warn(f"{what} not reached: {outcome.message}")
        return bool(outcome.success)

    def capture_and_perceive(self) -> tuple[float, ObjectGraspsArray, Grasp | None]:
        """A capture and the perception chain's answer for it. Images travel best-effort, so a frame can be lost on
        the way (a subscriber that just connected, a busy node): after ``recapture_after`` s without an answer the
        capture is repeated, until ``perception_timeout`` s have passed in all; then NodeFailure names the stage
        that did not answer."""
        deadline = time.monotonic() + float(self.v["perception_timeout"])
        stamps: list[float] = []
        while True:
            stamps.append(self.capture())
            wait = min(float(self.v["recapture_after"]), max(deadline - time.monotonic(), 0.0))
            found: list[float] = []

            def answered() -> bool:
                found.extend(s for s in stamps if s in self.stores["per_object"].messages)
                return bool(found)

            if self.spin_until(answered, wait):
                stamp = found[0]
                return stamp, *self.perceive(stamp)
            if time.monotonic() >= deadline:
                chain = [("depth", "sim_bridge / camera"), ("instances", "segmentation"),
                         ("candidates", "grasp_detection"), ("per_object", "object_grasp_matching")]
                last = stamps[-1]
                stuck = next((who for key, who in chain if last not in self.stores[key].messages), "?")
                raise self._failure(f"no /grasps/per_object for {len(stamps)} capture(s) within "
                                    f"{self.v['perception_timeout']:.0f} s (stuck at {stuck})")
            self.get_logger().warn(f"no answer to the capture at {stamps[-1]:.3f} within {wait:.0f} s: capturing "
                                   f"again")

    def align_and_perceive(self) -> tuple[float, ObjectGraspsArray, Grasp | None]:
        """Monozone view alignment: the alignment node moves the camera, captures and detects; its answer is
        published on the matching node's topics with the final capture's stamp, which its response names."""
        timeout = float(self.v["align_timeout"])
        response = self.call(self.align_client, Trigger.Request(), timeout)
        if not response.success:
            raise NodeFailure(f"view alignment failed: {response.message}")
        self.get_logger().info(f"view alignment: {response.message}")
        # back to the observation pose: the pick's approach is planned from there, as without alignment (a joint
        # move from a low aligned view to the pre-grasp pose can sweep the fingers through the pile); the grasp
        # stays valid, it is in the camera frame at the aligned capture's stamp
        self.call(self.home_client, Trigger.Request(), float(self.v["service_timeout"]))
        stamp = self.exact_stamp(printed_stamp(response.message), "per_object",
                                 float(self.v["selection_timeout"]) + 3.0)
        if stamp not in self.stores["per_object"].messages:
            raise self._failure(f"no /grasps/per_object for the aligned capture at {stamp:.3f}")
        return stamp, *self.perceive(stamp)

    def perceive(self, stamp: float) -> tuple[ObjectGraspsArray, Grasp | None]:
        per_object = self.stores["per_object"].messages[stamp]
        selected = None
        if any(len(o.grasps) for o in per_object.objects):
            selected = self.wait_for("selected", stamp, float(self.v["selection_timeout"]))
        return per_object, selected

    def execute(self, grasp: Grasp) -> Any:
        """Send the grasp; returns the ExecuteGrasp result."""
        if not self.execute_client.wait_for_server(timeout_sec=10.0):
            raise self._failure(f"action {contract.EXECUTE_GRASP} is not available")
        goal = ExecuteGrasp.Goal(grasp=grasp, place_back=bool(self.v["place_back"]))
        send = self.execute_client.send_goal_async(goal)
        timeout = float(self.v["execution_timeout"])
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
        return result.result().result

    # ------------------------------------------------------------------------------------------------ loop
    def stage_times(self, stamp: float, requested: float, done: float) -> dict[str, float]:
        times: dict[str, float] = {}
        if self.v["view_alignment"]:  # moves, captures and detection all happen inside the alignment node
            at = self.stores["per_object"].arrival.get(stamp, requested)
            times["alignment"] = max(at - requested, 0.0)
            times["execution"] = max(done - at, 0.0)
            return times
        arrival = {k: self.stores[k].arrival.get(stamp) for k in ("depth", "instances", "candidates", "per_object")}
        previous, names = requested, ("capture", "segmentation", "detection", "matching")
        for name, key in zip(names, ("depth", "instances", "candidates", "per_object")):
            at = arrival[key]
            if at is not None:
                times[name] = max(at - previous, 0.0)
                previous = at
        times["execution"] = max(done - previous, 0.0)
        return times

    def save_images(self, episode: int, attempt: int, stamp: float, grasp: Grasp | None,
                    prefix: str = "") -> dict[str, str]:
        """Depth, overlays and the chosen grasp of the capture at ``stamp`` as PNGs (keys prefixed by ``prefix``)."""
        if not self.v["save_images"]:
            return {}
        images: dict[str, np.ndarray] = {}
        try:
            depth = self.stores["depth"].messages.get(stamp)
            if depth is not None:
                images["depth"] = np.array(depth_image_metres(depth))
            for key in ("seg_overlay", "grasp_overlay", "mva_debug"):
                msg = self.stores[key].messages.get(stamp)
                if msg is not None:
                    images[key] = np.array(image_array(msg))
            if grasp is not None:
                base = images.get("seg_overlay", images.get("grasp_overlay"))
                if base is not None and base.ndim == 3:
                    images["chosen_grasp"] = draw_grasp(base, grasp.center_u, grasp.center_v, grasp.angle,
                                                        grasp.rect_width, grasp.rect_height)
            return save_attempt_images(self.run_dir, episode, attempt, {prefix + k: v for k, v in images.items()})
        except Exception as exc:  # images are a by-product: never lose the attempt over them
            self.get_logger().warn(f"attempt images not saved: {type(exc).__name__}: {exc}")
            return {}

    def run_episode(self, index: int) -> EpisodeRecord:
        sc = self.scenario
        seed = sc.seed + index
        started = time.monotonic()
        methods: dict[str, str] = {}
        scenario = {**sc.to_dict(), "seed": seed, "place_back": bool(self.v["place_back"])}
        stop_reason, message, present = "", "", sc.num_objects
        tracker = EpisodeTracker(self.limits, sc.num_objects)
        self.failed_positions = []
        start_census = None
        try:
            if self.v["reset_scene"]:
                request = ResetScene.Request(scene_type=sc.scene_type, num_objects=sc.num_objects, seed=seed,
                                             object_source=sc.object_source, objects_dir=sc.objects_dir,
                                             split=sc.split, max_rest_width=float(sc.max_rest_width))
                response = self.call(self.reset_client, request, float(self.v["reset_timeout"]))
                if not response.success:
                    raise RuntimeError(f"scene reset refused: {response.message}")
            self.call(self.home_client, Trigger.Request(), float(self.v["service_timeout"]))
            if self.v["view_alignment"]:  # a new scene: targets remembered from the last one mean nothing
                self.call(self.align_reset_client, Trigger.Request(), float(self.v["service_timeout"]))
            methods = self.read_methods()
            self.home_camera = self.observation_camera_pose() if self.extra_views else None
            start_census = self.fresh_census(time.monotonic())
            if start_census is not None:
                present = len(start_census.on_table)
                tracker.num_objects = present
            self.get_logger().info(f"episode {index}: {sc.num_objects} objects ({sc.scene_type}, {sc.split} split, "
                                   f"seed {seed}), {present} on the table; methods {methods}")
            while not stop_reason:
                stop_reason = tracker.stop_reason(time.monotonic() - started) or self.attempt(index, tracker)
        except NodeFailure as exc:
            stop_reason, message = STOP_NODE_FAILURE, str(exc)
            self.get_logger().error(f"episode {index} ended: {exc}")
        except Exception as exc:
            stop_reason, message = STOP_ERROR, f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"episode {index} ended by an error: {message}")
        # Objects carried into the bin (ground truth); without it, each successful grasp counts as one removal.
        removed = tracker.successes
        end_census = self.fresh_census(time.monotonic()) if stop_reason != STOP_NODE_FAILURE else None
        if end_census is None and self.v["use_ground_truth"] and self.gt_objects is not None:
            end_census = self.fresh_census(-math.inf)  # the last known state
        if start_census is not None and end_census is not None:
            removed = len(set(end_census.in_bin) - set(start_census.in_bin))
        if self.v["place_back"]:
            removed = 0
        left = self.objects_left(end_census) if end_census is not None else None
        limit = float(self.v["graspable_width"])
        left_graspable = -1 if left is None else sum(o["footprint_width_m"] <= limit for o in left)
        return EpisodeRecord(episode=index, scenario=scenario, methods=methods, objects_present=present,
                             objects_removed=min(removed, present), attempts=tracker.attempts,
                             successes=tracker.successes, stop_reason=stop_reason,
                             wall_time_s=time.monotonic() - started, message=message,
                             objects_left_graspable=left_graspable, objects_left=left or [])

    def attempt(self, episode: int, tracker: EpisodeTracker) -> str:
        """One attempt; returns a stop reason found by perception ('' = go on). Records the attempt if one was
        made. NodeFailure propagates (after recording the attempt when it happened during execution)."""
        number = tracker.attempts + 1
        t_start = time.monotonic()
        self.call(self.home_client, Trigger.Request(), float(self.v["service_timeout"]))
        before = self.fresh_census(t_start)
        requested = time.monotonic()
        stamp, per_object, grasp, view, reason = self.observe(episode, number)
        if reason or grasp is None:
            return reason or STOP_NO_GRASP
        name = self.object_name(stamp, grasp.center_u, grasp.center_v)
        record = AttemptRecord(
            episode=episode, attempt=number, instance_id=int(grasp.instance_id), object_name=name,
            grasp_quality=float(grasp.quality), grasp_width_m=float(grasp.width), success=False,
            failure_reason="", message="", os_score=math.nan, oe_score=math.nan, planning_time_s=math.nan,
            execution_time_s=math.nan, stage_times_s={}, wall_time_s=math.nan,
            objects_on_table_before=-1 if before is None else len(before.on_table), objects_on_table_after=-1,
            images={})
        failure: NodeFailure | None = None
        try:
            result = self.execute(grasp)
            record.success, record.failure_reason, record.message = bool(result.success), result.failure_reason, \
                result.message
            record.os_score = float(result.os_score) if result.os_score >= 0 else math.nan
            record.oe_score = float(result.oe_score) if result.oe_score >= 0 else math.nan
            record.planning_time_s, record.execution_time_s = float(result.planning_time), \
                float(result.execution_time)
        except NodeFailure as exc:
            failure = exc
            record.failure_reason, record.message = "no_result", str(exc)
        done = time.monotonic()
        record.stage_times_s = self.stage_times(stamp, requested, done)
        record.wall_time_s = done - t_start
        if failure is None:
            after = self.fresh_census(done)
            record.objects_on_table_after = -1 if after is None else len(after.on_table)
        record.images = self.save_images(episode, number, stamp, grasp)
        tracker.record(record.success, record.failure_reason)
        pose = self.camera_pose_at(stamp)
        world = None if pose is None else tuple(transform_points(np.array(_position(grasp)), *pose))
        if not record.success:
            self.failed_positions.append((view, _position(grasp), world,
                                          record.failure_reason in NO_RETRY_FAILURES, record.failure_reason))
        elif self.failed_positions:  # an object is gone: what an approach met next to it may have gone too
            _, _, worlds, flags, reasons = zip(*self.failed_positions)
            flags = still_ruled_out(flags, reasons, worlds, world, float(self.v["collision_retry_radius"]))
            self.failed_positions = [(v, p, w, flag, reason)
                                     for (v, p, w, _, reason), flag in zip(self.failed_positions, flags)]
        self.attempts.append(record)
        outcome = "success" if record.success else f"failed ({record.failure_reason or 'unknown'})"
        self.get_logger().info(
            f"episode {episode} attempt {number}: {name or 'instance ' + str(record.instance_id)}, quality "
            f"{record.grasp_quality:.2f}, width {100 * record.grasp_width_m:.1f} cm: {outcome}, "
            f"{record.wall_time_s:.1f} s")
        if failure is not None:
            raise failure
        if self.v["view_alignment"] and record.failure_reason in PLANNING_FAILURES:
            # the alignment node would hand the same target out again: tell it the arm cannot reach it
            self.call(self.align_avoid_client, Trigger.Request(), float(self.v["service_timeout"]))
        return ""

    def avoid_repeats(self, grasp: Grasp, per_object: ObjectGraspsArray, view: Any,
                      stamp: float) -> tuple[Grasp | None, bool]:
        """`avoid_failed` against the grasps that failed in this episode, compared in the world (from each capture's
        camera pose), so that a grasp that failed from one view is known from any other; where a camera pose is not
        known, in the camera frame of the same view. With view alignment the alignment node keeps its own memory of
        failed targets."""
        if self.v["view_alignment"]:
            return grasp, False
        radius = float(self.v["retry_exclusion_radius"])
        candidates = [g for o in per_object.objects for g in o.grasps]
        pose = self.camera_pose_at(stamp)
        if pose is not None:
            here, *others = transform_points(np.array([_position(g) for g in [grasp] + candidates]), *pose)
            alternatives = [(g, w, float(g.quality)) for g, w in zip(candidates, others)]
            failed = [w for _, _, w, _, _ in self.failed_positions if w is not None]
            no_retry = [w for _, _, w, hopeless, _ in self.failed_positions if w is not None and hopeless]
            return avoid_failed(grasp, here, alternatives, failed, radius, no_retry)
        alternatives = [(g, _position(g), float(g.quality)) for g in candidates]
        failed = [p for v, p, _, _, _ in self.failed_positions if v == view]
        no_retry = [p for v, p, _, hopeless, _ in self.failed_positions if v == view and hopeless]
        return avoid_failed(grasp, _position(grasp), alternatives, failed, radius, no_retry)

    def camera_pose_at(self, stamp: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The world pose (position, quaternion xyzw) of the camera at the capture ``stamp`` from /camera/pose (None
        when it has not come)."""
        msg = self.camera_poses.messages.get(stamp)
        return None if msg is None else pose_arrays(msg.pose)

    def write(self) -> dict:
        title = f"declutter {self.scenario.name}: {self.scenario.num_objects} objects, {self.scenario.split} split"
        return write_run_folder(self.run_dir, self.episodes, self.attempts, title=title)

    def run(self) -> int:
        """Every episode, writing the run folder after each; 1 if an episode ended in a node failure."""
        code = 0
        if not self.spin_until(lambda: not self.missing_nodes(), float(self.v["startup_timeout"])):
            self.get_logger().warn(f"starting without {', '.join(self.missing_nodes())} (not seen within "
                                   f"{self.v['startup_timeout']:.0f} s)")
        for index in range(int(self.v["episodes"])):
            record = self.run_episode(index)
            self.episodes.append(record)
            metrics = self.write()
            self.get_logger().info(
                f"episode {index} done: {record.stop_reason}, {record.successes}/{record.attempts} grasps, "
                f"{record.objects_removed}/{record.objects_present} objects removed "
                f"({record.objects_left_graspable} graspable ones left), {record.wall_time_s:.0f} s")
            if record.objects_left:
                self.get_logger().info("left on the table (footprint width, at world x, y): " + ", ".join(
                    f"{o['name']} {100 * o['footprint_width_m']:.1f} cm at ({o['x']:+.2f}, {o['y']:+.2f}) m"
                    for o in record.objects_left))
            if record.stop_reason == STOP_NODE_FAILURE:
                code = 1
                break
        self.get_logger().info(
            f"run done: GSR {100 * metrics['gsr']:.1f} % ({metrics['successes']}/{metrics['attempts']}), DR "
            f"{100 * metrics['dr']:.1f} % ({metrics['objects_removed']}/{metrics['objects_present']}); "
            f"results in {self.run_dir}")
        return code


def main(argv: list[str] | None = None) -> int:
    node: DeclutterNode | None = None
    code = 0
    with InterruptOnStop():  # Ctrl-C / SIGTERM: KeyboardInterrupt here, not rclpy's handlers (runner.StopRequest)
        rclpy.init(args=argv if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = DeclutterNode()
            code = node.run()
            if not node.v["exit_when_done"]:
                while rclpy.ok():
                    rclpy.spin_once(node, timeout_sec=SPIN_PERIOD_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            if node is not None and (node.attempts or node.episodes):
                node.write()  # keep what was measured
        except (ValueError, FileNotFoundError) as exc:
            print(f"declutter: cannot start: {exc}", file=sys.stderr)
            code = 2
        finally:
            rclpy.try_shutdown()
            if node is not None:
                node.destroy_node()
    return code


if __name__ == "__main__":
    sys.exit(main())
