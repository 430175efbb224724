"""The four Fast UOIS losses: signs, zeros at perfect predictions, gradients, weighting."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from graspseg_ros.segmentation.losses import (LossConfig, center_offset_loss, class_weights, cluster_pair_loss,
                                              clustering_loss, inverse_frequency_weights, object_centres,
                                              separation_loss, total_loss, weighted_cross_entropy)
from graspseg_ros.segmentation.model import OBJECT, TABLE, SegmentationUNet, UNetConfig

H, W = 32, 48


def make_batch(spacing: float = 0.008, boxes=((4, 14, 4, 14), (4, 14, 30, 44), (20, 30, 10, 24))):
    """One image: a table (class 1) at z = 0.7 m filling the frame, a background strip (class 0) and square objects
    raised 5 cm, pixels ``spacing`` metres apart (object centres > 0.1 m apart); exact GT offsets (object centre -
    point)."""
    v, u = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    xyz = np.stack([u * spacing, v * spacing, np.full(u.shape, 0.7)], axis=-1).astype(np.float32)
    semantic = np.full((H, W), TABLE, dtype=np.int64)
    semantic[:, -2:] = 0
    instance = np.zeros((H, W), dtype=np.int64)
    for k, (r0, r1, c0, c1) in enumerate(boxes, start=1):
        instance[r0:r1, c0:c1] = k
        semantic[r0:r1, c0:c1] = OBJECT
        xyz[r0:r1, c0:c1, 2] = 0.65
    offsets = np.zeros_like(xyz)
    for k in range(1, len(boxes) + 1):
        m = instance == k
        offsets[m] = xyz[m].mean(axis=0) - xyz[m]
    to_t = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].contiguous()  # noqa: E731
    return {"xyz": to_t(xyz), "semantic": torch.from_numpy(semantic)[None],
            "instance": torch.from_numpy(instance)[None], "offsets": to_t(offsets)}


def perfect_logits(semantic: torch.Tensor, margin: float = 30.0) -> torch.Tensor:
    return F.one_hot(semantic, 3).permute(0, 3, 1, 2).float() * margin


@pytest.fixture(scope="module")
def batch():
    return make_batch()


def test_class_weights_are_inverse_to_counts_and_sum_to_one(batch):
    w = class_weights(batch["semantic"])
    assert w.sum().item() == pytest.approx(1.0, abs=1e-5)
    sem = batch["semantic"][0]
    for c in range(3):
        n = int((sem == c).sum())
        assert w[0][sem == c].sum().item() == pytest.approx(1 / 3, abs=1e-5)
        assert w[0][sem == c][0].item() == pytest.approx(1 / (3 * n), rel=1e-5)
    valid = torch.zeros_like(sem, dtype=torch.bool)[None]
    assert inverse_frequency_weights(batch["semantic"], valid).sum() == 0


def test_weighted_cross_entropy(batch):
    sem = batch["semantic"]
    assert weighted_cross_entropy(perfect_logits(sem), sem).item() < 1e-6
    uniform = torch.zeros(1, 3, H, W)
    assert weighted_cross_entropy(uniform, sem).item() == pytest.approx(np.log(3), rel=1e-5)
    wrong = perfect_logits((sem + 1) % 3)
    assert weighted_cross_entropy(wrong, sem).item() > 10
    # balanced: flipping all object pixels costs as much as flipping all table pixels despite their sizes
    obj_wrong = torch.where((sem == OBJECT)[:, None], perfect_logits(torch.zeros_like(sem)), perfect_logits(sem))
    tab_wrong = torch.where((sem == TABLE)[:, None], perfect_logits(torch.zeros_like(sem)), perfect_logits(sem))
    assert weighted_cross_entropy(obj_wrong, sem).item() == pytest.approx(
        weighted_cross_entropy(tab_wrong, sem).item(), rel=1e-4)


def test_center_offset_loss(batch):
    args = (batch["semantic"], batch["instance"])
    gt = batch["offsets"]
    assert center_offset_loss(gt.clone(), gt, *args).item() == 0.0
    # the target off the objects is 0 whatever the data says there
    garbage = torch.where((batch["instance"] > 0)[:, None], gt, torch.full_like(gt, 5.0))
    assert center_offset_loss(gt.clone(), garbage, *args).item() == 0.0
    pred = gt + 0.05 * (batch["instance"] > 0)[:, None].float()
    loss = center_offset_loss(pred, gt, *args, beta=0.01)
    # 1/3 of the weight on the objects, each of the 3 components off by 5 cm -> 3 * (0.05 - 0.005) / 3
    assert loss.item() == pytest.approx(0.045, rel=1e-4)
    assert center_offset_loss(pred, gt, *args, weighting="instance").item() > 0
    with pytest.raises(ValueError):
        center_offset_loss(pred, gt, *args, weighting="bogus")


def test_clustering_loss_zero_for_perfect_votes_and_positive_otherwise(batch):
    votes = batch["xyz"] + batch["offsets"]  # every vote exactly on its object's centre; centres >= 0.1 m apart
    loss = clustering_loss(votes, batch["offsets"], batch["instance"])
    assert loss.item() < 1e-8
    noise = torch.randn(batch["offsets"].shape, generator=torch.Generator().manual_seed(0))
    noisy_off = batch["offsets"] + 0.02 * noise
    noisy_off = noisy_off.requires_grad_(True)
    noisy = clustering_loss(batch["xyz"] + noisy_off, noisy_off, batch["instance"],
                            generator=torch.Generator().manual_seed(1))
    assert noisy.item() > 1e-5
    noisy.backward()
    assert noisy_off.grad.abs().sum() > 0
    # no objects -> zero, still differentiable
    empty = torch.zeros_like(batch["instance"])
    assert clustering_loss(votes, batch["offsets"], empty).item() == 0.0


def test_cluster_pair_loss_hand_example():
    points = torch.tensor([[0.0, 0.0, 0.0]])
    data = torch.tensor([[0.03, 0.0, 0.0], [0.06, 0.0, 0.0]])
    # same label at 3 cm -> d^2; other label at 6 cm -> (0.1 - 0.06)^2; weights 1 * 1/2 each
    loss = cluster_pair_loss(points, torch.tensor([1]), data, torch.tensor([1, 2]), delta=0.1)
    assert loss.item() == pytest.approx(0.5 * 0.03 ** 2 + 0.5 * 0.04 ** 2, rel=1e-5)


def test_separation_loss(batch):
    centres = object_centres(batch["xyz"], batch["offsets"], batch["instance"])
    ids, cen = centres[0]
    assert ids.tolist() == [1, 2, 3] and cen.shape == (3, 3)
    perfect = batch["xyz"] + batch["offsets"]
    best = separation_loss(perfect, batch["instance"], centres).item()
    # votes of object 1 placed on object 2's centre: much worse
    swapped = perfect.clone()
    m1 = (batch["instance"][0] == 1)
    swapped[0][:, m1] = cen[1][:, None]
    assert separation_loss(swapped, batch["instance"], centres).item() > best + 0.5
    # farther apart objects separate better (the same layout scaled up)
    far = make_batch(spacing=0.03)
    far_loss = separation_loss(far["xyz"] + far["offsets"], far["instance"],
                               object_centres(far["xyz"], far["offsets"], far["instance"])).item()
    assert far_loss < best
    one = make_batch(boxes=((4, 14, 4, 14),))
    assert separation_loss(one["xyz"] + one["offsets"], one["instance"],
                           object_centres(one["xyz"], one["offsets"], one["instance"])).item() == pytest.approx(0.0)
    votes = perfect.clone().requires_grad_(True)
    separation_loss(votes, batch["instance"], centres).backward()
    assert votes.grad.abs().sum() > 0


def test_total_loss_combines_parts_and_trains_the_network(batch):
    torch.manual_seed(0)
    model = SegmentationUNet(UNetConfig(base_channels=8, depth=3, groups=4, max_channels=32))
    outputs = model(batch["xyz"])
    total, parts = total_loss(outputs, batch, generator=torch.Generator().manual_seed(0))
    assert set(parts) == {"semantic", "offset", "clustering", "separation", "total"}
    combined = 3 * parts["semantic"] + 5 * parts["offset"] + parts["clustering"] + parts["separation"]
    assert parts["total"] == pytest.approx(combined, rel=1e-5)
    assert all(v >= 0 for v in parts.values())
    total.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None for g in grads)
    assert model.offset_head.weight.grad.abs().sum() > 0 and model.semantic_head.weight.grad.abs().sum() > 0
    # perfect predictions: only the (inherently non-zero) separation term is left
    total, parts = total_loss((perfect_logits(batch["semantic"]), batch["offsets"]), batch)
    assert parts["semantic"] < 1e-6 and parts["offset"] == 0.0 and parts["clustering"] < 1e-8
    assert parts["total"] == pytest.approx(parts["separation"], abs=1e-5)
    # weights switch parts off; a dict output is accepted
    _, parts = total_loss({"logits": outputs[0], "offsets": outputs[1]}, batch, weights=(1, 0, 0, 0))
    assert parts["offset"] == parts["clustering"] == parts["separation"] == 0.0
    with pytest.raises(ValueError, match="lack"):
        total_loss(outputs, {"xyz": batch["xyz"]})


def test_invalid_pixels_do_not_count(batch):
    logits = perfect_logits(batch["semantic"])
    invalid = torch.zeros(1, H, W, dtype=torch.bool)
    invalid[0, 20:30, 10:24] = True  # object 3 has no depth
    targets = dict(batch, valid=~invalid)
    base = total_loss((logits, batch["offsets"]), targets)[1]
    messy_logits = torch.where(invalid[:, None], torch.randn(1, 3, H, W), logits)
    messy_off = torch.where(invalid[:, None], torch.randn(1, 3, H, W), batch["offsets"])
    messy = total_loss((messy_logits, messy_off), targets)[1]
    for key in ("semantic", "offset", "clustering"):
        assert messy[key] == pytest.approx(base[key], abs=1e-6), key


def test_loss_config_validation():
    with pytest.raises(ValueError):
        LossConfig(weights=(1, 2, 3))
    with pytest.raises(ValueError):
        LossConfig(tau=0)
