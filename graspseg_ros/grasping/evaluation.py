"""Rectangle accuracy of a grasp detector on stored labelled views (the grasp benchmark and the trainer's
validation use it).

For every object of every view with at least one physically successful trial, the detector runs in instance mode on
the ground-truth instance (so the grasp stage is scored apart from segmentation) and its predictions are matched to
the object's successful rectangles (`rectangle_accuracy`, `rectangles.rectangle_match`); docs/grasp_labels.md
describes the labels.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator, Protocol, Sequence

import numpy as np

from graspseg_ros.grasping.grasp_maps import load_grasp_view
from graspseg_ros.grasping.rectangles import (GraspRectangle, rectangle_match, rectangle_to_grasp,
                                              rectangles_from_array)
from graspseg_ros.instances import is_isolated
from graspseg_ros.segmentation.data import MANIFEST_NAME, list_shards

LOG = logging.getLogger(__name__)


class InstanceDetector(Protocol):
    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int, intrinsics): ...


class MaskEdgeAngles:
    """A detector whose candidates are turned to the angle whose jaw lines meet the instance mask's edges closest to
    perpendicular (MCIGP's grasp candidate optimisation, part 1: `graspseg_ros.mcigp.grasp_optimisation`'s
    ``optimise_angle``; the 3D grasp turned with it, centre, depth and opening kept). For scoring how much that step
    adds to a detector; the deployed form, with its re-measured opening and fit and clearance checks, is
    `graspseg_ros.mcigp.isgd`."""

    def __init__(self, detector: InstanceDetector, step_deg: float = 2.0) -> None:
        self.detector, self.step_deg = detector, float(step_deg)

    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int, intrinsics) -> list:
        from graspseg_ros.mcigp.grasp_optimisation import optimise_angle

        mask = np.asarray(labels) == int(instance_id)
        out = []
        for g in self.detector.detect_instance(depth_m, labels, instance_id, intrinsics):
            rect = optimise_angle(g.rectangle, mask, self.step_deg)
            grasp = dataclasses.replace(rectangle_to_grasp(rect, float(g.grasp.position[2]), intrinsics),
                                        width=g.grasp.width, quality=g.grasp.quality)
            out.append(dataclasses.replace(g, rectangle=rect, grasp=grasp))
        return out


class CheckedFirst:
    """The grasps of ``checked`` (a detector with the open-gripper clearance check, as the grasp_detection node
    runs), or, for an object it leaves without one, those of ``unchecked`` (a detector of the same method without
    the check; the benchmark's is the method alone, `configs.stage_alone`, e.g. no width margin for
    ``mask_geometry``): the best grasp known to clear its neighbours where there is one, else the best guess. The
    node itself skips such an object (it tries another); a score per object needs an answer for every object."""

    def __init__(self, checked: InstanceDetector, unchecked: InstanceDetector) -> None:
        self.checked, self.unchecked = checked, unchecked

    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int, intrinsics) -> list:
        return (self.checked.detect_instance(depth_m, labels, instance_id, intrinsics)
                or self.unchecked.detect_instance(depth_m, labels, instance_id, intrinsics))


@dataclass(frozen=True)
class JawOpening:
    """How the labels' rectangles were opened: contact width + ``margin_m``, at most ``max_m`` (m).

    A label rectangle spans the jaw opening its trial used, while a detected grasp's width is the object's (the arm
    opens ``open_margin`` beyond it); each prediction is therefore scored as the rectangle of the opening the labels
    would have used for it, as Cornell's and Jacquard's rectangles are the open gripper's."""

    margin_m: float
    max_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0 and self.max_m > 0):
            raise ValueError(f"need margin_m >= 0 and max_m > 0, got {self.margin_m}, {self.max_m}")

    @classmethod
    def of_labels(cls, root: Path) -> JawOpening | None:
        """The opening of the label set under ``root`` (its manifest's ``candidates.open_margin`` and
        ``gripper.max_opening``); None, with a warning, when the manifest does not say."""
        try:
            params = json.loads((Path(root) / MANIFEST_NAME).read_text())["params"]
            return cls(float(params["candidates"]["open_margin"]), float(params["gripper"]["max_opening"]))
        except (OSError, KeyError, TypeError, ValueError) as exc:
            LOG.warning("%s: no jaw opening in the manifest (%s); predictions are scored at their own width",
                        root, exc)
            return None

    def rectangle(self, prediction: Any, intrinsics) -> GraspRectangle:
        """``prediction``'s rectangle (a `detector.Grasp2D3D`) widened to this opening of its 3D grasp's width,
        at its TCP depth (the rectangle as it is when that depth is not positive)."""
        rect, depth = prediction.rectangle, float(prediction.grasp.position[2])
        if not (math.isfinite(depth) and depth > 0):
            return rect
        opening = min(float(prediction.grasp.width) + self.margin_m, self.max_m)
        focal = intrinsics.focal_px
        return dataclasses.replace(rect, width=opening * focal / depth)


