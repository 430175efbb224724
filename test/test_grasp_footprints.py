"""FootprintDepth: the nearest valid surface under rotated boxes, against a pixel-by-pixel reference; the batched
clearance helpers against their one-grasp forms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import (GripperClearance, blocking_depth, blocking_depths, fit_by_rotation,
                                             grippers_fit, mask_chord_px, mask_chords_px, prepare_depth,
                                             turned_grasps)
from graspseg_ros.grasping.footprints import FootprintDepth
from graspseg_ros.grasping.rectangles import GraspRectangle


def reference_nearest(depth: np.ndarray, centre, axis, half_along: float, half_across: float) -> float:
    """Every pixel centre tested on its own (the definition in `FootprintDepth.nearest`'s docstring)."""
    rows, cols = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    du, dv = cols - centre[0], rows - centre[1]
    inside = ((np.abs(du * axis[0] + dv * axis[1]) <= half_along)
              & (np.abs(-du * axis[1] + dv * axis[0]) <= half_across))
    values = depth[inside]
    values = values[np.isfinite(values) & (values > 0)]
    return float(values.min()) if values.size else math.inf


def random_depth(rng: np.random.Generator, shape=(60, 80)) -> np.ndarray:
    depth = rng.uniform(0.3, 0.8, shape).astype(np.float32)
    depth[rng.random(shape) < 0.15] = np.nan
    depth[rng.random(shape) < 0.05] = 0.0
    depth[rng.random(shape) < 0.02] = np.inf
    return depth


def test_nearest_matches_the_pixel_by_pixel_definition() -> None:
    rng = np.random.default_rng(7)
    depth = random_depth(rng)
    image = FootprintDepth(depth)
    n = 600
    centres = np.c_[rng.uniform(-15, 95, n), rng.uniform(-15, 75, n)]
    angles = rng.uniform(-math.pi, math.pi, n)
    angles[:100] = rng.choice([0.0, math.pi / 2, -math.pi / 2, math.pi], 100)  # axis-aligned boxes
    centres[:50] = np.round(centres[:50]) + rng.choice([0.0, 0.5], (50, 2))  # edges through pixel centres
    axes = np.c_[np.cos(angles), np.sin(angles)]
    half_along = rng.uniform(0, 25, n)
    half_across = rng.uniform(0, 12, n)
    half_along[:30] = np.round(half_along[:30])
    got = image.nearest(centres, axes, half_along, half_across)
    want = [reference_nearest(depth, centres[i], axes[i], half_along[i], half_across[i]) for i in range(n)]
    assert np.array_equal(got, np.array(want))
    assert np.isinf(got).any() and np.isfinite(got).any()  # boxes off the image / on invalid pixels, and the rest


def test_nearest_edge_cases() -> None:
    depth = np.full((10, 12), 0.5, np.float32)
    depth[4, 6] = 0.3
    image = FootprintDepth(depth)
    assert image.nearest(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0)).shape == (0,)
    one = image.nearest([[6.0, 4.0]], [[1.0, 0.0]], [0.0], [0.0])  # a zero-size box holds its centre pixel
    assert one.tolist() == [pytest.approx(0.3)]
    assert image.nearest([[6.5, 4.5]], [[1.0, 0.0]], [0.4], [0.4]).tolist() == [math.inf]  # no pixel centre inside
    assert image.nearest([[100.0, 4.0]], [[1.0, 0.0]], [3.0], [3.0]).tolist() == [math.inf]  # off the image
    assert np.isnan(depth).sum() == 0 and image.depth.dtype == np.float32
    with pytest.raises(ValueError):
        FootprintDepth(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="finite"):
        image.nearest([[math.nan, 4.0]], [[1.0, 0.0]], [3.0], [3.0])


INTR = CameraIntrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)


def cluttered_scene(rng: np.random.Generator) -> np.ndarray:
    depth = np.full((240, 320), 0.6, np.float32)
    for _ in range(25):
        u0, v0 = rng.integers(0, 300), rng.integers(0, 220)
        depth[v0:v0 + rng.integers(8, 40), u0:u0 + rng.integers(8, 40)] = 0.6 - rng.uniform(0.01, 0.1)
    depth[rng.random(depth.shape) < 0.02] = np.nan
    return depth


