"""The scoring helpers of the grasp benchmark: hits of a ranked list, mask-edge angle optimisation of a detector."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.detector import Grasp2D3D
from graspseg_ros.grasping.evaluation import MaskEdgeAngles, object_hits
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
