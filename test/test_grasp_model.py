"""Grasp net: output shapes, input normalisation, loss, checkpoints, fused inference copy."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspseg_ros.grasping.grasp_maps import angle_bin_centres, angle_bin_of
from graspseg_ros.grasping.model import (BinnedGraspNetOutput, CheckpointError, GraspNetOutput, GraspNet,
                                         GraspNetConfig, binned_output, grasp_loss, inference_copy, load_model,
                                         normalise_depth, prepare_depth_input, quality_logits, save_model)

SMALL = GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1)


@pytest.fixture(autouse=True)
def _threads():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.mark.parametrize("size", [(33, 47), (224, 224), (9, 64)])
def test_output_maps_have_input_size(size):
    net = GraspNet(SMALL).eval()
    with torch.no_grad():
        out = net(torch.randn(2, 1, *size))
    assert isinstance(out, GraspNetOutput)
    for tensor in out:
        assert tensor.shape == (2, 1, *size)
        assert tensor.dtype == torch.float32
    assert 0.0 <= float(out.quality_prob().min()) and float(out.quality_prob().max()) <= 1.0


def test_rgbd_input_and_wrong_channels():
    net = GraspNet(GraspNetConfig(in_channels=4, channels=(4, 8, 8, 8), num_residual=0)).eval()
    depth = np.full((20, 30), 0.6, np.float32)
    rgb = np.zeros((20, 30, 3), np.uint8)
    x = prepare_depth_input(depth, rgb)
    assert x.shape == (1, 4, 20, 30)
    assert torch.allclose(x[0, 1:], torch.full((3, 20, 30), -0.5))
    with torch.no_grad():
        assert net(x).width.shape == (1, 1, 20, 30)
    with pytest.raises(ValueError, match="expected input"):
        net(torch.zeros(1, 1, 20, 30))


def test_default_size_is_small():
    net = GraspNet()
    n = sum(p.numel() for p in net.parameters())
    assert 0.3e6 < n < 1.2e6


def test_config_validation_and_round_trip():
    with pytest.raises(ValueError, match="in_channels"):
        GraspNetConfig(in_channels=3)
    with pytest.raises(ValueError, match="channels"):
        GraspNetConfig(channels=(8, 8, 8))
    with pytest.raises(ValueError, match="max_width_px"):
        GraspNetConfig(max_width_px=0)
    with pytest.raises(ValueError, match="unknown"):
        GraspNetConfig.from_dict({"bogus": 1})
    assert GraspNetConfig.from_dict(SMALL.to_dict()) == SMALL


def test_normalise_depth_subtracts_valid_median_and_zeros_invalid():
    depth = np.array([[0.6, 0.6, 0.57], [np.nan, 0.0, 0.6]], np.float32)
    out = normalise_depth(depth)
    np.testing.assert_allclose(out, [[0.0, 0.0, -0.03], [0.0, 0.0, 0.0]], atol=1e-6)
    assert np.all(normalise_depth(np.full((3, 3), np.nan)) == 0.0)
    with pytest.raises(ValueError, match="2-D"):
        normalise_depth(np.zeros(5))


def _targets(shape=(2, 1, 16, 16), seed=0):
    g = torch.Generator().manual_seed(seed)
    quality = torch.zeros(shape)
    quality[..., 4:9, 5:11] = torch.rand(shape[0], 1, 5, 6, generator=g) * 0.9 + 0.05
    angle = torch.rand(shape, generator=g) * np.pi - np.pi / 2
    width = torch.rand(shape, generator=g)
    on = quality > 0
    return GraspNetOutput(quality, torch.cos(2 * angle) * on, torch.sin(2 * angle) * on, width * on)


def test_loss_zero_on_perfect_prediction_positive_otherwise():
    target = _targets()
    perfect = GraspNetOutput(quality_logits(target.quality), target.cos2, target.sin2, target.width)
    terms = grasp_loss(perfect, target)
    assert float(terms.total) < 1e-6
    wrong = GraspNetOutput(perfect.quality, -target.cos2, target.sin2, target.width)
    terms = grasp_loss(wrong, target)
    assert float(terms.cos2) > 0.01 and float(terms.quality) < 1e-6
    assert float(terms.total) == pytest.approx(float(terms.quality + terms.cos2 + terms.sin2 + terms.width))


def test_geometry_terms_only_where_quality_by_default():
    target = _targets()
    off = target.quality == 0
    # wrong angle / width only where there is no grasp: ignored by default, counted by the GR-ConvNet variant
    pred = GraspNetOutput(quality_logits(target.quality), target.cos2 + 0.5 * off, target.sin2,
                          target.width + 0.5 * off)
    assert float(grasp_loss(pred, target).total) < 1e-6
    full = grasp_loss(pred, target, geometry_where_quality=False)
    assert float(full.cos2) > 0.05 and float(full.width) > 0.05
    # no grasp pixel at all: the geometry terms are 0, not NaN
    empty = GraspNetOutput(*(torch.zeros_like(t) for t in target))
    terms = grasp_loss(GraspNetOutput(torch.zeros_like(target.quality), *target[1:]), empty)
    assert float(terms.cos2) == 0.0 and np.isfinite(float(terms.total))


def test_loss_gradients_reach_the_net_and_accepts_3d_targets():
    net = GraspNet(SMALL)
    target = _targets(shape=(2, 1, 16, 16))
    terms = grasp_loss(net(torch.randn(2, 1, 16, 16)), tuple(t[:, 0] for t in target))
    terms.total.backward()
    assert all(p.grad is not None for p in net.parameters())
    with pytest.raises(ValueError, match="target"):
        grasp_loss(net(torch.randn(2, 1, 16, 16)), tuple(t[:, :, :8] for t in target))


def test_save_load_round_trip_weights_only(tmp_path):
    net = GraspNet(SMALL)
    with torch.no_grad():
        for p in net.parameters():
            p.normal_()
    net.eval()
    path = tmp_path / "sub" / "grasp.pt"
    save_model(path, net, metadata={"crop_size": 224, "data": {"scenes": 3}})
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"state_dict", "config", "metadata"}
    loaded, meta = load_model(path)
    assert meta == {"crop_size": 224, "data": {"scenes": 3}}
    assert loaded.config == SMALL and not loaded.training
    x = torch.randn(1, 1, 24, 24)
    with torch.no_grad():
        for a, b in zip(net(x), loaded(x)):
            assert torch.equal(a, b)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="readable"):
        load_model(bad)
    torch.save({"state_dict": {}, "config": SMALL.to_dict()}, bad)
    with pytest.raises(CheckpointError, match="lacks"):
        load_model(bad)
    torch.save({"state_dict": {}, "config": SMALL.to_dict(), "metadata": {}}, bad)
    with pytest.raises(CheckpointError, match="weights"):
        load_model(bad)
    with pytest.raises(ValueError, match="weights_only"):
        save_model(tmp_path / "x.pt", GraspNet(SMALL), metadata={"bad": object()})


def test_inference_copy_matches_original():
    net = GraspNet(SMALL)
    with torch.no_grad():  # non-trivial BatchNorm statistics so the folding matters
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
    net.eval()
    x = torch.randn(1, 1, 30, 26)
    fused = inference_copy(net, torch.float32)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    with torch.no_grad():
        for a, b in zip(net(x), fused(x.contiguous(memory_format=torch.channels_last))):
            torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
        bf = inference_copy(net, torch.bfloat16)
        out = bf(x.to(torch.bfloat16).contiguous(memory_format=torch.channels_last))
        assert out.quality.dtype == torch.float32
        torch.testing.assert_close(out.quality, net(x).quality, atol=0.1, rtol=0.05)


def test_bce_quality_loss_is_cross_entropy_with_weighted_grasp_pixels():
    target = _targets()
    positives = target.quality > 0
    assert positives.any() and (~positives).any()
    logits = torch.full_like(target.quality, -2.0)  # "no grasp anywhere", as an untrained net starts
    pred = GraspNetOutput(logits, target.cos2, target.sin2, target.width)
    p = torch.sigmoid(logits)
    per_pixel = -(target.quality * torch.log(p) + (1 - target.quality) * torch.log(1 - p))
    plain = grasp_loss(pred, target, quality_loss="bce")
    assert float(plain.quality) == pytest.approx(float(per_pixel.mean()), rel=1e-5)
    weighted = grasp_loss(pred, target, quality_loss="bce", positive_weight=4.0)
    w = 1.0 + 3.0 * positives.float()
    assert float(weighted.quality) == pytest.approx(float((w * per_pixel).mean()), rel=1e-5)
    # a sure, wrong "no grasp" is punished far harder than by the smooth L1 on probabilities, which saturates at 0.5
    sure = GraspNetOutput(torch.full_like(logits, -12.0), *pred[1:])
    assert float(grasp_loss(sure, target, quality_loss="bce").quality) > 10 * float(grasp_loss(sure, target).quality)
    # and a confident, right prediction of binary labels costs almost nothing
    binary = GraspNetOutput(positives.float(), *target[1:])
    right = GraspNetOutput(torch.where(positives, 12.0, -12.0), *pred[1:])
    assert float(grasp_loss(right, binary, quality_loss="bce").quality) < 1e-4
    with pytest.raises(ValueError, match="quality_loss"):
        grasp_loss(pred, target, quality_loss="mse")
    with pytest.raises(ValueError, match="positive_weight"):
        grasp_loss(pred, target, quality_loss="bce", positive_weight=0.0)


BINNED = GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1, angle_bins=6)


def test_angle_class_net_reports_the_most_likely_class_angle():
    net = GraspNet(BINNED).eval()
    with torch.no_grad():
        out = net(torch.randn(2, 1, 20, 28))
    assert isinstance(out, BinnedGraspNetOutput) and out.angle_logits.shape == (2, 6, 20, 28)
    assert all(t.shape == (2, 1, 20, 28) for t in out[:4])
    centres = torch.from_numpy(angle_bin_centres(6))
    assert torch.allclose(out.angle(), centres[out.angle_logits.argmax(dim=1, keepdim=True)], atol=1e-5)
    # hand-made logits: class 4 wins at every pixel; quality is its own map
    logits = torch.full((1, 6, 3, 3), -5.0)
    logits[:, 4] = 2.0
    made = binned_output(torch.full((1, 1, 3, 3), 1.5), logits, torch.zeros(1, 1, 3, 3))
    assert torch.allclose(made.quality_prob(), torch.sigmoid(torch.tensor(1.5)).expand(1, 1, 3, 3))
    assert torch.allclose(made.angle(), torch.full((1, 1, 3, 3), float(centres[4])), atol=1e-6)
    for bad in (1, 3, -2):
        with pytest.raises(ValueError, match="angle_bins"):
            GraspNetConfig(angle_bins=bad)


def test_angle_class_loss_is_cross_entropy_against_the_class_shares():
    net = GraspNet(BINNED)
    target = _targets(shape=(2, 1, 16, 16))
    grasp = target.quality > 0
    classes = torch.zeros(2, 6, 16, 16)
    classes[:, 2] = grasp[:, 0].float()  # grasps succeeded in classes 2 and 5 everywhere they succeeded
    classes[:, 5] = grasp[:, 0].float()
    terms = grasp_loss(net(torch.randn(2, 1, 16, 16)), (*target, classes), quality_loss="bce")
    assert float(terms.cos2) == 0.0 and float(terms.sin2) == 0.0 and float(terms.angle.detach()) > 0
    terms.total.backward()
    assert all(p.grad is not None for p in net.parameters())
    # the best the softmax can do is half on each of the two classes: the loss is then log 2, whatever the
    # logits off the grasp pixels
    logits = torch.full((2, 6, 16, 16), -20.0)
    logits[:, 2] = torch.where(grasp[:, 0], 5.0, -30.0)
    logits[:, 5] = torch.where(grasp[:, 0], 5.0, 30.0)
    split = binned_output(quality_logits(target.quality), logits, target.width)
    assert float(grasp_loss(split, (*target, classes)).angle) == pytest.approx(np.log(2.0), abs=1e-4)
    one_sided = binned_output(quality_logits(target.quality), torch.where(torch.arange(6)[None, :, None, None] == 2,
                                                                          10.0, -10.0).expand(2, 6, 16, 16),
                              target.width)
    assert float(grasp_loss(one_sided, (*target, classes)).angle) > 5.0  # class 5 left out: -0.5 log(tiny)
    with pytest.raises(ValueError, match="5 targets"):
        grasp_loss(split, target)
    with pytest.raises(ValueError, match="angle-class target"):
        grasp_loss(split, (*target, classes[:, :3]))


def test_angle_bins_cover_the_half_circle():
    centres = angle_bin_centres(12)
    assert centres[0] == pytest.approx(-np.pi / 2 + np.pi / 24) and np.all(np.diff(centres) > 0)
    assert np.array_equal(angle_bin_of(centres, 12), np.arange(12))
    # modulo pi: theta and theta + pi are the same grasp
    assert np.array_equal(angle_bin_of(centres + np.pi, 12), np.arange(12))
    assert int(angle_bin_of(np.pi / 2, 12)) == 0  # pi/2 is -pi/2
