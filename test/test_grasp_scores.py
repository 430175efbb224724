"""graspseg_ros.arm.grasp_scores: top-down footprints and the OS / OE scores of the three-stage paper (section III)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.arm.grasp_scores import (box_surface_points, convex_hull_2d, footprint_anisotropy, footprint_mask,
                                       footprint_scores, footprint_scores_from_poses, major_orientation,
                                       object_points_world, orientation_score, overlap_score, top_down_footprint,
                                       wrap_angle_difference)
from graspseg_ros.arm.kinematics import Pose

BOX = box_surface_points((0.05, 0.025, 0.02))  # a 10 x 5 x 4 cm box (2:1 footprint), centred on its frame
RESTING = Pose.from_xyz_rpy((0.5, 0.1, 0.02), (0.0, 0.0, 0.0))


def yawed(pose: Pose, yaw_deg: float, shift=(0.0, 0.0, 0.0)) -> Pose:
    return Pose.from_xyz_rpy(pose.position + np.asarray(shift), (0.0, 0.0, math.radians(yaw_deg)) + pose.rpy())


def test_identical_poses_score_one():
    os_score, oe_score = footprint_scores_from_poses(BOX, RESTING, RESTING)
    assert os_score == 1.0 and oe_score == 1.0


def test_quarter_turn_of_a_two_to_one_box():
    os_score, oe_score = footprint_scores_from_poses(BOX, RESTING, yawed(RESTING, 90.0))
    assert oe_score == pytest.approx(0.5, abs=1e-3)
    # by hand: intersection = 5 x 5 cm square, union = 2 * (10 x 5) - 5 x 5 = 75 cm^2 -> 25 / 75
    assert os_score == pytest.approx(1.0 / 3.0, abs=0.01)


def test_shift_by_half_the_box_length():
    os_score, oe_score = footprint_scores_from_poses(BOX, RESTING, yawed(RESTING, 0.0, (0.05, 0.0, 0.0)))
    # intersection 5 x 5, union 15 x 5 -> 1/3; a pure translation leaves the orientation alone
    assert os_score == pytest.approx(1.0 / 3.0, abs=0.01)
    assert oe_score == pytest.approx(1.0, abs=1e-9)
    far = footprint_scores_from_poses(BOX, RESTING, yawed(RESTING, 0.0, (0.2, 0.0, 0.0)))
    assert far[0] == 0.0


def test_orientation_wraps_around_the_axis_symmetry():
    assert wrap_angle_difference(179.0, 1.0) == pytest.approx(2.0)
    assert orientation_score(179.0, 1.0) == pytest.approx(1.0 - 2.0 / 180.0)
    assert orientation_score(1.0, 179.0) == pytest.approx(1.0 - 2.0 / 180.0)
    assert orientation_score(10.0, 100.0) == pytest.approx(0.5)
    # directed angles (the paper's 0 for a half turn)
    assert orientation_score(0.0, 180.0, period=360.0) == pytest.approx(0.0)
    assert orientation_score(350.0, 10.0, period=360.0) == pytest.approx(1.0 - 20.0 / 180.0)
    with pytest.raises(ValueError):
        orientation_score(0.0, float("nan"))


def test_major_orientation_follows_the_yaw():
    for yaw in (0.0, 30.0, 90.0, 135.0, 170.0, 200.0):
        points = object_points_world(BOX, yawed(RESTING, yaw))
        mask = top_down_footprint(points, 0.001)
        assert major_orientation(mask) == pytest.approx(yaw % 180.0, abs=0.5)
        assert footprint_anisotropy(mask) == pytest.approx(0.75, abs=0.02)
    # rotating a box about its long (x) axis does not change its footprint's orientation
    tipped = Pose.from_xyz_rpy(RESTING.position, (math.pi / 2, 0.0, math.radians(40.0)))
    assert major_orientation(top_down_footprint(object_points_world(BOX, tipped))) == pytest.approx(40.0, abs=0.5)


def test_footprint_area_and_grid():
    mask = footprint_mask(object_points_world(BOX, RESTING), 0.001, bounds=(0.4, 0.0, 0.6, 0.2))
    assert mask.shape == (200, 200)
    assert np.count_nonzero(mask) == pytest.approx(100 * 50, rel=0.02)
    rows, cols = np.nonzero(mask)
    # rows are y, columns x: the box spans x 0.45..0.55 and y 0.075..0.125
    assert cols.min() == pytest.approx(50, abs=1) and cols.max() == pytest.approx(149, abs=1)
    assert rows.min() == pytest.approx(75, abs=1) and rows.max() == pytest.approx(124, abs=1)
    # the point method depends on the sampling density (5 mm here): a 1.5-cell radius leaves holes, a radius of
    # ~ the spacing fills the box but bulges out by that radius
    world = object_points_world(BOX, RESTING)
    sparse = top_down_footprint(world, 0.001, origin=(0.4, 0.0), shape=(200, 200), method="points")
    filled = top_down_footprint(world, 0.001, origin=(0.4, 0.0), shape=(200, 200), method="points",
                                point_radius=0.004)
    assert overlap_score(mask, sparse) < 0.5
    assert overlap_score(mask, filled) > 0.75 and np.all(filled[mask])


def test_overlap_score_is_the_jaccard_index():
    a = np.zeros((4, 4), dtype=bool)
    b = np.zeros((4, 4), dtype=bool)
    a[0:2, 0:2] = True
    b[1:3, 1:3] = True
    assert overlap_score(a, b) == pytest.approx(1 / 7)
    with pytest.raises(ValueError):
        overlap_score(a, np.zeros((3, 3), dtype=bool))
    with pytest.raises(ValueError):
        overlap_score(np.zeros((2, 2), bool), np.zeros((2, 2), bool))
    with pytest.raises(ValueError):
        major_orientation(np.zeros((2, 2), bool))


def test_convex_hull_and_input_validation():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.2, 0.7]])
    hull = convex_hull_2d(square)
    assert len(hull) == 4 and {tuple(p) for p in hull} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    with pytest.raises(ValueError):
        footprint_scores(np.zeros((0, 3)), BOX)
    with pytest.raises(ValueError):
        top_down_footprint(BOX, 0.001, origin=(0.0, 0.0))
    with pytest.raises(ValueError):
        object_points_world(BOX, (np.zeros(3), np.zeros(4)))
    with pytest.raises(ValueError):
        top_down_footprint(BOX, method="alpha")


def test_object_points_world_applies_the_pose():
    pose = Pose.from_xyz_rpy((0.3, -0.2, 0.1), (0.1, 0.2, 0.3))
    assert np.allclose(object_points_world(BOX, pose), pose.transform_points(BOX))
    assert np.allclose(object_points_world(BOX, pose.position, pose.quaternion), pose.transform_points(BOX))
