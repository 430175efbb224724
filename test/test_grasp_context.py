"""The grasp net's context channels: what they hold, the widened net, the detector's input and the training path."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.context import UNSEEN_VALUE, context_input, with_context
from graspseg_ros.grasping.configs import InstanceGraspConfig, stage_alone
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.model import (GraspNet, GraspNetConfig, load_model, normalise_depth, prepare_depth_input,
                                         save_model, valid_median)
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.grasping.train import Sample, make_batch, symmetry
from graspseg_ros.grasping.train import main as train_main

pytestmark = pytest.mark.usefixtures("restore_torch_threads")

SMALL = dict(channels=(4, 8, 8, 8), num_residual=1, angle_bins=12)


def test_neighbours_share_the_depth_channels_median_and_unseen_pixels_are_flagged():
    depth = np.full((8, 8), 0.6, np.float32)
    depth[2:4, 2:4] = 0.55
    neighbours = np.full((8, 8), np.nan, np.float32)
    neighbours[5, 5] = 0.52
    unseen = np.zeros((8, 8), bool)
    unseen[:, 7] = True
    out = context_input(depth, neighbours, unseen)
    assert out.shape == (2, 8, 8) and out.dtype == np.float32
    # the neighbour's value is its depth minus the median the depth channel subtracts
    median = 0.6 - normalise_depth(depth)[0, 0]
    assert out[0, 5, 5] == pytest.approx(0.52 - median) and np.count_nonzero(out[0]) == 1
    assert np.array_equal(out[1] == np.float32(UNSEEN_VALUE), unseen) and np.count_nonzero(out[1]) == 8
    assert not context_input(depth, None, None).any()
    with pytest.raises(ValueError, match="neighbour depth"):
        context_input(depth, neighbours[:4], None)
    with pytest.raises(ValueError, match="unseen"):
        context_input(depth, None, unseen[:, :4])


def test_a_median_passed_in_is_the_one_both_channels_subtract():
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 0.7, (16, 16)).astype(np.float32)
    depth[0, :5] = np.nan
    neighbours = np.where(rng.random((16, 16)) < 0.3, 0.55, np.nan).astype(np.float32)
    median = valid_median(depth)
    # the caller's median (the detector computes it once per crop) gives exactly what each computes on its own
    assert np.array_equal(normalise_depth(depth, median), normalise_depth(depth))
    assert np.array_equal(context_input(depth, neighbours, None, median), context_input(depth, neighbours, None))
    assert np.array_equal(prepare_depth_input(depth, None, median).numpy(), prepare_depth_input(depth).numpy())
    # and it is the one used
    shifted = context_input(depth, neighbours, None, median + 0.01)
    there = np.isfinite(neighbours)
    assert np.allclose(shifted[0][there], context_input(depth, neighbours, None)[0][there] - 0.01, atol=1e-6)
    assert np.allclose(normalise_depth(depth, median + 0.01)[1:], normalise_depth(depth)[1:] - 0.01, atol=1e-6)
    with pytest.raises(ValueError, match="one crop"):
        prepare_depth_input(np.stack([depth, depth]), None, median)


def test_config_counts_the_context_channels_and_old_configs_load_without_them(tmp_path):
    config = GraspNetConfig(context_channels=2)
    assert config.input_channels == 3 and GraspNetConfig(in_channels=4, context_channels=2).input_channels == 6
    with pytest.raises(ValueError, match="context_channels"):
        GraspNetConfig(context_channels=1)
    old = GraspNetConfig().to_dict()
    del old["context_channels"]  # a checkpoint written before the field existed
    assert GraspNetConfig.from_dict(old).context_channels == 0
    net = GraspNet(GraspNetConfig(context_channels=2, **SMALL))
    save_model(tmp_path / "c.pt", net)
    assert load_model(tmp_path / "c.pt")[0].config.input_channels == 3
    with pytest.raises(ValueError, match=r"\[B, 3, H, W\]"):
        net(torch.zeros(1, 1, 16, 16))


def test_widened_net_gives_the_starting_maps_whatever_the_context():
    torch.manual_seed(0)
    net = GraspNet(GraspNetConfig(**SMALL)).eval()
    for p in net.parameters():  # not the initial BatchNorm statistics only
        p.data.add_(0.1 * torch.randn_like(p))
    wide = with_context(net)
    assert wide.config.context_channels == 2 and not wide.training
    x = 0.05 * torch.randn(2, 1, 32, 32)
    with torch.no_grad():
        before = net(x)
        after = wide(torch.cat([x, torch.randn(2, 2, 32, 32)], dim=1))
    for a, b in zip(before, after):
        assert torch.equal(a, b)
    assert wide.stem[0].weight.shape[1] == 3 and not wide.stem[0].weight[:, 1:].any()
    with pytest.raises(ValueError, match="already"):
        with_context(wide)


class _Recorder(nn.Module):
    """A context net that keeps the input it was given."""

    def __init__(self, net: GraspNet) -> None:
        super().__init__()
        self.net, self.config, self.inputs = net.eval(), net.config, []

    def forward(self, x):
        self.inputs.append(x.float().clone())
        return self.net(x.float())


def net_detector(net) -> GraspDetector:
    """The detector of the net ``net`` on 64 px crops, the grasp stage alone."""
    maps = GraspNetMaps(net, crop_size=64, threads=1, max_width_px=150.0, warmup_runs=0)
    return GraspDetector(maps, stage_alone(InstanceGraspConfig(crop_size_px=64)))


def _two_boxes(height=120, width=160):
    depth = np.full((height, width), 0.70, np.float32)
    labels = np.zeros((height, width), np.int32)
    depth[50:70, 60:80], labels[50:70, 60:80] = 0.65, 1
    depth[50:70, 84:92], labels[50:70, 84:92] = 0.62, 2  # a taller neighbour 4 px to the right
    depth[0:10, 0:14], labels[0:10, 0:14] = 0.66, 3  # cut by the image's corner
    intr = CameraIntrinsics(fx=150.0, fy=150.0, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)
    return depth, labels, intr


def test_detector_feeds_a_context_net_the_neighbours_and_the_unseen_pixels():
    torch.manual_seed(0)
    recorder = _Recorder(GraspNet(GraspNetConfig(context_channels=2, **SMALL)))
    detector = net_detector(recorder)
    assert detector.in_channels == 3 and detector.maps.context_channels == 2 and not detector.maps.rgb_input
    depth, labels, intr = _two_boxes()
    detector.detect_instances(depth, labels, intr, [1])
    x = recorder.inputs[-1][0].numpy()
    assert x.shape == (3, 64, 64)
    inp = detector.instance_net_input(depth, labels, 1, intr)
    window = inp.window
    # the neighbour's pixels carry its median-centred depth (0.62 - table), nothing else does
    median = 0.70  # most of the crop is the fitted table
    rows, cols = np.nonzero(x[1])
    u, v = window.to_full(cols, rows)
    assert np.all((u > 83) & (u < 92.5) & (v > 49) & (v < 70.5))
    assert np.allclose(x[1][rows, cols], 0.62 - median, atol=1e-3)
    assert not x[2].any()  # instance 1's window lies inside the image
    # the box at the corner: its window reaches outside the image, flagged in the third channel
    detector.detect_instances(depth, labels, intr, [3])
    corner = recorder.inputs[-1][0].numpy()
    flagged = corner[2] == np.float32(0.1)
    assert flagged.any() and np.array_equal(flagged, detector.instance_net_input(depth, labels, 3, intr).unseen)
    # the depth channel is the masked depth, as for a net without context
    assert np.allclose(corner[0], normalise_depth(detector.masked_instance_depth(depth, labels, 3, intr)[0]))


def test_symmetry_moves_every_channel_like_the_depth():
    rng = np.random.default_rng(0)
    depth = rng.random((16, 16)).astype(np.float32)
    stack = np.stack([depth, 2 * depth, -depth])
    rect = np.array([[3.0, 5.0, 0.2, 6.0, 2.0]], np.float32)
    for k in range(8):
        alone, rects = symmetry(depth, rect, k)
        moved, rects_stack = symmetry(stack, rect, k)
        assert np.array_equal(moved, np.stack([alone, 2 * alone, -alone])) and np.array_equal(rects, rects_stack)
    with pytest.raises(ValueError, match="square"):
        symmetry(np.zeros((2, 4, 6), np.float32), rect, 1)


def test_batches_with_context_keep_the_channels_aligned():
    depth = np.full((32, 32), 0.7, np.float16)
    depth[4:10, 20:26] = 0.65
    neighbours = np.full((32, 32), np.nan, np.float16)
    neighbours[4:10, 20:26] = 0.6  # drawn where the object is, so the two channels must move together
    unseen = np.zeros((32, 32), bool)
    unseen[4:10, 20:26] = True
    sample = Sample(depth, np.array([[23.0, 7.0, 0.0, 6.0, 2.0]], np.float32), neighbours, unseen)
    x, _ = make_batch([sample] * 8, np.arange(8), 32, 150.0, np.random.default_rng(3), angle_bins=12, context=True)
    assert x.shape == (8, 3, 32, 32)
    for b in range(8):
        obj = x[b, 0] < 0
        assert torch.equal(obj, x[b, 1] != 0) and torch.equal(obj, x[b, 2] == np.float32(UNSEEN_VALUE))
    plain, _ = make_batch([sample], np.arange(1), 32, 150.0, np.random.default_rng(3), angle_bins=12)
    assert plain.shape == (1, 1, 32, 32)


def test_context_training_widens_the_starting_net(tmp_path, capsys, one_box_grasp_labels):
    one_box_grasp_labels(tmp_path / "train")
    common = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "train"), "--batch", "2",
              "--crop-size", "64", "--threads", "1", "--no-progress", "--steps", "1", "--eval-every", "1"]
    small = ["--channels", "8", "16", "32", "64", "--num-residual", "1"]
    start = tmp_path / "start.pt"
    assert train_main(common + ["--out", str(start)] + small) == 0
    tuned = tmp_path / "tuned.pt"
    assert train_main(common + ["--out", str(tuned), "--init", str(start), "--context"]) == 0
    model, meta = load_model(tuned)
    assert model.config.context_channels == 2 and meta["context_channels"] == 2
    assert model.stem[0].weight.shape[1] == 3
    fresh = tmp_path / "fresh.pt"
    assert train_main(common + ["--out", str(fresh), "--context"] + small) == 0
    assert load_model(fresh)[0].config.context_channels == 2
    capsys.readouterr()
    # a context net teaches a context student (all channels), a net without context one with them (its channels)
    student = tmp_path / "student.pt"
    assert train_main(common + ["--out", str(student), "--teacher", str(tuned), "--context"] + small) == 0
    assert train_main(common + ["--out", str(student), "--teacher", str(start), "--context"] + small) == 0
    assert load_model(student)[0].config.context_channels == 2
    capsys.readouterr()
    # a context net can be neither fine-tuned as one without nor teach one without
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--init", str(tuned)]) == 2
    assert "context channels" in capsys.readouterr().err
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--teacher", str(tuned)] + small) == 2
    assert "needs a student" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_quality_map_of_a_crop_gives_a_context_net_empty_context_channels():
    torch.manual_seed(1)
    depth = np.full((64, 64), 0.7, np.float32)
    depth[20:40, 24:36] = 0.64
    depth[0, :8] = np.nan
    for config in (GraspNetConfig(context_channels=2, **SMALL), GraspNetConfig(**SMALL)):
        recorder = _Recorder(GraspNet(config))
        detector = net_detector(recorder)
        quality = detector.quality_map(depth)
        x = recorder.inputs[-1]
        assert x.shape == (1, config.input_channels, 64, 64) and quality.shape == (64, 64)
        assert np.array_equal(x[0, 0].numpy(), normalise_depth(depth)) and not x[0, 1:].any()
        assert np.allclose(quality, detector.run_network(x)[0].quality)
        assert 0.0 <= quality.min() and quality.max() <= 1.0
    with pytest.raises(ValueError, match="64 x 64"):
        detector.quality_map(depth[:32])
