"""The four training losses of Fast UOIS (paper Sec. 3.3, following UOIS-Net-3D) and their weighted sum.

Network outputs: ``logits [B, 3, H, W]`` (0 background, 1 table, 2 object) and ``offsets [B, 3, H, W]`` (metres,
camera frame, pixel -> centre of its object); the targets are `total_loss`'s. Every loss is computed per image and
averaged over the images in which it is defined; the choices where the paper is vague are `LossConfig`'s fields.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from graspseg_ros.segmentation.clustering import adaptive_seeds, mean_shift, planar_offset_norm

DEFAULT_WEIGHTS = (3.0, 5.0, 1.0, 1.0)
LOSS_NAMES = ("semantic", "offset", "clustering", "separation")
_EPS = 1e-12


@dataclass(frozen=True)
class LossConfig:
    """Hyper-parameters of the losses.

    weights: of L_SS, L_CO, L_C, L_Sep in the total (3, 5, 1, 1). huber_beta: the offset loss's Huber beta (m; 0.01:
    quadratic below 1 cm, where torch's default of 1 would make it a pure L2). offset_weighting: 'semantic' (the
    class weights of Eq. 12, the paper's wording) or 'instance' (every segment equally, as UOIS-Net-3D's code).
    cluster_num_seeds / cluster_iterations / cluster_delta (m) / cluster_max_points: the clustering loss's seed
    subset, unrolled GMS steps, margin and vote subset (memory bound). sigma (m) / kernel_size (px): its GMS
    bandwidth and adaptive seeding. tau (1 / m): the separation loss's softmax scale.
    """

    weights: tuple[float, float, float, float] = DEFAULT_WEIGHTS
    huber_beta: float = 0.01
    offset_weighting: str = "semantic"
    cluster_num_seeds: int = 50
    cluster_iterations: int = 5
    cluster_delta: float = 0.1
    cluster_max_points: int = 4096
    sigma: float = 0.02
    kernel_size: int = 13
    tau: float = 15.0

    def __post_init__(self) -> None:
        if len(self.weights) != 4 or not all(np.isfinite(w) and w >= 0 for w in self.weights):
            raise ValueError(f"weights must be 4 non-negative numbers (SS, CO, C, Sep), got {self.weights}")
        if self.offset_weighting not in ("semantic", "instance"):
            raise ValueError(f"offset_weighting must be 'semantic' or 'instance', got {self.offset_weighting!r}")
        for name in ("huber_beta", "cluster_delta", "sigma", "tau"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("cluster_num_seeds", "cluster_iterations", "cluster_max_points", "kernel_size"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive int, got {getattr(self, name)}")


def _check_map(name: str, t: Tensor, shape: Sequence[int]) -> None:
    if tuple(t.shape) != tuple(shape):
        raise ValueError(f"{name} has shape {tuple(t.shape)}, expected {tuple(shape)}")


def default_valid(xyz: Tensor) -> Tensor:
    """``[B, H, W]`` bool: pixels whose input point is not the all-zero "invalid" marker."""
    return (xyz != 0).any(dim=1)


def inverse_frequency_weights(labels: Tensor, valid: Tensor | None = None) -> Tensor:
    """Pixel weights ``[B, H, W]``: 1 / (n_l * L) for a valid pixel of label l, where n_l is the number of valid pixels
    with that label in its image and L the number of labels present; each image's weights sum to 1 (0 when it has no
    valid pixel)."""
    if labels.dim() != 3:
        raise ValueError(f"labels must be [B, H, W], got {tuple(labels.shape)}")
    valid = torch.ones_like(labels, dtype=torch.bool) if valid is None else valid.bool()
    weights = torch.zeros(labels.shape, dtype=torch.float32, device=labels.device)
    for b in range(labels.shape[0]):
        lab = labels[b][valid[b]]
        if lab.numel() == 0:
            continue
        values, inverse, counts = torch.unique(lab, return_inverse=True, return_counts=True)
        per_label = 1.0 / (counts.float() * len(values))
        weights[b][valid[b]] = per_label[inverse]
    return weights


def class_weights(labels: Tensor, valid: Tensor | None = None) -> Tensor:
    """Eq. 12's weights for semantic labels ``[B, H, W]``: inverse to the class pixel counts, summing to 1 per image."""
    return inverse_frequency_weights(labels, valid)


def _per_image_mean(values: Tensor, defined: Tensor) -> Tensor:
    """Mean of per-image losses over the images where the loss is defined (0 with a graph when none is)."""
    if bool(defined.any()):
        return values[defined].mean()
    return values.sum() * 0.0


