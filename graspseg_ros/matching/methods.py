"""Registered ``matching`` methods (which object a grasp is on) and ``selection`` methods (which grasp to run)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from graspseg_ros.matching.assignment import boxes_from_labels, match_by_keypoint_rule, match_by_mask
from graspseg_ros.matching.selection import Selection, select_grasp
from graspseg_ros.registry import register
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class MaskMatchingConfig:
    contact_tolerance_px: int = setting(6, "a jaw contact this far off the instance's mask still counts as on it")


@dataclass(frozen=True)
class KeypointMatchingConfig:
    iou_threshold: float = setting(0.4, "least IoU of the grasp rectangle with the object's box (the keypoint "
                                        "paper's rule; the closest box centre wins)")


@dataclass(frozen=True)
class NoSettings:
    pass


@dataclass(frozen=True)
class MaskMatcher:
    config: MaskMatchingConfig

    def assign(self, candidates: Sequence[Any], labels: np.ndarray, boxes: Mapping[int, Any]) -> list[int]:
        return match_by_mask(candidates, labels, contact_tolerance_px=self.config.contact_tolerance_px,
                             boxes=dict(boxes))


@dataclass(frozen=True)
class KeypointMatcher:
    config: KeypointMatchingConfig

    def assign(self, candidates: Sequence[Any], labels: np.ndarray, boxes: Mapping[int, Any]) -> list[int]:
        return match_by_keypoint_rule(candidates, boxes_from_labels(labels), iou_threshold=self.config.iou_threshold)


@dataclass(frozen=True)
class DetectorMatcher:
    config: NoSettings

    def assign(self, candidates: Sequence[Any], labels: np.ndarray, boxes: Mapping[int, Any]) -> list[int]:
        return [int(c.instance_id) if int(c.instance_id) in boxes else -1 for c in candidates]


register("matching", "mask", MaskMatchingConfig, default=True,
         summary="centre and both jaw contacts on the instance's mask, jaws clear of the other instances")(MaskMatcher)
register("matching", "keypoint", KeypointMatchingConfig,
         summary="the keypoint paper's rule: rectangle IoU with the object box over a threshold, closest "
                 "centre")(KeypointMatcher)
register("matching", "detector", NoSettings,
         summary="the instance the detector found the grasp on")(DetectorMatcher)


@dataclass(frozen=True)
class ClosestConfig:
    depth_tie_m: float = setting(0.005, "objects this much farther than the closest one still tie with it")


@dataclass(frozen=True)
class PolicySelector:
    """`select_grasp` with one policy."""

    policy: str
    depth_tie_m: float = 0.005

    def select(self, objects: Sequence[Any]) -> Selection | None:
        return select_grasp(objects, self.policy, depth_tie_m=self.depth_tie_m)


@register("selection", "isolated_first", NoSettings, default=True,
          summary="objects clear of their neighbours first, then the best grasp (Fast UOIS)")
def isolated_first(config: NoSettings, **_context: Any) -> PolicySelector:
    return PolicySelector("isolated_first")


@register("selection", "closest_to_camera", ClosestConfig,
          summary="the objects nearest the camera, then the best grasp")
def closest_to_camera(config: ClosestConfig, **_context: Any) -> PolicySelector:
    return PolicySelector("closest_to_camera", config.depth_tie_m)


@register("selection", "best_quality", NoSettings, summary="the single best grasp of all objects")
def best_quality(config: NoSettings, **_context: Any) -> PolicySelector:
    return PolicySelector("best_quality")
