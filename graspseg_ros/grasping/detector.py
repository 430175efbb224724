"""The instance-grasp pipeline both grasp detection methods share, around a pluggable map predictor.

Frames and units: the depth image ``[H, W]`` holds the optical-frame Z in metres (NaN / inf / <= 0 invalid); the
intrinsics are those of that image; grasp rectangles are in its pixels (pixel centres at integer coordinates, see
`graspseg_ros.camera_model`); 3D grasps are in the camera optical frame (REP-103), grasp frame +z = approach,
+y = closing axis (`rectangles.Grasp3D`). The steps of one call are in `GraspDetector`'s docstring.
"""
from __future__ import annotations

import time
from typing import Any, Protocol, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import GripperClearance
from graspseg_ros.grasping.configs import DETECTION_MODES, InstanceGraspConfig
from graspseg_ros.grasping.crops import SCENE_MODES, Boxes, Crop, CropWindow, InstanceInput, instance_box
from graspseg_ros.grasping.grasp_maps import GraspMaps
from graspseg_ros.grasping.gripper_fit import GripperFit
from graspseg_ros.grasping.placement import Grasp2D3D, GraspPlacement, PeakSearch, suppress
from graspseg_ros.grasping.table_landing import fingers_land_clear
from graspseg_ros.gripper import PANDA_HAND, GripperSpec
from graspseg_ros.instances import check_labels, instance_boxes, instance_stats, order_instances

__all__ = ["Grasp2D3D", "GraspDetector", "MapPredictor"]


class MapPredictor(Protocol):
    """What makes a crop's grasp maps (crop pixels; quality in [0, 1], width / ``max_width_px``).

    ``name``: the method; ``max_width_px``: the width maps' normaliser; ``label_open_margin_m``: how much wider than
    the contact width its widths are; ``constant_angle``: the angle maps are constant per crop (the peak search does
    not smooth them); ``scene``: works on scene crops (no instance mask); ``neighbours``: the instance crops must hold
    the other instances' depth; ``rgb_input``: it needs the colour image; ``notes`` / ``summary``: for logs. A
    predictor with a network also has ``in_channels``, ``run_network(batch)`` and ``quality_map(depth_crop)``."""

    name: str
    max_width_px: float
    label_open_margin_m: float
    constant_angle: bool
    scene: bool
    neighbours: bool
    rgb_input: bool
    notes: list[str]
    summary: str

    def prepare(self, crops: Sequence[Crop]) -> Any:
        ...

    def predict(self, crops: Sequence[Crop], prepared: Any, intrinsics: CameraIntrinsics) -> list[GraspMaps]:
        ...


def _check_depth(depth_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D [H, W] image in metres, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be floating point metres (NaN = invalid), got dtype {depth.dtype}")
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth shape {depth.shape} does not match the intrinsics "
                         f"({intrinsics.height}, {intrinsics.width})")
    return depth.astype(np.float32, copy=False)


def _check_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    lab = check_labels(labels)
    if lab.shape != shape:
        raise ValueError(f"labels shape {lab.shape} does not match the depth {shape}")
    return lab


