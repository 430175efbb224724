"""The grasp_detection stage in the registry (both methods from their configs) and the split of the detector into the
shared pipeline and its map predictors."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from graspseg_ros import registry
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.configs import InstanceGraspConfig, MaskGeometryConfig, NetGraspConfig, stage_alone
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.geometric import MaskGeometryMaps
from graspseg_ros.grasping.grasp_maps import GraspMaps
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.perception.frame import Frame

INTR = CameraIntrinsics.realsense_d435(320, 240)
STAGE = "grasp_detection"

pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def boxes(*specs):
    """Depth of a table at 0.6 m with boxes (col0, row0, w, h, top_z) and their labels 1, 2, ..."""
    depth = np.full((INTR.height, INTR.width), 0.6, np.float32)
    labels = np.zeros(depth.shape, np.int32)
    for k, (c, r, w, h, z) in enumerate(specs, start=1):
        depth[r:r + h, c:c + w] = z
        labels[r:r + h, c:c + w] = k
    return depth, labels


def geometry_maps() -> MaskGeometryMaps:
    """The geometric maps of 224 px crops for objects up to 6.5 cm wide."""
    return MaskGeometryMaps(0.065, crop_size=224, quality_threshold=0.3, smoothing_sigma=2.0, top_band_m=0.03)


def test_both_methods_are_registered_and_build_from_their_configs(tmp_path):
    from graspseg_ros.grasping.model import save_model

    methods = registry.methods(STAGE)
    assert set(methods) == {"mask_geometry", "net"} and registry.default_method(STAGE) == "mask_geometry"
    assert methods["mask_geometry"].config is MaskGeometryConfig and methods["net"].config is NetGraspConfig
    hand = GripperSpec(max_opening_m=0.07, pad_width_m=0.015)
    geometry = registry.choice(STAGE, {"grasp_detection.top_k": 2, "grasp_detection.width_margin_m": 0.01})
    detector = geometry.build(gripper=hand)
    assert isinstance(detector, GraspDetector) and isinstance(detector.maps, MaskGeometryMaps)
    assert detector.top_k == 2 and detector.max_fitting_width_m() == pytest.approx(0.06)
    assert detector.clearance is not None and detector.clearance.hand is hand  # the node's default: check on
    assert detector.placement.jaw_size_m == 0.015 and detector.placement.max_width_m == 0.07
    path = tmp_path / "grasp.pt"
    save_model(path, GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=0, max_width_px=100.0)))
    net = registry.choice(STAGE, {"grasp_detection.method": "net", "grasp_detection.weights": str(path),
                                  "grasp_detection.threads": 1, "grasp_detection.precision": "fp32",
                                  "grasp_detection.warmup_runs": 0, "grasp_detection.collision_check": False})
    detector = net.build(gripper=hand)
    assert isinstance(detector.maps, GraspNetMaps) and detector.maps.max_width_px == 100.0
    assert detector.clearance is None and detector.max_fitting_width_m() == 0.07  # no check: the whole opening
    assert detector.refine_width and detector.mode == "instances" and detector.in_channels == 1
    assert detector.summary == "grasp.pt, fp32, fused graph" and detector.notes == []


def test_wrong_values_are_clear_value_errors():
    for values, words in (({"grasp_detection.method": "antipodal"}, "unknown grasp_detection method"),
                          ({"grasp_detection.top_k": 0}, "top_k"),
                          ({"grasp_detection.quality_threshold": 1.5}, "quality_threshold"),
                          ({"grasp_detection.instance_order": "random"}, "instance_order"),
                          ({"grasp_detection.clearance.tolerance_m": -0.01}, "tolerance_m"),
                          ({"grasp_detection.top_band_m": -0.01}, "top_band_m"),
                          ({"grasp_detection.method": "net", "grasp_detection.test_time_flips": 3}, "test_time_flips"),
                          ({"grasp_detection.method": "net", "grasp_detection.mode": "everywhere"}, "mode")):
        with pytest.raises(ValueError, match=words):
            registry.choice(STAGE, values)
    with pytest.raises(ValueError, match="width_margin_m must be below the hand's opening"):
        registry.choice(STAGE, {"grasp_detection.width_margin_m": 0.08}).build()
    with pytest.raises(ValueError, match="net only"):
        GraspDetector(geometry_maps(), MaskGeometryConfig(), mode="scene")
    with pytest.raises(ValueError, match="224 px crops"):
        GraspDetector(geometry_maps(), MaskGeometryConfig(crop_size_px=160))
    assert registry.parse_overrides(["grasp_detection.method=net,grasp_detection.clearance.tolerance_m=0.002"]) == {
        STAGE: {"method": "net", "clearance.tolerance_m": 0.002}}


def test_the_stage_alone_drops_what_the_node_adds():
    net, geometry = stage_alone(NetGraspConfig()), stage_alone(MaskGeometryConfig())
    assert not (net.collision_check or net.search_when_blocked or net.refine_width)
    assert not (geometry.collision_check or geometry.search_when_blocked) and geometry.width_margin_m == 0.0
    assert geometry.top_band_m == MaskGeometryConfig().top_band_m  # the method's own rules stay


def test_detect_takes_the_frames_instances_in_order_up_to_max_instances():
    # 1 is isolated, 2 and 3 touch each other and 3 is the nearest: isolated first gives 1, 3, 2
    depth, labels = boxes((20, 20, 30, 30, 0.56), (150, 100, 30, 30, 0.57), (180, 100, 30, 30, 0.55))
    base = stage_alone(MaskGeometryConfig())
    frame = Frame(depth, INTR)
    for order, limit, expected in (("isolated_first", 12, [1, 3, 2]), ("closest_to_camera", 2, [3, 1]),
                                   ("isolated_first", 0, [])):
        config = dataclasses.replace(base, instance_order=order, max_instances=limit)
        detector = registry.get(STAGE, "mask_geometry").build(config)
        grasps = detector.detect(frame, labels)
        seen = list(dict.fromkeys(g.instance_id for g in grasps))
        assert seen == expected
        per_instance = detector.detect_instances(depth, labels, INTR, expected) if expected else {}
        assert [(g.instance_id, g.rectangle) for g in grasps] == [
            (g.instance_id, g.rectangle) for i in expected for g in per_instance[i]]
    with pytest.raises(ValueError, match="needs instances"):
        detector.detect(frame, None)


class FlatMaps:
    """A map predictor of its own (the protocol a new method implements): one grasp at every crop's centre."""

    name = "flat"
    max_width_px = 100.0
    label_open_margin_m = 0.0
    constant_angle = True
    scene = True
    neighbours = False
    rgb_input = False
    notes: list[str] = []
    summary = "a test predictor"

    def prepare(self, crops):
        return len(crops)

    def predict(self, crops, prepared, intrinsics):
        assert prepared == len(crops)
        size = crops[0].depth.shape[0]
        quality = np.zeros((size, size), np.float32)
        quality[size // 2, size // 2] = 1.0
        angle = np.ones((size, size), np.float32)
        return [GraspMaps(quality, angle, 0 * angle, 0.3 * angle, self.max_width_px) for _ in crops]


def test_the_pipeline_runs_any_map_predictor():
    depth, labels = boxes((100, 80, 60, 60, 0.55))
    config = dataclasses.replace(stage_alone(InstanceGraspConfig()), smoothing_sigma_px=0.0)
    detector = GraspDetector(FlatMaps(), config, mode="scene")
    (scene,) = detector.detect(Frame(depth, INTR), None)
    assert scene.instance_id == -1 and scene.rectangle.u == pytest.approx(159.5, abs=1.0)
    (grasp,) = detector.detect(Frame(depth, INTR), labels)
    window = detector.instance_window(labels, 1)
    assert grasp.instance_id == 1 and (grasp.rectangle.u, grasp.rectangle.v) == pytest.approx(
        window.to_full(112, 112))
    assert grasp.rectangle.width == pytest.approx(30.0 * window.scale) and grasp.surface_depth_m == pytest.approx(0.55)
    with pytest.raises(ValueError, match="flat grasp method has no network"):
        detector.quality_map(depth[:224, :224])


def test_the_net_predictor_makes_its_maps_from_its_prepared_batch():
    torch.manual_seed(0)
    maps = GraspNetMaps(GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1)), threads=1, bf16=False,
                        warmup_runs=0)
    depth, labels = boxes((140, 100, 40, 40, 0.57))
    crops = [InstanceGraspConfig().crop_maker().instance_crop(depth, labels, None, 1)]
    prepared = maps.prepare(crops)
    assert prepared.shape == (1, 1, 224, 224)
    for x, y in zip(maps.predict(crops, prepared, INTR)[0].stack(), maps.run_network(prepared)[0].stack()):
        np.testing.assert_array_equal(x, y)
    detector = GraspDetector(maps, stage_alone(InstanceGraspConfig()))
    np.testing.assert_array_equal(detector.quality_map(crops[0].depth), maps.quality_map(crops[0].depth))
    assert detector.in_channels == 1 and detector.peaks.angle_smoothing_sigma == 2.0
    geometry = GraspDetector(geometry_maps(), stage_alone(MaskGeometryConfig()))
    assert geometry.peaks.angle_smoothing_sigma == 0.0  # constant angle maps are not smoothed
    assert geometry.maps.prepare(crops) is None and geometry.maps.max_width_px == pytest.approx(224 * 2 ** 0.5)
