"""arm_execution in the sim, through topics and the ExecuteGrasp / MoveCamera actions (graph: sim_bridge + arm)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import Grasp
from graspseg_nodes.capture_client import SimClient, spin_until
from graspseg_nodes.conversions import pose_arrays, pose_msg, time_msg
from graspseg_ros import contract
from graspseg_ros.arm.kinematics import Pose
from sim_bridge.objects import box_urdf

pytestmark = pytest.mark.integration

BOX = (0.04, 0.06, 0.05)  # full size (m); the jaws close along the 4 cm side
BIN_CENTER, BIN_INNER = (-0.06, 0.55), (0.30, 0.30)


@pytest.fixture(scope="module")
def cell(module_domain_id, tmp_path_factory, launch_graph):
    objects = tmp_path_factory.mktemp("objects")
    (objects / "box.urdf").write_text(box_urdf(BOX))
    overrides = {"sim_bridge": {"capture_rate_hz": 0.0, "real_time_factor": 0.0, "scene.num_objects": 1,
                                "scene.source": "dir", "scene.objects_dir": str(objects), "scene.split": "all",
                                "scene.type": "packed", "scene.settle_time_s": 0.5, "camera.width_px": 160,
                                "camera.height_px": 120}}
    with launch_graph("pick", module_domain_id, overrides, tmp_path_factory.mktemp("pick_logs"), "arm_test") as s:
        sim = SimClient(s.node, s.executor)
        pick = ActionClient(s.node, ExecuteGrasp, contract.EXECUTE_GRASP)
        camera = ActionClient(s.node, MoveCamera, contract.MOVE_CAMERA)
        joints: list[JointState] = []
        s.node.create_subscription(JointState, contract.JOINT_STATES, joints.append, 10)
        assert pick.wait_for_server(timeout_sec=60.0), "arm_execution did not come up"
        home = s.node.create_client(Trigger, contract.GO_HOME)
        # the action server can be found before the node's /joint_states subscription has matched the sim's
        deadline = time.monotonic() + 60.0
        while not sim.call(home, Trigger.Request(), 30.0).success:
            assert time.monotonic() < deadline, "arm_execution got no joint states"
            spin_until(None, lambda: False, 0.2, s.executor)
        yield s.graph, s.node, s.executor, sim, pick, camera, joints


def run_goal(executor, client, goal, timeout=180.0):
    future = client.send_goal_async(goal)
    assert spin_until(None, future.done, 30.0, executor)
    handle = future.result()
    assert handle.accepted
    result_future = handle.get_result_async()
    assert spin_until(None, result_future.done, timeout, executor), "no result"
    return result_future.result().result


def box_grasp(sim: SimClient) -> tuple[Grasp, object]:
    """A top-down grasp across the box's narrow side, from the ground truth (frame world)."""
    cap = sim.capture()
    (obj,) = cap.messages["objects"].objects
    position, quaternion = pose_arrays(obj.pose)
    box_x = Pose(position, quaternion).rotation()[:, 0]
    closing = np.array([box_x[0], box_x[1], 0.0]) / np.linalg.norm(box_x[:2])
    approach = np.array([0.0, 0.0, -1.0])
    rotation = np.column_stack([np.cross(closing, approach), closing, approach])
    grasp_pose = Pose.from_rotation(position, rotation)
    grasp = Grasp(pose=pose_msg(grasp_pose.position, grasp_pose.quaternion), width=BOX[0], quality=1.0,
                  instance_id=int(obj.label))
    grasp.header.frame_id = contract.WORLD_FRAME
    return grasp, obj


def stamp_s(msg: JointState) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def settled_arm_q(executor, joints, span_s=0.5, tol=2e-3, timeout=30.0):
    """The arm's seven joints once they have stayed within ``tol`` rad over the last ``span_s`` s of fresh joint states.

    The list's last entry alone can be a stale message from before the previous goal ended, or one taken while the arm
    is still easing into its rest pose; either makes a later comparison fail for motion the test did not cause.
    """
    def at_rest() -> bool:
        if len(joints) < 2 or stamp_s(joints[-1]) - stamp_s(joints[0]) < span_s:
            return False
        recent = np.array([m.position[:7] for m in joints if stamp_s(m) >= stamp_s(joints[-1]) - span_s])
        return bool(np.max(np.ptp(recent, axis=0)) < tol)

    joints.clear()
    assert spin_until(None, at_rest, timeout, executor), "the arm did not come to rest"
    return np.array(joints[-1].position[:7])


