"""Rectangle accuracy of a grasp detector on stored labelled views (the grasp benchmark and the trainer's
validation use it).

For every object of every view with at least one physically successful trial: the detector runs in instance mode on
the ground-truth instance (so the grasp stage is scored apart from segmentation); top-1 / top-5 = the best / any of
the five best predictions matches a successful rectangle of that object (`rectangles.rectangle_match`: IoU > 0.25
and angle difference < 30 degrees). An object for which the detector returns nothing (or raises ValueError on bad
input) counts as a miss.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator, Protocol, Sequence

import numpy as np

from graspseg_ros.grasping.grasp_maps import load_grasp_view
from graspseg_ros.grasping.rectangles import (GraspRectangle, rectangle_match, rectangle_to_grasp,
                                              rectangles_from_array)
from graspseg_ros.segmentation_data import list_shards


class InstanceDetector(Protocol):
    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int, intrinsics): ...


class MaskEdgeAngles:
    """A detector whose candidates are turned to the angle whose jaw lines meet the instance mask's edges closest to
    perpendicular (MCIGP's grasp candidate optimisation, part 1: `monozone.optimise_angle`; the 3D grasp turned with
    it, centre, depth and opening kept). For scoring how much that step adds to a detector; the deployed form, with
    its re-measured opening and fit and clearance checks, is `instance_specific.InstanceSpecificDetector`."""

    def __init__(self, detector: InstanceDetector, step_deg: float = 2.0) -> None:
        self.detector, self.step_deg = detector, float(step_deg)

    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int, intrinsics) -> list:
        from graspseg_ros.monozone import optimise_angle

        mask = np.asarray(labels) == int(instance_id)
        out = []
        for g in self.detector.detect_instance(depth_m, labels, instance_id, intrinsics):
            rect = optimise_angle(g.rectangle, mask, self.step_deg)
            grasp = dataclasses.replace(rectangle_to_grasp(rect, float(g.grasp.position[2]), intrinsics),
                                        width=g.grasp.width, quality=g.grasp.quality)
            out.append(dataclasses.replace(g, rectangle=rect, grasp=grasp))
        return out


@dataclass
class RectangleAccuracy:
    """objects scored, and the shares (0..1) whose best / any of five best predictions matched."""

    objects: int
    top1: float
    top5: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def object_hits(predictions: Sequence[GraspRectangle], truths: Sequence[GraspRectangle], k: int = 5) -> list[bool]:
    """Whether each of the first ``k`` predictions matches some ground-truth rectangle."""
    return [rectangle_match(rect, truths) for rect in predictions[:k]]


def labelled_objects(root: Path, max_views: int | None = None
                     ) -> Iterator[tuple[Any, np.ndarray, int, list[GraspRectangle]]]:
    """(view, its instance image as int32, object label, the object's successful rectangles) of every object of the
    labelled views under ``root`` (the first ``max_views`` views when given) that has a successful trial and is
    visible: the objects both scores use."""
    views = 0
    for shard, count in list_shards(Path(root)):
        for index in range(count):
            if max_views is not None and views >= max_views:
                return
            views += 1
            stored = load_grasp_view(shard, index)
            view, labels = stored.view, stored.labels
            instances = view.instances.astype(np.int32)
            for label in np.unique(labels.labels[labels.success]):
                truths = rectangles_from_array(labels.rectangles[labels.success & (labels.labels == label)])
                if truths and np.any(instances == label):
                    yield view, instances, int(label), truths


def rectangle_accuracy(detector: InstanceDetector, root: Path, max_views: int | None = None) -> RectangleAccuracy:
    """Top-1 / top-5 rectangle accuracy over the labelled views under ``root`` (the first ``max_views`` of them
    when given)."""
    top1 = top5 = objects = 0
    for view, instances, label, truths in labelled_objects(root, max_views):
        try:
            predictions = detector.detect_instance(view.depth, instances, label, view.intrinsics)
        except ValueError:
            predictions = []
        objects += 1
        hits = object_hits([g.rectangle for g in predictions], truths)
        top1 += bool(hits and hits[0])
        top5 += any(hits)
    return RectangleAccuracy(objects, top1 / max(objects, 1), top5 / max(objects, 1))


@dataclass
class LabelConsistency:
    """How well the labels can score a real grasp: objects (with >= 1 success), those with a single success, and
    over objects the share of an object's successful rectangles that match another of its successes (``random``:
    the expected top-1 of a predictor that proposes one of the object's real successful grasps at random) and
    whether any does (``best``: the top-1 of the best such grasp). Each success is scored against the others only,
    so both slightly understate what the full label set would grant; an object with one success scores 0."""

    objects: int
    single: int
    random: float
    best: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def success_agreement(truths: Sequence[GraspRectangle]) -> tuple[float, bool]:
    """(share of the rectangles that match another one of ``truths``, whether any does); (0, False) for fewer
    than two."""
    hits = [rectangle_match(t, list(truths[:k]) + list(truths[k + 1:])) for k, t in enumerate(truths)]
    return (float(np.mean(hits)) if len(hits) > 1 else 0.0), (len(hits) > 1 and any(hits))


def label_consistency(root: Path) -> LabelConsistency:
    """`LabelConsistency` of the labelled views under ``root`` (the objects the rectangle metric scores)."""
    shares: list[float] = []
    bests: list[float] = []
    single = 0
    for _, _, _, truths in labelled_objects(root):
        share, any_hit = success_agreement(truths)
        single += len(truths) == 1
        shares.append(share)
        bests.append(float(any_hit))
    n = len(shares)
    return LabelConsistency(n, single, float(np.mean(shares)) if n else 0.0, float(np.mean(bests)) if n else 0.0)
