"""Instance-specific grasp detection (ISGD) of MCIGP: one target object at the centre of the aligned monozone.

After monozone view alignment (`aligner`) the target is the object at the image centre; `InstanceSpecificDetector`
runs the steps of MCIGP section IV-B (Algorithm 1) on it (docs/monozone.md). Frames and units as in
`graspseg_ros.grasping.detector`: depth [H, W] metres (NaN invalid), labels [H, W] ints (0 = no object), grasps in
the camera optical frame.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import DepthLike, GripperClearance, gripper_fits, mask_chord_px, prepare_depth
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.grasping.rectangles import rectangle_to_grasp
from graspseg_ros.mcigp.cross_prompt import cross_prompted_mask
from graspseg_ros.mcigp.grasp_optimisation import optimise_angle, rotate_about, unrotate_rectangle
from graspseg_ros.mcigp.sampling import jaw_side_depth_ok, refine_width, shallowest
from graspseg_ros.settings import setting


class MaskedGraspDetector(Protocol):
    """What ISGD needs of a grasp detector: grasps on given instances of a label image, the widest object the hand
    closes on, and the clearance check it runs (None: none)."""

    clearance: GripperClearance | None

    def detect_instances(self, depth: np.ndarray, labels: np.ndarray, intrinsics: CameraIntrinsics,
                         instance_ids: Sequence[int]) -> dict[int, list[Grasp2D3D]]:
        ...

    def max_fitting_width_m(self) -> float:
        ...


@dataclass(frozen=True)
class ISGDConfig:
    """Switches and thresholds of instance-specific grasp detection (`InstanceSpecificDetector`)."""

    cps: bool = setting(True, "cross-prompted segmentation (false: the single centre prompt's mask only)")
    gco: bool = setting(True, "grasp candidate optimisation (equations 8 and 9)")
    gco_step_deg: float = setting(2.0, "GCO part 1: the candidates' turns are tried in steps of this")
    input_rotation_deg: float = setting(30.0, "GCO part 2: the input is rotated by this at a time when nothing "
                                              "was found")
    max_input_rotations: int = setting(3, "GCO part 2 tries at most this many rotated inputs (each a full "
                                          "detection)")
    depth_threshold_m: float = setting(0.009, "T_d of equation 10: a jaw-side pixel this much nearer than the "
                                              "grasp centre rejects the candidate")
    region_grow_threshold_m: float = setting(0.01, "CPS: the depth-thresholded dilation keeps pixels within this "
                                                   "of the first mask's median depth")
    calibration_margin_m: float = setting(0.005, "added on each side of the opening after the width refinement")

    def __post_init__(self) -> None:
        if not 0 < self.gco_step_deg <= 90 or not 0 < self.input_rotation_deg < 360:
            raise ValueError(f"gco_step_deg must be in (0, 90] and input_rotation_deg in (0, 360), got "
                             f"{self.gco_step_deg}, {self.input_rotation_deg}")
        if self.max_input_rotations < 0:
            raise ValueError(f"max_input_rotations must be >= 0, got {self.max_input_rotations}")
        for name in ("depth_threshold_m", "region_grow_threshold_m", "calibration_margin_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass
class ISGDResult:
    """What one call found: the final grasp (None if none), the candidates after each step, the target's refined
    mask and the instance id it came from (0: from depth region growing), and per-stage notes."""

    grasp: Grasp2D3D | None
    candidates: list[Grasp2D3D]
    mask: np.ndarray
    instance_id: int
    notes: dict[str, object] = field(default_factory=dict)


class InstanceSpecificDetector:
    """ISGD around a grasp detector:

    1. **Cross-prompted segmentation** (`cross_prompt.cross_prompted_mask`): the instance under the centre from our
       segmentation (SAM's role), refined by the four geometric prompts and depth-thresholded growing -> mask Mr
       (``cps=False``: the single-prompt mask Mf only, the paper's "SP" ablation).
    2. **Masked detection**: every pixel outside Mr is background for the grasp detector (a ``grasp_detection``
       method, with its gripper-clearance check on the real depth), so every candidate lies on the target.
    3. **Grasp candidate optimisation** (``gco``, `grasp_optimisation`) part 2 first when the detector found
       nothing: the input is rotated by ``input_rotation_deg`` at a time until candidates appear, and they are
       mapped back (equation 9); part 1: each candidate is turned, in ``gco_step_deg`` steps, to the angle whose jaw
       lines meet the mask edges closest to perpendicular (equation 8), its opening re-measured on the mask (kept as
       it was if the turned grasp would not fit the hand or the clearance check).
    4. **Sampling** (`sampling`): candidates whose jaw-side pixels lie nearer to the camera than the centre by more
       than ``depth_threshold_m`` are dropped (equation 10), the one with the shallowest centre wins (equation 11).
    5. **Optimal grasp refinement** (`_refine`): the opening shrinks to the mask's extent under the grasp, the centre
       moves to its middle, and ``calibration_margin_m`` is added on each side (never beyond the widest object the
       hand can open around, the detector's ``max_fitting_width_m``).
    """

    def __init__(self, detector: MaskedGraspDetector, config: ISGDConfig = ISGDConfig()) -> None:
        self.detector = detector
        self.config = config

    # ------------------------------------------------------------------------------------------------ pieces
    def target_mask(self, depth: np.ndarray, labels: np.ndarray, u: float, v: float) -> tuple[np.ndarray, int]:
        cps = cross_prompted_mask(labels, depth, u, v, threshold_m=self.config.region_grow_threshold_m)
        mask = cps.refined if self.config.cps else cps.first
        return np.asarray(mask, bool), int(cps.instance_id)

    def _detect(self, depth: np.ndarray, mask: np.ndarray, intr: CameraIntrinsics) -> list[Grasp2D3D]:
        if not mask.any():  # e.g. a rotated copy that turned the target out of the image
            return []
        labels = mask.astype(np.int32)  # the target is instance 1, everything else background
        return self.detector.detect_instances(depth, labels, intr, [1]).get(1, [])

    def _detect_rotated(self, depth: np.ndarray, mask: np.ndarray, intr: CameraIntrinsics) -> list[Grasp2D3D]:
        """GCO part 2: detect on rotated copies of the input and map the candidates back (equation 9)."""
        centre = ((intr.width - 1) / 2.0, (intr.height - 1) / 2.0)
        steps = min(int(round(360.0 / self.config.input_rotation_deg)) - 1, self.config.max_input_rotations)
        for k in range(1, steps + 1):
            angle = math.radians(k * self.config.input_rotation_deg)
            d_rot = rotate_about(depth, angle, centre)
            m_rot = rotate_about(mask.astype(np.uint8), angle, centre) > 0
            found = self._detect(d_rot, m_rot, intr)
            if found:
                back = []
                for g in found:
                    rect = unrotate_rectangle(g.rectangle, angle, centre)
                    tcp = float(g.grasp.position[2])
                    back.append(Grasp2D3D(rect, g.quality, rectangle_to_grasp(rect, tcp, intr),
                                          g.surface_depth_m, g.instance_id))
                return back
        return []

    def _optimise(self, g: Grasp2D3D, mask: np.ndarray, depth: DepthLike, intr: CameraIntrinsics) -> Grasp2D3D:
        """GCO part 1 for one candidate: the most perpendicular angle, the opening re-measured; the candidate as it
        was when the turned grasp would not fit the hand or the clearance check (the detector checked it already)."""
        turned = self._turned(g, mask, depth, intr)
        return g if turned is None else turned

    def _turned(self, g: Grasp2D3D, mask: np.ndarray, depth: DepthLike, intr: CameraIntrinsics) -> Grasp2D3D | None:
        rect = optimise_angle(g.rectangle, mask, step_deg=self.config.gco_step_deg)
        tcp = float(g.grasp.position[2])
        f = intr.focal_px
        chord = mask_chord_px(mask, rect.u, rect.v, rect.axis())
        if chord > 0:
            rect = dataclasses.replace(rect, width=chord)
        width_m = rect.width * tcp / f
        if width_m > self.detector.max_fitting_width_m():
            return None
        clearance = self.detector.clearance
        if clearance is not None and not gripper_fits(depth, intr, rect, tcp, width_m, clearance):
            return None
        grasp = dataclasses.replace(rectangle_to_grasp(rect, tcp, intr), width=width_m)
        return Grasp2D3D(rect, g.quality, grasp, g.surface_depth_m, g.instance_id)

    def _refine(self, g: Grasp2D3D, mask: np.ndarray, depth: DepthLike, intr: CameraIntrinsics) -> Grasp2D3D:
        """Optimal grasp refinement (step 5 of the class docstring); ``g`` itself when the refined grasp fails the
        clearance check (re-centring can move a finger onto a neighbour)."""
        refined = self._refined(g, mask, intr)
        clearance = self.detector.clearance
        if clearance is not None and not gripper_fits(depth, intr, refined.rectangle, float(refined.grasp.position[2]),
                                                      refined.width_m, clearance):
            return g
        return refined

    def _refined(self, g: Grasp2D3D, mask: np.ndarray, intr: CameraIntrinsics) -> Grasp2D3D:
        tcp = float(g.grasp.position[2])
        f = intr.focal_px
        margin_px = self.config.calibration_margin_m * f / tcp
        rect = refine_width(g.rectangle, mask, margin_px)
        limit = self.detector.max_fitting_width_m()
        if rect.width * tcp / f > limit:  # never wider than the hand can open around (the margin included)
            rect = dataclasses.replace(rect, width=limit * f / tcp)
        width_m = rect.width * tcp / f
        grasp = dataclasses.replace(rectangle_to_grasp(rect, tcp, intr), width=width_m)
        return Grasp2D3D(rect, g.quality, grasp, g.surface_depth_m, g.instance_id)

    # ------------------------------------------------------------------------------------------------ public
    def detect(self, depth: np.ndarray, labels: np.ndarray, intr: CameraIntrinsics,
               centre_uv: tuple[float, float] | None = None, allowed: np.ndarray | None = None) -> ISGDResult:
        """The final grasp on the object at ``centre_uv`` (default: the image centre). ``allowed`` (bool [H, W]):
        where the target may be (e.g. the object pixels of the workspace: region growing never leaks onto the
        table)."""
        cfg = self.config
        u, v = centre_uv if centre_uv is not None else ((intr.width - 1) / 2.0, (intr.height - 1) / 2.0)
        depth = np.asarray(depth, np.float32)
        mask, instance_id = self.target_mask(depth, labels, u, v)
        if allowed is not None:
            mask &= np.asarray(allowed, bool)
        notes: dict[str, object] = {"mask_pixels": int(mask.sum()), "instance_id": instance_id}
        if not mask.any():
            return ISGDResult(None, [], mask, instance_id, notes)
        candidates = self._detect(depth, mask, intr)
        notes["detected"] = len(candidates)
        # the depth prepared once for every clearance check of this call
        footprints = prepare_depth(depth) if self.detector.clearance is not None else depth
        if cfg.gco:
            if not candidates:  # part 2: other views of the same pixels
                candidates = self._detect_rotated(depth, mask, intr)
                notes["after_input_rotation"] = len(candidates)
            candidates = [self._optimise(g, mask, footprints, intr) for g in candidates]
        kept = [g for g in candidates if jaw_side_depth_ok(depth, g.rectangle, cfg.depth_threshold_m)]
        notes["after_depth_filter"] = len(kept)
        if not kept:
            return ISGDResult(None, candidates, mask, instance_id, notes)
        best = kept[shallowest([g.rectangle for g in kept], depth)]
        final = self._refine(best, mask, footprints, intr)
        others = [g for g in kept if g is not best]
        return ISGDResult(final, [final] + others, mask, instance_id, notes)
