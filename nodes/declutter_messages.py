"""Messages of the declutter task's interfaces as the library's types (`graspseg_ros.tasks.declutter.io`)."""
from __future__ import annotations

import math
from typing import Any

from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.tasks.declutter.io import Capture, GraspOutcome, Observation, SeenObject, TaskGrasp, WorldObject


def task_grasp(msg: Any) -> TaskGrasp:
    """A graspseg_interfaces/Grasp; the message itself is the grasp's ``source`` (what ExecuteGrasp takes)."""
    p, q = msg.pose.position, msg.pose.orientation
    rect = GraspRectangle(float(msg.center_u), float(msg.center_v), float(msg.angle), float(msg.rect_width),
                          float(msg.rect_height), float(msg.quality))
    return TaskGrasp((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), float(msg.width), float(msg.quality),
                     int(msg.instance_id), rect, msg)


def observation(stamp: float, per_object: Any, selected: Any | None) -> Observation:
    """/grasps/per_object (ObjectGraspsArray) and /grasps/selected (Grasp or None) of the capture at ``stamp``."""
    objects = tuple(SeenObject(int(o.instance_id), (o.centroid.x, o.centroid.y, o.centroid.z),
                               tuple(task_grasp(g) for g in o.grasps)) for o in per_object.objects)
    return Observation(Capture(stamp), objects, None if selected is None else task_grasp(selected))


def world_objects(msg: Any) -> list[WorldObject]:
    """/sim/ground_truth/objects (SimObjectArray)."""
    out = []
    for o in msg.objects:
        p, q, lo, hi = o.pose.position, o.pose.orientation, o.local_aabb_min, o.local_aabb_max
        out.append(WorldObject(int(o.label), o.name, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (lo.x, lo.y, lo.z),
                               (hi.x, hi.y, hi.z)))
    return out


def grasp_outcome(result: Any) -> GraspOutcome:
    """An ExecuteGrasp result (OS / OE -1: not measured, NaN)."""
    return GraspOutcome(bool(result.success), result.failure_reason, result.message,
                        float(result.os_score) if result.os_score >= 0 else math.nan,
                        float(result.oe_score) if result.oe_score >= 0 else math.nan,
                        float(result.planning_time), float(result.execution_time))
