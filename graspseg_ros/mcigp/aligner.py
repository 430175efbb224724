"""`MonozoneAligner`: MCIGP's alignment loop (capture, moves, target choice with avoidance, ISGD, target memory) over
a small camera I/O protocol, so that the same loop runs under ROS (nodes/monozone_io.py) and in-process.

The steps of one request are `MonozoneAligner.align_and_detect`'s; docs/monozone.md describes the method.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.mcigp import alignment
from graspseg_ros.mcigp.config import MonozoneConfig
from graspseg_ros.mcigp.debug_image import AlignmentView, debug_image
from graspseg_ros.mcigp.isgd import InstanceSpecificDetector, ISGDResult, MaskedGraspDetector
from graspseg_ros.mcigp.targets import TargetMemory, pixels_near, world_extent
from graspseg_ros.perception.frame import Frame

MODES = ("depth", "quality", "fixed")
ALREADY_ALIGNED_M = 0.002  # a move shorter than this is not made
NOTHING_IN_VIEW = "nothing (else) on the table in view"


class CameraIOError(RuntimeError):
    """The camera I/O could not capture or move (a timeout, a service that is not there)."""


class AlignmentError(RuntimeError):
    """A request that failed; the message ends with what the alignment did until then."""


class CameraIO(Protocol):
    """The eye-in-hand camera the alignment looks through and moves (plain methods, library types)."""

    def capture(self, with_labels: bool) -> tuple[Frame, np.ndarray | None]:
        """A new frame, its ``camera_pose`` (world) set, and with ``with_labels`` its instance labels [H, W] int
        (0 = none; else None). CameraIOError when no complete frame came."""
        ...

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Move the camera's optical frame to ``position`` (3,) m, ``quaternion`` (4,) xyzw in world; returns when
        the move is over. CameraIOError when it failed."""
        ...


@dataclass(frozen=True)
class AlignmentTarget:
    """The object a request detected on, as the alignment reports it: instance id (at least 1), pixel count, box
    (x, y, w, h) px, the mean of its mask's valid points (camera frame, m; NaN without any) and its candidates."""

    instance_id: int
    pixel_count: int
    bbox: tuple[int, int, int, int]
    centroid_m: tuple[float, float, float]
    candidates: list[Grasp2D3D]


@dataclass
class AlignmentOutcome:
    """One request: the frame the result belongs to (the grasp is in its camera frame), its labels (None: nothing
    was found to detect on), the ISGD result (None: nothing on the table), the views aligned on, the camera poses
    moved to, and one log line per step."""

    frame: Frame
    labels: np.ndarray | None
    result: ISGDResult | None
    views: list[AlignmentView] = field(default_factory=list)
    moves: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    log: list[str] = field(default_factory=list)

    @property
    def grasp(self) -> Grasp2D3D | None:
        return None if self.result is None else self.result.grasp

    def target(self) -> AlignmentTarget | None:
        """The target object (None: no target mask)."""
        result = self.result
        if result is None or not result.mask.any():
            return None
        rows, cols = np.nonzero(result.mask)
        intr, z = self.frame.intrinsics, self.frame.depth_m[rows, cols]
        ok = np.isfinite(z) & (z > 0)
        centroid = (math.nan,) * 3
        if ok.any():
            x = (cols[ok] - intr.cx) * z[ok] / intr.fx
            y = (rows[ok] - intr.cy) * z[ok] / intr.fy
            centroid = (float(x.mean()), float(y.mean()), float(z[ok].mean()))
        bbox = (int(cols.min()), int(rows.min()), int(cols.max() - cols.min() + 1), int(rows.max() - rows.min() + 1))
        return AlignmentTarget(int(max(result.instance_id, 1)), int(rows.size), bbox, centroid,
                               list(result.candidates))

    def message(self, elapsed_s: float) -> str:
        """``grasp; <log>; <s> s; stamp <stamp>`` (``no grasp; ...`` without one)."""
        return (f"{'grasp' if self.grasp is not None else 'no grasp'}; {'; '.join(self.log)}; {elapsed_s:.2f} s; "
                f"stamp {self.frame.stamp:.9f}")

    def debug_image(self) -> np.ndarray:
        """The views and the final one with the target and its grasps (`debug_image.debug_image`), RGB uint8."""
        labels = self.labels if self.labels is not None else np.zeros(self.frame.shape, int)
        return debug_image(self.views, self.frame.depth_m, labels, self.result)


