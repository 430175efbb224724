"""The segmenter's oneDNN-fused network graph (graspseg_ros.runtime.fused_graph): same outputs as the eager net,
chosen only where it is safe (a checkpoint loaded here, float32), refused or skipped otherwise."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import graspseg_ros.segmentation.segmenter as segmenter_module
from graspseg_ros.runtime.fused_graph import fuse_for_cpu
from graspseg_ros.segmentation.model import SegmentationUNet, UNetConfig, save_model
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter

SMALL = UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32)


@pytest.fixture()
def checkpoint(tmp_path):
    torch.manual_seed(0)
    model = SegmentationUNet(SMALL)
    with torch.no_grad():  # non-trivial GroupNorm affine parameters, so a wrong fusion would show
        for module in model.modules():
            if isinstance(module, torch.nn.GroupNorm):
                module.weight.uniform_(0.5, 1.5)
                module.bias.uniform_(-0.2, 0.2)
    path = tmp_path / "net.pt"
    save_model(path, model, metadata={"inference_size": [64, 48]})
    return path


def scene(height: int = 96, width: int = 128) -> np.ndarray:
    rng = np.random.default_rng(1)
    v, u = np.mgrid[0:height, 0:width]
    z = np.full((height, width), 0.6, np.float32)
    z[20:50, 30:60] = 0.55
    z[60:80, 80:110] = 0.57
    xyz = np.stack([(u - width / 2) * z / 100.0, (v - height / 2) * z / 100.0, z], axis=-1).astype(np.float32)
    xyz += rng.normal(0, 0.001, xyz.shape).astype(np.float32)
    xyz[0:4, 0:6] = np.nan
    return xyz


def test_auto_fuses_a_loaded_checkpoint_and_matches_the_eager_net(checkpoint):
    fused = FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, bf16=False)
    eager = FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, bf16=False, network_graph="eager")
    assert fused.network_graph_used == "fused" and eager.network_graph_used == "eager"
    assert fused.network_graph_note == ""
    small = fused.preprocess(scene())
    x = torch.from_numpy(np.ascontiguousarray(np.nan_to_num(small).transpose(2, 0, 1)))[None]
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        for a, b in zip(fused._net(x), eager.model(x)):
            torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
    a, b = fused.segment(scene()), eager.segment(scene())
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.semantic, b.semantic)


def test_a_padded_working_size_is_fused_correctly(checkpoint):
    """60x40 is not a multiple of 8: the traced graph keeps the padding and the crop back."""
    fused = FastUOISSegmenter(checkpoint, inference_size=(60, 40), threads=None, warmup_runs=0, bf16=False)
    eager = FastUOISSegmenter(checkpoint, inference_size=(60, 40), threads=None, warmup_runs=0, bf16=False,
                              network_graph="eager")
    assert fused.padded and fused.network_graph_used == "fused"
    out_f, out_e = fused.run_network(fused.preprocess(scene())), eager.run_network(eager.preprocess(scene()))
    assert out_f.semantic.shape == (40, 60)
    np.testing.assert_allclose(out_f.offsets, out_e.offsets, atol=1e-5)
    assert (out_f.semantic == out_e.semantic).mean() > 0.999


def test_a_module_passed_in_runs_eagerly_unless_asked(checkpoint):
    """A module may still be trained (the trainer's validation): 'auto' must not copy its weights into a graph."""
    model = SegmentationUNet(SMALL)
    seg = FastUOISSegmenter(model, inference_size=(64, 48), threads=None, warmup_runs=0, bf16=False)
    assert seg.network_graph_used == "eager" and seg._net is seg.model
    asked = FastUOISSegmenter(model, inference_size=(64, 48), threads=None, warmup_runs=0, bf16=False,
                              network_graph="fused")
    assert asked.network_graph_used == "fused"


def test_bf16_and_bad_values_are_refused_or_run_eagerly(checkpoint):
    assert FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, bf16=True).network_graph_used == "eager"
    with pytest.raises(ValueError, match="float32"):
        FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, bf16=True, network_graph="fused")
    with pytest.raises(ValueError, match="network_graph"):
        FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, network_graph="jit")
    with pytest.raises(ValueError, match="float32"):
        fuse_for_cpu(SegmentationUNet(SMALL), torch.zeros(1, 3, 16, 16, dtype=torch.bfloat16))


def test_auto_falls_back_to_eager_when_tracing_fails(checkpoint, monkeypatch):
    def broken(module, example):
        raise RuntimeError("cannot trace this")

    monkeypatch.setattr(segmenter_module, "fuse_for_cpu", broken)
    seg = FastUOISSegmenter(checkpoint, threads=None, warmup_runs=1, bf16=False)
    assert seg.network_graph_used == "eager" and "cannot trace this" in seg.network_graph_note
    assert seg.segment(scene()).labels.shape == (96, 128)
    with pytest.raises(RuntimeError, match="cannot trace"):
        FastUOISSegmenter(checkpoint, threads=None, warmup_runs=0, bf16=False, network_graph="fused")
