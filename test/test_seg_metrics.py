"""UOIS overlap / boundary P/R/F on small hand-computed label maps."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.segmentation.metrics import (boundary_map, boundary_prf, default_tolerance, disk, evaluate,
                                               match_objects, mean_metrics, overlap_prf)


def square(shape: tuple[int, int], rows: slice, cols: slice, label: int = 1, out: np.ndarray | None = None):
    out = np.zeros(shape, dtype=np.int32) if out is None else out
    out[rows, cols] = label
    return out


def test_perfect_prediction_scores_one_and_ignores_label_values():
    gt = square((20, 20), slice(2, 8), slice(2, 8), 1)
    square((20, 20), slice(10, 18), slice(5, 15), 2, gt)
    pred = np.where(gt == 1, 7, np.where(gt == 2, 3, 0))  # same masks, other ids
    result = evaluate(pred, gt)
    for key in ("overlap_P", "overlap_R", "overlap_F", "boundary_P", "boundary_R", "boundary_F", "pct_075"):
        assert result[key] == pytest.approx(1.0), key
    assert result["num_gt"] == 2 and result["num_pred"] == 2 and result["num_detected"] == 2


def test_disjoint_objects_score_zero():
    gt = square((30, 30), slice(1, 6), slice(1, 6))
    pred = square((30, 30), slice(20, 28), slice(20, 28))
    result = evaluate(pred, gt)
    for key in ("overlap_P", "overlap_R", "overlap_F", "boundary_P", "boundary_R", "boundary_F", "pct_075"):
        assert result[key] == 0.0, key


def test_split_object_matches_one_half():
    # one 10x10 GT object predicted as two 10x5 halves: the Hungarian method keeps one half (50 px)
    gt = square((12, 12), slice(1, 11), slice(1, 11))
    pred = square((12, 12), slice(1, 11), slice(1, 6), 1)
    square((12, 12), slice(1, 11), slice(6, 11), 2, pred)
    result = overlap_prf(pred, gt)
    assert result == pytest.approx({"P": 0.5, "R": 0.5, "F": 0.5})
    # matched F_ij = 2 * 1 * 0.5 / 1.5 = 2/3 < 0.75 -> the object is not "detected"
    assert evaluate(pred, gt)["pct_075"] == 0.0


def test_merged_objects_and_oversized_prediction():
    # two 4x4 GT objects merged into one 32 px prediction: TP = 16, P = 16/32, R = 16/32
    gt = square((10, 10), slice(0, 4), slice(0, 4), 1)
    square((10, 10), slice(0, 4), slice(4, 8), 2, gt)
    pred = (gt > 0).astype(np.int32)
    assert overlap_prf(pred, gt) == pytest.approx({"P": 0.5, "R": 0.5, "F": 0.5})
    # a 4x4 object predicted with 4 extra pixels: P = 16/20, R = 1, F = 2 * 0.8 / 1.8
    gt1 = square((10, 10), slice(0, 4), slice(0, 4))
    pred1 = square((10, 10), slice(0, 5), slice(0, 4))
    assert overlap_prf(pred1, gt1) == pytest.approx({"P": 0.8, "R": 1.0, "F": 1.6 / 1.8})
    assert evaluate(pred1, gt1)["pct_075"] == 1.0  # F = 0.889 >= 0.75


def test_hungarian_matching_is_one_to_one_on_f():
    gt = square((10, 20), slice(0, 10), slice(0, 10), 1)
    square((10, 20), slice(0, 10), slice(10, 20), 2, gt)
    pred = square((10, 20), slice(0, 10), slice(0, 12), 5)  # covers object 1 and a sliver of object 2
    m = match_objects(pred, gt)
    assert m.pairs == ((0, 0),)
    assert m.intersections.tolist() == [[100.0], [20.0]]
    # TP = 100 of 120 predicted and 200 GT pixels
    assert overlap_prf(pred, gt) == pytest.approx({"P": 100 / 120, "R": 0.5, "F": 2 * (5 / 6) * 0.5 / (5 / 6 + 0.5)})


def test_boundary_map_follows_seg2bmap_convention():
    mask = square((7, 7), slice(2, 5), slice(2, 5)) > 0
    expected = np.zeros((7, 7), dtype=bool)
    expected[1, 1:5] = expected[4, 1:5] = True  # top row outside, bottom row inside
    expected[1:5, 1] = expected[1:5, 4] = True  # left column outside, right column inside
    np.testing.assert_array_equal(boundary_map(mask), expected)
    # the image border is not a boundary: a mask filling the image has none
    assert not boundary_map(np.ones((5, 5), dtype=bool)).any()


def test_boundary_tolerance():
    # GT 3x3 square and the same square shifted one pixel right: boundary maps are shifted copies with 12 pixels
    # each; 6 coincide exactly, all lie within 1 px of the other boundary
    gt = square((9, 9), slice(2, 5), slice(2, 5))
    pred = square((9, 9), slice(2, 5), slice(3, 6))
    assert boundary_prf(pred, gt, tolerance_px=0) == pytest.approx({"P": 0.5, "R": 0.5, "F": 0.5})
    assert boundary_prf(pred, gt, tolerance_px=1) == pytest.approx({"P": 1.0, "R": 1.0, "F": 1.0})
    assert overlap_prf(pred, gt) == pytest.approx({"P": 2 / 3, "R": 2 / 3, "F": 2 / 3})


def test_default_tolerance_and_disk():
    assert default_tolerance((480, 640)) == 3  # ceil(0.003 * 800)
    assert default_tolerance((240, 320)) == 2
    assert disk(1).tolist() == [[0, 1, 0], [1, 1, 1], [0, 1, 0]]
    assert disk(0).tolist() == [[1]]


def test_edge_cases_follow_uois():
    empty = np.zeros((5, 5), dtype=np.int32)
    obj = square((5, 5), slice(1, 3), slice(1, 3))
    assert overlap_prf(empty, empty) == {"P": 1.0, "R": 1.0, "F": 1.0}
    assert overlap_prf(empty, obj) == {"P": 1.0, "R": 0.0, "F": 0.0}
    assert overlap_prf(obj, empty) == {"P": 0.0, "R": 1.0, "F": 0.0}
    assert boundary_prf(empty, obj) == {"P": 1.0, "R": 0.0, "F": 0.0}
    assert evaluate(empty, empty)["pct_075"] == 1.0


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="same"):
        overlap_prf(np.zeros((3, 3), int), np.zeros((3, 4), int))
    with pytest.raises(ValueError, match="integer"):
        overlap_prf(np.zeros((3, 3), float), np.zeros((3, 3), int))


def test_mean_metrics_averages_images():
    gt = square((12, 12), slice(1, 11), slice(1, 11))
    pred = square((12, 12), slice(1, 11), slice(1, 6))
    mean = mean_metrics([evaluate(gt, gt), evaluate(pred, gt)])
    assert mean["num_images"] == 2
    assert mean["overlap_P"] == pytest.approx(1.0)  # both predictions lie inside the GT
    assert mean["overlap_R"] == pytest.approx(0.75)
    with pytest.raises(ValueError):
        mean_metrics([])
