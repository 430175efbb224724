"""The declutter task's `PerceptionSource` in-process: a capture of the sim and the perception chain on it, as the
segmentation, grasp_detection and object_grasp_matching nodes run it.

`SimPerception.observe` captures (`camera.SimCamera`), segments, detects (on the instances, or the whole image in
the detector's scene mode), orders and carries the candidates as the detection node sends them
(`grasps.best_first`), matches and selects. The report's images (depth, the instances over the colour image, the
candidates over the coloured depth, and the alignment's debug image) are drawn when asked for. Stage end times are
read from the loop's clock (the sim time: perception takes none of it).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.perception.frame import Frame
from graspseg_ros.perception.pipeline import PerceptionPipeline
from graspseg_ros.tasks.declutter.io import Capture, CameraPose, NodeFailure, Observation, SeenObject, TaskGrasp
from graspseg_ros.visualization import grasp_overlay, instance_overlay
from sim_bridge.inprocess.camera import SimCamera
from sim_bridge.inprocess.grasps import best_first, task_grasp


@dataclass
class Perceived:
    """What the chain made of one capture: its instance labels (None: not segmented), the labels the detector
    saw, the candidates' rectangles best first, when each stage was done (loop clock) and, after an alignment, its
    debug image (drawn on demand)."""

    labels: np.ndarray | None
    detector_labels: np.ndarray | None = None
    rectangles: list = field(default_factory=list)
    ends: dict[str, float] = field(default_factory=dict)
    debug_image: Callable[[], np.ndarray] | None = None


def seen_object(instance_id: int, centroid_m: Sequence[float], grasps: Sequence[TaskGrasp]) -> SeenObject:
    centroid = tuple(float(c) for c in centroid_m)
    if not all(math.isfinite(c) for c in centroid):
        centroid = (math.nan, math.nan, math.nan)
    return SeenObject(int(instance_id), centroid, tuple(grasps))  # type: ignore[arg-type]


class SimPerception:
    """`graspseg_ros.tasks.declutter.io.PerceptionSource` over ``camera`` and ``pipeline`` (module docstring);
    ``methods`` is what `methods` reports; the last ``keep`` captures are remembered for the images and times."""

    def __init__(self, camera: SimCamera, pipeline: PerceptionPipeline, clock: Callable[[], float],
                 methods: Mapping[str, str], save_images: bool = True, keep: int = 8) -> None:
        self.camera, self.pipeline, self.clock = camera, pipeline, clock
        self._methods, self.save_images, self.keep = dict(methods), bool(save_images), int(keep)
        self.perceived: OrderedDict[float, Perceived] = OrderedDict()
        self.scene_mode = getattr(pipeline.detector, "mode", "instances") == "scene"

    def remember(self, stamp: float, perceived: Perceived) -> None:
        self.perceived[stamp] = perceived
        while len(self.perceived) > self.keep:
            self.perceived.popitem(last=False)

    def segment(self, frame: Frame) -> np.ndarray:
        """The segmentation node's instances of ``frame`` (int32 labels)."""
        return self.pipeline.segment(frame).astype(np.int32)

    def observe(self) -> Observation:
        if self.pipeline.detector is None:
            raise NodeFailure("no grasp detection in this harness (it runs the view alignment's)")
        shot = self.camera.capture()
        frame, ends = shot.frame, {"capture": self.clock()}
        labels = self.segment(frame)
        ends["segmentation"] = self.clock()
        detector_labels = None if self.scene_mode else labels
        candidates = best_first(self.pipeline.detect(frame, detector_labels))
        ends["detection"] = self.clock()
        objects = self.pipeline.match(frame, labels, candidates)
        selection = self.pipeline.select(objects)
        ends["matching"] = self.clock()
        self.remember(shot.stamp, Perceived(labels, detector_labels, [g.rectangle for g in candidates], ends))
        seen = tuple(seen_object(o.instance_id, o.centroid_m, [task_grasp(g) for g in o.grasps]) for o in objects)
        return Observation(Capture(shot.stamp, frame), seen, None if selection is None else task_grasp(selection.grasp))

    def camera_pose(self, capture: Capture) -> CameraPose | None:
        shot = self.camera.shot(capture.stamp)
        return None if shot is None else shot.camera_pose

    def current_camera_pose(self) -> CameraPose | None:
        """The camera pose of a capture taken now, as the task node takes it."""
        return self.camera.capture().camera_pose

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        shots = self.camera.shots
        return next(reversed(shots.values())).frame.intrinsics if shots else None

    def images(self, capture: Capture) -> dict[str, np.ndarray]:
        shot, seen = self.camera.shot(capture.stamp), self.perceived.get(capture.stamp)
        if shot is None or not self.save_images:
            return {}
        images: dict[str, np.ndarray] = {"depth": shot.frame.depth_m}
        if seen is None:
            return images
        if seen.labels is not None:
            images["seg_overlay"] = instance_overlay(shot.rgb, seen.labels)
        if seen.debug_image is not None:
            images["mva_debug"] = seen.debug_image()
        elif seen.labels is not None:
            images["grasp_overlay"] = grasp_overlay(shot.frame.depth_m, seen.detector_labels, seen.rectangles)
        return images

    def stage_ends(self, capture: Capture) -> dict[str, float]:
        seen = self.perceived.get(capture.stamp)
        return {} if seen is None else dict(seen.ends)

    def methods(self) -> dict[str, str]:
        return dict(self._methods)
