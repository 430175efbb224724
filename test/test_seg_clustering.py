"""Adaptive clustering, the seeding baselines, Gaussian mean shift and the label clean-up."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from graspseg_ros.segmentation.clustering import (ClusteringConfig, adaptive_seeds, cluster, cluster_with_info,
                                                  distance_seeds, local_extrema_mask, mean_shift, merge_modes,
                                                  planar_offset_norm, random_seeds)
from graspseg_ros.segmentation.metrics import evaluate
from graspseg_ros.segmentation.postprocess import (PostprocessConfig, keep_largest_component, open_close,
                                                   postprocess, relabel_sequential, remove_small, resize_labels)

TABLE_Z = 0.7


def blob_scene(n_objects: int = 5, height: int = 120, width: int = 160, noise: float = 0.004, seed: int = 0):
    """Table at 0.7 m with ``n_objects`` discs raised above it (camera looking straight down), exact object centres
    and offsets (centre - point) with Gaussian noise of ``noise`` metres: votes form one tight blob per object."""
    rng = np.random.default_rng(seed)
    f = 615.0 * width / 640
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(u - (width - 1) / 2) / f, (v - (height - 1) / 2) / f, np.ones(u.shape)], axis=-1)
    z = np.full((height, width), TABLE_Z)
    instance = np.zeros((height, width), dtype=np.int32)
    placed: list[tuple[np.ndarray, float]] = []
    while len(placed) < n_objects:
        r = rng.uniform(0.03, 0.05)
        c = rng.uniform([-0.17, -0.11], [0.17, 0.11])
        if any(np.hypot(*(c - p)) < r + q + 0.015 for p, q in placed):
            continue
        placed.append((c, r))
        top = TABLE_Z - rng.uniform(0.03, 0.08)
        inside = (rays[..., 0] * top - c[0]) ** 2 + (rays[..., 1] * top - c[1]) ** 2 < r * r
        z[inside] = top
        instance[inside] = len(placed)
    xyz = (rays * z[..., None]).astype(np.float32)
    offsets = np.zeros_like(xyz)
    for k in range(1, n_objects + 1):
        m = instance == k
        offsets[m] = xyz[m].mean(axis=0) - xyz[m]
    offsets += (rng.normal(0.0, noise, xyz.shape) * (instance > 0)[..., None]).astype(np.float32)
    return xyz, instance, offsets


@pytest.fixture(scope="module")
def scene():
    return blob_scene()


def assert_recovers(labels: np.ndarray, instance: np.ndarray) -> None:
    result = evaluate(labels, instance)
    assert result["num_pred"] == result["num_gt"]
    assert result["overlap_F"] > 0.99, result


@pytest.mark.parametrize("seeding", ["adaptive", "distance", "random"])
def test_every_seeding_mode_recovers_the_objects(scene, seeding):
    xyz, instance, offsets = scene
    config = ClusteringConfig(seeding=seeding, num_seeds=100, min_cluster_pixels=20)
    labels = cluster(xyz, instance > 0, offsets, config)
    assert labels.dtype == np.int32 and labels.shape == instance.shape
    assert (labels[instance == 0] == 0).all()
    assert_recovers(labels, instance)


def test_adaptive_uses_few_seeds_and_fewer_with_bigger_kernel(scene):
    xyz, instance, offsets = scene
    counts = []
    for k in (5, 9, 13, 17):
        labels, info = cluster_with_info(xyz, instance > 0, offsets, ClusteringConfig(kernel_size=k,
                                                                                      min_cluster_pixels=20))
        assert_recovers(labels, instance)
        counts.append(info.num_seeds)
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts
    assert counts[-1] < counts[0]
    assert counts[-1] >= instance.max()  # at least one local minimum (the centre) per object
    assert counts[2] < 300


def test_local_extrema_hand_example():
    values = np.array([[0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0, 5.0]], dtype=np.float32)
    fg = np.array([[1, 1, 1, 1, 1, 1, 1, 0]], dtype=bool)  # the 5.0 is background and must not count
    np.testing.assert_array_equal(adaptive_seeds(values, fg, 3), [0, 3, 6])
    np.testing.assert_array_equal(np.flatnonzero(local_extrema_mask(values, fg, 7)), [0, 3, 6])
    # accepts tensors too
    np.testing.assert_array_equal(adaptive_seeds(torch.from_numpy(values), torch.from_numpy(fg), 3), [0, 3, 6])
    assert adaptive_seeds(values, np.zeros_like(fg), 3).size == 0
    with pytest.raises(ValueError, match="odd"):
        adaptive_seeds(values, fg, 4)


def test_planar_norm_uses_x_and_y_only():
    off = np.array([[[3.0, 4.0, 100.0]]], dtype=np.float32)
    assert planar_offset_norm(off)[0, 0] == pytest.approx(5.0)


def test_distance_seeds_are_farthest_points():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 3)).astype(np.float32)
    idx = distance_seeds(pts, 20, np.random.default_rng(0))
    assert len(set(idx.tolist())) == 20
    for s in range(1, 20):
        d = np.min(np.linalg.norm(pts[:, None] - pts[idx[:s]][None], axis=2), axis=1)
        assert d[idx[s]] == pytest.approx(d.max(), rel=1e-5)
    on_line = np.array([[0, 0, 0], [1, 0, 0], [4, 0, 0], [10, 0, 0]], dtype=np.float32)
    picks = distance_seeds(on_line, 3, np.random.default_rng(0))
    expected = {0: [0, 3, 2], 1: [1, 3, 2], 2: [2, 3, 0], 3: [3, 0, 2]}[int(picks[0])]
    assert picks.tolist() == expected
    assert len(distance_seeds(on_line, 10)) == 4


def test_random_seeds_are_distinct():
    idx = random_seeds(50, 30, np.random.default_rng(1))
    assert len(idx) == 30 and len(set(idx.tolist())) == 30 and idx.max() < 50
    assert len(random_seeds(5, 30)) == 5


def test_mean_shift_finds_blob_centres_and_is_differentiable():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.7], [0.15, 0.0, 0.7]], dtype=np.float32)
    votes = np.concatenate([c + rng.normal(0, 0.005, (300, 3)) for c in centres]).astype(np.float32)
    seeds = votes[[0, 50, 320, 599]]
    modes = mean_shift(votes, seeds, sigma=0.02, iterations=10)
    assert isinstance(modes, np.ndarray) and modes.shape == (4, 3)
    np.testing.assert_allclose(modes[:2], np.repeat(votes[:300].mean(0, keepdims=True), 2, 0), atol=2e-3)
    np.testing.assert_allclose(modes[2:], np.repeat(votes[300:].mean(0, keepdims=True), 2, 0), atol=2e-3)
    v = torch.from_numpy(votes).requires_grad_(True)
    out = mean_shift(v, v[[0, 320]], 0.02, 5)
    out.sum().backward()
    assert v.grad is not None and torch.isfinite(v.grad).all() and v.grad.abs().sum() > 0
    history = mean_shift(v.detach(), v.detach()[[0]], 0.02, 3, return_history=True)
    assert len(history) == 3
    early = mean_shift(votes, seeds, 0.02, 100, tolerance=1e-5)
    np.testing.assert_allclose(early, modes, atol=1e-3)


def test_mean_shift_far_seed_does_not_underflow():
    votes = np.zeros((10, 3), dtype=np.float32)
    modes = mean_shift(votes, np.array([[5.0, 0, 0]], dtype=np.float32), 0.02, 3)
    assert np.isfinite(modes).all()


def test_merge_modes_is_transitive():
    modes = np.array([[0, 0, 0], [0.04, 0, 0], [0.08, 0, 0], [1, 0, 0]], dtype=np.float32)
    centres, mapping = merge_modes(modes, 0.05)
    assert mapping.tolist() == [0, 0, 0, 1]
    np.testing.assert_allclose(centres, [[0.04, 0, 0], [1, 0, 0]], atol=1e-6)
    centres, mapping = merge_modes(modes, 0.01)
    assert len(centres) == 4
    assert merge_modes(np.zeros((0, 3)), 0.05)[0].shape == (0, 3)


def test_cluster_handles_empty_nan_and_small_clusters(scene):
    xyz, instance, offsets = scene
    assert not cluster(xyz, np.zeros(instance.shape, bool), offsets).any()
    sizes = np.bincount(instance.ravel())[1:]
    config = ClusteringConfig(min_cluster_pixels=int(sizes.min()) + 1)
    labels = cluster(xyz, instance > 0, offsets, config)
    assert labels.max() == len(sizes) - 1
    assert (labels[instance == 1 + int(np.argmin(sizes))] == 0).all()
    broken = xyz.copy()
    broken[instance == 1] = np.nan
    labels = cluster(broken, instance > 0, offsets, ClusteringConfig(min_cluster_pixels=20))
    assert (labels[instance == 1] == 0).all() and labels.max() == len(sizes) - 1
    with pytest.raises(ValueError, match="shape"):
        cluster(xyz, instance > 0, offsets[:10])


def test_config_validation():
    with pytest.raises(ValueError, match="seeding"):
        ClusteringConfig(seeding="kmeans")
    with pytest.raises(ValueError, match="odd"):
        ClusteringConfig(kernel_size=12)
    with pytest.raises(ValueError, match="sigma"):
        ClusteringConfig(sigma=0.0)


def test_postprocess_steps():
    labels = np.zeros((20, 20), dtype=np.int32)
    labels[1:9, 1:9] = 4
    labels[16:18, 16:18] = 4  # a second, small component of label 4
    labels[11:19, 1:9] = 9
    labels[15, 5] = 0  # a hole that closing fills
    labels[0, 19] = 2  # a 1-pixel speck that opening removes
    largest = keep_largest_component(labels)
    assert (largest[16:18, 16:18] == 0).all() and (largest[1:9, 1:9] == 4).all()
    small = remove_small(labels, 5)
    assert (small == 2).sum() == 0 and (small == 4).sum() == (labels == 4).sum()
    cleaned = open_close(labels, 3)
    assert cleaned[15, 5] == 9 and cleaned[0, 19] == 0
    assert (cleaned[1:9, 1:9] == 4).all() and (cleaned[11:19, 1:9] == 9).all()
    np.testing.assert_array_equal(np.unique(relabel_sequential(labels)), [0, 1, 2, 3])
    out = postprocess(labels, PostprocessConfig(), min_pixels=5)
    np.testing.assert_array_equal(np.unique(out), [0, 1, 2])
    assert (out[1:9, 1:9] == 1).all() and out[15, 5] == 2 and (out[16:18, 16:18] == 0).all()
    up = resize_labels(out.astype(np.uint16), (40, 40))
    assert up.shape == (40, 40) and up.dtype == np.uint16 and (up[::2, ::2] == out).all()


def test_closing_does_not_steal_pixels_of_another_instance():
    labels = np.zeros((12, 12), dtype=np.int32)
    labels[2:10, 2:6] = 1
    labels[2:10, 6:10] = 2
    labels[5, 6] = 1  # pixel of 1 inside 2: opening drops it, closing of 1 must not take 2's pixels
    out = open_close(labels, 3)
    assert (out[2:10, 7:10] == 2).all()
    assert set(np.unique(out[2:10, 2:6]).tolist()) == {1}


def test_seed_spacing_thins_seeds_in_vote_space_and_keeps_the_objects(scene):
    from graspseg_ros.segmentation.clustering import space_seeds

    votes = np.array([[0, 0, 0], [0.005, 0, 0], [0.03, 0, 0], [0.031, 0.001, 0], [0.1, 0, 0]], np.float32)
    assert space_seeds(votes, 0.02).tolist() == [0, 2, 4]  # greedy: each kept seed is >= 2 cm from the kept ones
    assert space_seeds(votes, 0.0).tolist() == [0, 1, 2, 3, 4]
    xyz, instance, offsets = scene
    full, info_full = cluster_with_info(xyz, instance > 0, offsets, ClusteringConfig(min_cluster_pixels=20))
    spaced, info_spaced = cluster_with_info(xyz, instance > 0, offsets,
                                            ClusteringConfig(min_cluster_pixels=20, seed_spacing=0.02))
    assert_recovers(spaced, instance)
    assert instance.max() <= info_spaced.num_seeds < info_full.num_seeds / 2
    with pytest.raises(ValueError):
        ClusteringConfig(seed_spacing=-0.01)


def test_vote_spread_hand_example():
    from graspseg_ros.segmentation.clustering import vote_spread

    votes = np.zeros((2, 3, 3), dtype=np.float32)
    votes[0, 1] = [0.03, 0, 0]  # 3 cm from its left, right and lower neighbours
    votes[1, 2] = [0, 0.004, 0]  # 4 mm from its left neighbour; its upper neighbour is not foreground
    fg = np.ones((2, 3), bool)
    fg[0, 2] = False
    np.testing.assert_allclose(vote_spread(votes, fg), [[0.03, 0.03, 0.0], [0.0, 0.03, 0.004]], atol=1e-7)
    with pytest.raises(ValueError, match="votes"):
        vote_spread(votes[..., :2], fg)


def test_weighted_mean_shift_ignores_zero_weight_votes():
    rng = np.random.default_rng(3)
    votes = np.concatenate([rng.normal(0, 0.004, (50, 3)), rng.normal(0.03, 0.004, (50, 3))]).astype(np.float32)
    seeds = np.array([[0.015, 0.015, 0.015]], np.float32)
    weights = np.r_[np.ones(50), np.zeros(50)].astype(np.float32)
    np.testing.assert_allclose(mean_shift(votes, seeds, 0.02, 10, weights=weights),
                               mean_shift(votes[:50], seeds, 0.02, 10), atol=1e-6)
    with pytest.raises(ValueError, match="weights"):
        mean_shift(votes, seeds, 0.02, 10, weights=weights[:10])


def bridged_pair(width: int = 60, height: int = 40, band: int = 8, separation: float = 0.06, seed: int = 0):
    """Two touching objects, A (left half) and B (right half), whose votes are exact (A at the origin, B
    ``separation`` away in x), except for a band of ``band`` pixels on each side of their border where every pixel votes
    for a random point between the centres, as a network unsure of the border does. Returns (xyz, foreground,
    offsets, truth)."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    xyz = np.stack([u * 0.002, v * 0.002, np.full(u.shape, 0.6)], axis=-1).astype(np.float32)
    truth = np.where(u < width // 2, 1, 2)
    centre_a, centre_b = np.array([0.0, 0.0, 0.6]), np.array([separation, 0.0, 0.6])
    votes = np.where((truth == 1)[..., None], centre_a, centre_b)
    border = np.abs(u - width // 2 + 0.5) < band
    votes[border] = centre_a + np.random.default_rng(seed).uniform(0, 1, (border.sum(), 1)) * (centre_b - centre_a)
    return xyz, np.ones(u.shape, bool), (votes - xyz).astype(np.float32), truth


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_density_spread_cuts_the_bridge_of_border_votes_between_two_objects(seed):
    xyz, fg, offsets, truth = bridged_pair(seed=seed)
    paper = ClusteringConfig(min_cluster_pixels=20)  # sigma 2 cm, merge radius 5 cm
    merged = cluster(xyz, fg, offsets, paper)
    assert merged.max() == 1  # the border votes fill the gap between the two modes, which then merge
    split = cluster(xyz, fg, offsets, replace(paper, density_spread=0.005))
    assert split.max() == 2
    assert evaluate(split, truth)["overlap_F"] > 0.8 > evaluate(merged, truth)["overlap_F"] + 0.2
    assert (split > 0).all()  # the unsteady votes leave the density, not the labels
    assert cluster(xyz, fg, offsets, replace(paper, density_spread=0.005, unsteady_weight=0.05)).max() == 2


def test_density_spread_keeps_every_vote_when_none_is_steady(scene):
    xyz, instance, offsets = scene  # 4 mm of noise on every vote: no two neighbouring votes within 0.1 mm
    base = ClusteringConfig(min_cluster_pixels=20)
    np.testing.assert_array_equal(cluster(xyz, instance > 0, offsets, replace(base, density_spread=1e-4)),
                                  cluster(xyz, instance > 0, offsets, base))
    assert_recovers(cluster(xyz, instance > 0, offsets, replace(base, density_spread=0.02)), instance)


def test_density_options_are_validated():
    for bad in (dict(density_spread=-0.001), dict(unsteady_weight=1.5), dict(density_spread=float("nan"))):
        with pytest.raises(ValueError):
            ClusteringConfig(**bad)


def test_depth_guided_upsampling_puts_the_label_border_on_the_depth_edge():
    from graspseg_ros.segmentation.postprocess import upsample_labels_by_depth

    # full resolution 8 x 8: an object (z = 0.5) on columns 0..2, table (z = 0.6) from column 3; the working
    # resolution (4 x 4, every second pixel) cannot place the border between columns 2 and 3
    xyz = np.zeros((8, 8, 3), np.float32)
    xyz[..., 0] = np.arange(8) * 0.004
    xyz[..., 2] = np.where(np.arange(8) < 3, 0.5, 0.6)
    small = xyz[::2, ::2].copy()
    labels = np.where(small[..., 2] < 0.55, 3, 0).astype(np.uint16)  # working columns 0, 1 -> full 0..3
    nearest = resize_labels(labels, (8, 8))
    assert (nearest[:, 3] == 3).all()  # nearest upsampling puts a table column into the object
    up = upsample_labels_by_depth(labels, small, xyz)
    np.testing.assert_array_equal(up, np.where(np.arange(8) < 3, 3, 0)[None, :].repeat(8, 0))
    assert up.dtype == np.uint16
    # an invalid full-resolution point keeps the nearest label; the same size is a copy
    xyz[0, 3] = np.nan
    assert upsample_labels_by_depth(labels, small, xyz)[0, 3] == 3
    np.testing.assert_array_equal(upsample_labels_by_depth(labels, small, small), labels)
    with pytest.raises(ValueError, match="xyz_small"):
        upsample_labels_by_depth(labels, small[:2], xyz)
    with pytest.raises(ValueError, match="radius"):
        upsample_labels_by_depth(labels, small, xyz, radius=0)
