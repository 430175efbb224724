"""Table-plane fit (RANSAC) and the removal of object labels lying on it (graspseg_ros.segmentation.table_plane and
its step in FastUOISSegmenter)."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.segmentation.model import TABLE, SegmentationUNet, UNetConfig
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.table_plane import Plane, TablePlaneConfig, fit_table_plane, off_table


def tilted_plane_points(n: int, rng: np.random.Generator, noise_m: float = 0.001) -> tuple[np.ndarray, np.ndarray,
                                                                                             float]:
    """Points of the plane n.p + d = 0 seen by a camera 0.6 m away and tilted 25 degrees, with normal noise."""
    tilt = np.deg2rad(25.0)
    normal = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    offset = 0.6
    u, v = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)
    a = np.array([1.0, 0.0, 0.0])
    b = np.cross(normal, a)
    points = -offset * normal + u[:, None] * a + v[:, None] * b + rng.normal(0, noise_m, n)[:, None] * normal
    return points, normal, offset


def test_ransac_finds_the_plane_among_outliers_and_is_deterministic():
    rng = np.random.default_rng(0)
    points, normal, offset = tilted_plane_points(4000, rng)
    outliers = rng.uniform(-0.3, 0.3, (1500, 3)) + np.array([0.0, 0.0, 0.5])  # 27 % clutter off the plane
    cloud = np.concatenate([points, outliers, np.full((10, 3), np.nan)])
    plane = fit_table_plane(cloud)
    assert plane is not None
    sign = np.sign(plane.normal @ normal)
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ normal)))) < 0.5
    assert abs(sign * plane.offset - offset) < 0.002
    assert plane.inliers > 0.5 * TablePlaneConfig().max_points
    again = fit_table_plane(cloud)
    assert np.array_equal(again.normal, plane.normal) and again.offset == plane.offset
    np.testing.assert_allclose(plane.distance(points[:50]), 0.0, atol=0.005)


def test_no_plane_when_too_few_points_or_none_dominates():
    rng = np.random.default_rng(1)
    points, _, _ = tilted_plane_points(100, rng)
    assert fit_table_plane(points) is None  # fewer than min_points
    assert fit_table_plane(np.full((500, 3), np.nan)) is None
    assert fit_table_plane(rng.uniform(-0.5, 0.5, (3000, 3))) is None  # a box of random points: no dominant plane
    assert fit_table_plane(points, TablePlaneConfig(min_points=50)) is not None


@pytest.mark.parametrize("bad", [dict(margin_m=-0.001), dict(inlier_m=0.0), dict(iterations=0),
                                 dict(min_points=2), dict(min_inlier_fraction=1.5), dict(margin_m=float("nan"))])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        TablePlaneConfig(**bad)


def test_off_table_drops_only_the_points_near_the_plane():
    plane = Plane(np.array([0.0, 0.0, 1.0]), -0.5)  # z = 0.5 m
    xyz = np.zeros((2, 3, 3), np.float32)
    xyz[..., 2] = [[0.5, 0.497, 0.49], [0.47, np.nan, 0.503]]
    mask = np.array([[True, True, True], [True, True, False]])
    kept = off_table(xyz, mask, plane, 0.005)
    assert kept.tolist() == [[False, False, True], [True, True, False]]  # NaN point kept; unmasked pixel stays out
    assert off_table(xyz, mask, plane, 0.0).tolist() == mask.tolist()
    assert off_table(xyz, mask, None, 0.005).tolist() == mask.tolist()


def table_scene() -> tuple[np.ndarray, np.ndarray]:
    """A 0.6 m deep table (z = 0.6) seen straight down, a 4 cm high box on it, labels of a net whose box mask spills
    two pixels onto the table, and a second 'instance' lying entirely on the table."""
    h, w = 40, 60
    xyz = np.zeros((h, w, 3), np.float32)
    xyz[..., 0], xyz[..., 1] = np.meshgrid(np.linspace(-0.2, 0.2, w), np.linspace(-0.15, 0.15, h))
    xyz[..., 2] = 0.6
    xyz[10:20, 10:25, 2] = 0.56
    labels = np.zeros((h, w), np.uint16)
    labels[8:22, 8:27] = 1  # box + spill
    labels[30:35, 40:50] = 2  # a false instance: flat on the table
    labels[25:28, 5:8] = 3
    xyz[25:28, 5:8, 2] = 0.58
    return xyz, labels


def test_segmenter_removes_table_pixels_and_renumbers():
    model = SegmentationUNet(UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32))
    xyz, labels = table_scene()
    seg = FastUOISSegmenter(model, inference_size=(60, 40), threads=None, warmup_runs=0,
                            table_plane=TablePlaneConfig(min_points=100))
    semantic = np.full(labels.shape, 2, np.uint8)
    plane = fit_table_plane(xyz[labels == 0], seg.table_plane)
    out = seg.remove_table(labels, xyz, plane, 0.005, semantic)
    assert out.dtype == np.uint16
    assert set(np.unique(out)) == {0, 1, 2}  # the flat instance is gone, the third renumbered 2
    assert np.array_equal((out == 1), (xyz[..., 2] == np.float32(0.56)))  # the box exactly, spill removed
    assert np.array_equal(out == 2, labels == 3)
    assert (semantic[(labels > 0) & (out == 0)] == TABLE).all() and (semantic[out > 0] == 2).all()
    # off: the segmenter's default, or a zero margin
    assert FastUOISSegmenter(model, inference_size=(60, 40), threads=None, warmup_runs=0).table_plane is None
    assert FastUOISSegmenter(model, inference_size=(60, 40), threads=None, warmup_runs=0,
                             table_plane=TablePlaneConfig(margin_m=0.0)).table_plane is None


def test_segment_runs_the_removal_end_to_end():
    """segment() with a network whose object mask spills onto the table: the spill is gone from the labels."""
    from graspseg_ros.segmentation.model import OBJECT
    from graspseg_ros.segmentation.segmenter import NetworkOutput

    model = SegmentationUNet(UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32))
    xyz, labels = table_scene()
    seg = FastUOISSegmenter(model, inference_size=(60, 40), threads=None, warmup_runs=0, min_cluster_fraction=None,
                            table_plane=TablePlaneConfig(min_points=100))
    box = labels == 1  # box + a 2-pixel spill onto the table
    centre = xyz[10:20, 10:25].reshape(-1, 3).mean(axis=0)

    def fake_network(small: np.ndarray) -> NetworkOutput:
        semantic = np.where(box, OBJECT, TABLE).astype(np.uint8)
        offsets = np.where(box[..., None], centre - small, 0.0).astype(np.float32)
        return NetworkOutput(small, semantic, offsets, box.copy())

    seg.run_network = fake_network
    with_removal = seg.segment(xyz)
    seg.table_plane = None
    without = seg.segment(xyz)
    assert without.num_instances == 1 and (without.labels > 0).sum() == box.sum()  # the spill, as the net said
    assert with_removal.num_instances == 1
    assert np.array_equal(with_removal.labels > 0, xyz[..., 2] == np.float32(0.56))  # only the box's top
    assert (with_removal.semantic[box & (with_removal.labels == 0)] == TABLE).all()


def test_fit_on_an_organised_cloud_with_a_mask():
    xyz, labels = table_scene()
    plane = fit_table_plane(xyz, TablePlaneConfig(min_points=100), mask=labels == 0)
    assert plane is not None and abs(abs(plane.normal[2]) - 1.0) < 1e-6 and abs(abs(plane.offset) - 0.6) < 1e-5
    assert fit_table_plane(xyz, TablePlaneConfig(min_points=100), mask=np.zeros_like(labels, bool)) is None
    with pytest.raises(ValueError, match="mask"):
        fit_table_plane(xyz, mask=labels[:-1] == 0)
