"""The declutter task's `World` over the sim, in-process: scene resets as ``/sim/reset_scene`` makes them, and the
ground truth (objects, instance labels of a capture) as ``/sim/ground_truth/*`` gives it."""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from graspseg_ros.tasks.declutter.io import Capture, WorldObject
from graspseg_ros.tasks.declutter.rules import Scenario
from sim_bridge.inprocess.camera import SimCamera
from sim_bridge.simulation import Simulation, scene_config_with

LOG = logging.getLogger(__name__)


def _floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


class SimWorld:
    """`graspseg_ros.tasks.declutter.io.World` over ``sim``; instance labels from ``camera``'s captures."""

    def __init__(self, sim: Simulation, camera: SimCamera, log: Any = LOG) -> None:
        self.sim, self.camera, self.log = sim, camera, log

    def reset_scene(self, scenario: Scenario, seed: int) -> None:
        """The sim node's reset: the request's non-empty fields over the scene the sim has; a refused request
        leaves the scene as it was, a failure mid-build restores it; both raise RuntimeError."""
        try:
            scene = scene_config_with(self.sim.scene_config, {
                "scene_type": scenario.scene_type, "num_objects": int(scenario.num_objects), "seed": int(seed),
                "source": scenario.object_source, "split": scenario.split, "objects_dir": scenario.objects_dir,
                "max_rest_width": float(scenario.max_rest_width)})
            self.sim.reset(scene)
        except (ValueError, FileNotFoundError, NotADirectoryError) as exc:
            raise RuntimeError(f"scene reset refused: reset refused, scene unchanged: {exc}") from exc
        except Exception as exc:
            self.log.error(f"reset failed ({type(exc).__name__}: {exc}); restoring the previous scene")
            self.sim.reset(self.sim.scene_config)
            raise RuntimeError(f"scene reset refused: reset failed: {exc}") from exc
        self.log.info(f"{scene.scene_type} scene with {len(self.sim.objects)} of {scene.num_objects} objects "
                      f"(source {scene.source}, split {scene.split}, seed {scene.seed})")

    def objects(self, after_s: float | None = None) -> list[WorldObject]:
        """The objects now (the sim stands still between the loop's steps, so every state is current)."""
        return [WorldObject(int(s.label), s.name, _floats(s.position), _floats(s.quaternion_xyzw),
                            _floats(s.local_aabb_min), _floats(s.local_aabb_max)) for s in self.sim.object_states()]

    def instance_labels(self, capture: Capture) -> np.ndarray | None:
        shot = self.camera.shot(capture.stamp)
        return None if shot is None else shot.instances

    def clear_hand(self) -> list[str]:
        return self.sim.clear_hand()