def test_pick_a_box_and_drop_it_in_the_bin(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=1).success
    grasp, obj = box_grasp(sim)
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp, place_back=False))
    assert result.success, (result.failure_reason, result.message)
    assert result.planning_time > 0 and result.execution_time > result.planning_time
    (after,) = sim.capture().messages["objects"].objects
    p = after.pose.position
    assert abs(p.x - BIN_CENTER[0]) < BIN_INNER[0] / 2 and abs(p.y - BIN_CENTER[1]) < BIN_INNER[1] / 2, p
    assert p.z < 0.0  # inside the bin, below the table top


def test_a_plan_only_goal_plans_the_pick_and_moves_nothing(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=1).success
    grasp, obj = box_grasp(sim)
    before = settled_arm_q(executor, joints)
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp, plan_only=True))
    assert result.success and result.message.startswith("plannable: pregrasp, approach, lift"), result.message
    assert result.execution_time == 0.0 and result.planning_time > 0
    np.testing.assert_allclose(settled_arm_q(executor, joints), before, atol=2e-3)
    (after,) = sim.capture().messages["objects"].objects
    assert abs(after.pose.position.x - obj.pose.position.x) < 1e-3  # the box was not touched
    far = ExecuteGrasp.Goal(grasp=grasp, plan_only=True)
    far.grasp.header.frame_id = "nowhere"
    refused = run_goal(executor, pick, far)
    assert not refused.success and refused.failure_reason == ExecuteGrasp.Result.REASON_INVALID_GOAL


def test_place_back_scores_are_high_for_a_box(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=2).success
    grasp, obj = box_grasp(sim)
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp, place_back=True))
    assert result.success, (result.failure_reason, result.message)
    assert result.os_score > 0.9 and result.oe_score > 0.9, (result.os_score, result.oe_score)


@pytest.mark.parametrize("case, reason", [
    ("out_of_reach", ExecuteGrasp.Result.REASON_UNREACHABLE),
    ("nan", ExecuteGrasp.Result.REASON_INVALID_GOAL),
    ("unknown_frame", ExecuteGrasp.Result.REASON_INVALID_GOAL),
    ("stale", ExecuteGrasp.Result.REASON_INVALID_GOAL),
])
def test_bad_goals_fail_cleanly_and_leave_the_arm(cell, case, reason):
    graph, node, executor, sim, pick, camera, joints = cell
    assert spin_until(None, lambda: bool(joints), 10.0, executor)
    grasp = Grasp(pose=pose_msg((0.5, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0)), width=0.03)
    grasp.header.frame_id = contract.WORLD_FRAME
    if case == "out_of_reach":
        grasp.pose.position.x = 2.0
    elif case == "nan":
        grasp.pose.position.y = math.nan
    elif case == "unknown_frame":
        grasp.header.frame_id = "moon"
    elif case == "stale":
        grasp.header.frame_id = contract.CAMERA_OPTICAL_FRAME
        grasp.header.stamp = time_msg(0.001)
    before = settled_arm_q(executor, joints)
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp), timeout=60.0)
    assert not result.success and result.failure_reason == reason, (result.failure_reason, result.message)
    after = settled_arm_q(executor, joints)
    assert np.max(np.abs(after - before)) < 0.01, (before, after)
    assert graph.is_running()


