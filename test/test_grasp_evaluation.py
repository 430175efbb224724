"""The scoring helpers of the grasp benchmark: hits of a ranked list, mask-edge angle optimisation of a detector,
predictions scored at the labels' jaw opening, the clearance-checked grasp first."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.grasping.evaluation import (CheckedFirst, JawOpening, MaskEdgeAngles, in_full_view, object_hits,
                                              scored_rectangles)
from graspseg_ros.grasping.rectangles import GraspRectangle, angle_difference, rectangle_to_grasp

INTR = CameraIntrinsics.realsense_d435(320, 240)


def test_object_hits_ranks_predictions_against_any_truth():
    truth = [GraspRectangle(50, 50, 0.0, 40, 10), GraspRectangle(80, 50, 1.2, 30, 10)]
    good = GraspRectangle(51, 50, 0.1, 40, 10)
    turned = GraspRectangle(50, 50, math.radians(60), 40, 10)
    assert object_hits([turned, good], truth) == [False, True]
    assert object_hits([good] * 7, truth, k=5) == [True] * 5
    assert object_hits([], truth) == []


class _Fixed:
    """A detector that always proposes one rectangle 30 degrees off across-the-box."""

    def detect_instance(self, depth_m, labels, instance_id, intrinsics):
        rect = GraspRectangle(160.0, 120.0, math.radians(60.0), 30.0, 8.0, 0.9)
        return [Grasp2D3D(rect, 0.9, rectangle_to_grasp(rect, 0.5, intrinsics), 0.49, instance_id)]


def test_mask_edge_angles_turn_the_grasp_across_a_box():
    labels = np.zeros((240, 320), np.int32)
    labels[110:131, 120:201] = 3  # a box 80 px long (u) and 20 px across (v): across = closing along v
    depth = np.full(labels.shape, 0.5, np.float32)
    (g,) = MaskEdgeAngles(_Fixed()).detect_instance(depth, labels, 3, INTR)
    assert math.degrees(angle_difference(g.rectangle.angle, math.pi / 2)) < 3.0
    assert (g.rectangle.u, g.rectangle.v, g.rectangle.width) == (160.0, 120.0, 30.0)
    # the 3D grasp turned with it: its closing axis (+y of the grasp frame) now points along image v
    from graspseg_ros.camera_model import quaternion_to_matrix

    closing = quaternion_to_matrix(g.grasp.quaternion)[:, 1]
    assert abs(closing[1]) > 0.99 and g.grasp.position[2] == pytest.approx(0.5) and g.instance_id == 3


def test_success_agreement_counts_successes_that_match_another():
    from graspseg_ros.grasping.evaluation import success_agreement

    agreeing = [GraspRectangle(50, 50, 0.0, 40, 10), GraspRectangle(52, 50, 0.1, 40, 10),
                GraspRectangle(50, 50, 1.5, 40, 10)]  # the third is turned by 86 degrees: matches neither
    share, any_hit = success_agreement(agreeing)
    assert share == pytest.approx(2 / 3) and any_hit
    assert success_agreement(agreeing[1:]) == (0.0, False)
    assert success_agreement(agreeing[:1]) == (0.0, False) and success_agreement([]) == (0.0, False)


def _at_depth(width_m: float, depth_m: float = 0.5, u: float = 160.0) -> Grasp2D3D:
    """A grasp closing along image u, ``width_m`` wide, with its TCP at ``depth_m``."""
    f = math.sqrt(INTR.fx * INTR.fy)
    rect = GraspRectangle(u, 120.0, 0.0, width_m * f / depth_m, 0.02 * f / depth_m, 0.9)
    return Grasp2D3D(rect, 0.9, rectangle_to_grasp(rect, depth_m, INTR), depth_m - 0.015, 1)


def test_predictions_are_scored_at_the_jaw_opening_the_labels_used():
    f = math.sqrt(INTR.fx * INTR.fy)
    opening = JawOpening(0.02, 0.08)
    narrow, wide = _at_depth(0.005), _at_depth(0.07, depth_m=0.4)
    assert narrow.grasp.width == pytest.approx(0.005)
    (r,) = scored_rectangles([narrow], INTR, opening)
    assert r.width == pytest.approx(0.025 * f / 0.5) and (r.u, r.v, r.angle, r.height) == \
        (narrow.rectangle.u, narrow.rectangle.v, narrow.rectangle.angle, narrow.rectangle.height)
    assert scored_rectangles([wide], INTR, opening)[0].width == pytest.approx(0.08 * f / 0.4)  # capped
    assert scored_rectangles([narrow], INTR, None)[0] == narrow.rectangle
    # a 5 mm object: its label spans the 2.5 cm the trial opened to, which the bare 5 mm rectangle cannot match
    # (IoU 0.2), the opening can
    truth = [_at_depth(0.025).rectangle]
    assert object_hits([narrow.rectangle], truth) == [False]
    assert object_hits(scored_rectangles([narrow], INTR, opening), truth) == [True]
    with pytest.raises(ValueError, match="margin_m"):
        JawOpening(-0.01, 0.08)


def test_the_jaw_opening_comes_from_the_labels_manifest(tmp_path, caplog):
    import json

    (tmp_path / "manifest.json").write_text(json.dumps(
        {"params": {"candidates": {"open_margin": 0.015}, "gripper": {"max_opening": 0.085}}}))
    assert JawOpening.of_labels(tmp_path) == JawOpening(0.015, 0.085)
    assert JawOpening.of_labels(tmp_path / "missing") is None and "no jaw opening" in caplog.text


class _Returns:
    def __init__(self, grasps: list) -> None:
        self.grasps, self.calls = grasps, 0

    def detect_instance(self, depth_m, labels, instance_id, intrinsics):
        self.calls += 1
        return list(self.grasps)


def test_checked_first_falls_back_only_where_the_check_left_nothing():
    checked_grasp, unchecked_grasp = _at_depth(0.03), _at_depth(0.03, u=100.0)
    checked, unchecked = _Returns([checked_grasp]), _Returns([unchecked_grasp])
    args = (np.zeros((240, 320), np.float32), np.ones((240, 320), np.int32), 1, INTR)
    assert CheckedFirst(checked, unchecked).detect_instance(*args) == [checked_grasp] and unchecked.calls == 0
    assert CheckedFirst(_Returns([]), unchecked).detect_instance(*args) == [unchecked_grasp]
    assert CheckedFirst(_Returns([]), _Returns([])).detect_instance(*args) == []


def test_an_object_on_the_image_border_is_not_in_full_view():
    labels = np.zeros((240, 320), np.int32)
    labels[100:120, 100:140] = 1
    labels[0:10, 50:60] = 2  # top edge
    labels[200:240, 300:320] = 3  # bottom right corner
    assert in_full_view(labels, 1) and not in_full_view(labels, 2) and not in_full_view(labels, 3)