def weighted_cross_entropy(logits: Tensor, labels: Tensor, weights: Tensor | None = None,
                           valid: Tensor | None = None) -> Tensor:
    """Eq. 12: sum_i w_i CE(S_i, S^_i) per image (w from `class_weights` unless given), averaged over the batch."""
    if logits.dim() != 4:
        raise ValueError(f"logits must be [B, C, H, W], got {tuple(logits.shape)}")
    _check_map("labels", labels, (logits.shape[0],) + tuple(logits.shape[2:]))
    if weights is None:
        weights = class_weights(labels, valid)
    ce = F.cross_entropy(logits.float(), labels.long(), reduction="none")
    per_image = (ce * weights).flatten(1).sum(dim=1)
    return _per_image_mean(per_image, weights.flatten(1).sum(dim=1) > 0)


def center_offset_loss(pred_offsets: Tensor, target_offsets: Tensor, semantic: Tensor, instance: Tensor,
                       valid: Tensor | None = None, beta: float = 0.01, weighting: str = "semantic") -> Tensor:
    """Eq. 13: weighted Huber (smooth L1, ``beta`` metres) between predicted and target offsets ``[B, 3, H, W]``.

    The target is the given offset on object pixels (``instance > 0``) and 0 elsewhere. Weights: the class weights of
    ``semantic`` (``weighting='semantic'``) or equal weight per segment (background, table, each object;
    ``'instance'``), over the valid pixels, summing to 1 per image.
    """
    if pred_offsets.dim() != 4 or pred_offsets.shape[1] != 3:
        raise ValueError(f"pred_offsets must be [B, 3, H, W], got {tuple(pred_offsets.shape)}")
    _check_map("target_offsets", target_offsets, pred_offsets.shape)
    map_shape = (pred_offsets.shape[0],) + tuple(pred_offsets.shape[2:])
    _check_map("semantic", semantic, map_shape)
    _check_map("instance", instance, map_shape)
    objects = (instance > 0).unsqueeze(1)
    target = torch.where(objects, target_offsets.float(), torch.zeros((), dtype=torch.float32))
    if weighting == "semantic":
        weights = class_weights(semantic, valid)
    elif weighting == "instance":
        # segments: background / table keep their class ids (negated), every object its own id
        segments = torch.where(instance > 0, instance.long(), -1 - semantic.long())
        weights = inverse_frequency_weights(segments, valid)
    else:
        raise ValueError(f"weighting must be 'semantic' or 'instance', got {weighting!r}")
    huber = F.smooth_l1_loss(pred_offsets.float(), target, reduction="none", beta=beta).sum(dim=1)
    per_image = (huber * weights).flatten(1).sum(dim=1)
    return _per_image_mean(per_image, weights.flatten(1).sum(dim=1) > 0)


def _balanced_weights(labels: Tensor) -> Tensor:
    """``[N]`` weights 1 / (n_label * #labels) for a label vector (sum 1)."""
    values, inverse, counts = torch.unique(labels, return_inverse=True, return_counts=True)
    return (1.0 / (counts.float() * len(values)))[inverse]


def cluster_pair_loss(points: Tensor, point_labels: Tensor, data: Tensor, data_labels: Tensor,
                      delta: float = 0.1) -> Tensor:
    """Eq. 14 for one step: sum_ij w_ij [1{Y_i = Y_j} d^2 + 1{Y_i != Y_j} [delta - d]_+^2] (``points [S, 3]`` = GMS
    state, ``data [N, 3]`` = votes Z). w_ij = a_i b_j with a_i = 1 / (#seeds with Y_i * #seed labels) and b_j =
    1 / (#points with Y_j * #point labels): inverse to the class sizes, summing to 1."""
    diff = points.unsqueeze(1) - data.unsqueeze(0)
    d2 = (diff * diff).sum(dim=2)
    same = point_labels.unsqueeze(1) == data_labels.unsqueeze(0)
    dist = torch.sqrt(d2.clamp(min=_EPS))
    pair = torch.where(same, d2, torch.clamp(delta - dist, min=0.0) ** 2)
    weights = _balanced_weights(point_labels).unsqueeze(1) * _balanced_weights(data_labels).unsqueeze(0)
    return (weights * pair).sum()


def _random_subset(count: int, size: int, generator: torch.Generator | None) -> Tensor:
    if count <= size:
        return torch.arange(count)
    return torch.randperm(count, generator=generator)[:size]


