"""Registered segmentation method ``fast_uois_refined``: Fast UOIS, then every mask refined from colour and depth.

The UOIS-Net-3D pairing of an initial depth segmentation with its Region Refinement Network
(`graspseg_ros.segmentation.refinement`). The config is `FastUOISConfig` (its fields, so both methods share those
settings under the same names) plus the refiner's; the Fast UOIS stage is built exactly as the ``fast_uois`` method
builds it. Without colour in the frame the masks are refined from depth alone when the refiner's checkpoint can
(it was trained with colour dropout and the flag channel), else the Fast UOIS result comes back unchanged; either
way it is said once in the log.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspseg_ros.registry import register
from graspseg_ros.segmentation.methods import FastUOISConfig, fast_uois
from graspseg_ros.settings import setting

DEFAULT_REFINER_WEIGHTS = "region_refiner.pt"
LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class FastUOISRefinedConfig(FastUOISConfig):
    refiner_weights: str = setting("", "region refiner checkpoint: '' = the shipped region_refiner.pt, a shipped "
                                       "file name or a path")
    refine_min_iou: float = setting(0.3, "a refined mask whose IoU with its Fast UOIS mask is below this keeps the "
                                         "Fast UOIS mask")
    refine_min_kept: float = setting(0.5, "so does a refined mask that keeps less than this share of its Fast UOIS "
                                          "mask")
    refine_merge_overlap: float = setting(0.0, "two refined masks sharing more than this share of the smaller one "
                                               "become one instance (0: never)")
    refine_depth_only: bool = setting(True, "without colour, refine from depth alone where the checkpoint can (else "
                                            "the Fast UOIS result as it is)")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("refine_min_iou", "refine_min_kept", "refine_merge_overlap"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {value}")


def base_config(config: FastUOISConfig) -> FastUOISConfig:
    """The `FastUOISConfig` part of a config (the fields ``fast_uois`` reads)."""
    return FastUOISConfig(**{f.name: getattr(config, f.name) for f in dataclasses.fields(FastUOISConfig) if f.init})


class RefinedSegmenter:
    """``segment(xyz, rgb=None)`` / ``segment_frame(frame)``: the Fast UOIS segmenter's result with its masks
    refined by a `RegionRefiner`; timings gain 'refinement' (and 'total' includes it), info gains 'refined' /
    'kept_initial' / 'merged' counts. ``min_pixels`` of the refiner's rules is the Fast UOIS minimum cluster
    size at the input resolution."""

    def __init__(self, base: Any, refiner: Any, min_cluster_fraction: float, depth_only: bool = True) -> None:
        self.base = base
        self.refiner = refiner
        self.min_cluster_fraction = float(min_cluster_fraction)
        self.depth_only = bool(depth_only) and refiner.depth_only
        self._said: set[str] = set()

    def _say_once(self, note: str) -> None:
        if note not in self._said:
            self._said.add(note)
            LOG.warning(note)

    def segment(self, xyz: np.ndarray, rgb: np.ndarray | None = None) -> Any:
        """Segment an organised cloud [H, W, 3] (m, NaN invalid) with its colour [H, W, 3] uint8 (or None)."""
        result = self.base.segment(xyz)
        started = time.perf_counter()
        refined, note = None, ""
        if rgb is None and not self.depth_only:
            note = ("no colour in the frame: the Fast UOIS masks are not refined (the refiner's checkpoint needs "
                    "colour)" if not self.refiner.depth_only else
                    "no colour in the frame: the Fast UOIS masks are not refined (refine_depth_only is off)")
        else:
            rules = dataclasses.replace(self.refiner.rules, min_pixels=int(
                round(self.min_cluster_fraction * result.labels.size)))
            refined = self.refiner.refine(result.labels, np.asarray(xyz), rgb, rules)
            if not refined.refined and refined.note != "nothing to refine":
                note = f"{refined.note}: the Fast UOIS masks are kept"
            elif refined.refined and rgb is None:
                note = "no colour in the frame: the masks are refined from depth alone"
        if note:
            self._say_once(note)
        timings = dict(result.timings)
        timings["refinement"] = (time.perf_counter() - started) * 1e3
        timings["total"] = timings.get("total", 0.0) + timings["refinement"]
        info = dict(result.info)
        if refined is not None and refined.refined:
            result = dataclasses.replace(result, labels=refined.labels, num_instances=int(refined.labels.max())
                                         if refined.labels.size else 0)
            info.update(refined=refined.info.refined, kept_initial=refined.info.kept_initial,
                        merged=refined.info.merged)
        return dataclasses.replace(result, timings=timings, info=info)

    def segment_frame(self, frame: Any) -> Any:
        """Segment a `graspseg_ros.perception.frame.Frame` with its colour (``frame.rgb``, None when it has none)."""
        return self.segment(frame.cloud(), getattr(frame, "rgb", None))

    @property
    def notes(self) -> list[str]:
        out = list(getattr(self.base, "notes", []))
        if not self.refiner.depth_only:
            out.append("the region refiner needs colour: frames without it keep the Fast UOIS masks")
        return out

    @property
    def summary(self) -> str:
        config = self.refiner.config
        colour = "colour and depth" if config.rgb else "depth"
        return (f"{getattr(self.base, 'summary', '')}; masks refined from {colour} at {config.crop_size}x"
                f"{config.crop_size}").lstrip("; ")


@register("segmentation", "fast_uois_refined", FastUOISRefinedConfig,
          summary="Fast UOIS, then every mask refined from colour and depth by a region refinement net "
                  "(UOIS-Net-3D's RRN)")
def fast_uois_refined(config: FastUOISRefinedConfig, **_context: object) -> RefinedSegmenter:
    """The `RefinedSegmenter` of ``config``."""
    from graspseg_ros.paths import resolve_weights
    from graspseg_ros.segmentation.refinement import PasteRules, RegionRefiner

    base = fast_uois(base_config(config))
    rules = PasteRules(min_iou=config.refine_min_iou, min_kept=config.refine_min_kept,
                       merge_overlap=config.refine_merge_overlap)
    refiner = RegionRefiner(resolve_weights(config.refiner_weights, DEFAULT_REFINER_WEIGHTS), rules)
    return RefinedSegmenter(base, refiner, config.min_cluster_fraction, config.refine_depth_only)