@dataclass
class _View:
    """One capture."""

    frame: Frame
    labels: np.ndarray | None

    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self.frame.camera_pose is None:
            raise CameraIOError("the capture has no camera pose")
        return self.frame.camera_pose

    @property
    def intr(self) -> CameraIntrinsics:
        return self.frame.intrinsics


@dataclass
class _Request:
    """What one request has done so far."""

    log: list[str] = field(default_factory=list)
    moves: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


class MonozoneAligner:
    """MCIGP's alignment loop (`align_and_detect`). ``mode``: one of `MODES`; ``quality_net`` (Q-MVA only): a grasp
    net with ``crop_size`` and ``quality_map`` (`alignment.QualityMapper`)."""

    def __init__(self, config: MonozoneConfig, camera: CameraIO, detector: MaskedGraspDetector, mode: str = "depth",
                 quality_net: alignment.QualityMapper | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "quality" and quality_net is None:
            raise ValueError("Q-MVA needs a grasp net's quality map (quality_net)")
        self.config, self.camera, self.mode, self.quality_net = config, camera, mode, quality_net
        self.isgd = InstanceSpecificDetector(detector, config)
        self.memory = TargetMemory(config.target_radius_m, config.max_retries)

    # ------------------------------------------------------------------------------------------------ memory
    def reset_memory(self) -> int:
        """Forget the places handed out (a new scene); returns how many there were."""
        return self.memory.reset()

    def avoid_last_target(self) -> bool:
        """Avoid the last target handed out from now on (the arm found no way to it); False when there is none."""
        return self.memory.avoid_last()

    # ------------------------------------------------------------------------------------------------ geometry
    def _searchable(self, filled: np.ndarray, view: _View, avoid: list[np.ndarray]) -> np.ndarray:
        """Object pixels of the workspace that are not near a place to avoid."""
        c = self.config
        position, quaternion = view.pose
        objects = alignment.workspace_mask(filled, view.intr, position, quaternion, c.table_lower_xy_m,
                                           c.table_upper_xy_m, table_z=c.table_z_m,
                                           min_height=c.min_object_height_m, max_height=c.max_object_height_m)
        return objects & ~pixels_near(filled, view.intr, position, quaternion, avoid)

    def _camera_target(self, u: float, v: float, z: float, view: _View) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        return alignment.camera_target(u, v, z, view.intr, *view.pose, c.table_lower_xy_m, c.table_upper_xy_m,
                                       c.table_z_m, c.min_camera_height_m, c.max_camera_height_m)

    def _capture(self, with_labels: bool) -> _View:
        return _View(*self.camera.capture(with_labels))

    # ------------------------------------------------------------------------------------------------ the loop
    def _plan(self) -> list[str]:
        if self.mode == "fixed":
            return []
        later = ["depth"] * self.config.depth_moves if self.mode == "depth" else ["quality"]
        return (["global"] + later)[: self.config.max_moves]

    def _align(self, request: _Request, avoid: list[np.ndarray]
               ) -> tuple[_View, tuple[float, float] | None, list[AlignmentView], bool]:
        """The moves onto one target; returns the final view (with its labels), the target pixel for ISGD (None:
        the image centre), the views aligned on and whether there is a target at all."""
        views: list[AlignmentView] = []
        view = self._capture(with_labels=self.mode == "fixed")
        moves = 0
        for step in self._plan():
            filled = alignment.fill_depth_holes(view.frame.depth_m)
            window = (None if step == "global" else
                      alignment.monozone_window(view.intr.width, view.intr.height, self.config.monozone_size_px))
            if step == "quality":
                uv = alignment.quality_target(filled, window, self.quality_net)
                found = None if uv is None else (uv[0], uv[1], float(filled[int(round(uv[1])), int(round(uv[0]))]))
            else:
                found = alignment.min_depth_pixel(filled, mask=self._searchable(filled, view, avoid), window=window)
            views.append(AlignmentView(view.frame.depth_m, found, window))
            if found is None:
                if step == "global":
                    request.log.append(NOTHING_IN_VIEW)
                    return view, None, views, False
                break
            u, v, z = found
            position, quaternion = self._camera_target(u, v, z, view)
            if np.linalg.norm(position - view.pose[0]) < ALREADY_ALIGNED_M:
                request.log.append(f"{step}: already aligned ({u:.0f}, {v:.0f})")
                continue
            self.camera.move_camera(position, quaternion)
            moves += 1
            request.moves.append((position, quaternion))
            request.log.append(f"{step} move {moves}: pixel ({u:.0f}, {v:.0f}) at {z:.3f} m -> camera "
                               f"{np.round(position, 3).tolist()}")
            view = self._capture(with_labels=False)
        if self.mode != "fixed":  # the final view's instances
            return self._capture(with_labels=True), None, views, True
        filled = alignment.fill_depth_holes(view.frame.depth_m)
        found = alignment.min_depth_pixel(filled, mask=self._searchable(filled, view, avoid))
        if found is None:
            request.log.append(NOTHING_IN_VIEW)
            return view, None, views, False
        return view, (found[0], found[1]), views, True

    def align_and_detect(self) -> AlignmentOutcome:
        """One request. AlignmentError when the camera I/O failed, with the log so far.

        1. capture the view with its camera pose;
        2. ``depth`` / ``quality``: the **global move** brings the minimum-depth pixel of the workspace (object
           surfaces over the table, depth holes filled, places to avoid left out) to the image centre; **D-MVA** then
           makes ``depth_moves`` more moves, each to the minimum inside the monozone; **Q-MVA** one move to the best
           grasp quality of a net's map inside the monozone (at most ``max_moves`` moves); the final view is captured
           with its instances. ``fixed``: no move; the target is the fixed view's minimum-depth object instead of the
           image centre;
        3. ISGD (`isgd`) on the target; when it has no grasp, the next target (its footprint avoided) is aligned to,
           up to ``max_targets``; a target handed out again at the same place is retried ``max_retries`` times, then
           avoided (`targets.TargetMemory`, until `reset_memory`; `avoid_last_target` avoids the last one at once).
        """
        request = _Request()
        try:
            return self._run(request)
        except CameraIOError as exc:
            raise AlignmentError(f"{exc} ({'; '.join(request.log)})") from exc

    def _run(self, request: _Request) -> AlignmentOutcome:
        avoid = self.memory.avoided()
        seen: AlignmentOutcome | None = None  # the last target without a grasp: reported as one ('no grasp')
        for attempt in range(max(self.config.max_targets, 1)):
            view, target, views, found = self._align(request, avoid)
            if not found:
                return seen or AlignmentOutcome(view.frame, None, None, views, request.moves, request.log)
            depth = view.frame.depth_m
            allowed = self._searchable(alignment.fill_depth_holes(depth), view, avoid)
            result = self.isgd.detect(depth, view.labels, view.intr, target, allowed=allowed)
            outcome = AlignmentOutcome(view.frame, view.labels, result, views, request.moves, request.log)
            request.log.append(f"target {attempt + 1}: instance {result.instance_id}, {int(result.mask.sum())} px, "
                               f"{result.notes}")
            centroid = world_extent(depth, view.intr, *view.pose, result.mask, self.config.target_radius_m)
            if centroid is None:
                return outcome
            request.log.append(f"target at {np.round(centroid, 3).tolist()} (x, y, z, radius)")
            if result.grasp is None:
                avoid.append(centroid)  # nothing to grasp on it: look for the next target
                seen = outcome
                continue
            before = self.memory.hand_out(centroid)
            if self.memory.given_up(before):
                request.log.append(f"target at {np.round(centroid[:3], 3).tolist()} handed out {before} times "
                                   f"already: avoiding it")
                avoid.append(centroid)
                outcome.result = dataclasses.replace(result, grasp=None, candidates=[])
                seen = outcome
                continue
            return outcome
        assert seen is not None  # every target tried had no grasp
        return seen
