"""Registered ``view_alignment`` methods: where the camera looks from before the grasp is chosen.

``none`` (default): no MCIGP, the task's fixed views with grasp_detection + matching (its factory returns None);
``depth`` (D-MVA), ``quality`` (Q-MVA) and ``fixed`` (MCIGP's instance-specific detection from the fixed view) build a
`aligner.MonozoneAligner` from the context ``camera`` (`aligner.CameraIO`), ``detector`` (the ``grasp_detection``
stage's method, ISGD's masked detector) and, for ``quality``, ``quality_net`` (a ``net`` detector: its quality map).
`build_aligner` builds all of it from flat stage values (a node's parameters or `paths.node_parameters`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from graspseg_ros import registry
from graspseg_ros.gripper import PANDA_HAND, GripperSpec
from graspseg_ros.mcigp.aligner import CameraIO, MonozoneAligner
from graspseg_ros.mcigp.alignment import QualityMapper
from graspseg_ros.mcigp.config import MonozoneConfig
from graspseg_ros.mcigp.isgd import MaskedGraspDetector
from graspseg_ros.registry import register

STAGE = "view_alignment"
QUALITY_DETECTOR = "net"  # the grasp_detection method whose quality map Q-MVA follows


@dataclass(frozen=True)
class NoAlignmentConfig:
    pass


@register(STAGE, "none", NoAlignmentConfig, default=True,
          summary="no MCIGP: the fixed views of the task, grasps from the grasp_detection and matching nodes")
def no_alignment(config: NoAlignmentConfig, **_context: Any) -> None:
    return None


def _aligner(mode: str) -> Callable[..., MonozoneAligner]:
    def factory(config: MonozoneConfig, *, camera: CameraIO, detector: MaskedGraspDetector,
                quality_net: QualityMapper | None = None) -> MonozoneAligner:
        return MonozoneAligner(config, camera, detector, mode, quality_net)

    factory.__name__ = f"{mode}_alignment"
    return factory


register(STAGE, "depth", MonozoneConfig,
         summary="MCIGP's D-MVA: the global move to the shallowest object, then depth_moves moves to the monozone's "
                 "minimum depth, then instance-specific grasp detection")(_aligner("depth"))
register(STAGE, "quality", MonozoneConfig,
         summary="MCIGP's Q-MVA: the global move, then one move to the grasp net's best quality in the monozone, "
                 "then instance-specific grasp detection")(_aligner("quality"))
register(STAGE, "fixed", MonozoneConfig,
         summary="MCIGP's instance-specific grasp detection on the fixed view's shallowest object, without "
                 "moving")(_aligner("fixed"))


def build_aligner(values: Mapping[str, Any], camera: CameraIO,
                  gripper: GripperSpec = PANDA_HAND) -> MonozoneAligner | None:
    """The ``view_alignment`` method of flat ``values`` (``view_alignment.*`` and ``grasp_detection.*``) with its
    detector (the ``grasp_detection`` choice, built with ``gripper``) and, for ``quality``, the net whose quality
    map it follows (the detector itself when it is the net); None for ``none``."""
    chosen = registry.choice(STAGE, values)
    if chosen.method == "none":
        return None
    detection = registry.choice("grasp_detection", values)
    detector = detection.build(gripper=gripper)
    quality_net = None
    if chosen.method == "quality":
        quality_net = detector if detection.method == QUALITY_DETECTOR else registry.choice(
            "grasp_detection", {**values, "grasp_detection.method": QUALITY_DETECTOR}).build(gripper=gripper)
    return chosen.build(camera=camera, detector=detector, quality_net=quality_net)
