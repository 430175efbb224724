"""Matching grasps to instances (mask rule, keypoint IoU rule), per-object summaries and selection policies."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics, backproject
from graspseg_ros.matching.assignment import (box_iou, box_rectangle, boxes_from_labels, jaw_contacts,
                                            jaw_footprints, match_by_keypoint_rule, match_by_mask,
                                            summarise_objects)
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.instances import instance_boxes, instance_stats, is_isolated, order_instances
from graspseg_ros.matching.selection import select_grasp

INTR = CameraIntrinsics.realsense_d435(160, 120)


def two_boxes(gap: int = 3):
    """Instance 1: columns 40..59, rows 40..69; instance 2 starts ``gap`` columns to the right of it."""
    labels = np.zeros((120, 160), np.int32)
    labels[40:70, 40:60] = 1
    labels[40:70, 60 + gap:80 + gap] = 2
    return labels


def test_jaw_geometry():
    rect = GraspRectangle(50.0, 50.0, 0.0, 20.0, 6.0)
    np.testing.assert_allclose(jaw_contacts(rect), [[60, 50], [40, 50]])
    feet = jaw_footprints(rect, 4.0)
    np.testing.assert_allclose(feet[0].min(axis=0), [60, 47])
    np.testing.assert_allclose(feet[0].max(axis=0), [64, 53])
    turned = GraspRectangle(50.0, 50.0, math.pi / 2, 20.0, 6.0)
    np.testing.assert_allclose(jaw_contacts(turned), [[50, 60], [50, 40]], atol=1e-9)


def test_mask_rule_accepts_grasp_across_the_instance():
    labels = two_boxes(gap=12)
    # across the 20 px wide box 1, opening 24 px: contacts 2 px outside the mask (within tolerance)
    good = GraspRectangle(49.5, 55.0, 0.0, 24.0, 8.0)
    assert match_by_mask([good], labels, contact_tolerance_px=4, jaw_thickness_px=4) == [1]
    # along the 30 px tall side with a 20 px opening: the contacts are inside the box
    along = GraspRectangle(49.5, 55.0, math.pi / 2, 20.0, 8.0)
    assert match_by_mask([along], labels) == [1]


def test_mask_rule_rejects_jaw_on_a_neighbour():
    labels = two_boxes(gap=3)
    grasp = GraspRectangle(49.5, 55.0, 0.0, 24.0, 8.0)  # the +u jaw (62..66) lands on box 2 (from column 63)
    assert match_by_mask([grasp], labels, contact_tolerance_px=4, jaw_thickness_px=4) == [-1]
    # the same grasp with the neighbour further away is fine
    assert match_by_mask([grasp], two_boxes(gap=12), contact_tolerance_px=4, jaw_thickness_px=4) == [1]
    assert match_by_mask([grasp], labels, contact_tolerance_px=4, jaw_thickness_px=4,
                         boxes=instance_boxes(labels)) == [-1]  # the caller's boxes: the same rule


def test_mask_rule_rejects_centre_or_contacts_off_the_instance():
    labels = two_boxes(gap=30)
    off_centre = GraspRectangle(100.0, 100.0, 0.0, 10.0, 6.0)
    too_wide = GraspRectangle(49.5, 55.0, 0.0, 40.0, 6.0)  # contacts 10 px outside box 1
    half_off = GraspRectangle(58.0, 55.0, 0.0, 14.0, 6.0)  # the +u contact at 65: 6 px off the box
    outside_image = GraspRectangle(49.5, 55.0, 0.0, 400.0, 6.0)
    assert match_by_mask([off_centre, too_wide, half_off, outside_image], labels, contact_tolerance_px=3) == [-1] * 4
    with pytest.raises(ValueError, match="labels"):
        match_by_mask([off_centre], labels.astype(float))


def test_mask_rule_centre_in_the_gap_takes_the_nearest_instance():
    labels = two_boxes(gap=2)  # gap columns 60 and 61
    # a thin vertical grasp in the gap: the contacts are within 2 px of both boxes, the nearest box wins
    near_2 = GraspRectangle(61.0, 55.0, math.pi / 2, 20.0, 1.0)
    near_1 = GraspRectangle(60.0, 55.0, math.pi / 2, 20.0, 1.0)
    assert match_by_mask([near_2, near_1], labels, contact_tolerance_px=2, jaw_thickness_px=2) == [2, 1]
    # with jaws wide enough to touch both boxes it belongs to neither
    wide_jaws = GraspRectangle(61.0, 55.0, math.pi / 2, 20.0, 4.0)
    assert match_by_mask([wide_jaws], labels, contact_tolerance_px=2, jaw_thickness_px=2) == [-1]


def test_box_iou_matches_areas():
    box = (10, 20, 30, 10)  # columns 10..39, rows 20..29
    same = box_rectangle(box)
    assert (same.u, same.v, same.width, same.height) == (24.5, 24.5, 30.0, 10.0)
    assert box_iou(same, box) == pytest.approx(1.0)
    half = GraspRectangle(17.0, 24.5, 0.0, 15.0, 10.0)  # the left half
    assert box_iou(half, box) == pytest.approx(0.5)
    turned = GraspRectangle(24.5, 24.5, math.pi / 2, 30.0, 10.0)  # a 10 x 30 cross over the 30 x 10 box
    assert box_iou(turned, box) == pytest.approx(100.0 / 500.0)
    assert box_iou(GraspRectangle(200.0, 200.0, 0.3, 10.0, 5.0), box) == 0.0


def test_keypoint_rule_picks_the_closest_centre_over_threshold():
    boxes = {1: (0, 0, 40, 20), 2: (10, 0, 40, 20), 5: (200, 200, 10, 10)}
    # overlaps both boxes 1 and 2 with IoU > 0.4; its centre is closer to box 2's centre (29.5, 9.5)
    grasp = GraspRectangle(27.0, 9.5, 0.0, 40.0, 20.0)
    assert box_iou(grasp, boxes[1]) > 0.4 and box_iou(grasp, boxes[2]) > 0.4
    small = GraspRectangle(19.5, 9.5, 0.0, 10.0, 5.0)  # IoU with every box below 0.4
    assert match_by_keypoint_rule([grasp, small], boxes) == [2, -1]
    assert match_by_keypoint_rule([small], boxes, iou_threshold=0.0) == [1]
    with pytest.raises(ValueError, match="iou_threshold"):
        match_by_keypoint_rule([grasp], boxes, iou_threshold=1.5)


@dataclass(frozen=True)
class FakeGrasp:
    rectangle: GraspRectangle
    quality: float
    instance_id: int = -1


def scene_depth(labels, heights):
    depth = np.full(labels.shape, 0.6, np.float32)
    for i, h in heights.items():
        depth[labels == i] = 0.6 - h
    return depth


def test_summaries_and_stats():
    labels = two_boxes(gap=2)
    labels[90:100, 120:130] = 3
    depth = scene_depth(labels, {1: 0.03, 2: 0.05, 3: 0.02})
    depth[40, 40] = np.nan
    grasps = [FakeGrasp(GraspRectangle(49.5, 55.0, 0.0, 20.0, 5.0), 0.4),
              FakeGrasp(GraspRectangle(49.5, 50.0, 0.0, 20.0, 5.0), 0.9),
              FakeGrasp(GraspRectangle(125.0, 95.0, 0.0, 8.0, 5.0), 0.5),
              FakeGrasp(GraspRectangle(5.0, 5.0, 0.0, 8.0, 5.0), 0.99)]
    assignment = [1, 1, 3, -1]
    objects = summarise_objects(labels, depth, INTR, grasps, assignment)
    assert [o.instance_id for o in objects] == [1, 2, 3]
    with_boxes = summarise_objects(labels, depth, INTR, grasps, assignment, boxes=instance_boxes(labels))
    assert [(o.instance_id, o.bbox, o.centroid_px, o.centroid_m.tolist(), o.isolated, o.grasps) for o in with_boxes] \
        == [(o.instance_id, o.bbox, o.centroid_px, o.centroid_m.tolist(), o.isolated, o.grasps) for o in objects]
    one, two, three = objects
    assert one.bbox == (40, 40, 20, 30) and one.pixel_count == 600
    assert one.centroid_px == pytest.approx((49.5, 54.5))
    expected = np.nanmean(backproject(depth, INTR)[labels == 1], axis=0)
    np.testing.assert_allclose(one.centroid_m, expected, atol=2e-5)
    assert [g.quality for g in one.grasps] == [0.9, 0.4] and all(g.instance_id == 1 for g in one.grasps)
    assert two.grasps == [] and len(three.grasps) == 1
    assert not one.isolated and not two.isolated and three.isolated
    assert two.near_depth_m == pytest.approx(0.55) and one.near_depth_m == pytest.approx(0.57)
    assert boxes_from_labels(labels)[3] == (120, 90, 10, 10)
    with pytest.raises(ValueError, match="assignments"):
        summarise_objects(labels, depth, INTR, grasps, [1])
    assert summarise_objects(np.zeros_like(labels), depth, INTR) == []


def test_isolation_distance():
    labels = two_boxes(gap=6)  # 6 empty columns: the nearest pixel of box 2 is 7 px from box 1
    assert is_isolated(labels, 1, isolation_px=6)
    assert not is_isolated(labels, 1, isolation_px=7)
    with pytest.raises(ValueError, match="not in"):
        is_isolated(labels, 9)


def test_instance_stats_match_the_whole_image_definition():
    """The per-box computation of `instance_stats` against the definitions written out over the whole image, on a
    random label image with touching, nested, split and edge instances, NaN depth and an absent id."""
    import cv2

    rng = np.random.default_rng(5)
    labels = np.zeros((60, 80), np.int32)
    for i in (1, 2, 3, 4, 6, 7):  # 5 never appears
        y, x = rng.integers(0, 50), rng.integers(0, 70)
        labels[y:y + rng.integers(3, 15), x:x + rng.integers(3, 15)] = i
    labels[0:4, 76:80] = 7  # instance 7 in two pieces, one at the image corner
    depth = rng.uniform(0.4, 0.8, labels.shape).astype(np.float32)
    depth[rng.random(labels.shape) < 0.2] = np.nan
    for r in (0, 3, 8):
        stats = instance_stats(labels, depth, isolation_px=r, near_percentile=20.0)
        present = sorted(int(i) for i in np.unique(labels) if i > 0)
        assert sorted(stats) == present
        for i in present:
            mask = labels == i
            grown = cv2.dilate(mask.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
            values = depth[mask & np.isfinite(depth)]
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            s = stats[i]
            assert s.pixel_count == int(mask.sum())
            assert s.isolated == (not (grown & (labels > 0) & ~mask).any())
            assert s.bbox == (cols[0], rows[0], cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1)
            assert (math.isnan(s.near_depth_m) if values.size == 0
                    else s.near_depth_m == pytest.approx(np.percentile(values, 20.0)))
    assert instance_stats(np.zeros((4, 4), np.int32), np.ones((4, 4))) == {}
    with pytest.raises(ValueError, match="isolation_px"):
        instance_stats(labels, depth, isolation_px=-1)


def test_order_and_selection_policies():
    labels = two_boxes(gap=2)
    labels[90:100, 120:130] = 3  # isolated, the lowest object
    depth = scene_depth(labels, {1: 0.03, 2: 0.05, 3: 0.02})
    stats = instance_stats(labels, depth)
    assert order_instances(stats, "isolated_first") == [3, 2, 1]
    assert order_instances(stats, "closest_to_camera") == [2, 1, 3]
    with pytest.raises(ValueError, match="best_quality"):
        order_instances(stats, "best_quality")
    r = GraspRectangle(0.0, 0.0, 0.0, 1.0, 1.0)
    grasps = [FakeGrasp(r, 0.5), FakeGrasp(r, 0.95), FakeGrasp(r, 0.3), FakeGrasp(r, 0.6), FakeGrasp(r, 0.2)]
    objects = summarise_objects(labels, depth, INTR, grasps, [1, 1, 2, 3, 3])
    pick = select_grasp(objects, "isolated_first")
    assert pick.instance_id == 3 and pick.grasp.quality == 0.6
    pick = select_grasp(objects, "closest_to_camera")
    assert pick.instance_id == 2 and pick.grasp.quality == 0.3
    pick = select_grasp(objects, "best_quality")
    assert pick.instance_id == 1 and pick.grasp.quality == 0.95
    # closest_to_camera with a tie in depth: the better grasp wins
    tied = summarise_objects(labels, scene_depth(labels, {1: 0.05, 2: 0.05, 3: 0.02}), INTR, grasps,
                             [1, 1, 2, 3, 3])
    assert select_grasp(tied, "closest_to_camera").instance_id == 1
    # no isolated object with grasps: isolated_first falls back to all objects
    assert select_grasp(objects[:2], "isolated_first").instance_id == 1
    # no grasps at all
    assert select_grasp(summarise_objects(labels, depth, INTR), "best_quality") is None
    assert select_grasp([], "isolated_first") is None
    with pytest.raises(ValueError, match="policy"):
        select_grasp(objects, "nearest")


def test_percentile_linear_is_numpys_default_percentile():
    from graspseg_ros.instances import percentile_linear

    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 10, 257):
        values = rng.uniform(0.3, 0.9, n).astype(np.float32)
        for q in (0.0, 10.0, 37.5, 50.0, 99.0, 100.0):
            assert percentile_linear(values, q) == pytest.approx(float(np.percentile(values, q)), abs=1e-7)
    assert percentile_linear(np.array([4.0, 1.0, 3.0, 2.0]), 50.0) == 2.5


def test_instance_boxes_are_the_tight_boxes_of_every_present_id():
    rng = np.random.default_rng(9)
    for trial in range(60):
        h, w = (int(x) for x in rng.integers(1, 50, 2))
        labels = np.zeros((h, w), np.int32)
        for i in rng.integers(1, 10, rng.integers(0, 7)):
            y, x = rng.integers(0, h), rng.integers(0, w)
            labels[y:y + rng.integers(1, 15), x:x + rng.integers(1, 15)] = i
        if trial % 4 == 0:
            labels[rng.random(labels.shape) < 0.1] = 3  # scattered pixels, runs across row ends
        want = {}
        for i in sorted(int(v) for v in np.unique(labels) if v > 0):
            rows, cols = np.flatnonzero((labels == i).any(axis=1)), np.flatnonzero((labels == i).any(axis=0))
            want[i] = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))
        got = instance_boxes(labels)
        assert got == want and list(got) == list(want)
    assert instance_boxes(np.zeros((0, 0), np.int32)) == {} and instance_boxes(np.zeros((3, 4), np.int32)) == {}