class GraspDetector:
    """The pipeline around ``maps`` with the shared settings ``config``, the hand ``gripper`` and what the method
    adds: ``mode`` ('instances' or 'scene': what `detect` is asked for by a node), ``scene_mode``
    (`crops.SCENE_MODES`), ``refine_width``, and ``max_fitting_width_m``, the widest object a grasp may close on
    (None: the hand's opening less the clearance check's open margin, the whole opening without the check).

    One call:

    1. crops (`crops.CropMaker`): scene windows, or per instance its masked depth with the table fitted under it;
    2. maps: the `MapPredictor` turns the crops into grasp maps (quality, cos 2θ, sin 2θ, width), in two steps so
       that the preparation counts as preprocessing: ``net`` (`net_maps.GraspNetMaps`, scene and instance mode) or
       ``mask_geometry`` (`geometric.MaskGeometryMaps`, from the instance masks; instance mode only);
    3. peaks -> rectangles -> 3D grasps (`placement`), with ``refine_width`` the grasps cut to their instance
       mask's chord;
    4. with ``collision_check``, the open-gripper clearance check with its turns and, with ``search_when_blocked``,
       the chord search (`gripper_fit`).

    The hand's largest opening caps the widths, its pad width is the rectangles' jaw size, and the clearance check
    tests its fingers and palm. `last_timings`: ms of the last call ('preprocess', 'network', 'postprocess',
    'total').
    """

    def __init__(self, maps: MapPredictor, config: InstanceGraspConfig = InstanceGraspConfig(), *,
                 gripper: GripperSpec = PANDA_HAND, mode: str = "instances", scene_mode: str = "centre",
                 refine_width: bool = False, max_fitting_width_m: float | None = None) -> None:
        if mode not in DETECTION_MODES:
            raise ValueError(f"mode must be one of {DETECTION_MODES}, got {mode!r}")
        if mode == "scene" and not maps.scene:
            raise ValueError(f"the {maps.name} grasp method needs instances: mode 'scene' is net only")
        if scene_mode not in SCENE_MODES:
            raise ValueError(f"scene_mode must be one of {SCENE_MODES}, got {scene_mode!r}")
        crop_size = getattr(maps, "crop_size", config.crop_size_px)
        if crop_size != config.crop_size_px:
            raise ValueError(f"the maps are made on {crop_size} px crops, the config has {config.crop_size_px}")
        self.maps, self.config, self.gripper = maps, config, gripper
        self.mode, self.scene_mode, self.refine_width = mode, scene_mode, bool(refine_width)
        self.crop_size = int(config.crop_size_px)
        self.crops = config.crop_maker()
        self.peaks = PeakSearch(config.quality_threshold, config.top_k, config.nms_distance_px,
                                config.smoothing_sigma_px, 0.0 if maps.constant_angle else config.smoothing_sigma_px)
        self.placement = GraspPlacement(config.grasp_depth_offset_m, config.table_clearance_m, gripper,
                                        config.depth_window_px,
                                        gripper.pad_width_m, gripper.max_opening_m, maps.label_open_margin_m,
                                        config.hollow_depth_m)
        self.clearance = GripperClearance(gripper, config.clearance) if config.collision_check else None
        if max_fitting_width_m is None:
            margin = self.clearance.open_margin_m if self.clearance is not None else 0.0
            max_fitting_width_m = max(gripper.max_opening_m - margin, 0.0)
        self._max_fitting_width_m = float(max_fitting_width_m)
        self.fit = None if self.clearance is None else GripperFit(
            self.clearance, self._max_fitting_width_m, config.search_when_blocked, self.placement,
            config.nms_distance_px, config.top_k)
        self.last_timings: dict[str, float] = {}

    # ------------------------------------------------------------------------------------------------ about
    @property
    def method(self) -> str:
        return self.maps.name

    @property
    def notes(self) -> list[str]:
        """Warnings about how the maps are made (e.g. a fused graph that fell back to eager)."""
        return list(self.maps.notes)

    @property
    def summary(self) -> str:
        return self.maps.summary

    @property
    def top_k(self) -> int:
        return self.config.top_k

    def max_fitting_width_m(self) -> float:
        """The widest object (m) a grasp may close on (constructor)."""
        return self._max_fitting_width_m

    def _network(self, what: str) -> Any:
        hook = getattr(self.maps, what, None)
        if hook is None:
            raise ValueError(f"the {self.method} grasp method has no network ({what})")
        return hook

    @property
    def in_channels(self) -> int:
        """The net's input channels (ValueError: a method without a net)."""
        return int(self._network("in_channels"))

    def run_network(self, batch: Any) -> list[GraspMaps]:
        """The net on a normalised batch ``[B, C, S, S]`` (`net_maps.GraspNetMaps.run_network`)."""
        return self._network("run_network")(batch)

    def quality_map(self, depth_crop_m: np.ndarray) -> np.ndarray:
        """The net's quality map of one depth crop at ``crop_size`` (`net_maps.GraspNetMaps.quality_map`; MCIGP's
        Q-MVA)."""
        return self._network("quality_map")(depth_crop_m)

    # ------------------------------------------------------------------------------------------------ crops
    def scene_windows(self, width: int, height: int) -> list[CropWindow]:
        """Crop windows of a ``width`` x ``height`` image for `detect_scene` (``scene_mode``)."""
        return self.crops.scene_windows(width, height, self.scene_mode)

    def instance_window(self, labels: np.ndarray, instance_id: int) -> CropWindow:
        """The window of `detect_instance` (`crops.CropMaker.window_around`)."""
        return self.crops.window_around(instance_box(labels, instance_id))

    def instance_net_input(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                           intrinsics: CameraIntrinsics, neighbours: bool = True) -> InstanceInput:
        """What the net's channels are made of for one instance (`crops.InstanceInput`; ``neighbours=False``:
        without the other instances' depth). ValueError when the instance is not in ``labels`` or has no valid
        depth."""
        depth = _check_depth(depth_m, intrinsics)
        lab = _check_labels(labels, depth.shape)
        crop = self.crops.instance_crop(depth, lab, None, int(instance_id), neighbours=neighbours)
        if crop is None:
            raise ValueError(f"instance {instance_id} has no valid depth")
        return InstanceInput(crop.depth, crop.window, crop.neighbours, crop.unseen)

    def masked_instance_depth(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                              intrinsics: CameraIntrinsics) -> tuple[np.ndarray, CropWindow]:
        """The crop the maps are made on for one instance (``crop_size`` squared, metres, before normalisation) and
        its window: the instance's depth, everything else the fitted table."""
        crop = self.instance_net_input(depth_m, labels, instance_id, intrinsics, neighbours=False)
        return crop.depth, crop.window

    def _check_rgb(self, rgb: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
        if not self.maps.rgb_input:
            return None
        if rgb is None:
            raise ValueError("this grasp net takes RGB-D input: pass rgb [H, W, 3]")
        colour = np.asarray(rgb)
        if colour.shape != (*shape, 3):
            raise ValueError(f"rgb must be [H, W, 3] matching the depth {shape}, got {colour.shape}")
        return colour

    # ------------------------------------------------------------------------------------------------ detection
    def detect(self, frame: Any, labels: np.ndarray | None) -> list[Grasp2D3D]:
        """The grasps of one `graspseg_ros.perception.frame.Frame`: with ``labels``, of at most ``max_instances``
        instances in ``instance_order``, instance by instance, each instance's best first; without, of the scene
        (`detect_scene`)."""
        if labels is None:
            return self.detect_scene(frame.depth_m, frame.intrinsics, frame.rgb)
        boxes = instance_boxes(labels)
        order = self.choose_instances(labels, frame.depth_m, self.config.instance_order,
                                      boxes=boxes)[:self.config.max_instances]
        if not order:
            return []
        per_instance = self.detect_instances(frame.depth_m, labels, frame.intrinsics, order, frame.rgb, boxes=boxes)
        return [g for i in order for g in per_instance.get(i, [])]

    def detect_scene(self, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                     rgb: np.ndarray | None = None) -> list[Grasp2D3D]:
        """Grasps in the whole scene (``scene_mode`` windows), best first, at most ``top_k``. ValueError for a
        method that needs instances."""
        if not self.maps.scene:
            raise ValueError(f"the {self.method} grasp method needs instances: use detect_instance(s) with a label "
                             "image (scene detection is only available with the grasp net)")
        t0 = time.perf_counter()
        depth = _check_depth(depth_m, intrinsics)
        colour = self._check_rgb(rgb, depth.shape)
        crops = [self.crops.scene_crop(depth, colour, w) for w in self.scene_windows(intrinsics.width,
                                                                                       intrinsics.height)]
        prepared = self.maps.prepare(crops)
        t1 = time.perf_counter()
        maps = self.maps.predict(crops, prepared, intrinsics)
        t2 = time.perf_counter()
        per_crop = self._postprocess(crops, maps, depth, None, intrinsics)
        grasps = suppress([g for gs in per_crop for g in gs], self.config.nms_distance_px, self.config.top_k)
        self._record(t0, t1, t2, time.perf_counter())
        return grasps

    def detect_instance(self, depth_m: np.ndarray, labels: np.ndarray, instance_id: int,
                        intrinsics: CameraIntrinsics, rgb: np.ndarray | None = None) -> list[Grasp2D3D]:
        """Grasps of one instance on its masked depth (instance mode), best first, at most ``top_k``, all
        with ``instance_id`` set. ValueError when the instance is not in ``labels``."""
        return self.detect_instances(depth_m, labels, intrinsics, [int(instance_id)], rgb)[int(instance_id)]

    def detect_instances(self, depth_m: np.ndarray, labels: np.ndarray, intrinsics: CameraIntrinsics,
                         instance_ids: Sequence[int] | None = None, rgb: np.ndarray | None = None, *,
                         boxes: Boxes | None = None) -> dict[int, list[Grasp2D3D]]:
        """`detect_instance` for several instances at once: {id: grasps}. ``instance_ids`` None: all instances, in
        `choose_instances` order. ``boxes``: `instances.instance_boxes` of ``labels`` when the caller has them
        already (one pass over the image less)."""
        t0 = time.perf_counter()
        depth = _check_depth(depth_m, intrinsics)
        lab = _check_labels(labels, depth.shape)
        colour = self._check_rgb(rgb, depth.shape)
        if boxes is None:
            boxes = instance_boxes(lab)
        ids = self.choose_instances(lab, depth, boxes=boxes) if instance_ids is None else [int(i) for i in instance_ids]
        result: dict[int, list[Grasp2D3D]] = {i: [] for i in ids}
        crops = [c for c in (self.crops.instance_crop(depth, lab, colour, i, boxes, self.maps.neighbours)
                             for i in ids) if c is not None]
        if not crops:
            now = time.perf_counter()
            self._record(t0, now, now, now)
            return result
        prepared = self.maps.prepare(crops)
        t1 = time.perf_counter()
        maps = self.maps.predict(crops, prepared, intrinsics)
        t2 = time.perf_counter()
        for crop, grasps in zip(crops, self._postprocess(crops, maps, depth, lab, intrinsics, boxes)):
            result[crop.instance_id] = grasps
        self._record(t0, t1, t2, time.perf_counter())
        return result

    def choose_instances(self, labels: np.ndarray, depth_m: np.ndarray, policy: str = "isolated_first", *,
                         boxes: Boxes | None = None) -> list[int]:
        """Instance ids in the order to try them: 'isolated_first' (isolated instances, then the others, each
        closest to the camera first; Fast UOIS) or 'closest_to_camera' (`instances.order_instances`). ``boxes``:
        `instances.instance_boxes` of ``labels`` when the caller has them already."""
        lab = check_labels(labels)
        return order_instances(instance_stats(lab, depth_m, self.config.isolation_px, boxes=boxes), policy)

    def _postprocess(self, crops: Sequence[Crop], maps: Sequence[GraspMaps], depth: np.ndarray,
                     labels: np.ndarray | None, intrinsics: CameraIntrinsics,
                     boxes: Boxes | None = None) -> list[list[Grasp2D3D]]:
        results = [self.placement.crop_grasps(self.peaks.find(m, crop.mask), crop, depth, labels, intrinsics)
                   for crop, m in zip(crops, maps)]
        if self.refine_width and labels is not None:
            results = [self.placement.refined_widths(gs, labels, intrinsics, boxes) for gs in results]
        if self.fit is not None:
            results = self.fit.apply(results, crops, depth, labels, intrinsics, boxes)
        return [self._at_table(crop, gs, depth, intrinsics) for crop, gs in zip(crops, results)]

    def _at_table(self, crop: Crop, grasps: Sequence[Grasp2D3D], depth: np.ndarray,
                  intrinsics: CameraIntrinsics) -> list[Grasp2D3D]:
        """`GraspPlacement.at_table` of each grasp; with the clearance step, the ones it turns to the table's normal
        only where their fingers come down there clear (`table_landing.fingers_land_clear`)."""
        placed = [self.placement.at_table(g, crop.table, intrinsics) for g in grasps]
        turned = [k for k, (g, p) in enumerate(zip(grasps, placed)) if p is not g]
        if self.fit is None or crop.table is None or not turned:
            return placed
        clear = fingers_land_clear([placed[k] for k in turned], depth, intrinsics, crop.table,
                                   self.fit.clearance.hand, self.fit.clearance.config)
        blocked = {k for k, ok in zip(turned, clear) if not ok}
        return [p for k, p in enumerate(placed) if k not in blocked]

    def _record(self, t0: float, t1: float, t2: float, t3: float) -> None:
        self.last_timings = {"preprocess": (t1 - t0) * 1e3, "network": (t2 - t1) * 1e3,
                             "postprocess": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
