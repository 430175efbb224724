"""`PerceptionPipeline`: segment -> detect -> match -> select on one `Frame`, each stage a registered method.

The nodes call one stage each (segmentation, grasp_detection, object_grasp_matching runs match + select); the
benchmarks and the in-process task call `PerceptionPipeline.run`, so every caller runs the same code. The stages'
interfaces are the protocols below; `registry` builds the objects that implement them.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping, Protocol, Sequence

import numpy as np

from graspseg_ros import registry
from graspseg_ros.perception.frame import Frame

if TYPE_CHECKING:
    from graspseg_ros.grasping.detector import Grasp2D3D
    from graspseg_ros.matching.assignment import ObjectSummary
    from graspseg_ros.matching.selection import Selection
    from graspseg_ros.segmentation.segmenter import SegmentationResult

PERCEPTION_STAGES = ("segmentation", "grasp_detection", "matching", "selection")


class InstanceSegmenter(Protocol):
    """Stage ``segmentation``: a frame -> instance labels ``[H, W]`` (0 = none, 1..K)."""

    def segment_frame(self, frame: Frame) -> "SegmentationResult":
        ...


class GraspDetector(Protocol):
    """Stage ``grasp_detection``: a frame and its instance labels (None: the whole scene) -> grasps, each with the
    instance it was found on (-1: none)."""

    def detect(self, frame: Frame, labels: np.ndarray | None) -> list["Grasp2D3D"]:
        ...


class GraspMatcher(Protocol):
    """Stage ``matching``: the instance each candidate grasps (-1: none). ``boxes``: `instance_boxes` of
    ``labels``."""

    def assign(self, candidates: Sequence[Any], labels: np.ndarray, boxes: Mapping[int, Any]) -> list[int]:
        ...


class GraspSelector(Protocol):
    """Stage ``selection``: the object and grasp to execute, or None when no object has a grasp."""

    def select(self, objects: Sequence["ObjectSummary"]) -> "Selection | None":
        ...


@dataclass
class PerceptionResult:
    """One frame through the pipeline: its instance labels, the candidates, the per-object summaries (grasps
    assigned, best first), the selection (None: nothing to grasp) and each stage's wall time (ms)."""

    frame: Frame
    labels: np.ndarray
    candidates: list[Any]
    objects: list[Any]
    selection: Any
    timings_ms: dict[str, float] = field(default_factory=dict)


class PerceptionPipeline:
    """The four perception stages over one frame (module docstring)."""

    def __init__(self, segmenter: InstanceSegmenter | None, detector: GraspDetector, matcher: GraspMatcher,
                 selector: GraspSelector) -> None:
        self.segmenter, self.detector, self.matcher, self.selector = segmenter, detector, matcher, selector

    @classmethod
    def from_choices(cls, choices: Mapping[str, registry.Choice] | None = None, *, segment: bool = True,
                     **context: Any) -> "PerceptionPipeline":
        """Each stage from its `registry.Choice` (missing stages: their default method and config). ``segment``
        False leaves the segmenter out (`run` then needs labels). ``context`` goes to every stage's factory
        that takes it (e.g. ``gripper``)."""
        choices = dict(choices or {})
        built: dict[str, Any] = {}
        for stage in PERCEPTION_STAGES:
            if stage == "segmentation" and not segment:
                built[stage] = None
                continue
            built[stage] = choices.get(stage, registry.choice(stage)).build(**context)
        return cls(built["segmentation"], built["grasp_detection"], built["matching"], built["selection"])

    def segment(self, frame: Frame) -> np.ndarray:
        if self.segmenter is None:
            raise ValueError("this pipeline has no segmenter: pass the labels")
        return np.asarray(self.segmenter.segment_frame(frame).labels)

    def detect(self, frame: Frame, labels: np.ndarray | None) -> list[Any]:
        return self.detector.detect(frame, labels)

    def match(self, frame: Frame, labels: np.ndarray, candidates: Sequence[Any]) -> list[Any]:
        """Per-object summaries of every instance with the candidates the matcher gives it."""
        from graspseg_ros.matching.assignment import summarise_objects
        from graspseg_ros.instances import instance_boxes

        boxes = instance_boxes(labels)
        assignment = self.matcher.assign(candidates, labels, boxes) if len(candidates) else []
        return summarise_objects(labels, frame.depth_m, frame.intrinsics, candidates, assignment, boxes=boxes)

    def select(self, objects: Sequence[Any]) -> Any:
        return self.selector.select(objects)

    def run(self, frame: Frame, labels: np.ndarray | None = None) -> PerceptionResult:
        """All four stages (the segmentation only when ``labels`` is None)."""
        times: dict[str, float] = {}
        t = time.perf_counter()
        if labels is None:
            labels = self.segment(frame)
            times["segmentation"] = 1e3 * (time.perf_counter() - t)
        t1 = time.perf_counter()
        candidates = self.detect(frame, labels)
        t2 = time.perf_counter()
        objects = self.match(frame, labels, candidates)
        selection = self.select(objects)
        t3 = time.perf_counter()
        times.update(detection=1e3 * (t2 - t1), matching=1e3 * (t3 - t2), total=1e3 * (t3 - t))
        return PerceptionResult(frame, labels, candidates, objects, selection, times)