def test_a_cancel_during_the_pregrasp_move_stops_the_arm_and_ends_canceled(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=1).success
    grasp, obj = box_grasp(sim)
    states: list[str] = []
    future = pick.send_goal_async(ExecuteGrasp.Goal(grasp=grasp), feedback_callback=lambda m: states.append(
        m.feedback.state))
    assert spin_until(None, future.done, 30.0, executor) and future.result().accepted
    handle = future.result()
    assert spin_until(None, lambda: "pregrasp" in states, 60.0, executor), states
    cancel = handle.cancel_goal_async()
    assert spin_until(None, cancel.done, 10.0, executor) and cancel.result().goals_canceling
    result_future = handle.get_result_async()
    assert spin_until(None, result_future.done, 30.0, executor), "no result"
    outcome = result_future.result()
    assert outcome.status == GoalStatus.STATUS_CANCELED, outcome.status
    assert outcome.result.failure_reason == ExecuteGrasp.Result.REASON_CANCELED, outcome.result.message
    assert "approach" not in states and "close" not in states, states  # it went no further
    settled_arm_q(executor, joints)  # and stays where it stopped
    (after,) = sim.capture().messages["objects"].objects
    assert abs(after.pose.position.z - obj.pose.position.z) < 0.005
    assert sim.call(node.create_client(Trigger, contract.GO_HOME), Trigger.Request(), 60.0).success


def test_a_burst_of_goals_is_answered_one_accepted_the_rest_rejected(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=1).success
    grasp, obj = box_grasp(sim)
    futures = [pick.send_goal_async(ExecuteGrasp.Goal(grasp=grasp)) for _ in range(40)]
    assert spin_until(None, lambda: all(f.done() for f in futures), 60.0, executor), \
        f"{sum(not f.done() for f in futures)} of {len(futures)} goals unanswered"
    accepted = [f.result() for f in futures if f.result().accepted]
    assert len(accepted) == 1
    result_future = accepted[0].get_result_async()
    assert spin_until(None, result_future.done, 180.0, executor)
    assert result_future.result().result.success, result_future.result().result.message


def test_move_camera_puts_the_camera_at_the_target_then_go_home(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    start_position, start_quaternion = pose_arrays(sim.capture().messages["pose"].pose)
    target = PoseStamped()
    target.header.frame_id = contract.WORLD_FRAME
    target.pose = pose_msg(start_position + np.array([0.05, -0.04, 0.0]), start_quaternion)
    result = run_goal(executor, camera, MoveCamera.Goal(target=target), timeout=60.0)
    assert result.success, result.message
    assert result.position_error < 0.005
    reached = sim.capture().messages["pose"].pose.position
    assert abs(reached.x - target.pose.position.x) < 0.005 and abs(reached.y - target.pose.position.y) < 0.005
    home = node.create_client(Trigger, contract.GO_HOME)
    response = sim.call(home, Trigger.Request(), 60.0)
    assert response.success, response.message
    back = sim.capture().messages["pose"].pose.position
    assert abs(back.x - start_position[0]) < 0.005 and abs(back.y - start_position[1]) < 0.005


def test_closing_on_nothing_is_an_empty_grasp(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=3).success
    grasp, obj = box_grasp(sim)
    away = -0.2 if obj.pose.position.y > 0 else 0.2  # an empty stretch of table beside the box
    grasp.pose.position.y = obj.pose.position.y + away
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp))
    assert not result.success and result.failure_reason == ExecuteGrasp.Result.REASON_EMPTY_GRASP, result.message


def test_fingers_landing_on_the_box_are_a_collision_on_approach(cell):
    graph, node, executor, sim, pick, camera, joints = cell
    assert sim.reset(seed=4).success
    grasp, obj = box_grasp(sim)
    # close across the 6 cm side with a 2 cm opening (+2 cm margin): the fingers come down on the box top
    turned = Pose(*pose_arrays(grasp.pose)) @ Pose.from_xyz_rpy((0, 0, 0), (0, 0, math.pi / 2))
    grasp.pose = pose_msg(turned.position - np.array([0.0, 0.0, 0.015]), turned.quaternion)
    grasp.width = 0.02
    result = run_goal(executor, pick, ExecuteGrasp.Goal(grasp=grasp))
    assert not result.success and result.failure_reason == ExecuteGrasp.Result.REASON_COLLISION, result.message
    (after,) = sim.capture().messages["objects"].objects
    assert abs(after.pose.position.z - obj.pose.position.z) < 0.01  # the box was not picked up
