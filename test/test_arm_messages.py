"""graspseg_nodes.arm_messages: goals, paths, gripper and ground-truth messages <-> the arm library's types."""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from graspseg_interfaces.msg import Grasp, SimObject, SimObjectArray
from graspseg_nodes.arm_messages import (camera_result_msg, object_boxes, pick_result_msg, stamped_pose,
                                         trajectory_msg)
from graspseg_nodes.conversions import pose_msg, time_msg
from graspseg_ros.arm.kinematics import Pose
from graspseg_ros.arm.pick import CameraMoveResult, PickResult
from graspseg_ros.arm.trajectories import JointPath


def test_a_path_becomes_a_trajectory_started_on_receipt():
    path = JointPath(np.array([0.0, 0.4, 1.2345678912]), np.array([[0.0, 1.0], [0.5, 1.5], [1.0, 2.0]]),
                     np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]]))
    msg = trajectory_msg(["a", "b"], path)
    assert msg.joint_names == ["a", "b"] and msg.header.stamp.sec == msg.header.stamp.nanosec == 0
    times = [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points]
    assert times == [(0, 1_000_000), (0, 400_000_000), (1, 234_567_891)]  # the first point at 1 ms
    assert list(msg.points[1].positions) == [0.5, 1.5] and list(msg.points[1].velocities) == [1.0, 1.0]


def test_a_grasp_goal_keeps_its_frame_stamp_and_raw_orientation():
    grasp = Grasp(pose=pose_msg((0.5, 0.1, 0.02), (0.0, 0.0, 0.0, 2.0)), width=0.04)
    grasp.header.frame_id, grasp.header.stamp = "camera_color_optical_frame", time_msg(12.5)
    pose = stamped_pose(grasp)
    assert pose.frame_id == "camera_color_optical_frame" and pose.stamp == 12.5
    np.testing.assert_array_equal(pose.quaternion_xyzw, [0.0, 0.0, 0.0, 2.0])  # the arm refuses it, not this
    target = PoseStamped()
    target.header.frame_id = "world"
    assert stamped_pose(target).frame_id == "world"


def test_ground_truth_objects_by_label():
    assert object_boxes(None) == {}
    obj = SimObject(label=3, pose=pose_msg((0.4, 0.0, 0.02), (0.0, 0.0, 0.0, 1.0)))
    obj.local_aabb_min.x, obj.local_aabb_max.z = -0.02, 0.025
    (label, box), = object_boxes(SimObjectArray(objects=[obj])).items()
    assert label == 3
    np.testing.assert_array_equal(box.position, [0.4, 0.0, 0.02])
    np.testing.assert_array_equal(box.local_aabb_min, [-0.02, 0.0, 0.0])
    np.testing.assert_array_equal(box.local_aabb_max, [0.0, 0.0, 0.025])


def test_results_become_action_results():
    msg = pick_result_msg(PickResult(False, "empty_grasp", "nothing", planning_time_s=0.25, execution_time_s=3.0))
    assert (msg.success, msg.failure_reason, msg.message) == (False, "empty_grasp", "nothing")
    assert msg.os_score == msg.oe_score == -1.0 and msg.planning_time == 0.25 and msg.execution_time == 3.0
    failed = camera_result_msg(CameraMoveResult(False, "no_ik: camera pose has no IK solution"))
    assert not failed.success and failed.reached.header.frame_id == ""
    reached = camera_result_msg(CameraMoveResult(True, "ok", Pose.from_xyz_rpy((0.5, 0, 0.6), (0, 0, 0)),
                                                 "panda_link0", 7.25, 0.001, 0.002))
    assert reached.reached.header.frame_id == "panda_link0" and reached.reached.header.stamp.sec == 7
    assert reached.reached.pose.position.x == 0.5 and reached.position_error == pytest.approx(0.001)
