"""Model-free mask_geometry grasp detector on ray-cast synthetic scenes, the method factory, and predict_maps."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspseg_ros.camera_model import CameraIntrinsics, project
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.geometric import MaskGeometryDetector, chord_maps, closing_axis_angle
from graspseg_ros.grasping.methods import DETECTION_METHODS, make_instance_detector
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig
from graspseg_ros.grasping.rectangles import angle_difference

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
TABLE_Z = 0.6  # camera looking straight down at the table


@pytest.fixture(autouse=True)
def _threads():
    previous = torch.get_num_threads()
    yield
    torch.set_num_threads(previous)


def _rays() -> tuple[np.ndarray, np.ndarray]:
    vv, uu = np.mgrid[0:INTR.height, 0:INTR.width].astype(np.float64)
    return (uu - INTR.cx) / INTR.fx, (vv - INTR.cy) / INTR.fy


def render(objects) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast depth (m) and labels (1, 2, ...) of objects standing on the table: ('box', x, y, length, width, yaw,
    height) with x, y the centre in the camera frame (m) and yaw the long side's angle from +x towards +y, or
    ('disc', x, y, radius, height). Side walls are visible where the perspective shows them."""
    rx, ry = _rays()
    depth = np.full(rx.shape, TABLE_Z)
    labels = np.zeros(rx.shape, np.int32)
    for k, (kind, x, y, *dims) in enumerate(objects, start=1):
        if kind == "box":
            length, width, yaw, height = dims
            c, s = math.cos(yaw), math.sin(yaw)
            # ray point t (rx, ry, 1) in box coordinates: o + t d per axis; slab intersection
            slabs = [(-(c * x + s * y), c * rx + s * ry, length / 2.0), (s * x - c * y, -s * rx + c * ry, width / 2.0)]
            near = np.full(rx.shape, TABLE_Z - height)
            far = np.full(rx.shape, TABLE_Z)
            for o, d, half in slabs:
                with np.errstate(divide="ignore", invalid="ignore"):
                    t1, t2 = (-half - o) / d, (half - o) / d
                near, far = np.maximum(near, np.minimum(t1, t2)), np.minimum(far, np.maximum(t1, t2))
            hit = near <= far
            z = near
        else:
            radius, height = dims
            top = TABLE_Z - height
            on_top = (rx * top - x) ** 2 + (ry * top - y) ** 2 <= radius ** 2
            on_base = (rx * TABLE_Z - x) ** 2 + (ry * TABLE_Z - y) ** 2 <= radius ** 2
            hit = on_top | on_base
            z = np.where(on_top, top, TABLE_Z - 0.5 * height)  # a wall pixel: about half way down
        hit &= z < depth
        depth[hit] = z[hit]
        labels[hit] = k
    return depth.astype(np.float32), labels


def pixel_of(x: float, y: float, z: float) -> np.ndarray:
    return project(np.array([[x, y, z]]), INTR)[0]


def test_rotated_box_is_grasped_across_its_narrow_side_at_its_centre():
    yaw = math.radians(30.0)
    depth, labels = render([("box", 0.02, 0.01, 0.12, 0.04, yaw, 0.03)])
    det = MaskGeometryDetector(grasp_depth_offset_m=0.015, table_clearance_m=0.005)
    grasps = det.detect_instances(depth, labels, INTR)[1]
    assert grasps and set(det.last_timings) == {"preprocess", "network", "postprocess", "total"}
    best = grasps[0]
    assert best.instance_id == 1 and 0.3 < best.quality <= 1.0
    centre = pixel_of(0.02, 0.01, TABLE_Z - 0.03)
    assert np.hypot(best.rectangle.u - centre[0], best.rectangle.v - centre[1]) < 3.0
    assert math.degrees(angle_difference(best.rectangle.angle, yaw + math.pi / 2)) < 5.0
    assert best.width_m == pytest.approx(0.04, abs=0.005)
    assert TABLE_Z - 0.03 < best.position[2] < TABLE_Z
    assert best.surface_depth_m == pytest.approx(TABLE_Z - 0.03, abs=1e-3)
    closing = best.grasp.rotation()[:, 1]
    assert math.degrees(math.acos(min(1.0, abs(closing @ [-math.sin(yaw), math.cos(yaw), 0.0])))) < 5.0
    # all grasps on the box, best first
    assert all(labels[int(round(g.rectangle.v)), int(round(g.rectangle.u))] == 1 for g in grasps)
    assert [g.quality for g in grasps] == sorted((g.quality for g in grasps), reverse=True)


def test_box_wider_than_the_gripper_both_ways_has_no_grasp():
    depth, labels = render([("box", 0.0, 0.0, 0.12, 0.10, 0.4, 0.03)])
    det = MaskGeometryDetector(max_width_m=0.08)
    assert det.detect_instance(depth, labels, 1, INTR) == []


def test_width_margin_rules_out_objects_that_barely_fit():
    depth, labels = render([("box", 0.0, 0.0, 0.12, 0.07, 0.0, 0.03)])
    assert MaskGeometryDetector(max_width_m=0.08).detect_instance(depth, labels, 1, INTR)
    assert MaskGeometryDetector(max_width_m=0.08, width_margin_m=0.015).detect_instance(depth, labels, 1, INTR) == []
    with pytest.raises(ValueError, match="width_margin_m"):
        MaskGeometryDetector(max_width_m=0.08, width_margin_m=0.08)