def _image_cluster_loss(votes: Tensor, offsets: Tensor, instance: Tensor, objects: Tensor, config: LossConfig,
                        generator: torch.Generator | None) -> Tensor | None:
    """Clustering loss of one image (votes / offsets ``[3, H, W]``), None when it has no object pixel."""
    flat = torch.nonzero(objects.reshape(-1)).squeeze(1)
    if flat.numel() == 0:
        return None
    norm = planar_offset_norm(offsets.detach().permute(1, 2, 0).float())
    seed_pixels = torch.from_numpy(adaptive_seeds(norm, objects.cpu().numpy(), config.kernel_size))
    if seed_pixels.numel() == 0:  # cannot happen with a non-empty mask, kept for safety
        seed_pixels = flat[:1].cpu()
    seed_pixels = seed_pixels[_random_subset(seed_pixels.numel(), config.cluster_num_seeds, generator)]
    seed_pixels = seed_pixels.to(flat.device)
    point_pixels = flat[_random_subset(flat.numel(), config.cluster_max_points, generator).to(flat.device)]
    all_votes = votes.reshape(3, -1).t()
    labels = instance.reshape(-1)
    origin = all_votes[point_pixels].detach().mean(dim=0)
    data = all_votes[point_pixels] - origin
    data_labels = labels[point_pixels]
    seed_labels = labels[seed_pixels]
    history = mean_shift(data, all_votes[seed_pixels] - origin, config.sigma, config.cluster_iterations,
                         return_history=True)
    steps = [cluster_pair_loss(x, seed_labels, data, data_labels, config.cluster_delta) for x in history]
    return torch.stack(steps).mean()


def clustering_loss(votes: Tensor, pred_offsets: Tensor, instance: Tensor, valid: Tensor | None = None,
                    config: LossConfig = LossConfig(), generator: torch.Generator | None = None) -> Tensor:
    """Eq. 14 over unrolled GMS from adaptive seeds. ``votes = xyz + pred_offsets``, all ``[B, 3, H, W]``;
    ``instance [B, H, W]``; ``generator`` drives the random seed / point subsets.

    Seeds: `adaptive_seeds` on the predicted 2D offset norm over the ground-truth object pixels, at the predicted
    votes there (the selection itself is not differentiated), a random subset of ``cluster_num_seeds`` when there are
    more. Data: the predicted votes of the object pixels (at most ``cluster_max_points``). GMS is unrolled for
    ``cluster_iterations`` steps and `cluster_pair_loss` is averaged over the steps."""
    if votes.dim() != 4 or votes.shape[1] != 3:
        raise ValueError(f"votes must be [B, 3, H, W], got {tuple(votes.shape)}")
    _check_map("pred_offsets", pred_offsets, votes.shape)
    _check_map("instance", instance, (votes.shape[0],) + tuple(votes.shape[2:]))
    objects = instance > 0
    if valid is not None:
        objects = objects & valid.bool()
    losses = [_image_cluster_loss(votes[b], pred_offsets[b], instance[b], objects[b], config, generator)
              for b in range(votes.shape[0])]
    defined = [loss for loss in losses if loss is not None]
    if not defined:
        return votes.sum() * 0.0
    return torch.stack(defined).mean()


def object_centres(xyz: Tensor, target_offsets: Tensor, instance: Tensor,
                   valid: Tensor | None = None) -> list[tuple[Tensor, Tensor]]:
    """Per image ``(ids [K], centres [K, 3])``: the mean ground-truth vote (xyz + target offset) of every object."""
    result = []
    for b in range(xyz.shape[0]):
        mask = instance[b] > 0
        if valid is not None:
            mask = mask & valid[b].bool()
        ids = torch.unique(instance[b][mask])
        gt_votes = (xyz[b] + target_offsets[b]).reshape(3, -1).t().float()
        labels = instance[b].reshape(-1)
        flat_mask = mask.reshape(-1)
        centres = torch.stack([gt_votes[flat_mask & (labels == i)].mean(dim=0) for i in ids]) if len(ids) else \
            torch.zeros(0, 3)
        result.append((ids, centres.detach()))
    return result


