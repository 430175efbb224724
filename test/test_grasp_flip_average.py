"""Test-time mirroring of the grasp net (`graspseg_ros.grasping.flip_average`, ``test_time_flips``)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.grasping.flip_average import check_flips, flipped_batch, merge_flipped
from graspseg_ros.grasping.grasp_maps import angle_bin_centres
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig

MIRRORS = [(False, False), (True, False), (False, True), (True, True)]  # (left-right, top-bottom) per copy


def mirror(t: torch.Tensor, left_right: bool, top_bottom: bool) -> torch.Tensor:
    dims = [d for d, on in ((-1, left_right), (-2, top_bottom)) if on]
    return t.flip(dims) if dims else t


def ideal_copies(maps: torch.Tensor, flips: int, sign_flip=None) -> torch.Tensor:
    """What a perfectly consistent net answers on the flipped copies: each copy's maps are the crop's own, mirrored
    like the copy (and with ``sign_flip`` applied where one mirror turned θ into -θ)."""
    out = []
    for lr, tb in MIRRORS[:flips]:
        m = mirror(maps, lr, tb)
        out.append(sign_flip(m) if sign_flip is not None and lr != tb else m)
    return torch.cat(out)


@pytest.mark.parametrize("flips", [1, 2, 4])
def test_a_consistent_regression_net_is_recovered_exactly(flips):
    g = torch.Generator().manual_seed(flips)
    logits = torch.randn(3, 1, 20, 24, generator=g)
    theta = (torch.rand(3, 1, 20, 24, generator=g) - 0.5) * math.pi
    width = torch.rand(3, 1, 20, 24, generator=g)
    cos2 = ideal_copies(torch.cos(2 * theta), flips)
    sin2 = ideal_copies(torch.sin(2 * theta), flips, sign_flip=lambda s: -s)
    merged = merge_flipped(ideal_copies(logits, flips), cos2, sin2, ideal_copies(width, flips), flips)
    assert merged.quality.shape == (3, 20, 24)
    torch.testing.assert_close(merged.quality, torch.sigmoid(logits)[:, 0])
    torch.testing.assert_close(merged.width, width[:, 0])
    torch.testing.assert_close(merged.cos2, torch.cos(2 * theta)[:, 0])
    torch.testing.assert_close(merged.sin2, torch.sin(2 * theta)[:, 0])


@pytest.mark.parametrize("channels_last", [False, True])  # the deployed net's output layout, and the plain one
@pytest.mark.parametrize("flips", [2, 4])
def test_a_consistent_angle_class_net_keeps_its_class(flips, channels_last):
    k = 12
    g = torch.Generator().manual_seed(7)
    index = torch.randint(0, k, (2, 16, 16), generator=g)
    logits = 4.0 * torch.nn.functional.one_hot(index, k).permute(0, 3, 1, 2).float()
    # a mirrored copy answers class k - 1 - i (centre -θ_i) where the crop has class i
    copies = ideal_copies(logits, flips, sign_flip=lambda a: a.flip(1))
    if channels_last:
        copies = copies.contiguous(memory_format=torch.channels_last)
    quality = torch.zeros(flips * 2, 1, 16, 16)
    merged = merge_flipped(quality, quality, quality, quality, flips, angle_logits=copies)
    theta = torch.from_numpy(angle_bin_centres(k))[index]
    torch.testing.assert_close(merged.cos2, torch.cos(2 * theta))
    torch.testing.assert_close(merged.sin2, torch.sin(2 * theta))
    torch.testing.assert_close(merged.quality, torch.full((2, 16, 16), 0.5))


def test_disagreeing_copies_are_averaged():
    """Two copies that disagree: quality is the mean probability, not the mean logit."""
    crop = torch.full((1, 1, 4, 4), 2.0)
    other = torch.full((1, 1, 4, 4), -2.0)
    zeros = torch.zeros(2, 1, 4, 4)
    merged = merge_flipped(torch.cat([crop, other]), zeros + 1.0, zeros, zeros, 2)
    expected = 0.5 * (torch.sigmoid(torch.tensor(2.0)) + torch.sigmoid(torch.tensor(-2.0)))
    torch.testing.assert_close(merged.quality, torch.full((1, 4, 4), float(expected)))


def test_flipped_batch_layout():
    x = torch.arange(2 * 3 * 4, dtype=torch.float32).reshape(2, 1, 3, 4)
    assert torch.equal(flipped_batch(x, 1), x)
    four = flipped_batch(x, 4)
    assert four.shape == (8, 1, 3, 4)
    assert torch.equal(four[2:4], x.flip(-1)) and torch.equal(four[4:6], x.flip(-2))
    assert torch.equal(four[6:8], x.flip((-1, -2)))


@pytest.mark.parametrize("bad", [0, 3, 8, 2.5, True, "2"])
def test_bad_flip_counts_are_refused(bad):
    with pytest.raises(ValueError, match="test_time_flips"):
        check_flips(bad)
    with pytest.raises(ValueError, match="test_time_flips"):
        GraspNetMaps(GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=0)), test_time_flips=bad,
                      warmup_runs=0)
    with pytest.raises(ValueError, match="a batch of 3"):
        merge_flipped(*(torch.zeros(3, 1, 4, 4) for _ in range(4)), 2)


@pytest.mark.parametrize("angle_bins", [0, 12])
def test_mirrored_crop_gives_mirrored_maps(angle_bins):
    """With left-right mirroring averaged in, the detector's maps are mirror-symmetric: the maps of a mirrored crop
    are the crop's maps mirrored, with the angles negated. Without it a random net is not (its stride-2 convolutions
    sample a mirrored crop on another grid). An angle-class net's most likely class can swap where two classes tie
    to rounding (a random net's classes are nearly even), so there only almost every pixel has to agree."""
    torch.manual_seed(3)
    net = GraspNet(GraspNetConfig(channels=(4, 8, 8, 8), num_residual=1, angle_bins=angle_bins)).eval()
    crop = torch.randn(1, 1, 64, 64)
    results = {}
    for flips in (1, 2):
        detector = GraspNetMaps(net, crop_size=64, bf16="fp32", test_time_flips=flips, warmup_runs=0)
        plain, mirrored = detector.run_network(torch.cat([crop, crop.flip(-1)]))
        quality_gap = float(np.abs(mirrored.quality[:, ::-1] - plain.quality).max())
        angle_off = (np.abs(mirrored.cos2[:, ::-1] - plain.cos2) + np.abs(mirrored.sin2[:, ::-1] + plain.sin2)) > 1e-4
        results[flips] = (quality_gap, float(angle_off.mean()))
    assert results[2][0] < 1e-6, results
    assert results[2][1] < (0.03 if angle_bins else 1e-9), results
    assert results[1][0] > 5e-4 and results[1][1] > 0.3, results  # the checks above are not trivially met