def test_a_side_wall_in_view_is_left_out_when_the_whole_mask_is_too_wide():
    # a 6 x 12 cm box 15 cm tall, 20 cm off the optical axis: its inner side wall adds about 60 px to the mask across
    # the box, which then looks 10 cm wide at the top's depth; the jaws only reach 2.4 cm below the top
    depth, labels = render([("box", 0.2, 0.0, 0.12, 0.06, math.pi / 2, 0.15)])
    mask = labels == 1
    cols = np.flatnonzero(mask[240])
    assert (cols[-1] - cols[0]) * 0.45 / INTR.fx > 0.09  # the mask across the box, at the top's depth
    assert MaskGeometryDetector(max_width_m=0.08, top_band_m=0.0).detect_instance(depth, labels, 1, INTR) == []
    found = MaskGeometryDetector(max_width_m=0.08).detect_instance(depth, labels, 1, INTR)
    assert found
    g = found[0]
    assert math.degrees(angle_difference(g.rectangle.angle, 0.0)) < 5.0  # closing across the box (along x)
    assert 0.055 < g.grasp.width < 0.075 and g.grasp.position[0] == pytest.approx(0.2, abs=0.015)
    with pytest.raises(ValueError, match="top_band_m"):
        MaskGeometryDetector(top_band_m=-0.01)


def test_top_surface_mask_keeps_the_band_below_the_nearest_surface():
    from graspseg_ros.grasping.geometric import top_surface_mask

    depth = np.full((10, 10), 0.50, np.float32)
    depth[:, 6:] = 0.56
    mask = np.ones((10, 10), bool)
    top = top_surface_mask(mask, depth, 0.03)
    assert top is not None and top[:, :6].all() and not top[:, 6:].any()
    assert top_surface_mask(mask, depth, 0.1) is None  # nothing left out
    assert top_surface_mask(mask, np.full((10, 10), np.nan, np.float32), 0.03) is None  # no valid depth


def test_disc_is_grasped_at_its_centre_and_neighbours_are_ignored():
    # a disc next to (touching) a box: the disc's grasp is at its centre, each instance gets its own grasps
    depth, labels = render([("disc", -0.03, 0.02, 0.03, 0.02), ("box", 0.052, 0.02, 0.10, 0.035, 0.0, 0.04)])
    assert (labels == 1).any() and (labels == 2).any()
    det = MaskGeometryDetector(top_k=3)
    result = det.detect_instances(depth, labels, INTR)
    assert set(result) == {1, 2} and result[1] and result[2]
    disc = result[1][0]
    centre = pixel_of(-0.03, 0.02, TABLE_Z - 0.02)
    assert np.hypot(disc.rectangle.u - centre[0], disc.rectangle.v - centre[1]) < 3.0
    assert disc.width_m == pytest.approx(0.06, abs=0.006) and disc.instance_id == 1
    assert all(g.instance_id == 2 and labels[int(round(g.rectangle.v)), int(round(g.rectangle.u))] == 2
               for g in result[2])
    assert math.degrees(angle_difference(result[2][0].rectangle.angle, math.pi / 2)) < 5.0


def test_chords_of_an_axis_aligned_rectangle():
    mask = np.zeros((60, 80), bool)
    mask[20:30, 10:50] = True  # 10 rows high, 40 columns wide: the short side is vertical
    angle = closing_axis_angle(mask)
    assert math.degrees(angle_difference(angle, math.pi / 2)) < 1.0
    along_len, along_tent, cross_len, cross_tent = chord_maps(mask, angle)
    assert np.all(along_len[mask] == 10) and np.all(cross_len[mask] == 40)
    assert np.all(along_len[~mask] == 0) and np.all(along_tent[~mask] == 0)
    quality = along_tent * cross_tent
    assert 0.0 < quality[mask].min() and quality.max() <= 1.0
    r, c = np.unravel_index(np.argmax(quality), quality.shape)
    assert abs(r - 24.5) <= 0.5 and abs(c - 29.5) <= 0.5
    assert closing_axis_angle(np.zeros((5, 5), bool)) is None


def test_scene_mode_and_the_network_are_not_available():
    depth, _ = render([("box", 0.0, 0.0, 0.06, 0.03, 0.0, 0.03)])
    det = MaskGeometryDetector()
    with pytest.raises(ValueError, match="needs instances"):
        det.detect_scene(depth, INTR)
    with pytest.raises(RuntimeError, match="no network"):
        det.run_network(torch.zeros(1, 1, 8, 8))


def test_factory(tmp_path):
    from graspseg_ros.grasping.model import save_model

    assert DETECTION_METHODS == ("net", "mask_geometry")
    with pytest.raises(ValueError, match="mask_geometry"):
        make_instance_detector("antipodal", None)
    geo = make_instance_detector("mask_geometry", None, top_k=2, threads=1, bf16=True, width_margin_m=0.01)
    assert isinstance(geo, MaskGeometryDetector) and geo.top_k == 2 and geo.width_margin_m == 0.01
    path = tmp_path / "grasp.pt"
    save_model(path, GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=0, max_width_px=100.0)))
    net = make_instance_detector("net", path, top_k=3, threads=1, bf16=False, warmup_runs=0, width_margin_m=0.01)
    assert type(net) is GraspDetector and net.top_k == 3 and net.max_width_px == 100.0


def test_default_predict_maps_is_the_network():
    torch.manual_seed(0)
    det = GraspDetector(GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1)), threads=1, bf16=False,
                        warmup_runs=0)
    depth, labels = render([("box", 0.0, 0.0, 0.08, 0.03, 0.2, 0.03)])
    crops = [det._instance_crop(depth, labels, None, 1)]
    batch = det._batch(crops)
    a, b = det.predict_maps(crops, batch, INTR), det.run_network(batch)
    assert len(a) == len(b) == 1
    for x, y in zip(a[0].stack(), b[0].stack()):
        np.testing.assert_array_equal(x, y)
