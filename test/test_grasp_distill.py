"""The distillation loss of a lighter grasp net: zero gradient at the teacher, shape checks, and a student that
learns the teacher's maps."""
from __future__ import annotations

import pytest
import torch

from graspseg_ros.grasping.distill import grasp_distillation_loss
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig, binned_output, GraspNetOutput


def _binned(seed: int, k: int = 12, shape=(2, 1, 16, 16)):
    g = torch.Generator().manual_seed(seed)
    b, _, h, w = shape
    return binned_output(torch.randn(b, 1, h, w, generator=g), torch.randn(b, k, h, w, generator=g),
                         torch.rand(b, 1, h, w, generator=g))


def test_the_loss_is_stationary_at_the_teacher_and_grows_away_from_it():
    teacher = _binned(0)
    leaves = [t.clone().requires_grad_(True) for t in (teacher.quality, teacher.angle_logits, teacher.width)]
    at_teacher = grasp_distillation_loss(binned_output(*leaves), teacher)
    at_teacher.total.backward()
    for leaf in leaves:
        assert leaf.grad.abs().max() < 1e-6
    assert at_teacher.angle.abs() < 1e-6 and at_teacher.width.abs() < 1e-9
    other = grasp_distillation_loss(_binned(1), teacher)
    assert other.total > at_teacher.total + 0.1
    assert other.angle > 0.1 and other.width > 0 and other.quality > at_teacher.quality


def test_angles_count_where_the_teacher_sees_a_grasp():
    teacher = _binned(0)
    student = _binned(1)
    sure_nothing = teacher._replace(quality=torch.full_like(teacher.quality, -30.0))
    # with no grasp anywhere in the teacher's view the angle and width disagreements weigh almost nothing
    loss = grasp_distillation_loss(student, sure_nothing)
    assert loss.angle < 1e-3 and loss.width < 1e-3
    weighted = grasp_distillation_loss(student, teacher._replace(quality=torch.full_like(teacher.quality, 30.0)))
    assert weighted.angle > 0.1


def test_mismatched_outputs_are_refused():
    teacher = _binned(0)
    plain = GraspNetOutput(teacher.quality, teacher.cos2, teacher.sin2, teacher.width)
    with pytest.raises(ValueError, match="both"):
        grasp_distillation_loss(plain, teacher)
    with pytest.raises(ValueError, match="angle classes"):
        grasp_distillation_loss(_binned(1, k=6), teacher)
    with pytest.raises(ValueError, match="shape"):
        grasp_distillation_loss(_binned(1, shape=(2, 1, 8, 8)), teacher)
    # a regression pair compares cos 2θ / sin 2θ instead
    regression = grasp_distillation_loss(plain, plain._replace(cos2=plain.cos2 + 1.0))
    assert regression.angle > 0.1


def test_a_small_student_learns_a_teachers_maps():
    torch.manual_seed(0)
    teacher = GraspNet(GraspNetConfig(channels=(8, 8, 8, 8), num_residual=1, angle_bins=6)).eval()
    torch.nn.init.normal_(teacher.heads.weight, std=1.0)  # maps that vary over the image, unlike a fresh net's
    student = GraspNet(GraspNetConfig(channels=(4, 4, 8, 8), num_residual=0, angle_bins=6))
    optimiser = torch.optim.Adam(student.parameters(), lr=3e-3)
    inputs = torch.randn(8, 1, 32, 32)
    with torch.no_grad():
        targets = teacher(inputs)
    floor = float(grasp_distillation_loss(targets, targets).total)  # the entropy of the teacher's soft targets
    losses = []
    for _ in range(120):
        loss = grasp_distillation_loss(student(inputs), targets).total
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()) - floor)
    assert losses[-1] < 0.5 * losses[0]
