"""Depth with holes, as a stereo camera gives it: the segmenter fills them before its net and keeps its objects."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.depth_noise import StereoNoiseParams, add_stereo_noise
from graspseg_ros.paths import weights_file
from graspseg_ros.segmentation.clustering import TUNED_CLUSTERING
from graspseg_ros.segmentation.metrics import evaluate
from graspseg_ros.segmentation.methods import DEFAULT_WEIGHTS
from graspseg_ros.segmentation.model import fill_invalid_nearest
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.table_plane import TablePlaneConfig


def test_fill_takes_the_nearest_valid_point():
    rng = np.random.default_rng(3)
    xyz = rng.uniform(0.2, 1.0, size=(30, 40, 3)).astype(np.float32)
    holes = rng.uniform(size=(30, 40)) < 0.1
    holes[5:12, 8:20] = True
    cloud = xyz.copy()
    cloud[holes] = np.nan
    filled = fill_invalid_nearest(cloud)
    assert np.isfinite(filled).all() and np.array_equal(filled[~holes], xyz[~holes])
    vr, vc = np.nonzero(~holes)
    for r, c in zip(*np.nonzero(holes)):
        dist = np.hypot(vr - r, vc - c)
        got = np.nonzero((xyz[vr, vc] == filled[r, c]).all(axis=1))[0]
        assert len(got) and dist[got].min() <= dist.min() + 0.5  # the mask-3 distance is approximate
    assert np.isnan(cloud).any()  # the input is not modified


def test_fill_leaves_complete_and_mostly_empty_clouds_alone():
    full = np.ones((4, 5, 3), np.float32)
    assert np.array_equal(fill_invalid_nearest(full), full)
    empty = np.full((4, 5, 3), np.nan, np.float32)
    empty[0, 0] = 1.0
    assert np.isnan(fill_invalid_nearest(empty)).sum() == empty.size - 3


@pytest.fixture(scope="module")
def view():
    from graspseg_benchmarks.segmentation import render_views

    return render_views(1, (320, 240), 4242, "test", None)[0]


def _segmenter(fill: bool) -> FastUOISSegmenter:
    return FastUOISSegmenter(weights_file(DEFAULT_WEIGHTS), clustering=TUNED_CLUSTERING, threads=1, bf16="fp32",
                             label_upsampling="depth", table_plane=TablePlaneConfig(), fill_invalid=fill)


def test_stereo_holes_do_not_lose_the_objects(view):
    xyz, truth = view
    z = xyz[..., 2].astype(np.float64)
    holed_z = add_stereo_noise(z, 307.5, np.random.default_rng(0), StereoNoiseParams(subpixel_px=0.0))
    holed = xyz.copy()
    holed[~np.isfinite(holed_z)] = np.nan
    assert 0.002 < np.isnan(holed[..., 2]).mean() < 0.05
    clean_f = evaluate(_segmenter(True).segment(xyz).labels.astype(np.int64), truth)["overlap_F"]
    filled_f = evaluate(_segmenter(True).segment(holed).labels.astype(np.int64), truth)["overlap_F"]
    unfilled_f = evaluate(_segmenter(False).segment(holed).labels.astype(np.int64), truth)["overlap_F"]
    # one 320x240 scene: clean 0.90, holes filled 0.84, holes left 0.72
    assert filled_f >= clean_f - 0.1, (clean_f, filled_f)
    assert filled_f >= unfilled_f + 0.05, (filled_f, unfilled_f)
