"""Distillation of a lighter grasp net from a trained one (``graspseg-train-grasps --teacher``).

A student with fewer channels and residual blocks trained on the physical labels alone would have to learn from the
few successful rectangles per crop again; the teacher's output maps are dense targets for every pixel of every crop.
A plain function of the two nets' outputs (no data, no files), added to the label loss by the trainer; the shipped
lighter nets and their costs: docs/grasping.md, docs/results.md.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from graspseg_ros.grasping.model import BinnedGraspNetOutput, GraspNetOutput

__all__ = ["DistillationTerms", "grasp_distillation_loss"]


class DistillationTerms(NamedTuple):
    """Total distillation loss and its terms (scalars)."""

    total: Tensor
    quality: Tensor
    angle: Tensor
    width: Tensor


def grasp_distillation_loss(student: GraspNetOutput | BinnedGraspNetOutput,
                            teacher: GraspNetOutput | BinnedGraspNetOutput, *, angle_weight: float = 1.0,
                            width_weight: float = 1.0, beta: float = 1.0) -> DistillationTerms:
    """Loss that pulls ``student``'s maps towards ``teacher``'s (both at the same resolution; teacher detached).

    * quality: binary cross-entropy of the student's logits against the teacher's probabilities (every pixel);
    * angle classes: the KL divergence of the student's class distribution from the teacher's, per pixel, weighted by
      the teacher's quality (the angle is only meaningful where the teacher sees a grasp);
    * width: smooth L1 (``beta``) between the width maps, weighted the same way.

    Both nets must be of the same kind: angle classes (same k) or cos 2θ / sin 2θ regression. For a regression pair
    the angle term is the smooth L1 of cos 2θ and sin 2θ, weighted like the width.
    """
    if isinstance(student, BinnedGraspNetOutput) != isinstance(teacher, BinnedGraspNetOutput):
        raise ValueError("student and teacher must both predict angle classes or both cos 2θ / sin 2θ")
    if student.quality.shape != teacher.quality.shape:
        raise ValueError(f"student maps {tuple(student.quality.shape)} and teacher maps "
                         f"{tuple(teacher.quality.shape)} differ in shape")
    target_q = torch.sigmoid(teacher.quality.detach().float())
    quality = F.binary_cross_entropy_with_logits(student.quality.float(), target_q)
    weight = target_q
    norm = weight.sum().clamp(min=1e-6)
    if isinstance(student, BinnedGraspNetOutput):
        if student.angle_logits.shape != teacher.angle_logits.shape:
            raise ValueError(f"student has {student.angle_logits.shape[1]} angle classes, the teacher "
                             f"{teacher.angle_logits.shape[1]}")
        log_p_teacher = F.log_softmax(teacher.angle_logits.detach().float(), dim=1)
        log_p_student = F.log_softmax(student.angle_logits.float(), dim=1)
        kl = (log_p_teacher.exp() * (log_p_teacher - log_p_student)).sum(dim=1, keepdim=True)
        angle = (kl * weight).sum() / norm
    else:
        per_pixel = (F.smooth_l1_loss(student.cos2.float(), teacher.cos2.detach().float(), beta=beta,
                                      reduction="none")
                     + F.smooth_l1_loss(student.sin2.float(), teacher.sin2.detach().float(), beta=beta,
                                        reduction="none"))
        angle = (per_pixel * weight).sum() / norm
    width_px = F.smooth_l1_loss(student.width.float(), teacher.width.detach().float(), beta=beta, reduction="none")
    width = (width_px * weight).sum() / norm
    total = quality + angle_weight * angle + width_weight * width
    return DistillationTerms(total, quality, angle, width)
