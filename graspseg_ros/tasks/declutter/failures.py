"""The grasps that failed in an episode, and the grasp to try instead of one that failed before.

The camera comes back to the same views, so an unchanged pile gives the same selection: a selected grasp within
``retry_exclusion_radius_m`` of one that failed is replaced by the best clear candidate of the view
(`rules.avoid_failed`). Grasps are compared in the world (from each capture's camera pose), so that a grasp that
failed from one view is known from every other; where a capture's camera pose is unknown, in the camera frame of
the same view. A success lifts the no-retry rule of approach collisions near it (`rules.still_ruled_out`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from graspseg_ros.camera_model import transform_points
from graspseg_ros.tasks.declutter.io import CameraPose, Observation, TaskGrasp
from graspseg_ros.tasks.declutter.rules import NO_RETRY_FAILURES, avoid_failed, still_ruled_out


@dataclass
class FailedGrasp:
    """A failed grasp: the view it was chosen from, its position in that view's camera frame, in the world (None:
    the capture's camera pose unknown), whether trying it again is hopeless, and the failure reason."""

    view: Any
    position: tuple[float, float, float]
    world: Any
    hopeless: bool
    reason: str


class FailedGrasps:
    """The failed grasps of one episode (module docstring)."""

    def __init__(self, exclusion_radius_m: float, collision_retry_radius_m: float) -> None:
        self.radius = float(exclusion_radius_m)
        self.collision_retry_radius = float(collision_retry_radius_m)
        self.failed: list[FailedGrasp] = []

    def instead_of(self, grasp: TaskGrasp, observation: Observation, view: Any,
                   pose: CameraPose | None) -> tuple[TaskGrasp | None, bool]:
        """The grasp to try for the selected ``grasp`` of ``observation`` seen from ``view`` (camera pose ``pose``):
        (grasp, whether it is another one); (None, False) when the only grasps are ones not worth trying again."""
        candidates = [g for o in observation.objects for g in o.grasps]
        if pose is not None:
            here, *others = transform_points(np.array([g.position_m for g in [grasp] + candidates]), *pose)
            alternatives = [(g, w, float(g.quality)) for g, w in zip(candidates, others)]
            failed = [f.world for f in self.failed if f.world is not None]
            no_retry = [f.world for f in self.failed if f.world is not None and f.hopeless]
            return avoid_failed(grasp, here, alternatives, failed, self.radius, no_retry)  # type: ignore[return-value]
        alternatives = [(g, g.position_m, float(g.quality)) for g in candidates]
        failed = [f.position for f in self.failed if f.view == view]
        no_retry = [f.position for f in self.failed if f.view == view and f.hopeless]
        return avoid_failed(grasp, grasp.position_m, alternatives, failed, self.radius,  # type: ignore[return-value]
                            no_retry)

    def record(self, grasp: TaskGrasp, view: Any, pose: CameraPose | None, success: bool, reason: str) -> None:
        """The outcome of ``grasp`` chosen from ``view`` (camera pose ``pose``)."""
        world = None if pose is None else tuple(transform_points(np.array(grasp.position_m), *pose))
        if not success:
            self.failed.append(FailedGrasp(view, grasp.position_m, world, reason in NO_RETRY_FAILURES, reason))
        elif self.failed:  # an object is gone: what an approach met next to it may have gone too
            flags = still_ruled_out([f.hopeless for f in self.failed], [f.reason for f in self.failed],
                                    [f.world for f in self.failed], world, self.collision_retry_radius)
            for f, flag in zip(self.failed, flags):
                f.hopeless = flag
