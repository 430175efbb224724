"""U-Net shapes, bf16 inference, checkpoints, input preparation and the segmentation pipeline."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspseg_ros.segmentation.clustering import ClusteringConfig
from graspseg_ros.segmentation.metrics import evaluate
from graspseg_ros.checkpoints import CheckpointError
from graspseg_ros.segmentation.model import (OBJECT, TABLE, SegmentationUNet, UNetConfig,
                                             count_parameters, load_model, prepare_input, resize_cloud, save_model)
from graspseg_ros.segmentation.segmenter import (FastUOISSegmenter, NetworkOutput, SegmentationResult, Segmenter)

SMALL = UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32)


@pytest.fixture(scope="module")
def small_model():
    torch.manual_seed(0)
    return SegmentationUNet(SMALL).eval()


@pytest.mark.parametrize("height,width", [(37, 53), (24, 32), (1, 1)])
def test_output_shapes_for_any_size(small_model, height, width):
    with torch.no_grad():
        logits, offsets = small_model(torch.randn(2, 3, height, width))
    assert logits.shape == (2, 3, height, width) and offsets.shape == (2, 3, height, width)
    assert logits.dtype == torch.float32 and offsets.dtype == torch.float32


def test_default_config_size_and_validation():
    model = SegmentationUNet()
    assert UNetConfig().channels() == (16, 32, 64, 128, 128)
    assert 1.0e6 < count_parameters(model) < 1.5e6
    with pytest.raises(ValueError, match="groups"):
        UNetConfig(base_channels=6, groups=4)
    with pytest.raises(ValueError):
        UNetConfig(depth=0)
    with pytest.raises(ValueError, match=r"\[B, 3, H, W\]"):
        model(torch.zeros(3, 8, 8))


def test_bf16_channels_last_inference_matches_fp32(small_model):
    x = torch.randn(1, 3, 30, 44)
    with torch.inference_mode():
        ref_logits, ref_off = small_model(x)
        model_cl = SegmentationUNet(SMALL).eval()
        model_cl.load_state_dict(small_model.state_dict())
        model_cl = model_cl.to(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            logits, off = model_cl(x.contiguous(memory_format=torch.channels_last))
    assert logits.dtype == torch.float32 and off.dtype == torch.float32  # heads run in float32
    assert torch.isfinite(logits).all() and torch.isfinite(off).all()
    corr = np.corrcoef(off.flatten().numpy(), ref_off.flatten().numpy())[0, 1]
    assert corr > 0.98
    assert (logits - ref_logits).abs().max() < 0.2 * ref_logits.abs().max() + 0.05


def test_save_load_round_trip(tmp_path, small_model):
    path = tmp_path / "sub" / "seg.pt"
    save_model(path, small_model, SMALL, {"input_size": [320, 240], "note": "test", "steps": 3})
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"state_dict", "config", "metadata"}
    model, metadata = load_model(path)
    assert metadata == {"input_size": [320, 240], "note": "test", "steps": 3}
    assert model.config == SMALL and not model.training
    x = torch.randn(1, 3, 16, 24)
    with torch.no_grad():
        for a, b in zip(model(x), small_model(x)):
            torch.testing.assert_close(a, b)


def test_checkpoint_errors(tmp_path, small_model):
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"this is not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_model(garbage)
    wrong_keys = tmp_path / "keys.pt"
    torch.save({"weights": small_model.state_dict()}, wrong_keys)
    with pytest.raises(CheckpointError, match="lacks keys"):
        load_model(wrong_keys)
    mismatch = tmp_path / "mismatch.pt"
    torch.save({"state_dict": small_model.state_dict(), "config": {"base_channels": 16}, "metadata": {}}, mismatch)
    with pytest.raises(CheckpointError, match="do not match"):
        load_model(mismatch)
    bad_config = tmp_path / "config.pt"
    torch.save({"state_dict": {}, "config": {"colour": 3}, "metadata": {}}, bad_config)
    with pytest.raises(CheckpointError, match="config"):
        load_model(bad_config)
    with pytest.raises(ValueError, match="weights_only"):
        save_model(tmp_path / "x.pt", small_model, metadata={"path": tmp_path})
    assert issubclass(CheckpointError, ValueError)


def test_prepare_input_and_resize_cloud():
    xyz = np.arange(4 * 6 * 3, dtype=np.float32).reshape(4, 6, 3)
    xyz[1, 2] = [np.nan, 0.0, 1.0]
    t = prepare_input(xyz)
    assert t.shape == (1, 3, 4, 6) and torch.isfinite(t).all()
    assert (t[0, :, 1, 2] == 0).all() and t[0, 2, 0, 1] == xyz[0, 1, 2]
    np.testing.assert_array_equal(resize_cloud(xyz, (3, 2), "nearest"), xyz[::2, ::2])
    area = resize_cloud(xyz, (3, 2), "area")
    np.testing.assert_allclose(area[0, 0], xyz[:2, :2].reshape(-1, 3).mean(0))
    np.testing.assert_allclose(area[0, 1], xyz[[0, 0, 1], [2, 3, 3]].mean(0))  # the NaN pixel is left out
    assert resize_cloud(xyz, (5, 3), "nearest").shape == (3, 5, 3)
    with pytest.raises(ValueError):
        resize_cloud(xyz, (3, 2), "bicubic")


def table_scene(height=60, width=80):
    """Organised cloud of a table at 0.7 m with two boxes, and the matching perfect network output."""
    f = 615.0 * width / 640
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    z = np.full((height, width), 0.7, dtype=np.float32)
    instance = np.zeros((height, width), dtype=np.int32)
    instance[10:30, 10:30] = 1
    instance[35:55, 45:70] = 2
    z[instance > 0] = 0.62
    xyz = np.stack([(u - width / 2) / f * z, (v - height / 2) / f * z, z], axis=-1).astype(np.float32)
    offsets = np.zeros_like(xyz)
    for k in (1, 2):
        offsets[instance == k] = xyz[instance == k].mean(0) - xyz[instance == k]
    semantic = np.where(instance > 0, OBJECT, TABLE).astype(np.uint8)
    return xyz, instance, offsets, semantic


def test_segmenter_pipeline_with_random_weights(tmp_path, small_model):
    path = tmp_path / "seg.pt"
    save_model(path, small_model, metadata={"input_size": [40, 30]})
    seg = FastUOISSegmenter(path, threads=None, warmup_runs=1)
    assert seg.inference_size == (40, 30)
    assert seg.clustering.min_cluster_pixels == round(500 / (640 * 480) * 40 * 30)
    xyz, _, _, _ = table_scene()
    xyz[0, :5] = np.nan
    result = seg.segment(xyz)
    assert isinstance(seg, Segmenter) and isinstance(result, SegmentationResult)
    assert result.labels.shape == (60, 80) and result.labels.dtype == np.uint16
    assert result.semantic.shape == (60, 80) and result.semantic.dtype == np.uint8
    assert set(result.timings) >= {"network", "clustering", "postprocess"}
    assert all(v >= 0 for v in result.timings.values())
    assert result.num_instances == int(result.labels.max())
    with pytest.raises(ValueError, match="organised cloud"):
        seg.segment(xyz[..., :2])
    seg_bf = FastUOISSegmenter(small_model, inference_size=(40, 30), bf16=True, threads=None, warmup_runs=0)
    assert seg_bf.segment(xyz).labels.shape == (60, 80)
    seg_depth = FastUOISSegmenter(small_model, inference_size=(40, 30), threads=None, warmup_runs=0,
                                  label_upsampling="depth")
    depth_labels = seg_depth.segment(xyz).labels
    assert depth_labels.shape == (60, 80) and depth_labels.dtype == np.uint16
    with pytest.raises(ValueError, match="label_upsampling"):
        FastUOISSegmenter(small_model, threads=None, warmup_runs=0, label_upsampling="bilinear")
    # 2 ** depth = 8: a working size off that multiple is padded by the net (the node warns about it)
    assert seg.padded and not FastUOISSegmenter(small_model, inference_size=(40, 32), threads=None,
                                                warmup_runs=0).padded


@pytest.mark.parametrize("seeding", ["adaptive", "distance"])
def test_segmenter_clusters_a_perfect_network_output(small_model, seeding):
    xyz, instance, offsets, semantic = table_scene()
    seg = FastUOISSegmenter(small_model, inference_size=(80, 60), threads=None, warmup_runs=0,
                            clustering=ClusteringConfig(seeding=seeding, kernel_size=7))
    output = NetworkOutput(xyz, semantic, offsets, semantic == OBJECT)
    labels, info = seg.instances_from_output(output)
    assert info["num_seeds"] > 0 and info["clustering_ms"] >= 0
    result = evaluate(labels, instance)
    assert result["overlap_F"] == pytest.approx(1.0) and result["num_pred"] == 2
