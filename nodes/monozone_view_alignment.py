"""ROS 2 node ``monozone_view_alignment``: MCIGP's monozone view alignment and instance-specific grasp detection.

On ``/monozone/align_and_detect`` (std_srvs/Trigger) it runs one alignment + detection:

1. capture (``/sim/capture`` when ``trigger_capture``, else the camera's next frame) and read the depth, its
   CameraInfo and the camera pose of that capture (``/camera/pose``);
2. **global alignment**: the minimum-depth valid pixel over the table's workspace (``table.lower`` / ``upper``,
   object heights ``min_object_height``..``max_object_height``; depth holes filled first) is brought to the image
   centre by a camera translation parallel to the image plane (MCIGP equation 4), through ``/arm/move_camera``;
3. **D-MVA** (``alignment: depth``): ``depth_moves`` more such moves, each to the minimum inside the central
   ``monozone_size`` square; **Q-MVA** (``alignment: quality``): one move to the highest grasp-quality pixel the grasp
   net predicts inside the monozone (equation 5); ``alignment: none``: no move at all (the fixed view; the target is
   then the minimum-depth object, not the image centre);
4. **ISGD** on the final capture's instances (``/segmentation/instances`` of that stamp):
   `graspseg_ros.mcigp.isgd` (cross-prompted segmentation, masked detection, grasp candidate
   optimisation, jaw-side depth filter, shallowest grasp, width refinement);
5. publishes ``/grasps/per_object`` (the target with its grasps; empty when nothing is on the table),
   ``/grasps/selected`` and ``/grasps/selected_pose`` with the final capture's header (the same topics and types as
   ``object_grasp_matching``, so the declutter task can use either), and ``/monozone/debug`` (rgb8: the stages side
   by side). The response's message ends with the final capture's stamp (``... stamp <s>``).

Camera moves stay inside ``table`` in x, y and between ``min_camera_height`` and ``max_camera_height`` above it;
at most ``max_moves`` per call; each move is logged. Not to be run beside ``object_grasp_matching`` (both publish the
selected grasp): config/graph_declutter_mva.yaml runs it instead of grasp_detection + matching.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import OrderedDict
from typing import Any

import cv2
import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from rclpy.action import ActionClient
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, RegionOfInterest
from std_srvs.srv import Trigger

from graspseg_interfaces.action import MoveCamera
from graspseg_interfaces.msg import Grasp, ObjectGrasps, ObjectGraspsArray
from graspseg_nodes.conversions import (InputError, depth_frame, grasp_msg, image_array, image_msg, match_stamp,
                                        pose_arrays, pose_msg, printed_stamp, remember)
from graspseg_nodes.runner import declare_parameters, run_node
from graspseg_ros import contract
from graspseg_ros.mcigp import monozone
from graspseg_ros.camera_model import CameraIntrinsics, backproject, transform_points
from graspseg_ros.grasping.clearance import gripper_clearance_from
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.mcigp.isgd import InstanceSpecificDetector, ISGDConfig
from graspseg_ros.grasping.methods import make_instance_detector
from graspseg_ros.visualization import colourise_depth, instance_overlay

ALIGNMENTS = ("depth", "quality", "none")
ALIGN_SERVICE = contract.MONOZONE_ALIGN
DEBUG_IMAGE = contract.MONOZONE_DEBUG
RESET_SERVICE = contract.MONOZONE_RESET

PARAMETERS: dict[str, Any] = {
    "alignment": "depth",          # depth (D-MVA) | quality (Q-MVA) | none (fixed view)
    "monozone_size": 224,          # px
    "depth_moves": 2,              # D-MVA moves inside the monozone after the global one
    "max_moves": 3,
    "max_targets": 10,             # targets tried per request when one has no grasp
    "max_retries": 1,              # a target returned again at the same place (its grasp failed) is retried this
                                   # many times, then avoided until /monozone/reset_memory
    "target_radius": 0.03,         # m: two targets closer than this (world) are the same object
    "table.lower": [0.1, -0.6],    # world x, y (m) the aligned point and the camera must stay over
    "table.upper": [0.9, 0.6],
    "table.z": 0.0,
    "min_object_height": 0.005,    # m above the table: lower points are the table
    "max_object_height": 0.35,
    "min_camera_height": 0.25,     # m above the table
    "max_camera_height": 0.8,
    "position_tolerance": 0.01,    # m for MoveCamera (a move that ends short only costs alignment accuracy)
    "cps": True,
    "gco": True,
    "gco_step_deg": 2.0,
    "input_rotation_deg": 30.0,
    "depth_threshold": 0.009,      # m, T_d of equation 10
    "calibration_margin": 0.005,   # m added on each side after the width refinement
    "method": "mask_geometry",     # grasp detector: mask_geometry | net
    "weights": "",                 # net weights ('' = shipped); Q-MVA always uses the net's quality
    "max_width": 0.08,
    "open_margin": 0.02,
    "finger_length": 0.036,
    "finger_thickness": 0.020,
    "finger_base_thickness": 0.027,
    "finger_width": 0.024,
    "palm_length": 0.20,
    "palm_width": 0.048,
    "grasp_depth_offset": 0.015,
    "trigger_capture": True,
    "capture_timeout": 20.0,       # s for one capture's depth + pose + instances, retries included
    "recapture_after": 6.0,        # s without all of a capture's messages before it is taken again (a lost frame)
    "move_timeout": 60.0,          # s for one MoveCamera goal
    "threads": 2,
    "max_image_pixels": 4096 * 3072,
}


class _Failed(RuntimeError):
    pass


class MonozoneViewAlignmentNode(Node):
    def __init__(self) -> None:
        super().__init__("monozone_view_alignment")
        v = declare_parameters(self, PARAMETERS)
        if v["alignment"] not in ALIGNMENTS:
            raise ValueError(f"alignment must be one of {ALIGNMENTS}, got {v['alignment']!r}")
        self.v = v
        clearance = gripper_clearance_from(v)
        detector = make_instance_detector(v["method"], v["weights"] or None, threads=int(v["threads"]),
                                          max_width_m=float(v["max_width"]), width_margin_m=float(v["open_margin"]),
                                          grasp_depth_offset_m=float(v["grasp_depth_offset"]), clearance=clearance)
        self.isgd = InstanceSpecificDetector(detector, ISGDConfig(
            cps=bool(v["cps"]), gco=bool(v["gco"]), gco_step_deg=float(v["gco_step_deg"]),
            input_rotation_deg=float(v["input_rotation_deg"]), depth_threshold_m=float(v["depth_threshold"]),
            calibration_margin_m=float(v["calibration_margin"])))
        self.quality_net = None
        if v["alignment"] == "quality":  # Q-MVA needs a quality map: the grasp net's
            self.quality_net = make_instance_detector("net", v["weights"] or None, threads=int(v["threads"]))
        self._lock = threading.Lock()
        self._info: CameraInfo | None = None
        self._stores: dict[str, OrderedDict[float, Any]] = {k: OrderedDict() for k in ("depth", "pose", "instances")}
        group = ReentrantCallbackGroup()
        sensor = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Image, contract.DEPTH_IMAGE, lambda m: self._keep("depth", m), sensor,
                                 callback_group=group)
        self.create_subscription(CameraInfo, contract.DEPTH_INFO, self._on_info, sensor, callback_group=group)
        self.create_subscription(PoseStamped, contract.CAMERA_POSE, lambda m: self._keep("pose", m), 5,
                                 callback_group=group)
        self.create_subscription(Image, contract.SEG_INSTANCES, lambda m: self._keep("instances", m), sensor,
                                 callback_group=group)
        self.capture_client = self.create_client(Trigger, contract.CAPTURE, callback_group=group)
        self.move_client = ActionClient(self, MoveCamera, contract.MOVE_CAMERA, callback_group=group)
        self.pub_objects = self.create_publisher(ObjectGraspsArray, contract.GRASPS_PER_OBJECT, 5)
        self.pub_selected = self.create_publisher(Grasp, contract.GRASP_SELECTED, 5)
        self.pub_selected_pose = self.create_publisher(PoseStamped, contract.GRASP_SELECTED_POSE, 5)
        self.pub_debug = self.create_publisher(Image, DEBUG_IMAGE, 2)
        self.create_service(Trigger, ALIGN_SERVICE, self._serve, callback_group=group)
        self.create_service(Trigger, RESET_SERVICE, self._reset_memory, callback_group=group)
        self.create_service(Trigger, contract.MONOZONE_AVOID_LAST, self._avoid_last, callback_group=group)
        self.memory = monozone.TargetMemory(float(v["target_radius"]), int(v["max_retries"]))
        self.get_logger().info(f"monozone_view_alignment ready: {v['alignment']} alignment, cps {v['cps']}, gco "
                               f"{v['gco']}, {v['method']} grasps")

    # ------------------------------------------------------------------------------------------------ plumbing
    def _on_info(self, msg: CameraInfo) -> None:
        self._info = msg

    def _keep(self, key: str, msg: Any) -> None:
        with self._lock:
            remember(self._stores[key], msg, keep=6)

    def _wait(self, done: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def capture(self, need_instances: bool) -> tuple[float, np.ndarray, CameraIntrinsics, np.ndarray, np.ndarray,
                                                        np.ndarray | None]:
        """One capture: stamp, depth (m), intrinsics, camera position and quaternion in world, instances (or None).
        Images travel best-effort: a capture whose messages are not all in after ``recapture_after`` s is taken
        again, up to ``capture_timeout`` s in all."""
        deadline = time.monotonic() + float(self.v["capture_timeout"])
        keys = ("depth", "pose") + (("instances",) if need_instances else ())
        while True:
            stamp = self._take()
            wait = min(float(self.v["recapture_after"]), max(deadline - time.monotonic(), 0.1))
            if self._wait(lambda: all(stamp in self._stores[k] for k in keys), wait):
                break
            if time.monotonic() >= deadline:
                missing = [k for k in keys if stamp not in self._stores[k]]
                raise _Failed(f"capture {stamp:.3f} incomplete after {self.v['capture_timeout']:.0f} s (missing "
                              f"{missing})")
            self.get_logger().warn(f"capture {stamp:.3f} incomplete after {wait:.0f} s: capturing again")
        with self._lock:
            depth_msg, pose = self._stores["depth"][stamp], self._stores["pose"][stamp]
            labels_msg = self._stores["instances"].get(stamp) if need_instances else None
        try:
            metres, intr = depth_frame(depth_msg, self._info, int(self.v["max_image_pixels"]))
        except InputError as exc:
            raise _Failed(f"depth frame: {exc}") from None
        position, quaternion = pose_arrays(pose.pose)
        labels = None if labels_msg is None else np.array(image_array(labels_msg)).astype(np.int32)
        return stamp, metres, intr, position, quaternion, labels

    def _take(self) -> float:
        """Trigger a capture (or wait for the camera's next depth image); its header stamp."""
        timeout = float(self.v["capture_timeout"])
        if self.v["trigger_capture"]:
            if not self.capture_client.wait_for_service(timeout_sec=5.0):
                raise _Failed(f"{contract.CAPTURE} is not available")
            future = self.capture_client.call_async(Trigger.Request())
            if not self._wait(future.done, timeout) or not future.result().success:
                raise _Failed("capture failed or timed out")
            printed = printed_stamp(future.result().message)

            def exact() -> float | None:
                with self._lock:
                    return match_stamp(list(self._stores["depth"]), printed)

            self._wait(lambda: exact() is not None, min(timeout, float(self.v["recapture_after"])))
            return exact() or round(printed, 9)
        with self._lock:
            before = max(self._stores["depth"], default=-math.inf)
        if not self._wait(lambda: max(self._stores["depth"], default=-math.inf) > before, timeout):
            raise _Failed("no new depth image")
        return max(self._stores["depth"])

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        if not self.move_client.wait_for_server(timeout_sec=5.0):
            raise _Failed(f"{contract.MOVE_CAMERA} is not available")
        target = PoseStamped(pose=pose_msg(position, quaternion))
        target.header.frame_id = contract.WORLD_FRAME
        goal = MoveCamera.Goal(target=target, position_tolerance=float(self.v["position_tolerance"]))
        for _ in range(5):  # the arm takes one motion at a time: a goal sent as the last one ends may be refused
            send = self.move_client.send_goal_async(goal)
            if not self._wait(send.done, 10.0):
                self.get_logger().warn("camera move: the arm did not answer the goal; going on from here")
                return
            if send.result().accepted:
                break
            time.sleep(0.3)
        else:
            self.get_logger().warn("camera move: the arm refused the goal 5 times; going on from here")
            return
        result = send.result().get_result_async()
        if not self._wait(result.done, float(self.v["move_timeout"])):
            raise _Failed("camera move timed out")
        outcome = result.result().result
        if not outcome.success:  # short of the target (or unreachable): go on from where the camera is
            self.get_logger().warn(f"camera move: {outcome.message}")

    # ------------------------------------------------------------------------------------------------ alignment
    def workspace(self, depth: np.ndarray, intr: CameraIntrinsics, position: np.ndarray,
                  quaternion: np.ndarray) -> np.ndarray:
        v = self.v
        return monozone.workspace_mask(depth, intr, position, quaternion, tuple(v["table.lower"]),
                                       tuple(v["table.upper"]), table_z=float(v["table.z"]),
                                       min_height=float(v["min_object_height"]),
                                       max_height=float(v["max_object_height"]))

    def target_pose(self, u: float, v_: float, z: float, intr: CameraIntrinsics, position: np.ndarray,
                    quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = self.v
        shift = monozone.alignment_translation(u, v_, z, intr)
        new_position, new_quaternion = monozone.aligned_camera_pose(position, quaternion, shift,
                                                                    tuple(v["table.lower"]), tuple(v["table.upper"]))
        height = float(np.clip(new_position[2] - float(v["table.z"]), float(v["min_camera_height"]),
                               float(v["max_camera_height"])))
        new_position[2] = float(v["table.z"]) + height
        return new_position, new_quaternion

    def quality_target(self, depth: np.ndarray, window: tuple[int, int, int, int]) -> tuple[float, float] | None:
        x0, y0, x1, y1 = window
        crop = np.asarray(depth[y0:y1, x0:x1], np.float32)
        if not np.isfinite(crop).any():
            return None
        net = self.quality_net
        size = net.crop_size
        resized = cv2.resize(np.nan_to_num(crop, nan=0.0), (size, size), interpolation=cv2.INTER_AREA)
        resized[resized <= 0] = np.nan
        quality = net.quality_map(resized)  # a context net gets empty context channels, as in scene mode
        full = np.zeros(depth.shape, np.float32)
        full[y0:y1, x0:x1] = cv2.resize(quality, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
        return monozone.q_mva_target(full, window)

    def align(self, log: list[str], avoid: list[np.ndarray]) -> tuple[float, np.ndarray, CameraIntrinsics,
                                                                      np.ndarray | None, tuple[float, float] | None,
                                                                      list[np.ndarray], np.ndarray, np.ndarray]:
        """The moves; returns the final capture (stamp, depth, intrinsics, instances), the target pixel for ISGD
        (None: the image centre), debug images of each view and the final camera pose. Pixels within target_radius
        of an ``avoid`` point (world) are not aligned to."""
        mode = self.v["alignment"]
        views: list[np.ndarray] = []
        stamp, depth, intr, position, quaternion, labels = self.capture(need_instances=mode == "none")
        moves = 0
        plan = [] if mode == "none" else ["global"] + (["depth"] * int(self.v["depth_moves"]) if mode == "depth"
                                                       else ["quality"])
        target: tuple[float, float] | None = None
        for step in plan[: int(self.v["max_moves"])]:
            filled = monozone.fill_depth_holes(depth)
            mask = self.workspace(filled, intr, position, quaternion) & ~self.near(filled, intr, position,
                                                                                   quaternion, avoid)
            window = None if step == "global" else monozone.monozone_window(intr.width, intr.height,
                                                                             int(self.v["monozone_size"]))
            if step == "quality":
                uv = self.quality_target(filled, window)
                found = None if uv is None else (uv[0], uv[1], float(filled[int(round(uv[1])), int(round(uv[0]))]))
            else:
                found = monozone.min_depth_pixel(filled, mask=mask, window=window)
            views.append(self._debug_view(depth, found, window))
            if found is None:
                if step == "global":
                    log.append("nothing (else) on the table in view")
                    return stamp, depth, intr, None, None, views, position, quaternion
                break
            u, v_, z = found
            new_position, new_quaternion = self.target_pose(u, v_, z, intr, position, quaternion)
            if np.linalg.norm(new_position - position) < 0.002:
                log.append(f"{step}: already aligned ({u:.0f}, {v_:.0f})")
                continue
            self.move_camera(new_position, new_quaternion)
            moves += 1
            log.append(f"{step} move {moves}: pixel ({u:.0f}, {v_:.0f}) at {z:.3f} m -> camera "
                       f"{np.round(new_position, 3).tolist()}")
            stamp, depth, intr, position, quaternion, labels = self.capture(need_instances=False)
        if mode == "none":
            filled = monozone.fill_depth_holes(depth)
            mask = self.workspace(filled, intr, position, quaternion) & ~self.near(filled, intr, position, quaternion,
                                                                                   avoid)
            found = monozone.min_depth_pixel(filled, mask=mask)
            if found is None:
                log.append("nothing (else) on the table in view")
                return stamp, depth, intr, None, None, views, position, quaternion
            target = (found[0], found[1])
        else:  # the final view's instances
            stamp, depth, intr, position, quaternion, labels = self.capture(need_instances=True)
        return stamp, depth, intr, labels, target, views, position, quaternion

    def near(self, depth: np.ndarray, intr: CameraIntrinsics, position: np.ndarray, quaternion: np.ndarray,
             points: list[np.ndarray]) -> np.ndarray:
        """Pixels whose world point lies within target_radius (horizontally) of any of ``points``."""
        out = np.zeros(depth.shape, bool)
        if not points:
            return out
        world = transform_points(backproject(depth, intr), position, quaternion)
        for p in points:  # (x, y, z, radius): the target's centroid and horizontal extent
            with np.errstate(invalid="ignore"):
                out |= np.hypot(world[..., 0] - p[0], world[..., 1] - p[1]) <= p[3]
        return out

    def target_centroid(self, depth: np.ndarray, intr: CameraIntrinsics, position: np.ndarray,
                        quaternion: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """(x, y, z, radius): the world centroid of the target's points and their largest horizontal distance from it
        + 1 cm (at least target_radius), or None without valid points."""
        world = transform_points(backproject(depth, intr), position, quaternion)[mask]
        world = world[np.all(np.isfinite(world), axis=1)]
        if not len(world):
            return None
        centre = world.mean(axis=0)
        extent = float(np.hypot(world[:, 0] - centre[0], world[:, 1] - centre[1]).max())
        return np.array([*centre, max(extent + 0.01, float(self.v["target_radius"]))])

    def _reset_memory(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = True, f"forgot {self.memory.reset()} target(s)"
        return response

    def _avoid_last(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.memory.avoid_last()
        response.message = ("the last target is avoided until reset_memory" if response.success
                            else "no target handed out since the last reset")
        return response

    # ------------------------------------------------------------------------------------------------ output
    def _debug_view(self, depth: np.ndarray, found: Any, window: Any) -> np.ndarray:
        img = colourise_depth(depth)
        h, w = depth.shape
        cv2.drawMarker(img, (w // 2, h // 2), (255, 255, 255), cv2.MARKER_CROSS, 20, 1)
        if window is not None:
            cv2.rectangle(img, window[:2], (window[2] - 1, window[3] - 1), (255, 255, 255), 1)
        if found is not None:
            cv2.circle(img, (int(round(found[0])), int(round(found[1]))), 6, (255, 0, 255), 2)
        return img

    def publish(self, header: Any, depth: np.ndarray, intr: CameraIntrinsics, result: Any, labels: np.ndarray,
                views: list[np.ndarray]) -> None:
        out = ObjectGraspsArray(header=header)
        if result is not None and result.mask.any():
            rows, cols = np.nonzero(result.mask)
            entry = ObjectGrasps(instance_id=int(max(result.instance_id, 1)), pixel_count=int(rows.size),
                                 bbox=RegionOfInterest(x_offset=int(cols.min()), y_offset=int(rows.min()),
                                                       width=int(cols.max() - cols.min() + 1),
                                                       height=int(rows.max() - rows.min() + 1)))
            z = depth[rows, cols]
            ok = np.isfinite(z) & (z > 0)
            if ok.any():
                x = (cols[ok] - intr.cx) * z[ok] / intr.fx
                y = (rows[ok] - intr.cy) * z[ok] / intr.fy
                entry.centroid = Point(x=float(x.mean()), y=float(y.mean()), z=float(z[ok].mean()))
            for g in result.candidates:
                entry.grasps.append(self._grasp_msg(g, header, entry.instance_id))
            out.objects.append(entry)
        self.pub_objects.publish(out)
        if result is not None and result.grasp is not None:
            msg = self._grasp_msg(result.grasp, header, out.objects[0].instance_id)
            self.pub_selected.publish(msg)
            self.pub_selected_pose.publish(PoseStamped(header=header, pose=msg.pose))
        self._publish_debug(header, depth, labels, result, views)

    @staticmethod
    def _grasp_msg(g: Grasp2D3D, header: Any, instance_id: int) -> Grasp:
        return grasp_msg(g.rectangle, g.position, g.quaternion, g.width_m, g.quality, instance_id, header)

    def _publish_debug(self, header: Any, depth: np.ndarray, labels: np.ndarray | None, result: Any,
                       views: list[np.ndarray]) -> None:
        from graspseg_ros.tasks.declutter.report import draw_grasp

        panels = list(views)
        final = colourise_depth(depth)
        if labels is not None:
            final = instance_overlay(final, labels)
        if result is not None and result.mask.any():
            edges = cv2.morphologyEx(result.mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
            final[edges] = (255, 0, 255)
            for g in result.candidates[1:]:
                r = g.rectangle
                final = draw_grasp(final, r.u, r.v, r.angle, r.width, r.height, (255, 255, 0))
            if result.grasp is not None:
                r = result.grasp.rectangle
                final = draw_grasp(final, r.u, r.v, r.angle, r.width, r.height, (0, 255, 0))
        panels.append(final)
        height = 240
        scaled = [cv2.resize(p, (int(p.shape[1] * height / p.shape[0]), height)) for p in panels]
        self.pub_debug.publish(image_msg(np.ascontiguousarray(np.hstack(scaled)), "rgb8", header))

    # ------------------------------------------------------------------------------------------------ service
    def _serve(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        started = time.monotonic()
        log: list[str] = []
        try:
            avoid = self.memory.avoided()
            seen = None  # the last target without a grasp: reported as an object without grasps ('no grasp')
            for attempt in range(max(int(self.v["max_targets"]), 1)):
                stamp, depth, intr, labels, target, views, position, quaternion = self.align(log, avoid)
                result = None
                if labels is None:
                    if seen is not None:
                        stamp, depth, intr, labels, views, result = seen
                    break
                filled = monozone.fill_depth_holes(depth)
                objects = self.workspace(filled, intr, position, quaternion) & ~self.near(filled, intr, position,
                                                                                          quaternion, avoid)
                result = self.isgd.detect(depth, labels, intr, target, allowed=objects)
                log.append(f"target {attempt + 1}: instance {result.instance_id}, {int(result.mask.sum())} px, "
                           f"{result.notes}")
                centroid = self.target_centroid(depth, intr, position, quaternion, result.mask)
                if centroid is None:
                    break
                log.append(f"target at {np.round(centroid, 3).tolist()} (x, y, z, radius)")
                if result.grasp is None:
                    avoid.append(centroid)  # nothing to grasp on it: look for the next target
                    seen = (stamp, depth, intr, labels, views, result)
                    continue
                before = self.memory.hand_out(centroid)
                if self.memory.given_up(before):
                    log.append(f"target at {np.round(centroid[:3], 3).tolist()} handed out {before} times already: "
                               f"avoiding it")
                    avoid.append(centroid)
                    result = dataclasses.replace(result, grasp=None, candidates=[])
                    seen = (stamp, depth, intr, labels, views, result)
                    continue
                break
            with self._lock:
                header = self._stores["depth"][stamp].header
            self.publish(header, depth, intr, result, labels if labels is not None else np.zeros(depth.shape, int),
                         views)
            found = result is not None and result.grasp is not None
            response.success = True
            response.message = (f"{'grasp' if found else 'no grasp'}; {'; '.join(log)}; "
                                f"{time.monotonic() - started:.2f} s; stamp {stamp:.9f}")
        except _Failed as exc:
            response.success, response.message = False, f"{exc} ({'; '.join(log)})"
        except Exception as exc:  # a request must never take the node down
            response.success, response.message = False, f"{type(exc).__name__}: {exc}"
        # two call sites: rclpy refuses one call site logging at two severities ("Logger severity cannot be changed
        # between calls"), which would leave this request without a response
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().error(response.message)
        return response


def main(argv: list[str] | None = None) -> int:
    return run_node(MonozoneViewAlignmentNode, "monozone_view_alignment", argv, threads=4)


if __name__ == "__main__":
    import sys

    sys.exit(main())
