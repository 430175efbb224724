"""The grasp net crop by crop with a fused encoder (`graspseg_ros.grasping.net_graph`, ``network_graph``)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig, inference_copy, save_model
from graspseg_ros.grasping.net_graph import PerCropFusedNet

SMALL = dict(channels=(4, 8, 8, 16), num_residual=1)


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def _trained_looking(config: GraspNetConfig, seed: int) -> GraspNet:
    """A net with random weights and BatchNorm statistics (folding them must matter)."""
    torch.manual_seed(seed)
    net = GraspNet(config)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    return net.eval()


@pytest.mark.parametrize("angle_bins,skips", [(0, True), (6, True), (6, False)])
def test_crop_by_crop_with_the_fused_encoder_gives_the_batch_maps(angle_bins, skips):
    net = inference_copy(_trained_looking(GraspNetConfig(**SMALL, angle_bins=angle_bins, skips=skips), angle_bins))
    fused = PerCropFusedNet(net, 64)
    x = torch.rand(3, 1, 64, 64).contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        expected, got = net(x), fused(x)
        single = fused(x[1:2])
    assert type(got) is type(expected)
    for a, b, c in zip(expected, got, single):
        assert a.shape == b.shape
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(c, a[1:2], rtol=1e-5, atol=1e-5)
    other = torch.rand(2, 1, 32, 40)  # not the graph's crop size: the net itself runs
    with torch.inference_mode():
        for a, b in zip(net(other), fused(other)):
            torch.testing.assert_close(b, a)


def test_what_the_fused_graph_refuses():
    net = inference_copy(_trained_looking(GraspNetConfig(**SMALL), 0))
    with pytest.raises(ValueError, match="multiple of 8"):
        PerCropFusedNet(net, 60)
    with pytest.raises(ValueError, match="float32"):
        PerCropFusedNet(inference_copy(_trained_looking(GraspNetConfig(**SMALL), 0), torch.bfloat16), 64)
    with pytest.raises(ValueError, match="GraspNet"):
        PerCropFusedNet(torch.nn.Conv2d(1, 4, 3), 64)


def test_the_detector_fuses_checkpoints_in_float32_by_default_and_the_maps_stay(tmp_path):
    path = tmp_path / "net.pt"
    save_model(path, _trained_looking(GraspNetConfig(**SMALL, angle_bins=6), 1))
    auto = GraspNetMaps(path, crop_size=64, threads=1, bf16="fp32", warmup_runs=1)
    eager = GraspNetMaps(path, crop_size=64, threads=1, bf16="fp32", warmup_runs=0, network_graph="eager")
    assert (auto.network_graph_used, auto.network_graph_note) == ("fused", "")
    assert eager.network_graph_used == "eager"
    batch = torch.rand(4, 1, 64, 64)
    for flips in (1, 2):
        auto.test_time_flips = eager.test_time_flips = flips
        for a, b in zip(auto.run_network(batch), eager.run_network(batch)):
            for name in ("quality", "cos2", "sin2", "width"):
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-5)
    # a module handed in (e.g. one being trained) runs as it is under 'auto'; 'fused' insists
    in_memory = GraspNetMaps(GraspNet(GraspNetConfig(**SMALL)), crop_size=64, threads=1, bf16="fp32",
                              warmup_runs=0)
    assert in_memory.network_graph_used == "eager"
    forced = GraspNetMaps(GraspNet(GraspNetConfig(**SMALL)), crop_size=64, threads=1, bf16="fp32", warmup_runs=0,
                           network_graph="fused")
    assert forced.network_graph_used == "fused"
    # where it cannot be built: 'auto' says why and runs the batch eagerly, 'fused' is an error
    odd = GraspNetMaps(path, crop_size=60, threads=1, bf16="fp32", warmup_runs=0)
    assert odd.network_graph_used == "eager" and "multiple of 8" in odd.network_graph_note
    with pytest.raises(ValueError, match="multiple of 8"):
        GraspNetMaps(path, crop_size=60, threads=1, bf16="fp32", warmup_runs=0, network_graph="fused")
    bf16 = GraspNetMaps(path, crop_size=64, threads=1, bf16="bf16", warmup_runs=0)
    assert bf16.network_graph_used == "eager" and "float32 only" in bf16.network_graph_note
    with pytest.raises(ValueError, match="float32 only"):
        GraspNetMaps(path, crop_size=64, threads=1, bf16="bf16", warmup_runs=0, network_graph="fused")
    with pytest.raises(ValueError, match="network_graph"):
        GraspNetMaps(path, crop_size=64, threads=1, warmup_runs=0, network_graph="jit")
