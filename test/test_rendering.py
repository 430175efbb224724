"""Tests of sim_bridge.rendering (against pybullet ray casts) and graspseg_ros.depth_noise."""
from __future__ import annotations

import importlib.util
from typing import Iterator

import numpy as np
import pybullet as p
import pytest

from graspseg_ros.camera_model import (CameraIntrinsics, matrix_to_quaternion, pixel_rays, project,
                                       transform_points)
from graspseg_ros.depth_noise import (DepthNoiseParams, add_gamma_noise, add_gp_noise_to_xyz, noisy_depth)
from sim_bridge.rendering import (projection_matrix, projection_matrix_array, render, view_matrix,
                                  view_matrix_array)
from sim_bridge.scene import SceneConfig, StaticWorld, populate_scene, reset_world


def look_at(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """Rotation (optical frame in world) of a camera at ``position`` looking at ``target``, rolled about its z."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    c, s = np.cos(roll), np.sin(roll)
    return R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def scene() -> Iterator[tuple[int, StaticWorld, dict[int, int]]]:
    c = p.connect(p.DIRECT)
    world = reset_world(c)
    objects = populate_scene(c, SceneConfig(scene_type="pile", num_objects=12, seed=3, source="primitives"))
    yield c, world, {o.body_id: o.label for o in objects}
    p.disconnect(c)


def test_matrices_follow_the_pinhole_model() -> None:
    """P V applied to world points gives NDC that map to exactly u = fx X/Z + cx, v = fy Y/Z + cy."""
    intr = CameraIntrinsics(640, 480, 600.0, 590.0, 330.0, 235.0)
    near, far = 0.05, 4.0
    rng = np.random.default_rng(0)
    position = np.array([0.2, -0.1, 0.7])
    q = matrix_to_quaternion(look_at(position, np.array([0.6, 0.1, 0.0]), roll=0.4))
    optical = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.3, 0.3, 50), rng.uniform(0.2, 3.0, 50)])
    world = transform_points(optical, position, q)
    P, V = projection_matrix_array(intr, near, far), view_matrix_array(position, q)
    clip = (P @ V @ np.column_stack([world, np.ones(50)]).T).T
    ndc = clip[:, :3] / clip[:, 3:]
    u = (ndc[:, 0] + 1.0) / 2.0 * intr.width - 0.5
    v = (1.0 - ndc[:, 1]) / 2.0 * intr.height - 0.5
    np.testing.assert_allclose(np.column_stack([u, v]), project(optical, intr), atol=1e-8)
    depth01 = (ndc[:, 2] + 1.0) / 2.0
    np.testing.assert_allclose(far * near / (far - depth01 * (far - near)), optical[:, 2], rtol=1e-9)
    # pybullet wants column-major lists.
    assert projection_matrix(intr, near, far) == P.T.reshape(-1).tolist()
    assert view_matrix(position, q) == V.T.reshape(-1).tolist()
    with pytest.raises(ValueError):
        projection_matrix(intr, 1.0, 0.5)


def _ray_cast(client: int, intr: CameraIntrinsics, position: np.ndarray, R: np.ndarray, max_depth: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: optical Z of the first hit along the pixel ray (NaN: nothing up to Z = max_depth), hit body."""
    rays = pixel_rays(intr).reshape(-1, 3) @ R.T
    near = 0.01
    start, end = position + rays * near, position + rays * max_depth
    hits = []
    for i in range(0, len(rays), 10000):
        hits += p.rayTestBatch(start[i:i + 10000].tolist(), end[i:i + 10000].tolist(), physicsClientId=client)
    body = np.array([h[0] for h in hits])
    z = near + np.array([h[2] for h in hits]) * (max_depth - near)
    z[body < 0] = np.nan
    return z.reshape(intr.height, intr.width), body.reshape(intr.height, intr.width)


def test_depth_and_instances_match_ray_casts(scene: tuple[int, StaticWorld, dict[int, int]]) -> None:
    client, world, labels = scene
    intr = CameraIntrinsics(320, 240, 300.0, 290.0, 170.3, 112.6)  # off-centre principal point
    position = np.array([-0.1, 0.05, 0.5])
    R = look_at(position, np.array([0.9, -0.05, 0.0]), roll=0.3)  # tilted, rolled; top rows see past the floor
    cap = render(client, intr, position, matrix_to_quaternion(R), labels, max_depth=3.0)
    assert cap.rgb.shape == (240, 320, 3) and cap.rgb.dtype == np.uint8
    assert cap.depth.dtype == np.float32 and cap.instances.dtype == np.uint16
    z_ray, body_ray = _ray_cast(client, intr, position, R, 3.0)
    valid = np.isfinite(cap.depth)
    hit = np.isfinite(z_ray)
    assert 0.1 < (~hit).mean() < 0.6, "the camera should see both the scene and empty space"
    assert np.mean(valid != hit) < 0.005  # NaN exactly where nothing is hit (up to pixels at the range limit)
    both = valid & hit
    err = np.abs(cap.depth - z_ray)[both] * np.linalg.norm(pixel_rays(intr)[both], axis=1)
    assert np.percentile(err, 95) <= 0.002, np.percentile(err, [50, 95, 99])
    assert np.median(err) < 1e-4
    # World points from the depth image agree with the ray hits too.
    points = transform_points(pixel_rays(intr)[both] * cap.depth[both][:, None], position, matrix_to_quaternion(R))
    ray_points = transform_points(pixel_rays(intr)[both] * z_ray[both][:, None], position, matrix_to_quaternion(R))
    assert np.percentile(np.linalg.norm(points - ray_points, axis=1), 95) <= 0.002
    label_ray = np.vectorize(lambda b: labels.get(int(b), 0))(body_ray).astype(np.uint16)
    assert np.mean(label_ray == cap.instances) >= 0.98
    assert set(np.unique(cap.instances)) - {0} <= set(labels.values())
    assert len(set(np.unique(cap.instances)) - {0}) >= 5
    assert np.all(cap.instances[~valid] == 0)
    on_table = cap.body_ids == world.table_id
    assert on_table.mean() > 0.05 and np.all(cap.instances[on_table] == 0)


def _table_plane_error(client: int, world: StaticWorld, intr: CameraIntrinsics, renderer: int | None) -> float:
    """Median |rendered - analytic| depth (m) over pixels showing the (flat) table top."""
    position = np.array([0.35, 0.25, 0.6])
    R = look_at(position, np.array([0.6, -0.1, 0.0]), roll=0.5)
    cap = render(client, intr, position, matrix_to_quaternion(R), {}, renderer=renderer)
    table = (cap.body_ids == world.table_id) & np.isfinite(cap.depth)
    rays = pixel_rays(intr) @ R.T
    analytic = -position[2] / rays[..., 2]
    assert table.mean() > 0.3
    # Pixels of the table top not covered by objects: the analytic plane depth is exact there.
    return float(np.median(np.abs(cap.depth - analytic)[table]))


def test_full_resolution_off_centre_principal_point(scene: tuple[int, StaticWorld, dict[int, int]]) -> None:
    client, world, _ = scene
    intr = CameraIntrinsics(640, 480, 600.0, 590.0, 330.0, 235.0)
    assert _table_plane_error(client, world, intr, None) < 1e-5


def _egl_client() -> int | None:
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or spec.origin is None:
        return None
    c = p.connect(p.DIRECT)
    if p.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=c) < 0:
        p.disconnect(c)
        return None
    return c


