"""Tests of the UOIS training-data generator (sim_bridge.datasets.uois) and its reader
(graspseg_ros.segmentation.data)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from graspseg_ros.camera_model import CameraIntrinsics, backproject
from graspseg_ros.depth_noise import DepthNoiseParams
from graspseg_ros.segmentation.data import (BACKGROUND, OBJECT, TABLE, UOISDataset, augment_depth, augment_xyz,
                                            centre_offsets, decode_depth, encode_depth, list_shards, load_view,
                                            noisy_xyz, semantic_labels, write_npz_atomic)
from sim_bridge.objects import split_of
from sim_bridge.datasets.uois import GenerationParams, SceneRandomization, generate, main

TINY = dict(num_scenes=2, views_per_scene=2, width=96, height=72, seed=5, shard_size=2, split="train",
            randomization=SceneRandomization(num_objects=(1, 3), settle_time=1.0), progress=False)


def _shard_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("shard_*.npz"))}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("uois") / "train"
    report = generate(out, workers=1, **TINY)
    assert report.shards_written == 2 and report.shards_skipped == 0 and report.num_views == 4
    assert report.views_per_second > 0 and report.bytes_on_disk > 0
    return out


def _views(folder: Path) -> list:
    return [load_view(path, i) for path, n in list_shards(folder) for i in range(n)]


# ------------------------------------------------------------------------------------------------- generator
def test_manifest_counts_and_train_split_only(tiny: Path) -> None:
    info = json.loads((tiny / "manifest.json").read_text())
    assert info["complete"] and info["num_views"] == 4 and info["num_shards"] == 2
    assert [s["file"] for s in info["shards"]] == ["shard_00000.npz", "shard_00001.npz"]
    assert info["objects"]["split"] == "train" and info["objects"]["splits_of_used"] == ["train"]
    keys = info["objects"]["keys"]
    assert keys and all(split_of(k) == "train" for k in keys)
    views = _views(tiny)
    assert [(v.scene_id, v.view_id) for v in views] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for v in views:
        assert 1 <= len(v.object_keys) <= 3 and set(v.object_keys) <= set(keys)
        assert v.depth.shape == v.instances.shape == v.semantic.shape == (72, 96)
        assert v.intrinsics == CameraIntrinsics.realsense_d435(96, 72)
        assert v.rgb is None and v.camera_pose.shape == (7,)
        cam = v.meta["camera"]
        assert 0.35 <= cam["distance"] <= 1.0 and 0.0 <= cam["tilt_deg"] <= 40.0
        # The camera is above the table, at the sampled distance from its look-at point.
        assert np.isclose(np.linalg.norm(v.camera_pose[:3] - np.array(cam["target"])), cam["distance"], atol=1e-5)
        assert v.camera_pose[2] > 0.25


def test_same_seed_identical_files_whatever_the_workers(tiny: Path, tmp_path: Path) -> None:
    report = generate(tmp_path / "again", workers=2, **TINY)
    assert report.shards_written == 2
    assert _shard_bytes(tmp_path / "again") == _shard_bytes(tiny)
    assert (tmp_path / "again" / "manifest.json").read_bytes() == (tiny / "manifest.json").read_bytes()
    other = generate(tmp_path / "other", workers=1, **dict(TINY, seed=6))
    assert other.shards_written == 2
    a, b = load_view(tiny / "shard_00000.npz", 0), load_view(tmp_path / "other" / "shard_00000.npz", 0)
    assert not np.array_equal(np.nan_to_num(a.depth), np.nan_to_num(b.depth))


def test_resume_skips_finished_shards(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "resume"
    generate(out, workers=1, **TINY)
    before = _shard_bytes(out)
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("shard_*.npz")}
    again = generate(out, workers=1, **TINY)
    assert (again.shards_written, again.shards_skipped) == (0, 2)
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("shard_*.npz")} == mtimes
    (out / "shard_00001.npz").unlink()
    (out / "shard_00000.npz.tmp123").write_bytes(b"half-written")  # left over by a killed run
    partial = generate(out, workers=1, **TINY)
    assert (partial.shards_written, partial.shards_skipped) == (1, 1)
    assert _shard_bytes(out) == before and not list(out.glob("*.tmp*"))
    with pytest.raises(ValueError, match="other parameters"):
        generate(out, workers=1, **dict(TINY, seed=99))
    assert generate(out, workers=1, resume=False, **TINY).shards_written == 2


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match="multiple of views_per_scene"):
        GenerationParams(num_scenes=2, views_per_scene=3, shard_size=4)
    with pytest.raises(ValueError, match="split"):
        GenerationParams(num_scenes=2, split="everything")
    with pytest.raises(ValueError, match="objects_dir"):
        GenerationParams(num_scenes=2, source="dir")
    with pytest.raises(ValueError, match="num_objects"):
        SceneRandomization(num_objects=(0, 3))


def test_cli_writes_a_data_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["--out", str(tmp_path / "cli"), "--scenes", "1", "--views", "2", "--size", "64x48",
               "--workers", "1", "--shard-size", "2", "--max-objects", "2", "--no-progress"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["views"] == 2 and printed["shards_written"] == 1
    assert main(["--out", str(tmp_path / "bad"), "--scenes", "1", "--views", "3", "--shard-size", "4"]) == 2


# ------------------------------------------------------------------------------------------------- labels
def test_semantics_consistent_with_instances_and_depth(tiny: Path) -> None:
    for v in _views(tiny):
        valid = np.isfinite(v.depth)
        np.testing.assert_array_equal(v.semantic == OBJECT, v.instances > 0)
        assert np.all(v.semantic[~valid] == BACKGROUND) and np.all(v.instances[~valid] == 0)
        assert np.count_nonzero(v.semantic == TABLE) > 0.2 * v.semantic.size
        assert np.count_nonzero(v.instances) > 0
        assert set(np.unique(v.semantic).tolist()) <= {BACKGROUND, TABLE, OBJECT}
        assert v.instances.max() <= len(v.object_keys)
        # The table top is at z = 0 in the world: its points are there (camera pose + depth reproduce it).
        from graspseg_ros.camera_model import transform_points
        world = transform_points(backproject(v.depth, v.intrinsics), v.camera_pose[:3], v.camera_pose[3:])
        table_z = world[v.semantic == TABLE][:, 2]
        assert np.median(np.abs(table_z)) < 2e-3


def test_semantic_labels_unit() -> None:
    body = np.array([[0, 1, 1], [5, 1, 7]])
    depth = np.array([[1.0, 1.0, np.nan], [1.0, 1.0, 1.0]])
    inst = np.array([[0, 0, 0], [0, 0, 2]])
    np.testing.assert_array_equal(semantic_labels(body, depth, inst, table_body_id=1),
                                  [[BACKGROUND, TABLE, BACKGROUND], [BACKGROUND, TABLE, OBJECT]])
    with pytest.raises(ValueError):
        semantic_labels(body[:1], depth, inst, 1)


def test_centre_offsets_point_to_the_instance_mean(tiny: Path) -> None:
    for v in _views(tiny):
        xyz = backproject(v.depth, v.intrinsics)
        off = centre_offsets(xyz, v.instances)
        assert off.shape == xyz.shape and off.dtype == np.float32
        assert np.all(off[v.instances == 0] == 0)
        for k in np.unique(v.instances[v.instances > 0]):
            m = v.instances == k
            votes = xyz[m].astype(np.float64) + off[m]
            np.testing.assert_allclose(votes, np.broadcast_to(xyz[m].astype(np.float64).mean(axis=0), votes.shape),
                                       atol=1e-5)


def test_centre_offsets_unit() -> None:
    xyz = np.zeros((2, 3, 3))
    xyz[..., 0] = [[0.0, 1.0, 2.0], [3.0, np.nan, 5.0]]
    inst = np.array([[1, 1, 0], [2, 1, 2]])
    off = centre_offsets(xyz, inst)
    # Instance 1: valid points x = 0, 1 (the NaN point is ignored), mean 0.5; instance 2: x = 3, 5, mean 4.
    np.testing.assert_allclose(off[..., 0], [[0.5, -0.5, 0.0], [1.0, 0.0, -1.0]])
    assert np.all(off[..., 1:] == 0)
    with pytest.raises(ValueError):
        centre_offsets(xyz, inst.astype(float))
    with pytest.raises(ValueError):
        centre_offsets(xyz[..., :2], inst)


def test_depth_encoding_round_trip(tmp_path: Path) -> None:
    d = np.array([[0.5, np.nan], [1.23456, -1.0]], dtype=np.float32)
    back = decode_depth(encode_depth(d))
    assert np.isnan(back[0, 1]) and np.isnan(back[1, 1])
    np.testing.assert_allclose(back[[0, 1], [0, 0]], [0.5, 1.23456], atol=6e-5)
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    write_npz_atomic(a, {"x": np.arange(5), "s": np.array(["k"])})
    write_npz_atomic(b, {"x": np.arange(5), "s": np.array(["k"])})
    assert a.read_bytes() == b.read_bytes()
    with np.load(a) as npz:
        np.testing.assert_array_equal(npz["x"], np.arange(5))
    with pytest.raises(ValueError, match="object"):
        write_npz_atomic(tmp_path / "c.npz", {"o": np.array([{}], dtype=object)})
    assert not (tmp_path / "c.npz").exists() and not list(tmp_path.glob("*.tmp*"))


# ------------------------------------------------------------------------------------------------- augmentation
def test_augmentation_keeps_invalid_and_has_unit_mean_ratio(tiny: Path) -> None:
    v = load_view(tiny / "shard_00000.npz", 0)
    valid = np.isfinite(v.depth)
    rng = np.random.default_rng(0)
    params = DepthNoiseParams(gamma_shape=1000.0)
    ratios = []
    for _ in range(300):
        noisy = augment_depth(v.depth, rng, params)
        assert np.array_equal(np.isfinite(noisy), valid)
        ratios.append(float(np.mean(noisy[valid] / v.depth[valid])))
    ratios = np.asarray(ratios)
    assert abs(ratios.mean() - 1.0) < 0.005 and 0.01 < ratios.std() < 0.06  # gamma(1000): std 1/sqrt(1000)
    clean = backproject(v.depth, v.intrinsics)
    cloud = augment_xyz(clean, rng, DepthNoiseParams(gp_std_range=(0.002, 0.003)))
    assert np.array_equal(np.isfinite(cloud).all(axis=2), valid)
    diff = cloud[valid] - clean[valid]
    assert 0.0 < np.abs(diff).mean() < 0.01
    full = noisy_xyz(v.depth, v.intrinsics, rng)
    assert np.array_equal(np.isfinite(full).all(axis=2), valid) and not np.allclose(full[valid], clean[valid])


# ------------------------------------------------------------------------------------------------- dataset
def test_dataset_items(tiny: Path) -> None:
    train = UOISDataset(tiny, train=True)
    clean = UOISDataset(tiny, train=False)
    assert len(train) == len(clean) == 4
    item = train[3]
    shapes = {"xyz": ((3, 72, 96), torch.float32), "semantic": ((72, 96), torch.int64),
              "instances": ((72, 96), torch.int64), "offsets": ((3, 72, 96), torch.float32),
              "valid": ((72, 96), torch.bool), "intrinsics": ((4,), torch.float32), "index": ((), torch.int64)}
    for name, (shape, dtype) in shapes.items():
        assert tuple(item[name].shape) == shape and item[name].dtype == dtype, name
    view = load_view(tiny / "shard_00001.npz", 1)
    ref = clean[3]
    expected = np.nan_to_num(backproject(view.depth, view.intrinsics)).transpose(2, 0, 1)
    np.testing.assert_array_equal(ref["xyz"].numpy(), expected)
    np.testing.assert_array_equal(ref["valid"].numpy(), np.isfinite(view.depth))
    assert torch.all(item["xyz"][:, ~item["valid"]] == 0)
    # Inputs are noisy (and differ per access), targets are clean.
    assert not torch.allclose(item["xyz"], ref["xyz"])
    assert not torch.equal(train[3]["xyz"], train[3]["xyz"])
    torch.testing.assert_close(item["offsets"], ref["offsets"])
    torch.testing.assert_close(item["semantic"], ref["semantic"])
    seeded = UOISDataset(tiny, train=True, seed=7)
    torch.testing.assert_close(seeded[2]["xyz"], UOISDataset(tiny, train=True, seed=7)[2]["xyz"])
    batch = next(iter(torch.utils.data.DataLoader(train, batch_size=2)))
    assert tuple(batch["xyz"].shape) == (2, 3, 72, 96)
    with pytest.raises(IndexError):
        train[4]


def test_dataset_horizontal_flip_is_a_mirrored_camera(tiny: Path) -> None:
    flipped = UOISDataset(tiny, train=True, noise=None, hflip_prob=1.0)[1]
    ref = UOISDataset(tiny, train=False)[1]
    torch.testing.assert_close(flipped["semantic"], ref["semantic"].flip(-1))
    torch.testing.assert_close(flipped["instances"], ref["instances"].flip(-1))
    sign = torch.tensor([-1.0, 1.0, 1.0])[:, None, None]
    torch.testing.assert_close(flipped["xyz"], ref["xyz"].flip(-1) * sign)
    torch.testing.assert_close(flipped["offsets"], ref["offsets"].flip(-1) * sign)
    fx, fy, cx, cy = flipped["intrinsics"].tolist()
    assert cx == pytest.approx(96 - 1 - ref["intrinsics"][2].item())
    # The mirrored points still obey the pinhole model of the mirrored camera: u = fx X / Z + cx.
    xyz, valid = flipped["xyz"].numpy(), flipped["valid"].numpy()
    v_idx, u_idx = np.nonzero(valid)
    u = fx * xyz[0, v_idx, u_idx] / xyz[2, v_idx, u_idx] + cx
    np.testing.assert_allclose(u, u_idx, atol=1e-3)


def test_dataset_stereo_views_are_filled_and_differ_from_the_plain_noise(tiny: Path) -> None:
    from graspseg_ros.segmentation.data import stereo_camera_depth

    view = load_view(tiny / "shard_00000.npz", 0)
    holed = stereo_camera_depth(view.depth, view.intrinsics, np.random.default_rng(0))
    assert np.isnan(holed).sum() > np.isnan(view.depth).sum()  # shadows and dropouts at the objects' edges
    stereo = UOISDataset(tiny, train=True, seed=3, stereo_prob=1.0)[0]
    plain = UOISDataset(tiny, train=True, seed=3)[0]
    # the holes are filled as the segmenter fills them: every pixel with a clean point has an input point
    assert torch.equal(stereo["valid"], plain["valid"])
    assert not torch.allclose(stereo["xyz"], plain["xyz"])
    torch.testing.assert_close(stereo["offsets"], plain["offsets"])
    with pytest.raises(ValueError):
        UOISDataset(tiny, stereo_prob=1.5)
