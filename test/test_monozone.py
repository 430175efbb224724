"""MCIGP (graspseg_ros.mcigp) on small synthetic scenes: 640 x 480, fx = fy = 600, table 0.6 m away: the alignment
geometry, CPS, GCO, sampling, the target memory and the alignment loop over a fake camera."""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics, transform_points
from graspseg_ros.gripper import PANDA_HAND
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.grasping.rectangles import GraspRectangle, angle_difference, rectangle_to_grasp
from graspseg_ros.mcigp import alignment, cross_prompt, grasp_optimisation, sampling
from graspseg_ros.mcigp.aligner import AlignmentError, CameraIOError, MonozoneAligner
from graspseg_ros.mcigp.config import MonozoneConfig
from graspseg_ros.mcigp.methods import build_aligner
from graspseg_ros.mcigp.targets import TargetMemory
from graspseg_ros.paths import node_parameters
from graspseg_ros.perception.frame import Frame

W, H = 640, 480
INTR = CameraIntrinsics(W, H, 600.0, 600.0, (W - 1) / 2.0, (H - 1) / 2.0)
DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # optical frame looking straight down: x -> world x, y -> world -y, z -> -z
TABLE_DEPTH = 0.6


# ------------------------------------------------------------------------------------------------ tiny renderer
@dataclass(frozen=True)
class Box:
    """Axis-aligned box on the table: world centre x, y (m), size x, y (m), top height (m)."""

    x: float
    y: float
    sx: float
    sy: float
    top: float


@dataclass(frozen=True)
class Sphere:
    x: float
    y: float
    z: float
    r: float


def render_scene(camera_xyz, boxes=(), spheres=(), table_half=(0.3, 0.22)) -> tuple[np.ndarray, np.ndarray]:
    """Depth (optical Z, m) and labels (boxes 1.., then spheres) seen by a camera looking straight down from
    ``camera_xyz``; box tops (their sides are not drawn), spheres, a table top at z = 0 within +-table_half and a
    floor 0.7 m below the table elsewhere."""
    cx, cy, cz = camera_xyz
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rx, ry = (uu - INTR.cx) / INTR.fx, (vv - INTR.cy) / INTR.fy  # per unit optical Z

    def world_xy(z_height):
        depth = cz - z_height
        return cx + rx * depth, cy - ry * depth

    wx, wy = world_xy(0.0)
    on_table = (np.abs(wx) <= table_half[0]) & (np.abs(wy) <= table_half[1])
    depth = np.where(on_table, cz, cz + 0.7)
    labels = np.zeros((H, W), np.int32)
    for k, b in enumerate(boxes, start=1):
        bx, by = world_xy(b.top)
        inside = (np.abs(bx - b.x) <= b.sx / 2) & (np.abs(by - b.y) <= b.sy / 2) & (cz - b.top < depth)
        depth = np.where(inside, cz - b.top, depth)
        labels[inside] = k
    for k, s in enumerate(spheres, start=len(boxes) + 1):
        # ray: world point = camera + Z * (rx, -ry, -1); solve |p - s|^2 = r^2 for Z
        d = np.stack([rx, -ry, -np.ones_like(rx)], axis=-1)
        o = np.array([cx - s.x, cy - s.y, cz - s.z])
        a = (d ** 2).sum(-1)
        bq = 2.0 * (d @ o)
        c = o @ o - s.r ** 2
        disc = bq ** 2 - 4 * a * c
        hit = disc >= 0
        z = np.where(hit, (-bq - np.sqrt(np.where(hit, disc, 0.0))) / (2 * a), np.inf)
        labels[z < depth] = k
        depth = np.minimum(depth, z)
    return depth.astype(np.float32), labels


def render(camera_xyz, boxes=(), spheres=(), table_half=(0.3, 0.22)) -> np.ndarray:
    return render_scene(camera_xyz, boxes, spheres, table_half)[0]


