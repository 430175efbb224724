"""Tests of graspseg_ros.grasping.grasp_maps: GG-CNN map encoding, peak detection, stored grasp labels."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from graspseg_ros.grasping.grasp_maps import (GraspLabels, GraspMaps, detect_grasps, encode_grasp_maps, find_peaks,
                                              grasp_view_from_npz, rectangle_mask, smooth_maps, view_grasp_maps)
from graspseg_ros.grasping.rectangles import GraspRectangle, angle_difference
from graspseg_ros.segmentation.data import write_npz_atomic

SHAPE = (240, 320)


def test_quality_covers_the_centre_third_with_the_rectangles_angle_and_width() -> None:
    r = GraspRectangle(100.0, 80.0, math.radians(30), 60.0, 24.0)
    maps = encode_grasp_maps([r], SHAPE, max_width_px=150.0)
    assert maps.quality.dtype == np.float32 and maps.quality.shape == SHAPE
    axis = r.axis()
    across = np.array([-axis[1], axis[0]])
    inside = [r.center + t * axis + s * across for t, s in ((0, 0), (9, 0), (-9, 0), (0, 11), (8, -10))]
    outside = [r.center + t * axis for t in (11, -11, 25)] + [r.center + 13 * across]
    for u, v in inside:
        iu, iv = int(round(u)), int(round(v))
        assert maps.quality[iv, iu] == 1.0
        assert maps.cos2[iv, iu] == pytest.approx(math.cos(math.radians(60)))
        assert maps.sin2[iv, iu] == pytest.approx(math.sin(math.radians(60)))
        assert maps.width[iv, iu] == pytest.approx(60.0 / 150.0)
    for u, v in outside:
        assert maps.quality[int(round(v)), int(round(u))] == 0.0
    # the drawn area is a third of the rectangle's: 20 x 24 px
    assert np.count_nonzero(maps.quality) == pytest.approx(20 * 24, rel=0.1)
    assert np.all(maps.width[maps.quality == 0] == 0) and np.all(maps.cos2[maps.quality == 0] == 0)
    np.testing.assert_allclose(maps.angle()[80, 100], math.radians(30), atol=1e-6)
    assert maps.stack().shape == (4, *SHAPE)


def test_small_and_off_image_rectangles() -> None:
    tiny = GraspRectangle(10.2, 20.4, 0.3, 0.5, 0.5)
    m = rectangle_mask(tiny, SHAPE)
    assert np.count_nonzero(m) == 1 and m[20, 10]
    assert not rectangle_mask(GraspRectangle(-50.0, -50.0, 0.0, 20.0, 10.0), SHAPE).any()
    edge = encode_grasp_maps([GraspRectangle(0.0, 0.0, 0.0, 60.0, 20.0)], SHAPE)
    assert edge.quality[0, 0] == 1.0 and edge.quality[:, 15:].max() == 0.0
    assert encode_grasp_maps([GraspRectangle(5, 5, 0, 600, 20)], SHAPE, max_width_px=150).width.max() == 1.0
    with pytest.raises(ValueError, match="max_width_px"):
        encode_grasp_maps([], SHAPE, max_width_px=0.0)
    with pytest.raises(ValueError, match="shape"):
        encode_grasp_maps([], (0, 5))


def test_maps_round_trip_to_rectangles() -> None:
    rng = np.random.default_rng(7)
    truths = []
    for row in range(3):
        for col in range(4):
            truths.append(GraspRectangle(40.0 + 80.0 * col + rng.uniform(-5, 5), 40.0 + 80.0 * row + rng.uniform(-5, 5),
                                         rng.uniform(-math.pi / 2, math.pi / 2), rng.uniform(30.0, 70.0),
                                         rng.uniform(12.0, 30.0)))
    maps = encode_grasp_maps(truths, SHAPE, max_width_px=150.0)
    found = detect_grasps(maps, num_grasps=20, threshold=0.2, min_distance=20)
    assert len(found) == len(truths)
    for t in truths:
        d = [math.hypot(f.u - t.u, f.v - t.v) for f in found]
        f = found[int(np.argmin(d))]
        assert min(d) <= 2.0
        assert math.degrees(angle_difference(f.angle, t.angle)) <= 5.0
        assert f.width == pytest.approx(t.width, rel=0.1)
        assert f.height == pytest.approx(f.width / 2.0) and 0.2 <= f.quality <= 1.0
        assert -math.pi / 2 <= f.angle < math.pi / 2
    assert [f.quality for f in found] == sorted((f.quality for f in found), reverse=True)
    fixed = detect_grasps(maps, num_grasps=3, height_px=15.0)
    assert len(fixed) == 3 and all(f.height == 15.0 for f in fixed)


def test_peaks_non_maximum_suppression_threshold_and_mask() -> None:
    q = np.zeros(SHAPE, np.float32)
    q[50, 50], q[50, 58], q[150, 200], q[100, 100] = 1.0, 0.9, 0.8, 0.1
    assert find_peaks(q, num_peaks=10, threshold=0.2, min_distance=10) == [(50, 50), (150, 200)]
    assert find_peaks(q, num_peaks=10, threshold=0.2, min_distance=5) == [(50, 50), (50, 58), (150, 200)]
    assert find_peaks(q, num_peaks=1, threshold=0.2, min_distance=5) == [(50, 50)]
    assert find_peaks(q, num_peaks=10, threshold=0.05, min_distance=5)[-1] == (100, 100)
    mask = np.zeros(SHAPE, bool)
    mask[140:160, 190:210] = True
    assert find_peaks(q, num_peaks=10, threshold=0.2, min_distance=10, mask=mask) == [(150, 200)]
    assert find_peaks(np.zeros(SHAPE, np.float32)) == [] and find_peaks(q, num_peaks=0) == []
    nan = q.copy()
    nan[0, 0] = np.nan
    assert find_peaks(nan, num_peaks=10, threshold=0.2, min_distance=10) == [(50, 50), (150, 200)]
    with pytest.raises(ValueError, match="mask shape"):
        find_peaks(q, mask=np.zeros((3, 3), bool))
    empty = GraspMaps(*(np.zeros(SHAPE, np.float32) for _ in range(4)))
    assert detect_grasps(empty) == []


def test_smoothed_width_ignores_the_empty_background() -> None:
    maps = encode_grasp_maps([GraspRectangle(100, 100, 0.0, 30.0, 8.0)], SHAPE, max_width_px=100.0)
    s = smooth_maps(maps)
    inside = maps.quality > 0
    np.testing.assert_allclose(s.width[inside], 0.3, atol=1e-5)  # not pulled towards the zeros around it
    assert s.quality.max() < 1.0 and s.quality[100, 100] == s.quality.max()


def _labels() -> GraspLabels:
    return GraspLabels(
        rectangles=np.array([[50, 60, 0.2, 40, 16], [150, 100, -0.7, 30, 12], [250, 200, 1.0, 20, 10]], np.float32),
        labels=np.array([1, 2, 1], np.int32), success=np.array([True, True, False]),
        poses=np.tile(np.array([0, 0, 0.5, 0, 0, 0, 1], np.float32), (3, 1)),
        widths_m=np.array([0.04, 0.03, 0.08], np.float32), outcomes=np.array([0, 0, 3], np.uint8),
        kinds=np.array([0, 1, 2], np.uint8), visible=np.array([True, False, True]),
        trial_ids=np.array([0, 1, 2], np.int32))


def test_grasp_labels_selection_and_storage(tmp_path: Path) -> None:
    labels = _labels()
    assert len(labels) == 3 and len(labels.for_object(1)) == 2
    assert [r.u for r in labels.successful_rectangles()] == [50.0, 150.0]
    assert [r.u for r in labels.successful_rectangles(label=1)] == [50.0]
    assert len(labels.subset(labels.kinds == 2)) == 1
    maps = view_grasp_maps(labels, SHAPE)  # only the visible successes: the first rectangle
    assert maps.quality[60, 50] == 1.0 and maps.quality[100, 150] == 0.0
    assert view_grasp_maps(labels, SHAPE, visible_only=False).quality[100, 150] == 1.0
    assert view_grasp_maps(labels, SHAPE, label=2).quality.max() == 0.0
    members = {f"{k}_0003": v for k, v in labels.to_arrays().items()}
    members["object_poses_0003"] = np.zeros((2, 7))
    write_npz_atomic(tmp_path / "x.npz", members)
    with np.load(tmp_path / "x.npz", allow_pickle=False) as npz:
        back = GraspLabels.from_npz(npz, 3)
    for name in ("rectangles", "labels", "success", "poses", "widths_m", "outcomes", "kinds", "visible", "trial_ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(labels, name))
    with pytest.raises(ValueError, match="disagree"):
        GraspLabels(**{**{k: getattr(labels, k) for k in ("rectangles", "labels", "success", "widths_m", "outcomes",
                                                           "kinds", "visible", "trial_ids")},
                       "poses": np.zeros((2, 7), np.float32)})
    with pytest.raises(KeyError):
        grasp_view_from_npz(members, 0)


def test_angle_classes_keep_every_direction_that_worked():
    from graspseg_ros.grasping.grasp_maps import angle_bin_of, encode_angle_classes

    across = GraspRectangle(30.0, 30.0, 0.0, 30.0, 10.0)
    along = GraspRectangle(30.0, 30.0, np.pi / 2 - 0.05, 30.0, 10.0)  # the same centre, turned by ~90 degrees
    classes = encode_angle_classes([across, along], (64, 64), bins=12)
    assert classes.shape == (12, 64, 64) and classes.dtype == np.float32
    k_across, k_along = int(angle_bin_of(across.angle, 12)), int(angle_bin_of(along.angle, 12))
    assert k_across != k_along
    assert classes[k_across, 30, 30] == 1.0 and classes[k_along, 30, 30] == 1.0  # both kept at the shared centre
    assert classes.sum(axis=0).max() == 2.0 and set(np.unique(classes)) == {0.0, 1.0}
    # the positive region of each class is the rectangle's centre third, as the quality map draws it
    quality = encode_grasp_maps([across], (64, 64)).quality
    assert np.array_equal(classes[k_across] > 0, quality > 0)
    with pytest.raises(ValueError, match="bins"):
        encode_angle_classes([across], (64, 64), bins=1)
