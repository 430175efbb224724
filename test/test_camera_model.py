"""Tests of graspseg_ros.camera_model: pinhole model, depth encodings, transforms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import (CameraIntrinsics, backproject, depth_to_metres, invert_pose,
                                       matrix_to_quaternion, metres_to_16uc1, project, quaternion_to_matrix,
                                       transform_points)

INTR = CameraIntrinsics(64, 48, 61.5, 58.0, 33.0, 22.5)  # off-centre principal point


def test_realsense_defaults_and_scaling() -> None:
    d435 = CameraIntrinsics.realsense_d435()
    assert (d435.width, d435.height, d435.fx, d435.fy, d435.cx, d435.cy) == (640, 480, 615.0, 615.0, 319.5, 239.5)
    half = CameraIntrinsics.realsense_d435(320, 240)
    assert (half.fx, half.fy, half.cx, half.cy) == pytest.approx((307.5, 307.5, 159.5, 119.5))
    back = half.scaled(640, 480)
    assert (back.fx, back.fy, back.cx, back.cy) == pytest.approx((615.0, 615.0, 319.5, 239.5))
    # The same 3-D point lands on the same relative image position (in pixel-edge units) after scaling.
    point = np.array([[0.1, -0.05, 0.8]])
    uv_full, uv_half = project(point, d435)[0], project(point, half)[0]
    np.testing.assert_allclose((uv_full + 0.5) / 2.0, uv_half + 0.5, atol=1e-9)


def test_matrix_round_trip_and_validation() -> None:
    K = INTR.matrix()
    assert K.shape == (3, 3) and K[0, 2] == 33.0 and K[1, 1] == 58.0
    assert CameraIntrinsics.from_matrix(K, 64, 48) == INTR
    assert CameraIntrinsics.from_matrix(K.reshape(-1).tolist(), 64, 48) == INTR
    skewed = K.copy()
    skewed[0, 1] = 0.5
    with pytest.raises(ValueError, match="skew"):
        CameraIntrinsics.from_matrix(skewed, 64, 48)
    with pytest.raises(ValueError):
        CameraIntrinsics.from_matrix(np.eye(2), 64, 48)
    with pytest.raises(ValueError):
        CameraIntrinsics(64, 48, -1.0, 50.0, 32.0, 24.0)
    with pytest.raises(ValueError):
        CameraIntrinsics(0, 48, 50.0, 50.0, 32.0, 24.0)


def test_backproject_project_round_trip() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 2.0, size=(INTR.height, INTR.width)).astype(np.float32)
    depth[3, 4] = np.nan
    depth[10, 20] = 0.0
    depth[11, 21] = np.inf
    xyz = backproject(depth, INTR)
    assert xyz.shape == (48, 64, 3) and xyz.dtype == np.float32
    invalid = np.zeros(depth.shape, bool)
    invalid[3, 4] = invalid[10, 20] = invalid[11, 21] = True
    assert np.isnan(xyz[invalid]).all() and np.isfinite(xyz[~invalid]).all()
    np.testing.assert_allclose(xyz[..., 2][~invalid], depth[~invalid], rtol=1e-6)
    uv = project(xyz[~invalid].reshape(-1, 3), INTR)
    vv, uu = np.nonzero(~invalid)
    np.testing.assert_allclose(uv, np.stack([uu, vv], axis=1), atol=2e-4)
    # The principal point pixel looks straight ahead.
    assert project(np.array([[0.0, 0.0, 1.0]]), INTR)[0] == pytest.approx((33.0, 22.5))


def test_project_behind_camera_is_nan_and_shapes_checked() -> None:
    uv = project(np.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0], [0.1, 0.2, 2.0]]), INTR)
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()
    with pytest.raises(ValueError, match="shape"):
        project(np.zeros((4, 2)), INTR)
    with pytest.raises(ValueError, match="does not match"):
        backproject(np.ones((INTR.width, INTR.height)), INTR)


def test_16uc1_conversions() -> None:
    mm = np.array([[0, 1, 1000], [1234, 65535, 0]], dtype=np.uint16)
    for encoding in ("16UC1", "mono16"):
        m = depth_to_metres(mm, encoding)
        assert m.dtype == np.float32
        assert np.isnan(m[0, 0]) and np.isnan(m[1, 2])
        np.testing.assert_allclose(m[0, 1:], [0.001, 1.0], rtol=1e-6)
        np.testing.assert_allclose(m[1, :2], [1.234, 65.535], rtol=1e-6)
    back = metres_to_16uc1(depth_to_metres(mm, "16UC1"))
    assert back.dtype == np.uint16 and np.array_equal(back, mm)
    metres = np.array([[np.nan, 0.0, -1.0, np.inf], [0.0014, 0.0016, 1.2345, 100.0]])
    assert metres_to_16uc1(metres).tolist() == [[0, 0, 0, 0], [1, 2, 1234, 65535]]


def test_32fc1_conversion_marks_invalid() -> None:
    d = np.array([[0.5, np.nan, 0.0], [np.inf, -0.2, 1.5]], dtype=np.float32)
    m = depth_to_metres(d, "32FC1")
    assert m[0, 0] == pytest.approx(0.5) and m[1, 2] == pytest.approx(1.5)
    assert np.isnan(m[[0, 0, 1, 1], [1, 2, 0, 1]]).all()
    assert d[0, 2] == 0.0  # input untouched


@pytest.mark.parametrize("array, encoding", [
    (np.zeros((4, 4), np.uint16), "8UC1"),
    (np.zeros((4, 4), np.uint16), "32FC1"),  # integer data labelled as float
    (np.zeros((4, 4), np.float32), "16UC1"),  # float data labelled as millimetres
    (np.zeros((4, 4, 1), np.float32), "32FC1"),  # not 2-D
])
def test_bad_depth_inputs_raise(array: np.ndarray, encoding: str) -> None:
    with pytest.raises(ValueError):
        depth_to_metres(array, encoding)


def test_transform_points_and_quaternions() -> None:
    q_z90 = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    out = transform_points(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.5]]), [1.0, 2.0, 3.0], q_z90)
    np.testing.assert_allclose(out, [[1.0, 3.0, 3.0], [0.0, 2.0, 3.5]], atol=1e-12)
    rng = np.random.default_rng(1)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    q *= np.sign(q[3])
    np.testing.assert_allclose(matrix_to_quaternion(quaternion_to_matrix(q)), q, atol=1e-12)
    t = rng.normal(size=3)
    pts = rng.normal(size=(5, 3))
    t_inv, q_inv = invert_pose(t, q)
    np.testing.assert_allclose(transform_points(transform_points(pts, t, q), t_inv, q_inv), pts, atol=1e-12)
    # NaN points stay NaN; shape (H, W, 3) is kept.
    grid = np.full((2, 3, 3), np.nan)
    assert np.isnan(transform_points(grid, t, q)).all() and transform_points(grid, t, q).shape == (2, 3, 3)
    with pytest.raises(ValueError):
        transform_points(np.zeros((3, 2)), t, q)
    with pytest.raises(ValueError):
        quaternion_to_matrix([0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_matrix_to_quaternion_of_half_turns_and_near_half_turns(axis) -> None:
    """Rotations whose trace is <= 0 (the branch on the largest diagonal entry): half turns about each axis and
    turns of 170 degrees about a tilted axis come back as the same rotation, w >= 0, unit length."""
    q = np.zeros(4)
    q[axis] = 1.0  # a half turn: w = 0
    for quat in (q, np.r_[np.sin(np.radians(85.0)) * np.roll([0.8, 0.6, 0.0], axis), np.cos(np.radians(85.0))]):
        quat = quat / np.linalg.norm(quat)
        back = matrix_to_quaternion(quaternion_to_matrix(quat))
        assert back[3] >= 0 and abs(np.linalg.norm(back) - 1.0) < 1e-12
        np.testing.assert_allclose(quaternion_to_matrix(back), quaternion_to_matrix(quat), atol=1e-12)