def test_opengl_renderer_matches_model_when_egl_is_available() -> None:
    c = _egl_client()
    if c is None:
        pytest.skip("pybullet EGL renderer plugin not available")
    try:
        world = reset_world(c)
        intr = CameraIntrinsics(320, 240, 300.0, 295.0, 165.0, 117.0)
        assert _table_plane_error(c, world, intr, p.ER_BULLET_HARDWARE_OPENGL) < 5e-4
    finally:
        p.disconnect(c)


def test_render_validates_ranges(scene: tuple[int, StaticWorld, dict[int, int]]) -> None:
    client, _, _ = scene
    intr = CameraIntrinsics.realsense_d435(64, 48)
    with pytest.raises(ValueError):
        render(client, intr, [0, 0, 1], [1, 0, 0, 0], {}, near=0.2, min_depth=0.1)
    with pytest.raises(ValueError):
        render(client, intr, [0, 0, 1], [1, 0, 0, 0], {}, renderer=12345)


# ------------------------------------------------------------------------------------------------- noise model
def test_gamma_noise_is_mean_one_multiplicative_and_keeps_nan() -> None:
    depth = np.full((20, 30), 1.0, dtype=np.float32)
    depth[0, 0], depth[1, 1] = np.nan, 0.0
    rng = np.random.default_rng(0)
    params = DepthNoiseParams(gamma_shape=1000.0)
    factors = []
    for _ in range(2000):
        noisy = add_gamma_noise(depth, rng, params)
        assert np.isnan(noisy[0, 0]) and np.isnan(noisy[1, 1])
        rest = noisy[2:, 2:]
        assert np.ptp(rest) < 1e-6  # one factor per image
        factors.append(float(rest[0, 0]))
    factors = np.asarray(factors)
    assert abs(factors.mean() - 1.0) < 0.003
    assert abs(factors.std() - 1.0 / np.sqrt(1000.0)) < 0.004


