"""Grasps as they travel between the nodes, in-process: a detector's grasp with the values a Grasp message carries.

Over ROS the grasp_detection node sends its candidates best first as Grasp messages, whose opening, quality and
rectangle are float32; matching, selection, the task and the arm all read those. `carried` gives a detector's grasp
the same values, so the in-process chain decides on the numbers the graph's nodes see. `task_grasp` is the task's
view of one (`graspseg_ros.tasks.declutter.io.TaskGrasp`, the carried grasp as its ``source``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.tasks.declutter.io import TaskGrasp


def _f32(value: float) -> float:
    return float(np.float32(value))


@dataclass(frozen=True)
class CarriedGrasp:
    """A grasp in the camera optical frame of its capture: rectangle (px, float32 values), quality (float32), the
    instance it is on (-1: none), TCP position (m) and orientation (xyzw), opening (m, float32) and the detector's
    own grasp."""

    rectangle: GraspRectangle
    quality: float
    instance_id: int
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    width_m: float
    detected: Any = None


def carried(grasp: Any, instance_id: int | None = None) -> CarriedGrasp:
    """``grasp`` (a `graspseg_ros.grasping.placement.Grasp2D3D`: ``rectangle``, ``quality``, ``position``,
    ``quaternion``, ``width_m``, ``instance_id``) as a Grasp message carries it; ``instance_id`` replaces its own."""
    r = grasp.rectangle
    quality = _f32(grasp.quality)
    rect = GraspRectangle(_f32(r.u), _f32(r.v), _f32(r.angle), _f32(r.width), _f32(r.height), quality)
    own = int(grasp.instance_id) if instance_id is None else int(instance_id)
    return CarriedGrasp(rect, quality, own, tuple(float(x) for x in grasp.position),  # type: ignore[arg-type]
                        tuple(float(x) for x in grasp.quaternion), _f32(grasp.width_m), grasp)  # type: ignore[arg-type]


def best_first(grasps: list[Any]) -> list[CarriedGrasp]:
    """The detector's candidates as the grasp_detection node sends them: best quality first, carried."""
    return [carried(g) for g in sorted(grasps, key=lambda g: -g.quality)]


def task_grasp(grasp: CarriedGrasp) -> TaskGrasp:
    return TaskGrasp(grasp.position, grasp.quaternion, grasp.width_m, grasp.quality, int(grasp.instance_id),
                     grasp.rectangle, grasp)
