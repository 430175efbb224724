"""A lighter Fast UOIS U-Net made from a trained one: channel selection for the start, distillation for training.

Training a narrower net from scratch would repeat the full one's schedule; instead `shrink_unet` starts it from the
trained net's strongest channels and `distillation_loss` adds the teacher's outputs as dense extra targets next to
the paper's four losses. Both are plain functions of tensors and modules (no data, no files), used by
``graspseg-train-uois --teacher``; the lighter net's cost and scores: docs/segmentation.md.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from graspseg_ros.segmentation.model import OBJECT, SegmentationUNet, UNetConfig


def _strongest_channels(norm: nn.GroupNorm, keep: int) -> Tensor:
    """Indices (sorted) of ``keep`` channels of ``norm``, the same number from each group, largest |gamma| first."""
    channels, groups = norm.num_channels, norm.num_groups
    if keep % groups:
        raise ValueError(f"cannot keep {keep} of {channels} channels in {groups} GroupNorm groups")
    per_group = channels // groups
    keep_per_group = keep // groups
    scale = norm.weight.detach().abs().reshape(groups, per_group)
    local = torch.topk(scale, keep_per_group, dim=1).indices
    chosen = local + torch.arange(groups).unsqueeze(1) * per_group
    return torch.sort(chosen.reshape(-1)).values


def _copy_block(source: nn.Sequential, target: nn.Sequential, in_index: Tensor) -> Tensor:
    """Copy the selected slice of one conv-GN-ReLU block; returns the indices of the output channels kept."""
    conv_s, norm_s = source[0], source[1]
    conv_t, norm_t = target[0], target[1]
    out_index = _strongest_channels(norm_s, conv_t.out_channels)
    with torch.no_grad():
        conv_t.weight.copy_(conv_s.weight[out_index][:, in_index])
        norm_t.weight.copy_(norm_s.weight[out_index])
        norm_t.bias.copy_(norm_s.bias[out_index])
    return out_index


def shrink_unet(teacher: SegmentationUNet, config: UNetConfig) -> SegmentationUNet:
    """A `SegmentationUNet` of ``config`` initialised from the corresponding channels of ``teacher``.

    ``config`` must have the teacher's depth, groups, input channels, classes and offset scale, and at most the
    teacher's channels at every level (each a multiple of the groups).

    Every conv-GroupNorm-ReLU block keeps, inside each GroupNorm group, the channels with the largest GroupNorm scale
    |gamma| (the network-slimming criterion: a channel whose normalised output is scaled towards 0 contributes
    little), and every following conv keeps the input channels that match; the student has the same number of
    groups. The result is a working but degraded net that fine-tuning brings back quickly.
    """
    t_cfg = teacher.config
    for name in ("depth", "groups", "in_channels", "num_classes", "offset_scale"):
        if getattr(config, name) != getattr(t_cfg, name):
            raise ValueError(f"student {name} {getattr(config, name)} differs from the teacher's "
                             f"{getattr(t_cfg, name)}")
    if any(s > t for s, t in zip(config.channels(), t_cfg.channels())):
        raise ValueError(f"student channels {config.channels()} exceed the teacher's {t_cfg.channels()}")
    student = SegmentationUNet(config)
    index = torch.arange(t_cfg.in_channels)
    encoder_out: list[Tensor] = []
    for t_level, s_level in zip(teacher.encoder, student.encoder):
        for t_block, s_block in zip(t_level, s_level):
            index = _copy_block(t_block, s_block, index)
        encoder_out.append(index)
    for position, (t_level, s_level) in enumerate(zip(teacher.decoder, student.decoder)):
        level = t_cfg.depth - 1 - position
        # decoder input = cat(upsampled deeper features, skip of this level), in the teacher's channel numbering
        deeper = t_cfg.channels()[level + 1]
        index = torch.cat((index, encoder_out[level] + deeper))
        for t_block, s_block in zip(t_level, s_level):
            index = _copy_block(t_block, s_block, index)
    with torch.no_grad():
        for name in ("semantic_head", "offset_head"):
            source, target = getattr(teacher, name), getattr(student, name)
            target.weight.copy_(source.weight[:, index])
            target.bias.copy_(source.bias)
    return student


def distillation_loss(student: tuple[Tensor, Tensor], teacher: tuple[Tensor, Tensor], valid: Tensor,
                      semantic: Tensor, temperature: float = 1.0, huber_beta: float = 0.01
                      ) -> tuple[Tensor, dict[str, float]]:
    """``KL(teacher || student)`` of the class distributions + smooth-L1 of the offsets; each a mean over pixels.

    ``student`` / ``teacher``: ``(logits [B,3,H,W], offsets [B,3,H,W])``; ``valid`` ``[B,H,W]`` bool (pixels with a
    point); ``semantic`` ``[B,H,W]`` ground-truth classes (the offset term uses the object pixels). The KL term is
    multiplied by ``temperature ** 2`` (the usual scaling, so its gradient does not shrink with the temperature).
    Returns ``(kl + offset, {'distill_kl', 'distill_offset'})``; a term without pixels is 0.
    """
    if temperature <= 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    s_logits, s_offsets = student
    t_logits, t_offsets = teacher
    if s_logits.shape != t_logits.shape or s_offsets.shape != t_offsets.shape:
        raise ValueError(f"student and teacher outputs differ in shape: {tuple(s_logits.shape)} vs "
                         f"{tuple(t_logits.shape)}")
    valid = valid.bool()
    zero = s_offsets.float().sum() * 0.0
    if valid.any():
        log_p = F.log_softmax(s_logits.float() / temperature, dim=1)
        log_q = F.log_softmax(t_logits.float().detach() / temperature, dim=1)
        kl_map = (log_q.exp() * (log_q - log_p)).sum(dim=1)
        kl = kl_map[valid].mean() * temperature ** 2
    else:
        kl = zero
    objects = valid & (semantic == OBJECT)
    if objects.any():
        diff = F.smooth_l1_loss(s_offsets.float(), t_offsets.float().detach(), reduction="none", beta=huber_beta)
        offset = diff.sum(dim=1)[objects].mean()
    else:
        offset = zero
    return kl + offset, {"distill_kl": float(kl.detach()), "distill_offset": float(offset.detach())}


__all__ = ["distillation_loss", "shrink_unet"]
