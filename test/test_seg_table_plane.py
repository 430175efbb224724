"""Table-plane fit (RANSAC) and the removal of object labels lying on it (graspseg_ros.segmentation.table_plane and
its step in FastUOISSegmenter)."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.segmentation.model import TABLE, SegmentationUNet, UNetConfig
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.table_plane import (Plane, TablePlaneConfig, enclosed_by_instance, fill_holes,
                                                    fit_table_plane, off_table)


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


def bowl_scene(gap: bool = False) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The table z = 0.6 seen straight down with a bowl-like object: a ring wall (radius 8-12 px, 5 cm high) around
    an inner bottom 3 mm above the table; the net's label covers the bowl and spills 2 px onto the table. With
    ``gap`` the wall is open on one side (a C), so it encloses nothing."""
    h, w = 48, 64
    xyz = np.zeros((h, w, 3), np.float32)
    xyz[..., 0], xyz[..., 1] = np.meshgrid(np.linspace(-0.2, 0.2, w), np.linspace(-0.15, 0.15, h))
    xyz[..., 2] = 0.6
    yy, xx = np.mgrid[:h, :w]
    radius = np.hypot(yy - 24, xx - 30)
    parts = {"wall": (radius >= 8) & (radius <= 12), "bottom": radius < 8, "spill": (radius > 12) & (radius <= 14)}
    if gap:
        parts["wall"] &= ~((abs(yy - 24) <= 2) & (xx > 30))
    xyz[parts["wall"], 2] = 0.55
    xyz[parts["bottom"], 2] = 0.597
    labels = (radius <= 14).astype(np.uint16)
    return xyz, labels, parts


TABLE_AT_60CM = Plane(np.array([0.0, 0.0, 1.0]), -0.6)


def test_an_instances_enclosed_inner_bottom_is_kept_and_its_spill_removed():
    xyz, labels, parts = bowl_scene()
    mask = labels > 0
    kept = off_table(xyz, mask, TABLE_AT_60CM, 0.005, labels)
    assert np.array_equal(kept, parts["wall"] | parts["bottom"])  # the inner bottom stays, the spill goes
    today = off_table(xyz, mask, TABLE_AT_60CM, 0.005)  # without the instances: every near pixel goes
    assert np.array_equal(today, parts["wall"])


def test_an_open_wall_encloses_nothing():
    xyz, labels, parts = bowl_scene(gap=True)
    kept = off_table(xyz, labels > 0, TABLE_AT_60CM, 0.005, labels)
    assert np.array_equal(kept, parts["wall"])


def test_enclosure_is_per_instance():
    """A flat false instance lying inside the bowl's hole is not enclosed by its own pixels: it goes; the bowl keeps
    its bottom around it."""
    xyz, labels, parts = bowl_scene()
    labels[22:27, 28:33] = 2  # inside the inner bottom
    kept = off_table(xyz, labels > 0, TABLE_AT_60CM, 0.005, labels)
    assert not kept[labels == 2].any()
    assert np.array_equal(kept, (parts["wall"] | parts["bottom"]) & (labels == 1))
    assert not enclosed_by_instance(labels, np.zeros_like(kept)).any()


def test_fill_holes_closes_a_wall_with_diagonal_steps():
    ring = np.zeros((7, 7), bool)
    for r, c in [(1, 3), (2, 2), (3, 1), (4, 2), (5, 3), (4, 4), (3, 5), (2, 4)]:  # a diamond: 8-connected only
        ring[r, c] = True
    filled = fill_holes(ring)
    assert filled[3, 3] and filled[2, 3] and filled[3, 2] and not filled[0, 0]
    assert np.array_equal(filled & ~ring, np.isin(np.arange(49).reshape(7, 7), [17, 23, 24, 25, 31]))
    assert np.array_equal(fill_holes(np.zeros((3, 3), bool)), np.zeros((3, 3), bool))


def test_off_table_checks_the_labels():
    xyz, labels, _ = bowl_scene()
    with pytest.raises(ValueError, match="same"):
        off_table(xyz, labels > 0, TABLE_AT_60CM, 0.005, labels[:-1])
    with pytest.raises(ValueError, match="integer"):
        enclosed_by_instance(labels.astype(np.float32), labels > 0)


@pytest.mark.parametrize("keep_enclosed", [True, False])
def test_segment_keeps_the_inner_bottom_unless_told_not_to(keep_enclosed):
    """segment() with a network that labels the whole bowl plus a spill: the table step keeps the inner bottom with
    keep_enclosed (the default), and removes it as before without."""
    from graspseg_ros.segmentation.model import OBJECT
    from graspseg_ros.segmentation.segmenter import NetworkOutput

    model = SegmentationUNet(UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32))
    xyz, labels, parts = bowl_scene()
    seg = FastUOISSegmenter(model, inference_size=(64, 48), threads=None, warmup_runs=0, min_cluster_fraction=None,
                            table_plane=TablePlaneConfig(min_points=100, keep_enclosed=keep_enclosed))
    bowl = labels > 0
    centre = xyz[bowl].mean(axis=0)

    def fake_network(small: np.ndarray) -> NetworkOutput:
        semantic = np.where(bowl, OBJECT, TABLE).astype(np.uint8)
        offsets = np.where(bowl[..., None], centre - small, 0.0).astype(np.float32)
        return NetworkOutput(small, semantic, offsets, bowl.copy())

    seg.run_network = fake_network
    result = seg.segment(xyz)
    assert result.num_instances == 1
    expected = parts["wall"] | parts["bottom"] if keep_enclosed else parts["wall"]
    assert np.array_equal(result.labels > 0, expected)
    assert (result.semantic[parts["bottom"]] == (OBJECT if keep_enclosed else TABLE)).all()


def test_the_methods_setting_reaches_the_table_step(monkeypatch):
    from graspseg_ros import registry
    from graspseg_ros.segmentation import segmenter

    made = {}
    monkeypatch.setattr(segmenter, "FastUOISSegmenter", lambda *args, **kwargs: made.update(kwargs))
    for value in (True, False):
        registry.choice("segmentation", {"segmentation.table_keep_enclosed": value}).build()
        assert made["table_plane"].keep_enclosed is value
    assert TablePlaneConfig().keep_enclosed
