"""Grasp detector on synthetic depth: peaks -> 3D grasps, instance masking, instance order, timings."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from graspseg_ros.camera_model import CameraIntrinsics, backproject, quaternion_to_matrix
from graspseg_ros.grasping.configs import InstanceGraspConfig, stage_alone
from graspseg_ros.grasping.crops import CropWindow, TableModel, resize_depth
from graspseg_ros.grasping.detector import Grasp2D3D, GraspDetector
from graspseg_ros.grasping.grasp_maps import GraspMaps, detect_grasps
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.gripper import PANDA_HAND, GripperSpec

INTR = CameraIntrinsics.realsense_d435(320, 240)  # fx = fy = 307.5 px
TABLE_Z = 0.6
BOX_TOP_Z = 0.57
TINY = GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1)
BARE = stage_alone(InstanceGraspConfig())  # the grasp stage alone: no clearance check, no chord search


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def scene(boxes):
    """Depth of a table at TABLE_Z with boxes [(col0, row0, w, h, top_z)] and their label image (1, 2, ...)."""
    depth = np.full((INTR.height, INTR.width), TABLE_Z, np.float32)
    labels = np.zeros(depth.shape, np.int32)
    for k, (c, r, w, h, z) in enumerate(boxes, start=1):
        depth[r:r + h, c:c + w] = z
        labels[r:r + h, c:c + w] = k
    return depth, labels


def detector(net=None, *, gripper=PANDA_HAND, scene_mode="centre", refine_width=False, label_open_margin_m=None,
             warmup_runs=0, bf16="auto", **config) -> GraspDetector:
    """The net detector of ``net`` (default: a tiny random net) with the pipeline settings ``config`` changed from
    `BARE`."""
    maps = GraspNetMaps(GraspNet(TINY) if net is None else net, threads=1, bf16=bf16, warmup_runs=warmup_runs,
                        label_open_margin_m=label_open_margin_m)
    return GraspDetector(maps, dataclasses.replace(BARE, **config), gripper=gripper, scene_mode=scene_mode,
                         refine_width=refine_width)


def hand_made_maps(size, peaks, max_width_px=150.0):
    """Maps with Gaussian quality bumps [(u, v, quality, angle, width_px)] in crop pixels."""
    vv, uu = np.mgrid[0:size, 0:size].astype(np.float32)
    q = np.zeros((size, size), np.float32)
    c = np.zeros_like(q)
    s = np.zeros_like(q)
    w = np.zeros_like(q)
    for u, v, quality, angle, width_px in peaks:
        bump = quality * np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * 4.0 ** 2))
        near = bump > q
        q = np.maximum(q, bump)
        c[near], s[near], w[near] = math.cos(2 * angle), math.sin(2 * angle), width_px / max_width_px
    return GraspMaps(q, c, s, w, max_width_px)


def crop_coords(window: CropWindow, u: float, v: float) -> tuple[float, float]:
    s = window.scale
    return (u - window.x0 + 0.5) / s - 0.5, (v - window.y0 + 0.5) / s - 0.5


def patch_network(det: GraspDetector, make_maps):
    calls = []

    def fake(batch):
        calls.append(batch.clone())
        return [make_maps(i) for i in range(batch.shape[0])]
    det.maps.run_network = fake
    return calls


def test_scene_peak_becomes_3d_grasp_at_the_right_place():
    depth, _ = scene([(180, 110, 40, 40, BOX_TOP_Z)])
    det = detector(grasp_depth_offset_m=0.015)
    window = det.scene_windows(INTR.width, INTR.height)[0]
    assert (window.x0, window.y0, window.side) == (48, 8, 224)
    u, v, angle, width_px = 200.0, 130.0, 0.3, 30.0
    cu, cv = crop_coords(window, u, v)
    patch_network(det, lambda i: hand_made_maps(224, [(cu, cv, 0.9, angle, width_px)]))
    grasps = det.detect_scene(depth, INTR)
    assert len(grasps) == 1
    g = grasps[0]
    assert isinstance(g, Grasp2D3D) and g.instance_id == -1
    assert g.rectangle.u == pytest.approx(u, abs=0.01) and g.rectangle.v == pytest.approx(v, abs=0.01)
    assert g.rectangle.angle == pytest.approx(angle, abs=1e-3)
    assert g.quality == pytest.approx(0.9 * 16 / (16 + 4), abs=0.01)  # bump sigma 4 smoothed by sigma 2
    assert g.surface_depth_m == pytest.approx(BOX_TOP_Z, abs=1e-6)
    tcp_z = BOX_TOP_Z + 0.015
    expected = backproject(np.full(depth.shape, tcp_z, np.float32), INTR)[130, 200]
    np.testing.assert_allclose(g.position, expected, atol=2e-3)
    surface_point = backproject(depth, INTR)[130, 200]
    np.testing.assert_allclose(g.position[:2], surface_point[:2], atol=5e-3)  # pushed (almost) straight down
    assert g.width_m == pytest.approx(width_px * tcp_z / INTR.fx, rel=0.02)
    R = quaternion_to_matrix(g.quaternion)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-6)  # approach = camera +z
    np.testing.assert_allclose(R[:, 1], [math.cos(angle), math.sin(angle), 0], atol=1e-6)  # closing axis
    np.testing.assert_allclose(np.cross(R[:, 1], R[:, 2]), R[:, 0], atol=1e-6)
    assert g.rectangle.height == pytest.approx(0.02 * INTR.fx / tcp_z, rel=1e-3)
    assert set(det.last_timings) == {"preprocess", "network", "postprocess", "total"}


def test_threshold_top_k_and_width_cap():
    depth, _ = scene([(60, 40, 200, 160, BOX_TOP_Z)])
    det = detector(top_k=2, quality_threshold=0.5, gripper=GripperSpec(max_opening_m=0.05))
    peaks = [(40, 40, 0.95, 0.0, 140.0), (120, 120, 0.8, 0.5, 30.0), (180, 60, 0.7, 1.0, 30.0),
             (60, 180, 0.3, 0.0, 30.0)]
    patch_network(det, lambda i: hand_made_maps(224, peaks))
    grasps = det.detect_scene(depth, INTR)
    assert len(grasps) == 2
    assert grasps[0].quality > grasps[1].quality > 0.5
    assert grasps[0].width_m == pytest.approx(0.05)  # 140 px at 0.585 m = 0.27 m, capped
    assert grasps[0].rectangle.width == pytest.approx(140.0, abs=2.0)


def test_instance_masking_leaves_only_the_instance():
    # instance 1 and a taller neighbour 2 next to it, on a tilted table (a plane in 3D)
    rays = backproject(np.ones((INTR.height, INTR.width), np.float32), INTR)
    normal, offset = np.array([0.0, -0.2, 1.0]), 0.6  # plane n . p = offset
    table = (offset / (rays @ normal)).astype(np.float32)
    depth = table.copy()
    labels = np.zeros(depth.shape, np.int32)
    depth[100:140, 120:160] -= 0.03
    labels[100:140, 120:160] = 1
    depth[100:140, 165:185] -= 0.08
    labels[100:140, 165:185] = 2
    depth[90:92, 100:110] = np.nan  # a hole in the table
    det = detector()
    crop, window = det.masked_instance_depth(depth, labels, 1, INTR)
    assert crop.shape == (224, 224) and window.scale == 1.0
    assert np.all(np.isfinite(crop))
    us, vs = window.pixel_grid()
    inside = (us >= 120) & (us < 160) & (vs >= 100) & (vs < 140)
    np.testing.assert_allclose(crop[inside], depth[100:140, 120:160].ravel(), atol=1e-6)
    rays_w = np.stack([(us - INTR.cx) / INTR.fx, (vs - INTR.cy) / INTR.fy, np.ones_like(us)], axis=-1)
    expected_table = offset / (rays_w @ normal)
    assert np.max(np.abs(crop[~inside] - expected_table[~inside])) < 1e-3  # neighbour gone, table extrapolated
    # the network input is the crop minus its median; peaks only on the instance
    cu, cv = crop_coords(window, 140, 120)
    calls = patch_network(det, lambda i: hand_made_maps(224, [(cu, cv, 0.6, 0.0, 30.0),
                                                              crop_coords(window, 175, 120) + (0.9, 0.0, 30.0)]))
    grasps = det.detect_instance(depth, labels, 1, INTR)
    assert len(calls) == 1 and calls[0].shape == (1, 1, 224, 224)
    net_in = calls[0][0, 0].numpy()
    np.testing.assert_allclose(net_in, crop - np.median(crop), atol=1e-5)
    assert len(grasps) == 1 and grasps[0].instance_id == 1
    assert grasps[0].rectangle.u == pytest.approx(140, abs=0.5)
    assert grasps[0].surface_depth_m == pytest.approx(float(depth[120, 140]), abs=1e-3)


def test_large_instance_window_is_downscaled_and_mapped_back():
    depth, labels = scene([(20, 20, 280, 200, BOX_TOP_Z)])
    det = detector(instance_margin=0.1)
    window = det.instance_window(labels, 1)
    assert window.side == math.ceil(1.2 * 280) and window.scale > 1.0
    cu, cv = crop_coords(window, 150.0, 110.0)
    patch_network(det, lambda i: hand_made_maps(224, [(cu, cv, 0.9, 0.0, 40.0)]))
    g = det.detect_instance(depth, labels, 1, INTR)[0]
    assert g.rectangle.u == pytest.approx(150.0, abs=0.6) and g.rectangle.v == pytest.approx(110.0, abs=0.6)
    assert g.rectangle.width == pytest.approx(40.0 * window.scale, rel=0.03)


def test_thin_object_finger_tips_stay_above_the_table():
    tip = PANDA_HAND.tip_beyond_tcp_m
    # the finger tips stop 5 mm above the table; on the 1 cm object the TCP (the pads' middle) lies above its top
    for height, tcp in ((0.02, TABLE_Z - 0.005 - tip), (0.01, TABLE_Z - 0.005 - tip)):
        depth, labels = scene([(140, 100, 40, 40, TABLE_Z - height)])
        det = detector(grasp_depth_offset_m=0.015, table_clearance_m=0.005)
        window = det.instance_window(labels, 1)
        patch_network(det, lambda i: hand_made_maps(224, [crop_coords(window, 160, 120) + (0.9, 0.0, 30.0)]))
        g = det.detect_instance(depth, labels, 1, INTR)[0]
        assert g.position[2] == pytest.approx(tcp, abs=1e-4), height


def test_tcp_depths_keep_the_tips_off_the_table_and_never_above_the_surface():
    place = detector(grasp_depth_offset_m=0.015, table_clearance_m=0.002).placement
    tip = PANDA_HAND.tip_beyond_tcp_m
    table = TableModel.constant(0.6)  # seen from straight above
    surface = np.array([0.55, 0.59, 0.597])
    u, v, angle, width_px = INTR.cx, INTR.cy, 0.3, np.array([40.0, 40.0, 10.0])
    expected = [0.565, 0.6 - 0.002 - tip, 0.6 - 0.002 - tip]  # tall: the offset; low and thin: the tips 2 mm up
    assert place.tcp_depths(surface, table, u, v, angle, width_px, INTR) == pytest.approx(expected)
    assert place.tcp_depths(surface, None, u, v, angle, width_px, INTR) == pytest.approx(surface + 0.015)
    # a table fitted nearer than the object (wrong): the tips stop at the object's surface, not above it
    assert float(place.tcp_depths(0.59, TableModel.constant(0.57), u, v, angle, 40.0, INTR)) == pytest.approx(0.59 - tip)


def test_from_a_tilted_view_the_lower_finger_tip_keeps_the_clearance():
    from graspseg_ros.grasping.placement import tip_depth_limits

    hand, clearance = PANDA_HAND, 0.002
    tilt = math.radians(20.0)
    # the table plane n . P = 1 with its normal tilted by 20 degrees about the camera's y axis, 0.6 m along the axis
    normal = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    n = normal / (0.6 * math.cos(tilt))
    fx, fy, cx, cy = INTR.fx, INTR.fy, INTR.cx, INTR.cy
    table = TableModel(n[0] / fx, n[1] / fy, n[2] - n[0] * cx / fx - n[1] * cy / fy)
    u, v, opening = 200.0, 100.0, 0.05
    for angle in (0.0, math.pi / 2.0, 0.7):
        z = float(tip_depth_limits(table, u, v, angle, opening, INTR, hand, clearance))
        ray = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
        closing = np.array([math.cos(angle), math.sin(angle), 0.0])
        across = np.array([math.sin(angle), -math.cos(angle), 0.0])
        heights = []  # every tip corner's height above the table with the TCP at z
        for sc in (-1.0, 1.0):
            for t in (0.0, hand.finger_thickness_m):
                for sa in (-1.0, 1.0):
                    corner = (z * ray + sc * (opening / 2.0 + t) * closing + sa * hand.finger_width_m / 2.0 * across
                              + np.array([0.0, 0.0, hand.tip_beyond_tcp_m]))
                    heights.append((1.0 - n @ corner) / np.linalg.norm(n))
        assert min(heights) == pytest.approx(clearance, abs=1e-9), angle
    # closing along the slope lifts the TCP by about (opening / 2 + thickness) * sin(tilt) against closing across it
    along = float(tip_depth_limits(table, u, v, 0.0, opening, INTR, hand, clearance))
    square = float(tip_depth_limits(table, u, v, math.pi / 2.0, opening, INTR, hand, clearance))
    ray = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
    lifted = (square - along) * float(normal @ ray)  # along the table's normal
    assert lifted == pytest.approx((opening / 2.0 + hand.finger_thickness_m - hand.finger_width_m / 2.0)
                                   * math.sin(tilt), rel=1e-6)


def test_a_grasp_held_up_by_the_table_approaches_along_its_normal():
    from graspseg_ros.grasping.placement import Grasp2D3D, table_normal
    from graspseg_ros.grasping.rectangles import GraspRectangle, rectangle_to_grasp

    place = detector(grasp_depth_offset_m=0.015, table_clearance_m=0.002).placement
    tip = PANDA_HAND.tip_beyond_tcp_m
    tilt = math.radians(20.0)
    normal = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    n = normal / (0.6 * math.cos(tilt))
    fx, fy, cx, cy = INTR.fx, INTR.fy, INTR.cx, INTR.cy
    table = TableModel(n[0] / fx, n[1] / fy, n[2] - n[0] * cx / fx - n[1] * cy / fy)
    assert table_normal(table, INTR) == pytest.approx(n)
    rect = GraspRectangle(180.0, 110.0, 0.4, 30.0, 10.0, 0.8)
    table_z = float(table.depth(rect.u, rect.v))
    for height, moved in ((0.004, True), (0.06, False)):  # a 4 mm thin object; a 6 cm tall one keeps its grasp
        surface = table_z - height
        g = Grasp2D3D(rect, 0.8, rectangle_to_grasp(rect, surface + 0.015, INTR), surface, 1)
        out = place.at_table(g, table, INTR)
        if not moved:
            assert out is g
            continue
        rotation = quaternion_to_matrix(out.grasp.quaternion)
        assert rotation[:, 2] == pytest.approx(normal, abs=1e-9)  # approach: into the table
        ray = np.array([(rect.u - cx) / fx, (rect.v - cy) / fy, 1.0])
        assert np.cross(out.grasp.position, ray) == pytest.approx(np.zeros(3), abs=1e-12)  # on the same ray
        height_tcp = (1.0 - n @ out.grasp.position) / np.linalg.norm(n)
        assert height_tcp == pytest.approx(0.002 + tip)  # every tip 2 mm above the table
        assert out.grasp.width == g.grasp.width and out.rectangle == rect and out.quality == g.quality
    assert place.at_table(g, None, INTR) is g


def test_choose_instances_order():
    # 1: isolated; 2 and 3 touch each other, 3 is the closest to the camera
    depth, labels = scene([(20, 20, 30, 30, 0.56), (150, 100, 30, 30, 0.57), (180, 100, 30, 30, 0.55)])
    det = detector()
    assert det.choose_instances(labels, depth, "isolated_first") == [1, 3, 2]
    assert det.choose_instances(labels, depth, "closest_to_camera") == [3, 1, 2]
    with pytest.raises(ValueError, match="instance order"):
        det.choose_instances(labels, depth, "random")
    # all instances in one batch, in that order
    calls = patch_network(det, lambda i: hand_made_maps(224, []))
    result = det.detect_instances(depth, labels, INTR)
    assert list(result) == [1, 3, 2] and all(v == [] for v in result.values())
    assert calls[0].shape[0] == 3


def test_real_tiny_net_end_to_end_and_tiles():
    torch.manual_seed(0)
    net = GraspNet(TINY)
    with torch.no_grad():
        net.heads.bias[0] = 3.0  # quality ~ 0.95 everywhere
    depth, labels = scene([(140, 100, 40, 40, BOX_TOP_Z)])
    depth[0:5, :] = np.nan
    det = detector(net, warmup_runs=1, scene_mode="tiles", top_k=4)
    windows = det.scene_windows(INTR.width, INTR.height)
    assert len(windows) == 4 and min(w.x0 for w in windows) == 0 and max(w.x0 + w.side for w in windows) == 320
    grasps = det.detect_scene(depth, INTR)
    assert 1 <= len(grasps) <= 4
    assert all(np.all(np.isfinite(g.position)) for g in grasps)
    inst = det.detect_instance(depth, labels, 1, INTR)
    assert all(labels[int(round(g.rectangle.v)), int(round(g.rectangle.u))] == 1 for g in inst)
    assert det.last_timings["network"] > 0


def test_bad_input():
    det = detector()
    depth, labels = scene([(140, 100, 40, 40, BOX_TOP_Z)])
    with pytest.raises(ValueError, match="intrinsics"):
        det.detect_scene(depth[:-1], INTR)
    with pytest.raises(ValueError, match="floating"):
        det.detect_scene((depth * 1000).astype(np.uint16), INTR)
    with pytest.raises(ValueError, match="not in the label image"):
        det.detect_instance(depth, labels, 7, INTR)
    with pytest.raises(ValueError, match="labels shape"):
        det.detect_instance(depth, labels[:-1], 1, INTR)
    with pytest.raises(ValueError, match="scene_mode"):
        detector(scene_mode="everywhere")
    with pytest.raises(ValueError, match="max_width_px"):
        GraspNetMaps(torch.nn.Identity(), threads=None, warmup_runs=0)
    # an instance without any valid depth has no grasps
    depth[100:140, 140:180] = np.nan
    patch_network(det, lambda i: hand_made_maps(224, [(112, 112, 0.9, 0.0, 30.0)]))
    assert det.detect_instance(depth, labels, 1, INTR) == []
    # an empty scene: no grasps
    patch_network(det, lambda i: hand_made_maps(224, []))
    assert det.detect_scene(np.full(depth.shape, np.nan, np.float32), INTR) == []
    assert det.detect_instances(depth, np.zeros_like(labels), INTR) == {}


def test_resize_depth_ignores_invalid_pixels():
    d = np.full((4, 4), 0.5, np.float32)
    d[0, 0] = np.nan
    d[2:, 2:] = np.nan
    out = resize_depth(d, 2)
    np.testing.assert_allclose(out[0, 0], 0.5)
    assert np.isnan(out[1, 1])


def test_detector_from_checkpoint(tmp_path):
    from graspseg_ros.grasping.model import save_model

    path = tmp_path / "grasp.pt"
    save_model(path, GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=0, max_width_px=100.0)),
               metadata={"crop_size": 224})
    det = GraspNetMaps(path, threads=1, warmup_runs=0, bf16=False)
    assert det.max_width_px == 100.0 and det.metadata == {"crop_size": 224}
    maps = det.run_network(torch.zeros(2, 1, 32, 32))
    assert len(maps) == 2 and maps[0].quality.shape == (32, 32) and maps[0].max_width_px == 100.0
    assert 0.0 <= maps[0].quality.min() <= maps[0].quality.max() <= 1.0


@pytest.mark.parametrize("bf16", [False, True])
def test_angle_class_net_grasps_take_the_winning_class_angle(bf16):
    net = GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1, angle_bins=12))
    with torch.no_grad():
        net.heads.bias[0] = 4.0  # quality
        net.heads.bias[1:-1] = -6.0
        net.heads.bias[1 + 3] = 4.0  # class 3 wins everywhere: centre -90 + 3.5 * 15 = -37.5 degrees
        net.heads.bias[-1] = 0.2  # width 0.2 * 150 px
    depth, labels = scene([(140, 100, 40, 40, BOX_TOP_Z)])
    det = detector(net, warmup_runs=1, bf16=bf16, top_k=3)
    grasps = det.detect_instance(depth, labels, 1, INTR)
    assert grasps and all(g.instance_id == 1 for g in grasps)
    for g in grasps:
        assert math.degrees(g.rectangle.angle) == pytest.approx(-37.5, abs=1.0)
        assert g.rectangle.quality == pytest.approx(1 / (1 + math.exp(-4.0)), abs=0.02)


def test_label_open_margin_turns_the_predicted_opening_into_the_contact_width(tmp_path):
    from graspseg_ros.grasping.model import save_model

    depth, _ = scene([(60, 40, 200, 160, BOX_TOP_Z)])
    peaks = [(112, 112, 0.95, 0.0, 40.0)]
    plain, narrowed = detector(), detector(label_open_margin_m=0.02)
    for det in (plain, narrowed):
        patch_network(det, lambda i: hand_made_maps(224, peaks))
    (a,), (b,) = plain.detect_scene(depth, INTR)[:1], narrowed.detect_scene(depth, INTR)[:1]
    assert a.width_m - b.width_m == pytest.approx(0.02, abs=1e-6)  # exactly the margin, in metres
    tcp = float(a.grasp.position[2])
    assert a.rectangle.width - b.rectangle.width == pytest.approx(0.02 * INTR.fx / tcp, rel=1e-4)
    # the default comes from the checkpoint: weights trained on openings say so in their metadata
    path = tmp_path / "g.pt"
    save_model(path, GraspNet(TINY), metadata={"label_open_margin_m": 0.02})
    assert GraspNetMaps(path, threads=1, warmup_runs=0).label_open_margin_m == 0.02
    assert detector().maps.label_open_margin_m == 0.0
    with pytest.raises(ValueError, match="label_open_margin_m"):
        detector(label_open_margin_m=-0.01)


def test_peak_search_around_the_mask_equals_the_whole_crop():
    """The peak search looks only at the part of the maps around the instance mask; its margin keeps the result that
    of the whole crop, flat-topped peaks whose centre falls half-way between pixels included."""
    import cv2

    rng = np.random.default_rng(11)
    peaks = detector(top_k=5, nms_distance_px=10).peaks
    size = 224
    for trial in range(12):
        noise = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), 6.0)
        q = (noise - noise.min()) / (noise.max() - noise.min())
        r0, c0 = rng.integers(20, 150, 2)
        q[r0:r0 + 6, c0:c0 + 7] = 1.0  # a flat top 6 x 7 px: its middle lies between pixels
        angle = cv2.GaussianBlur(rng.uniform(-1, 1, (size, size)).astype(np.float32), (0, 0), 5.0)
        width = rng.uniform(0.05, 0.3, (size, size)).astype(np.float32)
        maps = GraspMaps(q, np.cos(2 * angle), np.sin(2 * angle), width, 150.0)
        mask = np.zeros((size, size), np.uint8)
        cv2.ellipse(mask, (int(c0) + 3, int(r0) + 3), (int(rng.integers(5, 40)), int(rng.integers(5, 30))),
                    float(rng.uniform(0, 180)), 0, 360, 1, -1)
        mask = mask > 0
        whole = detect_grasps(maps, 5, 0.3, 10, height_px=1.0, mask=mask, quality_sigma=2.0, angle_sigma=2.0)
        found = peaks.find(maps, mask)
        assert len(found) == len(whole) > 0  # the same peaks, up to rounding in the sub-pixel centres
        np.testing.assert_allclose([r.as_array() for r in found], [r.as_array() for r in whole], rtol=0, atol=1e-9)
        assert [r.quality for r in found] == [r.quality for r in whole]
    assert peaks.find(GraspMaps(np.full((size, size), 0.1, np.float32), q, q, q, 150.0), mask) == []  # < threshold
    assert peaks.find(maps, np.zeros((size, size), bool)) == []


def test_detect_instances_with_the_callers_boxes_gives_the_same_grasps():
    from graspseg_ros.instances import instance_boxes

    depth, labels = scene([(60, 60, 30, 50, BOX_TOP_Z), (200, 100, 40, 40, 0.58)])
    det = detector()
    patch_network(det, lambda i: hand_made_maps(det.crop_size, [(112.0, 112.0, 0.9, 0.3, 30.0)]))
    boxes = instance_boxes(labels)
    order = det.choose_instances(labels, depth, boxes=boxes)
    assert order == det.choose_instances(labels, depth)
    def flat(per_instance):
        return {i: [(g.rectangle, g.quality, g.grasp.as_array().tolist(), g.width_m) for g in gs]
                for i, gs in per_instance.items()}
    with_boxes = flat(det.detect_instances(depth, labels, INTR, order, boxes=boxes))
    assert with_boxes == flat(det.detect_instances(depth, labels, INTR, order)) and any(with_boxes.values())


def test_refine_width_cuts_a_grasp_wider_than_its_mask_to_the_chord_and_the_matching_then_takes_it():
    from graspseg_ros import registry
    from graspseg_ros.matching.assignment import match_by_mask

    depth, labels = scene([(120, 100, 40, 40, BOX_TOP_Z), (200, 100, 30, 60, BOX_TOP_Z)])
    results = {}
    for refine in (False, True):
        det = detector(refine_width=refine)
        windows = {i: det.masked_instance_depth(depth, labels, i, INTR)[1] for i in (1, 2)}
        # instance 1: 70 px across a 40 px box (too wide); instance 2: 20 px across a 30 px box (narrower: kept)
        peaks = {0: [crop_coords(windows[1], 139.5, 119.5) + (0.9, 0.0, 70.0)],
                 1: [crop_coords(windows[2], 214.5, 129.5) + (0.9, 0.0, 20.0)]}
        patch_network(det, lambda i: hand_made_maps(224, peaks[i]))
        results[refine] = det.detect_instances(depth, labels, INTR, [1, 2])
    (raw1,), (raw2,) = results[False][1], results[False][2]
    (cut1,), (kept2,) = results[True][1], results[True][2]
    assert raw1.rectangle.width == pytest.approx(70.0, abs=1.0)
    assert cut1.rectangle.width == pytest.approx(40.0, abs=1.5)  # the box's chord through the centre
    tcp = float(cut1.grasp.position[2])
    assert cut1.width_m == pytest.approx(cut1.rectangle.width * tcp / INTR.fx, rel=1e-6)
    assert cut1.rectangle.center == pytest.approx(raw1.rectangle.center) and cut1.quality == raw1.quality
    np.testing.assert_allclose(cut1.grasp.position, raw1.grasp.position)
    assert kept2.rectangle.width == raw2.rectangle.width == pytest.approx(20.0, abs=1.0)
    # the mask rule puts the raw grasp's contacts 15 px off the box; the cut one's on its edges
    assert match_by_mask([raw1, cut1, kept2], labels) == [-1, 1, 2]
    # a net-only setting: mask_geometry (widths from the mask already) has none, the stage's value does not reach it
    geometry = registry.choice("grasp_detection", {"grasp_detection.method": "mask_geometry",
                                                   "grasp_detection.refine_width": True})
    assert not geometry.build().refine_width
