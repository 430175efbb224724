"""Model-free mask_geometry grasp detection on ray-cast synthetic scenes: its maps, chords, border and top-band
rules."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from graspseg_ros.grasping.configs import MaskGeometryConfig, stage_alone
from graspseg_ros.grasping.geometric import chord_maps, closing_axis_angle
from graspseg_ros.grasping.methods import mask_geometry
from graspseg_ros.grasping.rectangles import angle_difference

from grasp_scenes import INTR, TABLE_Z, pixel_of, render  # the ray-cast scenes

pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def geometry(**changes):
    """The mask_geometry detector alone (no clearance check, no width margin) with the config ``changes``."""
    return mask_geometry(dataclasses.replace(stage_alone(MaskGeometryConfig()), **changes))


def test_rotated_box_is_grasped_across_its_narrow_side_at_its_centre():
    yaw = math.radians(30.0)
    depth, labels = render([("box", 0.02, 0.01, 0.12, 0.04, yaw, 0.03)])
    det = geometry(grasp_depth_offset_m=0.015, table_clearance_m=0.005)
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
    det = geometry()
    assert det.detect_instance(depth, labels, 1, INTR) == []


def test_width_margin_rules_out_objects_that_barely_fit():
    depth, labels = render([("box", 0.0, 0.0, 0.12, 0.07, 0.0, 0.03)])
    assert geometry().detect_instance(depth, labels, 1, INTR)
    assert geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR) == []
    with pytest.raises(ValueError, match="width_margin_m"):
        geometry(width_margin_m=0.08)  # the hand's whole opening


def test_a_side_wall_in_view_is_left_out_when_the_whole_mask_is_too_wide():
    # a 6 x 12 cm box 15 cm tall, 20 cm off the optical axis: its inner side wall adds about 60 px to the mask across
    # the box, which then looks 10 cm wide at the top's depth; the jaws only reach 2.4 cm below the top
    depth, labels = render([("box", 0.2, 0.0, 0.12, 0.06, math.pi / 2, 0.15)])
    mask = labels == 1
    cols = np.flatnonzero(mask[240])
    assert (cols[-1] - cols[0]) * 0.45 / INTR.fx > 0.09  # the mask across the box, at the top's depth
    assert geometry(top_band_m=0.0, rim_band_m=0.0).detect_instance(depth, labels, 1, INTR) == []
    found = geometry().detect_instance(depth, labels, 1, INTR)
    assert found
    g = found[0]
    assert math.degrees(angle_difference(g.rectangle.angle, 0.0)) < 5.0  # closing across the box (along x)
    assert 0.055 < g.grasp.width < 0.075 and g.grasp.position[0] == pytest.approx(0.2, abs=0.015)
    with pytest.raises(ValueError, match="top_band_m"):
        geometry(top_band_m=-0.01)


def stepped_disc(outer_m: float, step_m: float, outside_h: float, inside_h: float) -> tuple[np.ndarray, np.ndarray]:
    """(depth, labels) of a disc of radius ``outer_m`` centred under the camera looking straight down: ``outside_h``
    (m) tall beyond radius ``step_m``, ``inside_h`` within it."""
    v, u = np.mgrid[0:INTR.height, 0:INTR.width].astype(np.float64)
    radius = np.hypot(u - INTR.cx, v - INTR.cy) * TABLE_Z / INTR.fx
    height = np.where(radius <= outer_m, np.where(radius >= step_m, outside_h, inside_h), 0.0)
    return (TABLE_Z - height).astype(np.float32), (radius <= outer_m).astype(np.int32)


def test_a_plate_too_wide_to_grasp_whole_is_grasped_by_its_rim():
    # a 20 cm plate seen from straight above: its rim ring (8-10 cm from the centre) 2 cm tall, its floor 4 mm;
    # the whole plate lies within the 3 cm top band, the rim band is the ring
    depth, labels = stepped_disc(0.10, 0.08, 0.02, 0.004)
    assert geometry(rim_band_m=0.0).detect_instance(depth, labels, 1, INTR) == []
    found = geometry().detect_instance(depth, labels, 1, INTR)
    assert found
    g = found[0]
    r = math.hypot(g.rectangle.u - INTR.cx, g.rectangle.v - INTR.cy) * TABLE_Z / INTR.fx
    assert 0.08 <= r <= 0.10 and g.grasp.width < 0.03  # on the ring, across its wall
    radial = math.atan2(g.rectangle.v - INTR.cy, g.rectangle.u - INTR.cx)
    assert math.degrees(angle_difference(g.rectangle.angle, radial)) < 10.0
    # a solid 20 cm disc 2 cm tall with a 5 cm wide step 1.5 cm high on top: its rim band, the step, would fit, but it
    # encloses no lower inside
    solid, _ = stepped_disc(0.10, 0.025, 0.02, 0.035)
    assert geometry(top_band_m=0.0).detect_instance(solid, labels, 1, INTR) == []
    with pytest.raises(ValueError, match="rim_band_m"):
        geometry(rim_band_m=-0.01)


def test_an_upright_cup_grasped_whole_is_held_under_its_rim_not_its_bottom():
    # a 5.4 cm cup 8 cm tall seen from straight above: 4 mm walls, its inside's bottom 5 mm above the table
    depth, labels = stepped_disc(0.027, 0.023, 0.08, 0.005)
    rim_tcp = TABLE_Z - 0.08 + MaskGeometryConfig().grasp_depth_offset_m
    (g, *_) = geometry().detect_instance(depth, labels, 1, INTR)
    assert g.grasp.position[2] == pytest.approx(rim_tcp, abs=0.003)
    assert g.surface_depth_m == pytest.approx(TABLE_Z - 0.08, abs=0.002)
    (flat, *_) = geometry(hollow_depth_m=0.0).detect_instance(depth, labels, 1, INTR)
    assert flat.grasp.position[2] > rim_tcp + 0.05  # under the bottom: the palm would sit on the rim
    with pytest.raises(ValueError, match="hollow_depth_m"):
        geometry(hollow_depth_m=-0.01)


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
    det = geometry(top_k=3)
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
    det = geometry()
    with pytest.raises(ValueError, match="needs instances"):
        det.detect_scene(depth, INTR)
    for call in (lambda: det.run_network(torch.zeros(1, 1, 8, 8)), lambda: det.quality_map(depth[:224, :224]),
                 lambda: det.in_channels):
        with pytest.raises(ValueError, match="no network"):
            call()


def test_runs_next_to_a_stop_are_cut():
    from graspseg_ros.grasping.geometric import _row_runs

    samples = np.array([[0, 1, 1, 0, 1, 1, 1, 0],
                        [0, 1, 1, 0, 1, 1, 1, 0]], bool)
    stops = np.zeros_like(samples)
    stops[0, 7] = True  # just after the second run of the first row
    length, tent, cut = _row_runs(samples, stops)
    assert length[0].tolist() == [0, 2, 2, 0, 3, 3, 3, 0]
    assert cut[0].tolist() == [False, False, False, False, True, True, True, False]
    assert not cut[1].any()
    assert not _row_runs(samples)[2].any()  # no stops: nothing is cut


def test_closing_chords_that_end_at_the_image_border_are_cut():
    from graspseg_ros.grasping.geometric import mask_grasp_maps, touches_unseen

    mask = np.zeros((64, 64), bool)
    mask[50:60, 10:40] = True  # 10 rows high: the short side is vertical, ...
    unseen = np.zeros_like(mask)
    unseen[60:] = True  # ... and the image ends just below it
    depth = np.full(mask.shape, 0.5, np.float32)
    vertical = mask_grasp_maps(mask, depth, 0.001, 0.08, 90.0, angle=math.pi / 2)
    assert vertical.quality.max() > 0.5
    cut = mask_grasp_maps(mask, depth, 0.001, 0.08, 90.0, angle=math.pi / 2, unseen=unseen)
    assert cut.quality.max() == 0.0  # every vertical chord ends at the border: its length is a lower bound only
    along = mask_grasp_maps(mask, depth, 0.001, 0.08, 90.0, angle=0.0, unseen=unseen)
    assert along.quality.max() > 0.5 and np.allclose(along.cos2, 1.0)  # chords along the border are whole
    assert touches_unseen(mask, unseen) and not touches_unseen(mask, None)
    far = np.zeros_like(mask)
    far[:5] = True
    assert not touches_unseen(mask, far)


def test_unseen_pixels_of_a_crop_window():
    from graspseg_ros.grasping.crops import CropWindow, unseen_pixels

    assert unseen_pixels(CropWindow(10, 10, 224, 224), (480, 640), 224) is None
    out = unseen_pixels(CropWindow(-10, 300, 224, 224), (480, 640), 224)
    assert out[:, :10].all() and not out[:180, 10:].any() and out[180:].all()  # rows 480.. of the image
    half = unseen_pixels(CropWindow(-10, 0, 448, 224), (480, 640), 224)  # 2 image px per crop px
    assert half[:, :5].all() and not half[:, 5:].any()


def test_peak_quality_is_that_of_the_smoothed_map():
    from graspseg_ros.grasping.grasp_maps import GraspMaps, peak_quality

    q = np.zeros((40, 40), np.float32)
    q[20, 20] = 1.0  # one pixel: smoothing spreads it out
    spot = GraspMaps(q, q, q, q, 10.0)
    assert peak_quality(spot, 0.0) == 1.0 and peak_quality(spot, 2.0) < 0.1
    q2 = np.zeros((40, 40), np.float32)
    q2[5:35, 5:35] = 1.0
    mask = np.zeros((40, 40), bool)
    mask[0, 0] = True
    wide = GraspMaps(q2, q2, q2, q2, 10.0)
    assert peak_quality(wide, 2.0) > 0.99 and peak_quality(wide, 2.0, mask) < 0.01
    assert peak_quality(wide, 2.0, np.zeros((40, 40), bool)) == -math.inf


def test_an_object_cut_off_by_the_image_border_is_closed_along_the_border():
    # a 6 x 8 cm box on the image's lower border: about 2 cm of its 8 cm length shows, so the visible part's short
    # side runs across the border, but the box is 8 cm that way; across the 6 cm it shows whole
    depth, labels = render([("box", 0.0, 0.25, 0.08, 0.06, math.pi / 2, 0.03)])
    mask = labels == 1
    assert mask[-1].any() and 0.01 < (mask.any(axis=1).sum() * 0.57 / INTR.fy) < 0.035
    g = geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR)
    assert g and math.degrees(angle_difference(g[0].rectangle.angle, 0.0)) < 5.0
    assert g[0].grasp.width == pytest.approx(0.06, abs=0.006)
    # a box too wide along the border (12 cm) still gets the grasp across it, the visible extent a lower bound
    depth, labels = render([("box", 0.0, 0.25, 0.12, 0.05, 0.0, 0.03)])
    g = geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR)
    assert g and math.degrees(angle_difference(g[0].rectangle.angle, math.pi / 2)) < 5.0
    # a 14 x 5 cm box at 20 degrees, cut by the border: along the border only the chords near its ends would fit, so
    # the turn is not taken (every chord along the turned axis must fit); the cut chords close across the box
    yaw = math.radians(20.0)
    depth, labels = render([("box", 0.0, 0.25, 0.14, 0.05, yaw, 0.03)])
    g = geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR)
    assert g and math.degrees(angle_difference(g[0].rectangle.angle, yaw + math.pi / 2)) < 30.0
    # a 2.5 cm wide bar running into the border: its best chord, along the border, is whole, so nothing turns; but
    # where its middle lies is not seen, and a narrow object is not grasped away from it (cut_lengthwise_width_m)
    depth, labels = render([("box", 0.0, 0.25, 0.12, 0.025, math.pi / 2, 0.03)])
    assert geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR) == []
    g = geometry(width_margin_m=0.015, cut_lengthwise_width_m=0.0).detect_instance(depth, labels, 1, INTR)
    assert g and math.degrees(angle_difference(g[0].rectangle.angle, 0.0)) < 5.0
    assert g[0].grasp.width == pytest.approx(0.025, abs=0.005)
    # the same bar whole in the image keeps its grasp
    depth, labels = render([("box", 0.0, 0.1, 0.12, 0.025, math.pi / 2, 0.03)])
    assert geometry(width_margin_m=0.015).detect_instance(depth, labels, 1, INTR)


def test_peak_pixel_is_where_the_smoothed_quality_peaks():
    from graspseg_ros.grasping.grasp_maps import GraspMaps, peak_pixel

    q = np.zeros((40, 40), np.float32)
    q[10:20, 25:35] = 1.0
    q[30, 5] = 1.0  # a lone pixel: as high as the block before smoothing, far lower after
    maps = GraspMaps(q, q, q, q, 10.0)
    row, col, value = peak_pixel(maps, 2.0)
    assert 13 <= row <= 16 and 28 <= col <= 31 and value > 0.8
    only = np.zeros((40, 40), bool)
    only[30, 5] = True
    assert peak_pixel(maps, 2.0, only)[:2] == (30, 5)
    assert peak_pixel(maps, 2.0, np.zeros((40, 40), bool)) is None


def _square_grid_chords(mask: np.ndarray, angle: float, unseen: np.ndarray | None) -> dict[str, np.ndarray]:
    """The chord maps sampled on the whole square turned grid around the crop centre (where `_chord_values` samples
    only the mask's part of it), per mask pixel in raster order: along / cross run length, tent and the cut flag.
    Written out here as an independent reference: a run is a maximal stretch of samples on the mask along a grid
    row (along) or column (cross)."""
    h, w = mask.shape
    cu, cv_ = float((w - 1) // 2), float((h - 1) // 2)
    half = int(math.ceil(math.hypot(w, h))) + 2
    c, s = math.cos(angle), math.sin(angle)
    steps = np.arange(-half, half + 1, dtype=np.float32)
    a, b = steps[None, :], steps[:, None]
    map_u = (cu + a * c - b * s).astype(np.float32)
    map_v = (cv_ + a * s + b * c).astype(np.float32)

    def sample(image: np.ndarray) -> np.ndarray:
        import cv2
        return cv2.remap(image.astype(np.uint8), map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0) > 0

    grid = sample(mask)
    stops = sample(unseen) if unseen is not None else np.zeros_like(grid)

    def runs(g: np.ndarray, st: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        length, tent, cut = np.zeros(g.shape), np.zeros(g.shape), np.zeros(g.shape)
        for r in np.flatnonzero(g.any(axis=1)):
            edges = np.flatnonzero(np.diff(np.r_[0, g[r].astype(int), 0]))
            for c0, c1 in zip(edges[0::2], edges[1::2]):  # the run is columns c0 .. c1 - 1
                n = c1 - c0
                length[r, c0:c1] = n
                tent[r, c0:c1] = 1.0 - np.abs(np.arange(n) - (n - 1) / 2.0) / (n / 2.0)
                cut[r, c0:c1] = float((c0 > 0 and st[r, c0 - 1]) or (c1 < g.shape[1] and st[r, c1]))
        return length, tent, cut

    along = runs(grid, stops)
    cross = [x.T for x in runs(grid.T, stops.T)]
    vv, uu = np.nonzero(mask)
    du, dv = uu - cu, vv - cv_
    cols = np.rint(du * c + dv * s).astype(int) + half
    rows = np.rint(-du * s + dv * c).astype(int) + half
    out = {}
    for name, g in (("along", along[0]), ("along_tent", along[1]), ("cross", cross[0]), ("cross_tent", cross[1]),
                    ("cut", along[2])):
        values = g[rows, cols].copy()
        for i in np.flatnonzero(~grid[rows, cols]):  # nearest sample off the mask: the best of the 3 x 3 around it
            values[i] = g[rows[i] - 1:rows[i] + 2, cols[i] - 1:cols[i] + 2].max()
        out[name] = values
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chord_values_on_the_mask_grid_equal_those_of_the_whole_turned_grid(seed):
    """The turned grid cut to the mask's own samples (plus 2 on each side) gives every mask pixel the runs, tents and
    cuts of the square grid around the whole crop: off-centre blobs, several angles, with and without unseen
    pixels."""
    import cv2

    from graspseg_ros.grasping.geometric import _chord_values
    rng = np.random.default_rng(seed)
    mask = np.zeros((90, 110), np.uint8)
    for _ in range(4):  # a lumpy, off-centre blob, at places one sample wide
        centre = (int(rng.integers(12, 60)), int(rng.integers(15, 50)))
        axes = (int(rng.integers(3, 20)), int(rng.integers(1, 12)))
        cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    mask = mask.astype(bool)
    unseen = np.zeros(mask.shape, bool)
    unseen[:, :16] = True  # the crop's left columns lie outside the image
    for angle in np.r_[0.0, math.pi / 4, rng.uniform(-math.pi / 2, math.pi / 2, size=14)]:
        for stops in (None, unseen):
            (vv, uu), values = _chord_values(mask, float(angle), stops)
            np.testing.assert_array_equal(np.stack([vv, uu]), np.stack(np.nonzero(mask)))
            ref = _square_grid_chords(mask, float(angle), stops)
            for name, got in zip(("along", "along_tent", "cross", "cross_tent", "cut"), values):
                np.testing.assert_allclose(got, ref[name], rtol=0, atol=1e-6, err_msg=f"{name} at {angle:.3f} rad")