def test_gp_noise_std_in_range_smooth_and_keeps_nan() -> None:
    rng = np.random.default_rng(1)
    xyz = np.zeros((240, 320, 3), dtype=np.float32)
    xyz[..., 2] = 1.0
    xyz[10:20, 10:20] = np.nan
    stds = []
    for _ in range(20):
        noisy = add_gp_noise_to_xyz(xyz, rng, DepthNoiseParams())
        assert np.isnan(noisy[10:20, 10:20]).all()
        diff = (noisy - xyz)[30:, 30:]
        assert np.isfinite(diff).all()
        stds.append(diff.std())
        # Smooth: neighbouring pixels are strongly correlated.
        dz = diff[..., 2]
        if dz.std() > 1e-5:
            assert np.corrcoef(dz[:, :-1].ravel(), dz[:, 1:].ravel())[0, 1] > 0.9
    assert max(stds) <= 0.003 * 1.2 and min(stds) >= 0.0
    fixed = DepthNoiseParams(gp_std_range=(0.002, 0.002))
    s = np.std(add_gp_noise_to_xyz(xyz, rng, fixed)[30:, 30:] - xyz[30:, 30:])
    assert 0.001 < s < 0.003


def test_noisy_depth_combines_both_and_keeps_invalid() -> None:
    rng = np.random.default_rng(2)
    depth = np.full((48, 64), 0.8, dtype=np.float32)
    depth[:5] = np.nan
    depth[5, :10] = 0.0
    out = noisy_depth(depth, rng, DepthNoiseParams())
    assert out.shape == depth.shape and out.dtype == np.float32
    assert np.isnan(out[:5]).all() and np.isnan(out[5, :10]).all()
    assert np.isfinite(out[6:]).all() and np.abs(out[6:] - 0.8).max() < 0.1
    quiet = noisy_depth(depth, rng, DepthNoiseParams(apply_gamma=False, apply_gp=False))
    np.testing.assert_array_equal(np.isnan(quiet), np.isnan(out))
    np.testing.assert_allclose(quiet[6:], 0.8)
    with pytest.raises(ValueError):
        noisy_depth(np.ones((2, 3, 4)), rng, DepthNoiseParams())
    with pytest.raises(ValueError):
        DepthNoiseParams(gamma_shape=0.0)
