"""The active-stereo (D435-like) depth noise used by the segmentation-methods benchmark."""
import numpy as np
import pytest

from graspseg_ros.depth_noise import StereoNoiseParams, add_stereo_noise, stereo_shadow

FX = 615.0


def _box_scene(near=0.55, far=0.6, shape=(120, 160)):
    depth = np.full(shape, far, np.float64)
    depth[40:80, 60:100] = near
    return depth


def test_shadow_band_lies_left_of_a_near_box_with_the_disparity_width():
    depth = _box_scene()
    shadow = stereo_shadow(depth, FX, 0.05, 32)
    expected = FX * 0.05 * (1 / 0.55 - 1 / 0.6)  # 4.7 px
    row = shadow[60]
    assert not row[60:].any()  # the box itself and the right side stay visible
    band = np.flatnonzero(row)
    assert band.max() == 59 and abs(len(band) - expected) <= 1.0
    assert not shadow[10].any()  # a row without the box


def test_noise_grows_with_the_square_of_the_distance():
    rng = np.random.default_rng(0)
    params = StereoNoiseParams(shadow=False, edge_dropout=0.0, hole_fraction=0.0)
    stds = []
    for z in (0.5, 1.0):
        flat = np.full((200, 200), z)
        stds.append(float(np.nanstd(add_stereo_noise(flat, FX, rng, params) - z)))
    assert stds[0] == pytest.approx(0.5 ** 2 * 0.08 / (424.0 * 0.05), rel=0.2)
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.15)


def test_invalid_stays_invalid_and_edges_lose_pixels():
    rng = np.random.default_rng(1)
    depth = _box_scene()
    depth[0:5, 0:5] = np.nan
    depth[5, 5] = 0.0
    out = add_stereo_noise(depth, FX, rng, StereoNoiseParams(hole_fraction=0.0))
    assert out.dtype == np.float32 and np.isnan(out[0:5, 0:5]).all() and np.isnan(out[5, 5])
    assert np.isnan(out[60, 50:60]).sum() >= 4  # the shadow band
    assert np.isnan(out[40:80, 99:101]).any()  # the right edge loses some pixels to dropout
    assert np.isfinite(out[100:, :]).mean() > 0.99


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        StereoNoiseParams(baseline_m=0.0)
    with pytest.raises(ValueError):
        StereoNoiseParams(edge_dropout=1.5)
    with pytest.raises(ValueError):
        add_stereo_noise(np.ones((4, 4)), 0.0, np.random.default_rng(0))
