"""The lighter U-Net's start from a trained one (channel selection) and the distillation loss."""
from __future__ import annotations

import json

import pytest
import torch

from graspseg_ros.segmentation.distill import distillation_loss, shrink_unet
from graspseg_ros.segmentation.model import OBJECT, SegmentationUNet, UNetConfig, load_model, save_model
from graspseg_ros.segmentation.train import main as train_main
from sim_bridge.datasets.uois import generate

TEACHER = UNetConfig(base_channels=8, depth=2, groups=2, max_channels=16)


def _teacher() -> SegmentationUNet:
    torch.manual_seed(0)
    model = SegmentationUNet(TEACHER)
    with torch.no_grad():  # distinct GroupNorm scales, so the selection has something to choose by
        for module in model.modules():
            if isinstance(module, torch.nn.GroupNorm):
                module.weight.copy_(torch.rand(module.num_channels) + 0.1)
                module.bias.normal_()
    return model.eval()


def test_shrinking_to_the_same_size_reproduces_the_teacher_exactly():
    teacher = _teacher()
    copy = shrink_unet(teacher, TEACHER).eval()
    x = torch.randn(2, 3, 24, 40)
    with torch.no_grad():
        for a, b in zip(teacher(x), copy(x)):
            assert torch.equal(a, b)


def test_shrinking_keeps_the_strongest_channels_of_each_group():
    teacher = _teacher()
    small = shrink_unet(teacher, UNetConfig(base_channels=4, depth=2, groups=2, max_channels=8))
    assert small.config.channels() == (4, 8, 8)
    norm_t = teacher.encoder[0][0][1]
    scale = norm_t.weight.detach().reshape(2, 4)
    expected = torch.cat([torch.topk(scale[g], 2).indices.sort().values + 4 * g for g in range(2)])
    conv_t, conv_s = teacher.encoder[0][0][0], small.encoder[0][0][0]
    assert torch.equal(small.encoder[0][0][1].weight, norm_t.weight[expected])
    assert torch.equal(conv_s.weight, conv_t.weight[expected])
    # the next block reads exactly those channels
    second_t, second_s = teacher.encoder[0][1], small.encoder[0][1]
    kept_out = torch.cat([torch.topk(second_t[1].weight.detach().reshape(2, 4)[g], 2).indices.sort().values + 4 * g
                          for g in range(2)])
    assert torch.equal(second_s[0].weight, second_t[0].weight[kept_out][:, expected])
    with torch.no_grad():
        logits, offsets = small(torch.randn(1, 3, 24, 40))
    assert logits.shape == (1, 3, 24, 40) and offsets.shape == (1, 3, 24, 40)


def test_shrinking_rejects_a_student_that_does_not_fit():
    teacher = _teacher()
    with pytest.raises(ValueError, match="depth"):
        shrink_unet(teacher, UNetConfig(base_channels=4, depth=3, groups=2, max_channels=8))
    with pytest.raises(ValueError, match="exceed"):
        shrink_unet(teacher, UNetConfig(base_channels=16, depth=2, groups=2, max_channels=32))


def test_distillation_loss_is_zero_for_identical_outputs_and_grows_with_the_difference():
    torch.manual_seed(1)
    logits, offsets = torch.randn(1, 3, 6, 8), 0.05 * torch.randn(1, 3, 6, 8)
    valid = torch.ones(1, 6, 8, dtype=torch.bool)
    semantic = torch.full((1, 6, 8), OBJECT)
    loss, parts = distillation_loss((logits, offsets), (logits, offsets), valid, semantic)
    assert float(loss) == pytest.approx(0.0, abs=1e-6) and parts["distill_kl"] == pytest.approx(0.0, abs=1e-6)
    near, _ = distillation_loss((logits + 0.1 * torch.randn_like(logits), offsets + 0.01), (logits, offsets), valid,
                                semantic)
    far, far_parts = distillation_loss((logits + torch.randn_like(logits), offsets + 0.1), (logits, offsets), valid,
                                       semantic)
    assert 0 < float(near) < float(far)
    # offsets: smooth L1 summed over xyz, beta 1 cm; a 0.1 m shift on every axis -> 3 * (0.1 - 0.005)
    assert far_parts["distill_offset"] == pytest.approx(3 * 0.095, rel=1e-4)


def test_distillation_loss_ignores_invalid_pixels_and_non_objects():
    logits = torch.zeros(1, 3, 2, 2)
    student_logits = logits.clone()
    student_logits[0, 0, 0, 0] = 5.0  # differs only on an invalid pixel
    offsets = torch.zeros(1, 3, 2, 2)
    student_offsets = offsets.clone()
    student_offsets[0, :, 1, 1] = 1.0  # differs only on a table pixel
    valid = torch.tensor([[[False, True], [True, True]]])
    semantic = torch.tensor([[[OBJECT, OBJECT], [OBJECT, 1]]])
    loss, parts = distillation_loss((student_logits, student_offsets), (logits, offsets), valid, semantic)
    assert float(loss) == pytest.approx(0.0, abs=1e-7)
    empty, _ = distillation_loss((student_logits, student_offsets), (logits, offsets), torch.zeros_like(valid),
                                 semantic)
    assert float(empty) == 0.0


def test_training_a_student_from_a_teacher(tmp_path, capsys):
    small = dict(num_scenes=3, views_per_scene=2, width=64, height=48, shard_size=2, workers=1, progress=False)
    generate(tmp_path / "train", seed=0, **small)
    generate(tmp_path / "val", seed=1, split="val", **dict(small, num_scenes=1))
    teacher_path = tmp_path / "teacher.pt"
    save_model(teacher_path, _teacher(), metadata={"input_size": [64, 48]})
    out = tmp_path / "student.pt"
    code = train_main(["--train", str(tmp_path / "train"), "--val", str(tmp_path / "val"), "--out", str(out),
                       "--steps", "3", "--batch", "2", "--crop", "full", "--eval-every", "3", "--eval-views", "1",
                       "--base-channels", "4", "--max-channels", "8", "--depth", "2", "--groups", "2",
                       "--teacher", str(teacher_path), "--distill-weight", "0.5", "--no-progress", "--threads", "1"])
    assert code == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["steps"] == 3
    model, meta = load_model(out)
    assert model.config.channels() == (4, 8, 8)
    assert meta["teacher"] == str(teacher_path) and meta["distill_weight"] == 0.5
    assert "distill_kl" in meta["final_loss"] and "distill_offset" in meta["final_loss"]