def test_batched_clearance_equals_one_grasp_at_a_time() -> None:
    rng = np.random.default_rng(3)
    depth = cluttered_scene(rng)
    prepared = prepare_depth(depth)
    assert prepare_depth(prepared) is prepared
    rects = [GraspRectangle(rng.uniform(0, 320), rng.uniform(0, 240), rng.uniform(-2, 2), rng.uniform(5, 40), 10.0)
             for _ in range(60)]
    tcps = rng.uniform(0.52, 0.62, 60)
    widths = rng.uniform(0.0, 0.06, 60)
    gripper = GripperClearance()
    values, parts = blocking_depths(prepared, INTR, rects, tcps, widths, gripper)
    # one at a time on the same preparation (its axial map, made for the deepest TCP, is reused)
    single = [blocking_depth(prepared, INTR, r, t, w, gripper) for r, t, w in zip(rects, tcps, widths)]
    assert [(float(v), p) for v, p in zip(values, parts)] == single
    assert {"finger", "palm", "outside"} <= set(parts)  # the scene exercises every outcome but ''
    assert grippers_fit(prepared, INTR, rects, tcps, widths).tolist() == [v <= 0 for v, _ in single]
    assert blocking_depths(prepared, INTR, [], [], [])[0].shape == (0,)


def test_chords_of_many_axes_and_of_a_cut_out_mask() -> None:
    rng = np.random.default_rng(5)
    mask = np.zeros((240, 320), bool)
    vv, uu = np.mgrid[0:240, 0:320]
    mask[((uu - 150.5) / 40) ** 2 + ((vv - 120) / 18) ** 2 <= 1] = True  # an ellipse 80 x 36 px
    mask[120, 165] = False  # a one-pixel gap is bridged (up to max_gap_px = 2 px between mask samples)
    angles = rng.uniform(-math.pi, math.pi, 12)
    axes = np.c_[np.cos(angles), np.sin(angles)]
    for u, v in ((150.5, 120.0), (149.5, 119.5), (171.0, 125.0)):  # half-pixel centres too
        many = mask_chords_px(mask, u, v, axes)
        assert many.tolist() == [mask_chord_px(mask, u, v, a) for a in axes]
    assert mask_chord_px(mask, 150.5, 120.0, np.array([1.0, 0.0])) == pytest.approx(80.0, abs=1.5)
    assert mask_chord_px(mask, 150.5, 120.0, np.array([0.0, 1.0])) == pytest.approx(36.0, abs=1.5)
    assert mask_chord_px(mask, 10.0, 10.0, np.array([1.0, 0.0])) == 0.0  # off the mask
    assert mask_chords_px(np.zeros((5, 5), bool), 2.0, 2.0, axes).tolist() == [0.0] * 12
    # turned_grasps on a cut-out starting at even pixels gives the turns on the whole image
    rect = GraspRectangle(149.5, 119.5, 0.3, 40.0, 10.0, quality=0.9)
    whole = turned_grasps(rect, 0.55, mask, 300.0, 0.07)
    cut = turned_grasps(rect, 0.55, mask[90:150, 100:200], 300.0, 0.07, mask_origin=(100, 90))
    assert whole == cut and len(whole) > 0
    assert all(r.quality < 0.9 for r, _ in whole)


def test_fit_by_rotation_takes_the_first_turn_that_fits() -> None:
    depth = np.full((240, 320), 0.6, np.float32)
    depth[110:130, 150:170] = 0.57  # a 2 x 2 cm square block
    depth[95:145, 141:149] = 0.56  # walls 1 cm taller than the block beside it along u: no closing across u
    depth[95:145, 170:178] = 0.56
    mask = np.zeros(depth.shape, bool)
    mask[110:130, 150:170] = True
    rect = GraspRectangle(159.5, 119.5, 0.0, 20.0, 10.0, quality=1.0)
    tcp = 0.585
    assert not grippers_fit(depth, INTR, [rect], [tcp], [0.02])[0]
    turned = fit_by_rotation(depth, INTR, rect, tcp, mask, 0.06)
    assert turned is not None
    options = turned_grasps(rect, tcp, mask, 300.0, 0.06)
    fits = grippers_fit(depth, INTR, [o[0] for o in options], [tcp] * len(options), [o[1] for o in options])
    assert turned == options[int(np.flatnonzero(fits)[0])]  # the first in ROTATION_OFFSETS_DEG order
    assert abs(abs(turned[0].angle) - math.pi / 2) < math.radians(46)