def rect_mask(u, v, angle, length, width) -> np.ndarray:
    """Filled rotated rectangle (length along ``angle``) as a bool [H, W] mask (sub-pixel corners)."""
    corners = GraspRectangle(u, v, angle, length, width).corners()
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [np.rint(corners * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


# ------------------------------------------------------------------------------------------------ MVA
def test_monozone_window_is_centred_and_clipped():
    assert alignment.monozone_window(640, 480) == (208, 128, 432, 352)
    x0, y0, x1, y1 = alignment.monozone_window(640, 480)
    assert ((x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2) == (INTR.cx, INTR.cy)
    assert alignment.monozone_window(200, 100) == (0, 0, 200, 100)
    with pytest.raises(ValueError):
        alignment.monozone_window(0, 480)


def test_d_mva_brings_the_highest_point_to_the_centre():
    boxes = (Box(0.12, 0.05, 0.08, 0.06, 0.06), Box(-0.05, 0.10, 0.05, 0.05, 0.08))
    sphere = (Sphere(-0.17, -0.11, 0.06, 0.04),)  # top at 0.10 m, the highest point of the scene
    cam = np.array([0.0, 0.0, TABLE_DEPTH])
    quat = DOWN.copy()
    window = alignment.monozone_window(W, H)
    first = None
    for move in range(3):
        depth = render(cam, boxes, sphere)
        found = alignment.min_depth_pixel(depth, window=None if move == 0 else window)
        assert found is not None
        u, v, z = found
        first = first or (u, v)
        t = alignment.alignment_translation(u, v, z, INTR)
        assert t[2] == 0.0
        new_cam, quat = alignment.aligned_camera_pose(cam, quat, t)
        assert new_cam[2] == pytest.approx(cam[2], abs=1e-12)  # parallel to the image plane = horizontal here
        np.testing.assert_allclose(quat, DOWN)
        cam = new_cam
    assert math.hypot(first[0] - INTR.cx, first[1] - INTR.cy) > 100  # it started far off-centre
    u, v, z = alignment.min_depth_pixel(render(cam, boxes, sphere), window=window)
    assert math.hypot(u - INTR.cx, v - INTR.cy) <= 2.0
    assert z == pytest.approx(TABLE_DEPTH - 0.10, abs=1e-3)
    np.testing.assert_allclose(cam[:2], [-0.17, -0.11], atol=2e-3)


def test_alignment_translation_and_clamped_pose():
    t = alignment.alignment_translation(INTR.cx + 60.0, INTR.cy - 30.0, 0.5, INTR)
    np.testing.assert_allclose(t, [0.05, -0.025, 0.0])
    pos, _ = alignment.aligned_camera_pose([0.0, 0.0, 0.6], DOWN, t)
    np.testing.assert_allclose(pos, [0.05, 0.025, 0.6])  # camera y points along world -y
    pos, _ = alignment.aligned_camera_pose([0.0, 0.0, 0.6], DOWN, [1.0, -1.0, 0.0], xy_lower=[-0.1, -0.1],
                                    xy_upper=[0.1, 0.1])
    np.testing.assert_allclose(pos, [0.1, 0.1, 0.6])
    with pytest.raises(ValueError):
        alignment.alignment_translation(10, 10, 0.0, INTR)


def test_min_depth_pixel_ignores_single_noisy_pixels_and_respects_mask_and_window():
    depth = np.full((H, W), TABLE_DEPTH, np.float32)
    depth[100:110, 500:510] = 0.5
    depth[300, 100] = 0.2  # one noisy pixel
    depth[50:60, 50:60] = np.nan
    u, v, z = alignment.min_depth_pixel(depth)
    assert 500 <= u < 510 and 100 <= v < 110 and z == pytest.approx(0.5)
    assert alignment.min_depth_pixel(depth, smooth_px=0)[:2] == (100, 300)
    u, v, _ = alignment.min_depth_pixel(depth, window=alignment.monozone_window(W, H))
    assert 208 <= u < 432 and 128 <= v < 352
    assert alignment.min_depth_pixel(depth, mask=np.zeros((H, W), bool)) is None
    assert alignment.min_depth_pixel(np.full((H, W), np.nan)) is None


def test_q_mva_target_is_the_argmax_inside_the_window():
    q = np.zeros((H, W))
    q[10, 10] = 5.0  # outside the monozone
    q[200, 300] = 1.0
    q[201, 301] = np.nan
    assert alignment.q_mva_target(q, alignment.monozone_window(W, H)) == (300, 200)
    with pytest.raises(ValueError):
        alignment.q_mva_target(np.full((H, W), np.nan), (0, 0, 10, 10))


def test_fill_depth_holes():
    depth = np.full((H, W), 0.6, np.float32)
    depth[:, 320:] = 0.5
    depth[200:210, 300:340] = np.nan
    depth[0, 0] = 0.0
    filled = alignment.fill_depth_holes(depth)
    assert np.all(np.isfinite(filled)) and np.all(filled > 0)
    assert filled[205, 305] == pytest.approx(0.6) and filled[205, 335] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        alignment.fill_depth_holes(np.full((4, 4), np.nan))


def test_workspace_mask_keeps_objects_drops_table_and_off_table():
    obj = Box(0.05, 0.02, 0.06, 0.06, 0.05)
    shelf = Box(0.28, 0.0, 0.04, 0.1, 0.1)  # elevated but beyond the table bounds below
    cam = [0.0, 0.0, TABLE_DEPTH]
    depth = render(cam, (obj, shelf), table_half=(0.35, 0.3))
    mask = alignment.workspace_mask(depth, INTR, cam, DOWN, (-0.25, -0.2), (0.25, 0.2))
    obj_px = depth == np.float32(TABLE_DEPTH - obj.top)
    shelf_px = depth == np.float32(TABLE_DEPTH - shelf.top)
    assert obj_px.sum() > 500 and shelf_px.sum() > 500
    assert mask[obj_px].all()
    assert not mask[shelf_px].any()
    assert not mask[depth == np.float32(TABLE_DEPTH)].any()
    assert mask.sum() == obj_px.sum()
    with pytest.raises(ValueError):
        alignment.workspace_mask(depth, INTR, cam, DOWN, (0.2, 0.2), (0.1, 0.3))


# ------------------------------------------------------------------------------------------------ CPS
def test_mask_edges_are_the_inner_boundary():
    m = np.zeros((20, 30), bool)
    m[5:15, 10:20] = True
    edges = cross_prompt.mask_edges(m)
    assert len(edges) == 36
    assert m[edges[:, 1], edges[:, 0]].all()


def test_farthest_pair_is_the_diagonal_and_perpendicular_pair_spans_the_short_side():
    angle, length, width = math.radians(30.0), 120.0, 40.0
    rect = GraspRectangle(320.0, 240.0, angle, length, width)
    mask = rect_mask(320.0, 240.0, angle, length, width)
    corners = rect.corners()
    p, q = cross_prompt.farthest_edge_pair(mask)
    dp = np.linalg.norm(corners - p, axis=1)
    dq = np.linalg.norm(corners - q, axis=1)
    i, j = int(np.argmin(dp)), int(np.argmin(dq))
    assert dp[i] <= 2.0 and dq[j] <= 2.0 and (i + 2) % 4 == j  # opposite corners
    ps, qs = cross_prompt.perpendicular_pair(mask, p, q)
    across = np.array([-math.sin(angle), math.cos(angle)])
    a_ps, a_qs = (ps - rect.center) @ across, (qs - rect.center) @ across
    assert a_ps * a_qs < 0  # one point on each long side
    assert abs(abs(a_ps) - width / 2) <= 2.0 and abs(abs(a_qs) - width / 2) <= 2.0
    span = float(np.linalg.norm(ps - qs))
    assert width - 2.0 <= span <= width / math.cos(math.atan2(width, length)) + 2.0
    with pytest.raises(ValueError):
        cross_prompt.farthest_edge_pair(np.zeros((10, 10), bool))


def test_instance_at_and_prompted_mask():
    labels = np.zeros((50, 50), np.int32)
    labels[10:20, 10:20] = 1
    labels[30:40, 30:40] = 2
    assert cross_prompt.instance_at(labels, 15, 15) == 1
    assert cross_prompt.instance_at(labels, 25, 15) == 1  # 6 px from instance 1
    assert cross_prompt.instance_at(labels, 25, 15, search_radius_px=3) == 0
    assert cross_prompt.instance_at(labels, 0, 49) == 0
    m = cross_prompt.prompted_mask(labels, np.array([[15, 15], [35, 35], [0, 49]]))
    assert np.array_equal(m, labels > 0)
    assert not cross_prompt.prompted_mask(labels, np.zeros((0, 2))).any()


def _split_scene():
    """Object top (depth 0.55) split into labels 1 | 2 with an unlabelled 3-px seam at the image centre; a taller
    neighbour (depth 0.50, label 3) touching its right side; table elsewhere."""
    depth = np.full((H, W), TABLE_DEPTH, np.float32)
    labels = np.zeros((H, W), np.int32)
    obj = np.zeros((H, W), bool)
    obj[200:280, 260:380] = True
    depth[obj] = 0.55
    labels[200:280, 260:319] = 1
    labels[200:280, 322:380] = 2
    depth[190:290, 380:430] = 0.50
    labels[190:290, 380:430] = 3
    return depth, labels, obj


def test_cps_falls_back_to_region_growing_and_the_prompts_join_a_split_instance():
    depth, labels, obj = _split_scene()
    res = cross_prompt.cross_prompted_mask(labels, depth, 320, 240)
    assert res.instance_id == 0
    assert np.array_equal(res.first, obj)  # grown over the object's depth from the centre disc
    assert res.points.shape == (4, 2)
    assert obj[res.points[:, 1], res.points[:, 0]].all()
    assert {1, 2} <= set(res.prompt_ids) and 3 not in res.prompt_ids
    assert np.array_equal(res.second, (labels == 1) | (labels == 2))
    assert np.array_equal(res.refined, obj)


def test_cps_recovers_a_split_instance_from_one_part():
    depth, labels, obj = _split_scene()
    res = cross_prompt.cross_prompted_mask(labels, depth, 280, 240)
    assert res.instance_id == 1
    assert np.array_equal(res.first, labels == 1)
    assert np.array_equal(res.grown, obj)  # depth-thresholded dilation crosses the seam, not the taller neighbour
    assert np.array_equal(res.refined, obj)
    assert not res.refined[labels == 3].any()


def test_depth_region_grow_stops_at_depth_steps():
    depth, _, obj = _split_scene()
    seed = np.zeros((H, W), bool)
    seed[240, 300] = True
    assert np.array_equal(cross_prompt.depth_region_grow(depth, seed), obj)
    limited = cross_prompt.depth_region_grow(depth, seed, max_iterations=5)
    assert limited.sum() == 11 * 11
    with pytest.raises(ValueError):
        cross_prompt.depth_region_grow(depth, seed[:10])


# ------------------------------------------------------------------------------------------------ GCO
@pytest.mark.parametrize("mask_angle_deg, skew_deg", [(0.0, 30.0), (25.0, -30.0)])
def test_gco_turns_a_skewed_candidate_perpendicular(mask_angle_deg, skew_deg):
    mask_angle = math.radians(mask_angle_deg)
    mask = rect_mask(320.0, 240.0, mask_angle, 160.0, 60.0)
    across = mask_angle + math.pi / 2  # closing across the 60 px side
    skewed = GraspRectangle(322.0, 238.0, across + math.radians(skew_deg), 100.0, 20.0, quality=0.7)
    assert grasp_optimisation.gco_cost(skewed, mask) > math.radians(40)
    assert grasp_optimisation.gco_cost(GraspRectangle(322.0, 238.0, across, 100.0, 20.0), mask) < math.radians(4)
    best = grasp_optimisation.optimise_angle(skewed, mask)
    assert math.degrees(angle_difference(best.angle, across)) <= 4.0
    assert (best.u, best.v, best.width, best.height, best.quality) == (322.0, 238.0, 100.0, 20.0, 0.7)
    left, right = grasp_optimisation.jaw_edge_angles(best, mask)
    assert abs(left - math.pi / 2) < math.radians(4) and abs(right - math.pi / 2) < math.radians(4)


def test_jaw_edge_angles_undefined_off_the_mask():
    mask = rect_mask(320.0, 240.0, 0.0, 160.0, 60.0)
    assert grasp_optimisation.jaw_edge_angles(GraspRectangle(100.0, 100.0, 0.0, 50.0, 20.0), mask) is None
    assert grasp_optimisation.gco_cost(GraspRectangle(100.0, 100.0, 0.0, 50.0, 20.0), mask) == math.inf


def _pca_rectangle(mask: np.ndarray) -> GraspRectangle:
    """A stand-in detector: the rectangle of a filled rectangular mask from its principal axes."""
    vs, us = np.nonzero(mask)
    pts = np.stack([us, vs], axis=1).astype(float)
    centre = pts.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((pts - centre).T))
    axis = vecs[:, 1]
    normal = np.array([-axis[1], axis[0]])
    along, across = (pts - centre) @ axis, (pts - centre) @ normal
    mid_a, mid_c = (along.max() + along.min()) / 2, (across.max() + across.min()) / 2
    c = centre + axis * mid_a + normal * mid_c
    return GraspRectangle(float(c[0]), float(c[1]), math.atan2(axis[1], axis[0]),
                          float(np.ptp(along) + 1), float(np.ptp(across) + 1))


@pytest.mark.parametrize("turn_deg", [30.0, -60.0, 150.0])
def test_eq9_round_trip_through_a_rotated_image(turn_deg):
    truth = GraspRectangle(250.0, 200.0, math.radians(20.0), 80.0, 30.0)
    mask = rect_mask(truth.u, truth.v, truth.angle, truth.width, truth.height)
    centre = (INTR.cx, INTR.cy)
    turn = math.radians(turn_deg)
    rotated = grasp_optimisation.rotate_about(mask, turn, centre)
    assert rotated.dtype == bool and abs(int(rotated.sum()) - int(mask.sum())) < 0.03 * mask.sum()
    found = _pca_rectangle(rotated)
    expected = grasp_optimisation.rotate_rectangle(truth, turn, centre)
    assert np.hypot(found.u - expected.u, found.v - expected.v) <= 1.0
    back = grasp_optimisation.unrotate_rectangle(found, turn, centre)
    assert np.hypot(back.u - truth.u, back.v - truth.v) <= 1.0
    assert math.degrees(angle_difference(back.angle, truth.angle)) <= 1.0
    assert abs(back.width - found.width) < 1e-9 and abs(back.height - found.height) < 1e-9
    direct = _pca_rectangle(mask)  # the same detector on the original image
    assert abs(back.width - direct.width) <= 1.0 and abs(back.height - direct.height) <= 1.0
    assert -math.pi / 2 <= back.angle < math.pi / 2


def test_rotate_about_keeps_labels_and_invalid_depth():
    labels = np.zeros((H, W), np.int32)
    labels[200:260, 300:340] = 7
    out = grasp_optimisation.rotate_about(labels, math.radians(90.0), (320.0, 230.0))
    assert out.dtype == np.int32 and set(np.unique(out)) == {0, 7}
    # p -> R(90) (p - c) + c turns the box u 300..339, v 200..259 into u 291..350, v 210..249
    assert out[240, 295] == 7 and out[240, 348] == 7 and out[205, 320] == 0 and out[252, 320] == 0
    assert out.sum() == labels.sum()
    depth = np.full((H, W), 0.6, np.float32)
    depth[100:140, 100:140] = np.nan
    depth[0:10, :] = 0.0
    rot = grasp_optimisation.rotate_about(depth, math.radians(10.0), (INTR.cx, INTR.cy))
    assert rot.dtype == np.float32
    hole = grasp_optimisation.rotate_rectangle(GraspRectangle(119.5, 119.5, 0.0, 1.0, 1.0), math.radians(10.0),
                                               (INTR.cx, INTR.cy))
    assert np.isnan(rot[int(round(hole.v)), int(round(hole.u))])
    finite = rot[np.isfinite(rot)]
    assert np.allclose(finite, 0.6) and not np.any(finite <= 0)


# ------------------------------------------------------------------------------------------------ sampling
def _neighbour_scene(with_neighbour: bool) -> np.ndarray:
    depth = np.full((H, W), TABLE_DEPTH, np.float32)
    depth[220:260, 290:350] = 0.55  # target object, 60 px along u
    if with_neighbour:
        depth[200:280, 352:400] = 0.48  # taller neighbour just right of it
    return depth


def test_jaw_side_depth_filter_rejects_a_jaw_on_a_taller_neighbour():
    grasp = GraspRectangle(320.0, 240.0, 0.0, 80.0, 20.0)  # jaw lines at u = 280 and 360
    assert not sampling.jaw_side_depth_ok(_neighbour_scene(True), grasp)
    assert sampling.jaw_side_depth_ok(_neighbour_scene(False), grasp)
    # the table under the jaws only fails the two-sided test; a grasp fitted inside the object passes it
    assert not sampling.jaw_side_depth_ok(_neighbour_scene(False), grasp, two_sided=True)
    fitted = GraspRectangle(320.0, 240.0, 0.0, 50.0, 20.0)
    assert sampling.jaw_side_depth_ok(_neighbour_scene(False), fitted, two_sided=True)
    assert not sampling.jaw_side_depth_ok(np.full((H, W), np.nan, np.float32), grasp)


def test_shallowest_picks_the_taller_object():
    depth = np.full((H, W), TABLE_DEPTH, np.float32)
    depth[100:160, 100:160] = 0.55
    depth[300:360, 400:460] = 0.48
    depth[330, 430] = np.nan
    rects = [GraspRectangle(130, 130, 0, 40, 10), GraspRectangle(50, 400, 0, 40, 10),
             GraspRectangle(430, 330, 0, 40, 10)]
    assert sampling.shallowest(rects, depth) == 2
    assert sampling.shallowest([], depth) == -1
    assert sampling.centre_depth(depth, 430, 330) == pytest.approx(0.48)


def test_refine_width_shrinks_and_recentres():
    mask = np.zeros((H, W), bool)
    mask[220:260, 300:340] = True  # 40 px along u, centre u = 319.5
    grasp = GraspRectangle(305.0, 240.0, 0.0, 120.0, 20.0, quality=0.9)
    out = sampling.refine_width(grasp, mask, margin_px=5.0)
    assert out.width == pytest.approx(50.0, abs=1.0)
    assert out.u == pytest.approx(319.5, abs=0.5) and out.v == pytest.approx(240.0)
    assert (out.angle, out.height, out.quality) == (0.0, 20.0, 0.9)
    tilted = GraspRectangle(320.0, 230.0, math.pi / 2, 100.0, 10.0)  # closing along v: 40 px of mask
    out = sampling.refine_width(tilted, mask, margin_px=0.0)
    assert out.width == pytest.approx(40.0, abs=1.0) and out.v == pytest.approx(239.5, abs=0.5)
    assert out.u == pytest.approx(320.0, abs=1e-6)
    miss = GraspRectangle(100.0, 100.0, 0.0, 30.0, 10.0)
    assert sampling.refine_width(miss, mask, 5.0) == miss


def test_target_memory_retries_a_failed_target_once_and_gives_up_an_unreachable_one_at_once() -> None:
    memory = TargetMemory(radius_m=0.03, max_retries=1)
    a, a_moved, b = (0.5, 0.0, 0.02, 0.04), (0.51, 0.01, 0.02, 0.04), (0.7, 0.2, 0.03, 0.04)
    assert memory.hand_out(a) == 0 and memory.avoided() == []
    assert memory.hand_out(a_moved) == 1  # the same place: handed out again, its grasp failed
    assert not memory.given_up(1)
    assert [tuple(p) for p in memory.avoided()] == [a]  # retried once: now avoided
    assert memory.given_up(2)
    assert memory.hand_out(b) == 0
    assert memory.avoid_last()  # the arm found no way to b
    assert len(memory.avoided()) == 2
    assert memory.reset() == 2 and memory.avoided() == [] and not memory.avoid_last()


# ------------------------------------------------------------------------------------------------ the loop
TABLE = dict(table_lower_xy_m=(-0.3, -0.22), table_upper_xy_m=(0.3, 0.22))


class FakeCamera:
    """`CameraIO` over `render_scene`: a move ends ``reach`` of the way to its target (an arm that stops short)."""

    def __init__(self, boxes=(), spheres=(), position=(0.0, 0.0, TABLE_DEPTH), reach=1.0):
        self.boxes, self.spheres, self.reach = boxes, spheres, reach
        self.position = np.array(position, float)
        self.home = self.position.copy()
        self.targets: list[np.ndarray] = []
        self.captures: list[bool] = []

    def capture(self, with_labels):
        depth, labels = render_scene(self.position, self.boxes, self.spheres)
        self.captures.append(with_labels)
        frame = Frame(depth, INTR, stamp=float(len(self.captures)), camera_pose=(self.position.copy(), DOWN.copy()))
        return frame, (labels if with_labels else None)

    def move_camera(self, position, quaternion):
        np.testing.assert_allclose(quaternion, DOWN)
        self.targets.append(np.array(position, float))
        self.position = self.position + self.reach * (np.asarray(position, float) - self.position)

    def go_home(self):
        self.position = self.home.copy()


class CentreDetector:
    """A stand-in grasp detector: one grasp at the mask's centroid, 2 cm below its surface; masks wider than
    ``max_width_m`` (along u, at the surface) get none."""

    clearance = None

    def __init__(self, max_width_m=0.09):
        self.max_width_m = max_width_m
        self.calls = 0

    def max_fitting_width_m(self):
        return self.max_width_m

    def detect_instances(self, depth, labels, intr, ids):
        self.calls += 1
        vs, us = np.nonzero(labels == 1)
        surface = float(np.nanmedian(depth[vs, us]))
        if (np.ptp(us) + 1) * surface / intr.fx > self.max_width_m and (np.ptp(vs) + 1) * surface / intr.fy > \
                self.max_width_m:
            return {}
        rect = GraspRectangle(float(us.mean()), float(vs.mean()), 0.0, 40.0, 20.0, quality=0.9)
        grasp = Grasp2D3D(rect, 0.9, rectangle_to_grasp(rect, surface + 0.02, intr), surface, 1)
        return {1: [grasp]}


def aligner_for(camera, mode="depth", detector=None, quality_net=None, **config):
    return MonozoneAligner(MonozoneConfig(**{**TABLE, **config}), camera, detector or CentreDetector(), mode,
                           quality_net)


def grasp_world_xy(outcome) -> np.ndarray:
    position, quaternion = outcome.frame.camera_pose
    return transform_points(outcome.grasp.position[None, :], position, quaternion)[0, :2]


TALL = Sphere(0.12, 0.08, 0.06, 0.04)  # top at 0.10 m, the highest point
LOW = Box(-0.10, -0.05, 0.05, 0.04, 0.05)


def test_the_global_move_brings_the_shallowest_point_to_the_image_centre():
    camera = FakeCamera((LOW,), (TALL,))
    outcome = aligner_for(camera, depth_moves=0).align_and_detect()
    assert len(camera.targets) == 1 and camera.captures == [False, False, True]
    np.testing.assert_allclose(camera.position[:2], [TALL.x, TALL.y], atol=3e-3)
    assert camera.position[2] == pytest.approx(TABLE_DEPTH)  # parallel to the image plane
    u, v, z = alignment.min_depth_pixel(outcome.frame.depth_m)
    assert math.hypot(u - INTR.cx, v - INTR.cy) <= 1.5 and z == pytest.approx(TABLE_DEPTH - TALL.z - TALL.r, abs=1e-3)
    assert outcome.grasp is not None and outcome.labels is not None
    np.testing.assert_allclose(grasp_world_xy(outcome), [TALL.x, TALL.y], atol=4e-3)
    assert outcome.message(0.5).startswith("grasp; global move 1: pixel")
    assert outcome.message(0.5).endswith("0.50 s; stamp 3.000000000")
    assert outcome.debug_image().shape == (240, 2 * 320, 3)  # the global view and the final one


@pytest.mark.parametrize("depth_moves", [1, 2])
def test_d_mva_makes_the_configured_moves_into_the_monozone(depth_moves):
    camera = FakeCamera((LOW,), (TALL,), reach=0.6)  # an arm that stops short: every move leaves something to align
    outcome = aligner_for(camera, depth_moves=depth_moves).align_and_detect()
    assert len(camera.targets) == 1 + depth_moves
    assert [w is None for w in (view.window for view in outcome.views)] == [True] + [False] * depth_moves
    assert all(view.window == alignment.monozone_window(W, H) for view in outcome.views[1:])
    steps = [line.split(" move ")[0] for line in outcome.log if " move " in line]
    assert steps == ["global"] + ["depth"] * depth_moves
    errors = [np.hypot(*(t[:2] - [TALL.x, TALL.y])) for t in camera.targets]
    assert errors[-1] < 3e-3  # each move aims at the same top again
    left = np.hypot(*(camera.position[:2] - [TALL.x, TALL.y]))
    assert left == pytest.approx(np.hypot(TALL.x, TALL.y) * 0.4 ** (1 + depth_moves), abs=3e-3)
    assert len(aligner_for(FakeCamera((LOW,), (TALL,), reach=0.6), max_moves=1).align_and_detect().moves) == 1


def test_fixed_makes_no_move_and_detects_on_the_shallowest_object():
    camera = FakeCamera((LOW,), (TALL,))
    outcome = aligner_for(camera, mode="fixed").align_and_detect()
    assert camera.targets == [] and camera.captures == [True] and outcome.views == []
    np.testing.assert_allclose(grasp_world_xy(outcome), [TALL.x, TALL.y], atol=4e-3)


class PeakNet:
    """A stand-in grasp net for Q-MVA: its quality map peaks at one crop pixel."""

    crop_size = 32

    def __init__(self, peak_rc):
        self.peak_rc = peak_rc

    def quality_map(self, crop):
        assert crop.shape == (32, 32)
        q = np.zeros((32, 32), np.float32)
        q[self.peak_rc] = 1.0
        return q


def test_q_mva_moves_to_the_best_quality_in_the_monozone():
    camera = FakeCamera((LOW,), (TALL,))
    outcome = aligner_for(camera, mode="quality", quality_net=PeakNet((16, 24))).align_and_detect()
    assert [line.split(" move ")[0] for line in outcome.log if " move " in line] == ["global", "quality"]
    (u, v, _), = [view.point for view in outcome.views[1:]]
    x0, y0, x1, y1 = alignment.monozone_window(W, H)
    assert (u, v) == (x0 + round(24.5 * (x1 - x0) / 32 - 0.5), y0 + round(16.5 * (y1 - y0) / 32 - 0.5))
    with pytest.raises(ValueError):
        aligner_for(camera, mode="quality")


def test_a_target_without_a_grasp_is_left_for_the_next_one():
    wide = Box(0.12, 0.08, 0.12, 0.12, 0.10)  # wider than the stand-in hand both ways
    camera = FakeCamera((LOW, wide))
    outcome = aligner_for(camera).align_and_detect()
    assert "target 1:" in outcome.message(0.0) and "target 2:" in outcome.message(0.0)
    np.testing.assert_allclose(grasp_world_xy(outcome), [LOW.x, LOW.y], atol=4e-3)
    lone = aligner_for(FakeCamera((wide,))).align_and_detect()  # nothing else: reported without a grasp
    assert lone.grasp is None and lone.result is not None and lone.result.mask.any()
    assert lone.message(0.0).startswith("no grasp;") and "nothing (else) on the table in view" in lone.log


def test_an_avoided_target_is_skipped_until_the_memory_is_reset():
    camera = FakeCamera((LOW,), (TALL,))
    aligner = aligner_for(camera)
    assert not aligner.avoid_last_target()
    np.testing.assert_allclose(grasp_world_xy(aligner.align_and_detect()), [TALL.x, TALL.y], atol=4e-3)
    assert aligner.avoid_last_target()  # e.g. the arm found no way to it
    camera.go_home()
    np.testing.assert_allclose(grasp_world_xy(aligner.align_and_detect()), [LOW.x, LOW.y], atol=4e-3)
    assert aligner.reset_memory() == 2
    camera.go_home()
    np.testing.assert_allclose(grasp_world_xy(aligner.align_and_detect()), [TALL.x, TALL.y], atol=4e-3)


@pytest.mark.parametrize("max_retries", [0, 1, 2])
def test_the_memory_gives_up_a_target_after_max_retries(max_retries):
    camera = FakeCamera((LOW,), (TALL,))
    aligner = aligner_for(camera, max_retries=max_retries)
    targets = []
    for _ in range(max_retries + 2):  # each grasp "fails": the same scene again
        camera.go_home()
        outcome = aligner.align_and_detect()
        targets.append("tall" if np.hypot(*(grasp_world_xy(outcome) - [TALL.x, TALL.y])) < 0.01 else "low")
    assert targets == ["tall"] * (max_retries + 1) + ["low"]
    avoided = aligner.memory.avoided()[0]  # (with max_retries 0 the low one is avoided too)
    np.testing.assert_allclose(avoided[:2], [TALL.x, TALL.y], atol=4e-3)


def test_an_empty_table_and_a_failing_camera():
    outcome = aligner_for(FakeCamera()).align_and_detect()
    assert outcome.result is None and outcome.grasp is None and outcome.labels is None
    assert outcome.log == ["nothing (else) on the table in view"]

    class Broken(FakeCamera):
        def move_camera(self, position, quaternion):
            raise CameraIOError("camera move timed out")

    with pytest.raises(AlignmentError, match=r"camera move timed out \(\)"):
        aligner_for(Broken((), (TALL,))).align_and_detect()


def test_the_registered_methods_build_the_aligner_from_the_node_parameters():
    values = {**node_parameters("monozone_view_alignment"), **{f"view_alignment.{k}": v for k, v in TABLE.items()}}
    assert build_aligner({**values, "view_alignment.method": "none"}, FakeCamera()) is None
    camera = FakeCamera((LOW,), (TALL,))
    aligner = build_aligner({**values, "view_alignment.method": "fixed", "view_alignment.max_retries": 3}, camera)
    assert aligner.mode == "fixed" and aligner.config.max_retries == 3 and aligner.quality_net is None
    outcome = aligner.align_and_detect()  # the grasp_detection stage's mask_geometry on the sphere
    assert camera.targets == [] and outcome.grasp is not None and outcome.grasp.width_m <= PANDA_HAND.max_opening_m
    assert np.hypot(*(grasp_world_xy(outcome) - [TALL.x, TALL.y])) < TALL.r  # on the sphere, not the box
    quality = build_aligner({**values, "view_alignment.method": "quality"}, camera)
    assert quality.quality_net.method == "net" and quality.isgd.detector.method == "mask_geometry"
