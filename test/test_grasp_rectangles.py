"""Tests of graspseg_ros.grasping.rectangles: rectangle geometry, IoU, the rectangle metric, 2D <-> 3D grasps."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics, matrix_to_quaternion, project
from graspseg_ros.grasping.rectangles import (Grasp3D, GraspRectangle, angle_difference, best_match,
                                              convex_intersection_area, grasp_to_rectangle, rectangle_iou,
                                              rectangle_match, rectangle_to_grasp, rectangles_from_array,
                                              rectangles_to_array, transform_grasp, wrap_angle)

INTR = CameraIntrinsics.realsense_d435()  # 640x480, f = 615 px, centre (319.5, 239.5)


def rect(u: float, v: float, deg: float, w: float = 40.0, h: float = 20.0) -> GraspRectangle:
    return GraspRectangle(u, v, math.radians(deg), w, h)


# ------------------------------------------------------------------------------------------------- geometry
def test_angles_are_compared_modulo_180_degrees() -> None:
    assert math.degrees(angle_difference(math.radians(170), math.radians(-5))) == pytest.approx(5.0)
    assert angle_difference(math.radians(90), math.radians(-90)) == pytest.approx(0.0, abs=1e-12)
    assert math.degrees(angle_difference(0.0, math.radians(89))) == pytest.approx(89.0)
    assert math.degrees(angle_difference(0.0, math.radians(91))) == pytest.approx(89.0)
    assert math.degrees(angle_difference(math.radians(30), math.radians(390))) == pytest.approx(0.0, abs=1e-9)
    assert wrap_angle(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.radians(170)) == pytest.approx(math.radians(-10))
    assert rect(0, 0, 135).normalized().angle == pytest.approx(math.radians(-45))


def test_corners_and_containment() -> None:
    r = rect(100, 50, 0, 40, 20)
    np.testing.assert_allclose(r.corners(), [[80, 40], [120, 40], [120, 60], [80, 60]])
    turned = rect(100, 50, 90, 40, 20)
    c = turned.corners()
    np.testing.assert_allclose(c.mean(axis=0), [100, 50])
    np.testing.assert_allclose(np.ptp(c, axis=0), [20, 40], atol=1e-9)  # the closing axis runs along v now
    assert convex_intersection_area(c, c) == pytest.approx(800.0)
    assert list(r.contains(np.array([[100, 50], [119, 59], [121, 50], [100, 61]]))) == [True, True, False, False]
    np.testing.assert_allclose(r.axis(), [1.0, 0.0])


def test_iou_of_hand_made_pairs() -> None:
    a = rect(100, 100, 0)
    assert rectangle_iou(a, a) == pytest.approx(1.0)
    assert rectangle_iou(a, rect(110, 100, 0)) == pytest.approx(600 / 1000)  # 30 x 20 overlap of two 40 x 20
    assert rectangle_iou(a, rect(100, 100, 90)) == pytest.approx(400 / 1200)  # a 20 x 20 cross
    assert rectangle_iou(a, rect(200, 100, 0)) == 0.0
    assert rectangle_iou(a, rect(100, 100, 180)) == pytest.approx(1.0)
    square = rect(0, 0, 0, 10, 10)
    octagon = 2.0 * (math.sqrt(2.0) - 1.0) * 100  # a square and itself turned by 45 degrees
    assert rectangle_iou(square, rect(0, 0, 45, 10, 10)) == pytest.approx(octagon / (200 - octagon))
    assert rectangle_iou(rect(0, 0, 0, 0, 0), rect(0, 0, 0, 0, 0)) == 0.0


def test_rectangle_metric() -> None:
    truth = rect(100, 100, 0)
    assert rectangle_match(rect(104, 102, 25), [truth])  # IoU well above 0.25, 25 deg apart
    assert not rectangle_match(rect(100, 100, 35), [truth])  # angle too far although the IoU is high
    assert rectangle_iou(rect(130, 100, 0), truth) == pytest.approx(10 * 20 / (1600 - 200))
    assert not rectangle_match(rect(130, 100, 0), [truth])  # same angle, IoU 1/7
    assert rectangle_match(rect(100, 100, 175), [rect(100, 100, -3)])  # 8 deg apart through the 180 symmetry
    assert not rectangle_match(truth, [])
    # IoU exactly 0.25 does not count (strictly greater): shift a 40 x 20 rectangle by 24 px -> 16 / 64 = 0.25
    assert rectangle_iou(rect(124, 100, 0), truth) == pytest.approx(0.25)
    assert not rectangle_match(rect(124, 100, 0), [truth])
    assert rectangle_match(rect(123, 100, 0), [truth])
    # the best of several: the one with the highest IoU among those within the angle
    truths = [rect(100, 100, 80), rect(110, 100, 0), rect(101, 100, 5)]
    assert best_match(rect(100, 100, 0), truths) == 2
    assert best_match(rect(100, 100, 0), truths, angle_threshold_deg=1.0) == 1
    with pytest.raises(ValueError, match="iou_threshold"):
        rectangle_match(truth, [truth], iou_threshold=1.5)


def test_array_conversions_and_validation() -> None:
    rs = [rect(1, 2, 10, 30, 12), rect(5, 6, -40, 50, 20)]
    arr = rectangles_to_array(rs)
    assert arr.shape == (2, 5) and arr.dtype == np.float32
    back = rectangles_from_array(arr)
    np.testing.assert_allclose([b.as_array() for b in back], [r.as_array() for r in rs], rtol=1e-6)
    assert rectangles_from_array(np.zeros((0, 5))) == [] and rectangles_to_array([]).shape == (0, 5)
    with pytest.raises(ValueError, match="5 numbers"):
        GraspRectangle.from_array([1, 2, 3])
    with pytest.raises(ValueError, match=">= 0"):
        GraspRectangle(0, 0, 0, -1, 5)
    with pytest.raises(ValueError, match="finite"):
        GraspRectangle(float("nan"), 0, 0, 1, 5)


# ------------------------------------------------------------------------------------------------- 2D <-> 3D
def _grasp(position, closing, approach=(0.0, 0.0, 1.0), width=0.05) -> Grasp3D:
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(closing, float)
    y = y - (y @ z) * z
    y /= np.linalg.norm(y)
    return Grasp3D(np.asarray(position, float), matrix_to_quaternion(np.column_stack([np.cross(y, z), y, z])), width)


def test_a_top_down_grasp_projects_as_expected() -> None:
    g = _grasp([0.0, 0.0, 0.5], [1.0, 0.0, 0.0], width=0.05)
    r = grasp_to_rectangle(g, INTR, jaw_size_m=0.02)
    assert (r.u, r.v) == pytest.approx((319.5, 239.5))
    assert r.angle == pytest.approx(0.0, abs=1e-12)
    assert r.width == pytest.approx(0.05 * 615 / 0.5) and r.height == pytest.approx(0.02 * 615 / 0.5)
    down = grasp_to_rectangle(_grasp([0.1, -0.05, 0.4], [0.0, 1.0, 0.0]), INTR)
    assert down.angle == pytest.approx(-math.pi / 2)  # image +v, normalised to [-90, 90) degrees
    assert (down.u, down.v) == pytest.approx((319.5 + 615 * 0.25, 239.5 - 615 * 0.125))
    diagonal = grasp_to_rectangle(_grasp([0.0, 0.0, 0.5], [1.0, 1.0, 0.0]), INTR)
    assert diagonal.angle == pytest.approx(math.pi / 4)


def test_rectangle_to_grasp_inverts_grasp_to_rectangle() -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        position = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.8)])
        approach = np.array([*rng.normal(0.0, 0.15, size=2), 1.0])
        closing = np.array([*rng.normal(size=2), 0.0])
        g = _grasp(position, closing, approach, width=rng.uniform(0.01, 0.08))
        r = grasp_to_rectangle(g, INTR)
        back = rectangle_to_grasp(r, float(position[2]), INTR, approach=approach)
        np.testing.assert_allclose(back.position, position, atol=1e-9)
        assert abs(float(back.rotation()[:, 1] @ g.rotation()[:, 1])) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(back.rotation()[:, 2], approach / np.linalg.norm(approach), atol=1e-9)
        assert back.width == pytest.approx(g.width, rel=5e-3)  # perspective: the pads are not symmetric in 2D
        again = grasp_to_rectangle(back, INTR)
        assert math.degrees(angle_difference(again.angle, r.angle)) < 1e-6
        assert (again.u, again.v) == pytest.approx((r.u, r.v))
    # along the optical axis the round trip is exact
    g = _grasp([0.05, 0.02, 0.5], [0.3, 1.0, 0.0], width=0.04)
    back = rectangle_to_grasp(grasp_to_rectangle(g, INTR), 0.5, INTR)
    assert back.width == pytest.approx(0.04, rel=2e-3)


def test_rectangle_to_grasp_bad_input() -> None:
    r = rect(320, 240, 0)
    with pytest.raises(ValueError, match="depth"):
        rectangle_to_grasp(r, 0.0, INTR)
    with pytest.raises(ValueError, match="approach"):
        rectangle_to_grasp(r, 0.5, INTR, approach=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="front of the camera"):
        grasp_to_rectangle(_grasp([0.0, 0.0, -0.5], [1.0, 0.0, 0.0]), INTR)
    with pytest.raises(ValueError, match="finite"):
        Grasp3D(np.array([0.0, 0.0, np.nan]), np.array([0.0, 0.0, 0.0, 1.0]), 0.05)


def test_transform_grasp() -> None:
    g = _grasp([0.1, 0.0, 0.5], [1.0, 0.0, 0.0])
    turn = matrix_to_quaternion(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))  # +90 deg about z
    out = transform_grasp(g, [1.0, 2.0, 3.0], turn)
    np.testing.assert_allclose(out.position, [1.0, 2.1, 3.5], atol=1e-12)
    np.testing.assert_allclose(out.rotation()[:, 1], [0.0, 1.0, 0.0], atol=1e-12)
    assert out.width == g.width


def test_rectangle_to_grasp_along_the_optical_axis_by_default() -> None:
    """The default approach (the optical axis, taken on a shortcut) gives what the same approach given as any other
    vector along +z gives, and inverts grasp_to_rectangle; the closing axis points along +angle."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        rect = GraspRectangle(rng.uniform(50, 590), rng.uniform(50, 430), rng.uniform(-math.pi / 2, math.pi / 2),
                              rng.uniform(5, 120), 10.0, rng.uniform(0, 1))
        depth = float(rng.uniform(0.3, 0.9))
        g = rectangle_to_grasp(rect, depth, INTR)
        for approach in (np.array([0.0, 0.0, 2.0]), [0.0, 0.0, 1.0]):
            other = rectangle_to_grasp(rect, depth, INTR, approach=approach)
            np.testing.assert_allclose(other.as_array(), g.as_array(), atol=1e-12)
            assert other.width == pytest.approx(g.width, abs=1e-12)
        np.testing.assert_allclose(g.rotation()[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
        assert g.quality == rect.quality
        back = grasp_to_rectangle(g, INTR, jaw_size_m=rect.height * depth / INTR.focal_px)
        assert (back.u, back.v, back.width) == pytest.approx((rect.u, rect.v, rect.width), abs=1e-6)
        assert math.degrees(angle_difference(back.angle, rect.angle)) < 1e-6
        ahead = project((g.position + 1e-3 * g.rotation()[:, 1])[None], INTR)[0] - [rect.u, rect.v]
        assert ahead @ [math.cos(rect.angle), math.sin(rect.angle)] > 0