def separation_loss(votes: Tensor, instance: Tensor, centres: Sequence[tuple[Tensor, Tensor]],
                    valid: Tensor | None = None, tau: float = 15.0) -> Tensor:
    """Eqs. 15-16: cross-entropy of softmax_j(-tau d(c_j, U_i)) with the pixel's own object, weighted per object
    (each object's pixels share 1 / #objects, so small objects count as much as large ones). The centres are the
    means of the ground-truth votes, so the loss does not depend on how the data generator defines a centre.

    ``votes [B, 3, H, W]`` predicted U; ``centres`` per image ``(ids [K], centres [K, 3])`` (see `object_centres`).
    """
    if votes.dim() != 4 or votes.shape[1] != 3:
        raise ValueError(f"votes must be [B, 3, H, W], got {tuple(votes.shape)}")
    if len(centres) != votes.shape[0]:
        raise ValueError(f"need one (ids, centres) pair per image, got {len(centres)} for batch {votes.shape[0]}")
    losses = []
    for b, (ids, cen) in enumerate(centres):
        mask = instance[b] > 0
        if valid is not None:
            mask = mask & valid[b].bool()
        if len(ids) == 0 or not bool(mask.any()):
            continue
        u = votes[b].reshape(3, -1).t()[mask.reshape(-1)].float()  # [N, 3]
        labels = instance[b].reshape(-1)[mask.reshape(-1)]
        target = torch.searchsorted(ids.to(labels.device), labels)
        if bool((target >= len(ids)).any()) or bool((ids[target.clamp(max=len(ids) - 1)] != labels).any()):
            raise ValueError("centres do not cover every object id of the instance map")
        diff = u.unsqueeze(1) - cen.to(u.device).unsqueeze(0)
        dist = torch.sqrt((diff * diff).sum(dim=2).clamp(min=_EPS))
        ce = F.cross_entropy(-tau * dist, target, reduction="none")
        losses.append((ce * _balanced_weights(labels)).sum())
    if not losses:
        return votes.sum() * 0.0
    return torch.stack(losses).mean()


def _unpack_outputs(outputs: Any) -> tuple[Tensor, Tensor]:
    if isinstance(outputs, Mapping):
        return outputs["logits"], outputs["offsets"]
    logits, offsets = outputs
    return logits, offsets


def total_loss(outputs: Any, targets: Mapping[str, Tensor], weights: Sequence[float] | None = None,
               config: LossConfig = LossConfig(),
               generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, float]]:
    """``lambda_SS L_SS + lambda_CO L_CO + lambda_C L_C + lambda_Sep L_Sep``.

    ``outputs``: ``(logits, offsets)`` or a dict with those keys; ``targets``: a dict of

    * ``'xyz' [B, 3, H, W]`` the network input (metres, invalid = 0),
    * ``'semantic' [B, H, W]`` long class labels,
    * ``'instance' [B, H, W]`` long object ids (0 = no object, ids > 0; need not be consecutive),
    * ``'offsets' [B, 3, H, W]`` ground-truth offsets (only object pixels are read; elsewhere the target is 0),
    * optional ``'valid' [B, H, W]`` bool: pixels that count (default: pixels whose xyz is not all zero).

    ``weights`` overrides ``config.weights``.
    Returns the total (a scalar with a graph) and the unweighted parts as floats (keys `LOSS_NAMES`, plus 'total').
    A part whose weight is 0 is not computed.
    """
    missing = [k for k in ("xyz", "semantic", "instance", "offsets") if k not in targets]
    if missing:
        raise ValueError(f"targets lack keys {missing}")
    logits, offsets = _unpack_outputs(outputs)
    lam = tuple(config.weights if weights is None else weights)
    if len(lam) != 4:
        raise ValueError(f"weights must have 4 entries (SS, CO, C, Sep), got {lam}")
    xyz = targets["xyz"].float()
    semantic = targets["semantic"].long()
    instance = targets["instance"].long()
    valid = targets.get("valid")
    valid = default_valid(xyz) if valid is None else valid.bool()
    offsets = offsets.float()
    votes = xyz + offsets
    parts: dict[str, Tensor] = {}
    zero = offsets.sum() * 0.0
    parts["semantic"] = weighted_cross_entropy(logits, semantic, valid=valid) if lam[0] else zero
    parts["offset"] = center_offset_loss(offsets, targets["offsets"], semantic, instance, valid,
                                         config.huber_beta, config.offset_weighting) if lam[1] else zero
    parts["clustering"] = clustering_loss(votes, offsets, instance, valid, config, generator) if lam[2] else zero
    if lam[3]:
        centres = object_centres(xyz, targets["offsets"].float(), instance, valid)
        parts["separation"] = separation_loss(votes, instance, centres, valid, config.tau)
    else:
        parts["separation"] = zero
    total = sum(w * parts[name] for w, name in zip(lam, LOSS_NAMES))
    report = {name: float(parts[name].detach()) for name in LOSS_NAMES}
    report["total"] = float(total.detach())
    return total, report


__all__ = [
    "DEFAULT_WEIGHTS", "LOSS_NAMES", "LossConfig", "center_offset_loss", "class_weights",
    "cluster_pair_loss", "clustering_loss", "default_valid", "inverse_frequency_weights", "object_centres",
    "separation_loss", "total_loss", "weighted_cross_entropy",
]