def in_full_view(instances: np.ndarray, label: int) -> bool:
    """True when no pixel of instance ``label`` lies on the border of the image ``instances``."""
    m = np.asarray(instances) == int(label)
    return not bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


@dataclass
class RectangleAccuracy:
    """objects scored, and the shares (0..1) whose best / any of five best predictions matched; the same for the
    objects fully in view and for the isolated ones among them; ``jaw_opening``: whether predictions were scored at
    the labels' opening."""

    objects: int
    top1: float
    top5: float
    in_view_objects: int = 0
    in_view_top1: float = 0.0
    in_view_top5: float = 0.0
    isolated_objects: int = 0
    isolated_top1: float = 0.0
    isolated_top5: float = 0.0
    jaw_opening: bool = False

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def object_hits(predictions: Sequence[GraspRectangle], truths: Sequence[GraspRectangle], k: int = 5) -> list[bool]:
    """Whether each of the first ``k`` predictions matches some ground-truth rectangle."""
    return [rectangle_match(rect, truths) for rect in predictions[:k]]


def scored_rectangles(predictions: Sequence[Any], intrinsics, jaw_opening: JawOpening | None) -> list[GraspRectangle]:
    """The rectangles the metric compares of ``predictions`` (`detector.Grasp2D3D`): each widened to
    ``jaw_opening`` (None: as they are)."""
    return [g.rectangle if jaw_opening is None else jaw_opening.rectangle(g, intrinsics) for g in predictions]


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


_OF_LABELS: Any = object()


def rectangle_accuracy(detector: InstanceDetector, root: Path, max_views: int | None = None,
                       jaw_opening: JawOpening | None = _OF_LABELS) -> RectangleAccuracy:
    """Top-1 / top-5 rectangle accuracy over the labelled views under ``root`` (the first ``max_views`` of them
    when given), of all objects, of those fully in view and of the isolated ones. ``jaw_opening``: how the
    predictions are widened before they are compared (default: `JawOpening.of_labels`; None: scored at their own
    width).

    Top-1 / top-5 = the best / any of the five best predictions matches a successful rectangle of the object (IoU >
    0.25 and angle difference < 30 degrees). An object for which the detector returns nothing (or raises ValueError
    on bad input) counts as a miss. Fully in view: no mask pixel on the image border (a cut-off object's visible part
    need not show how it lies); isolated: no other instance within `instances.DEFAULT_ISOLATION_PX` px. One-object
    data sets such as Cornell and Jacquard hold objects that are both."""
    if jaw_opening is _OF_LABELS:
        jaw_opening = JawOpening.of_labels(root)
    hits1: list[bool] = []
    hits5: list[bool] = []
    isolated: list[bool] = []
    in_view: list[bool] = []
    for view, instances, label, truths in labelled_objects(root, max_views):
        try:
            predictions = detector.detect_instance(view.depth, instances, label, view.intrinsics)
        except ValueError:
            predictions = []
        hits = object_hits(scored_rectangles(predictions, view.intrinsics, jaw_opening), truths)
        hits1.append(bool(hits and hits[0]))
        hits5.append(any(hits))
        isolated.append(is_isolated(instances, label))
        in_view.append(in_full_view(instances, label))
    iso, seen = np.asarray(isolated, bool), np.asarray(in_view, bool)

    def share(hits: list[bool], mask: np.ndarray | None = None) -> float:
        h = np.asarray(hits, bool) if mask is None else np.asarray(hits, bool)[mask]
        return float(h.mean()) if h.size else 0.0

    return RectangleAccuracy(len(hits1), share(hits1), share(hits5), int(seen.sum()), share(hits1, seen),
                             share(hits5, seen), int(iso.sum()), share(hits1, iso), share(hits5, iso),
                             jaw_opening is not None)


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
