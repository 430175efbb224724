"""The arm's dry run (ArmConfig.dry_run): plans as a real pick does, shows the plan, sends nothing to the robot.

In-process over the pybullet sim (graspseg_ros.arm.pick + sim_bridge.inprocess.arm), and one launched-graph test
(`integration`) of the node: the plan on /arm/planned_trajectory, no publisher on the command topics, the goal
SUCCEEDED with success false and a message that says it was a dry run.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from graspseg_ros import contract
from graspseg_ros.arm import failures
from graspseg_ros.arm.config import ArmConfig, HandEye
from graspseg_ros.arm.kinematics import Pose
from graspseg_ros.arm.pick import StampedPose
from graspseg_ros.arm.trajectories import JointPath
from sim_bridge.inprocess.arm import in_process_arm
from sim_bridge.objects import box_urdf
from sim_bridge.scene import SceneConfig
from sim_bridge.simulation import SimConfig, Simulation

BOX = (0.04, 0.06, 0.05)  # full size (m); the jaws close along the 4 cm side
PATH_STAGES = ("pregrasp", "approach", "lift", "to_bin", "home")  # the stages of a clean pick that move the arm


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> SceneConfig:
    objects = tmp_path_factory.mktemp("objects")
    (objects / "box.urdf").write_text(box_urdf(BOX))
    return SceneConfig(scene_type="packed", num_objects=1, seed=1, source="dir", objects_dir=str(objects),
                       split="all", settle_time=0.5)


class Recorder:
    """The arm's commands to the robot (passed on to the sim) and the plans it displays."""

    def __init__(self, arm) -> None:
        self.paths: list[JointPath] = []
        self.gripper: list[tuple[float, float]] = []
        self.shown: list[JointPath] = []
        send, grip = arm.io.send_path, arm.io.command_gripper

        def send_path(path: JointPath) -> None:
            self.paths.append(path)
            send(path)

        def command_gripper(width: float, effort: float) -> None:
            self.gripper.append((width, effort))
            grip(width, effort)

        arm.io.send_path, arm.io.command_gripper = send_path, command_gripper
        arm.display = self.shown.append


def make_arm(sim: Simulation, dry_run: bool):
    mount = sim.config.eye_in_hand
    config = ArmConfig(robot=sim.config.robot, hand_eye=HandEye(tuple(mount.xyz), tuple(mount.rpy)), dry_run=dry_run)
    arm = in_process_arm(sim, config)
    arm.io.record()
    return arm, Recorder(arm)


def box_grasp(obj) -> StampedPose:
    """A top-down grasp across the box's narrow side (world frame)."""
    box_x = Pose(obj.position, obj.quaternion_xyzw).rotation()[:, 0]
    closing = np.array([box_x[0], box_x[1], 0.0]) / np.linalg.norm(box_x[:2])
    approach = np.array([0.0, 0.0, -1.0])
    pose = Pose.from_rotation(obj.position, np.column_stack([np.cross(closing, approach), closing, approach]))
    return StampedPose(pose.position, pose.quaternion, "world")


@pytest.fixture(scope="module")
def real_pick(scene):
    """A real pick of the box in a fresh sim: its result, the stages it reported and the paths it sent."""
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=False)
        (obj,) = sim.object_states()
        stages: list[str] = []
        result = arm.execute_grasp(box_grasp(obj), BOX[0], feedback=stages.append)
        return result, stages, rec.paths, len(rec.gripper)


def test_the_real_pick_this_compares_with_moves_and_succeeds(real_pick):
    result, stages, paths, gripper_commands = real_pick
    assert result.success, (result.failure_reason, result.message)
    assert not result.dry_run and not result.planned
    assert tuple(s for s in stages if s in PATH_STAGES) == PATH_STAGES
    assert len(paths) == len(PATH_STAGES) and gripper_commands >= 3  # open, close, check, release


def test_a_dry_run_plans_the_real_picks_trajectory_shows_it_and_sends_nothing(scene, real_pick):
    real, _, real_paths, _ = real_pick
    with Simulation(SimConfig(scene=scene)) as sim:  # the same scene, the same start
        arm, rec = make_arm(sim, dry_run=True)
        (obj,) = sim.object_states()
        t0, q0 = sim.time, arm.io.joint_state()[1]
        stages: list[str] = []
        result = arm.execute_grasp(box_grasp(obj), BOX[0], feedback=stages.append)

        assert rec.paths == [] and rec.gripper == []  # nothing went to the robot
        assert sim.time == t0  # a dry run does not wait on the robot: the sim never stepped
        np.testing.assert_allclose(arm.io.joint_state()[1], q0, atol=1e-9)
        (after,) = sim.object_states()
        np.testing.assert_allclose(after.position, obj.position, atol=1e-9)

        assert not result.success and result.dry_run and result.planned
        assert result.failure_reason == failures.REASON_NONE
        assert result.message.startswith("dry run: ") and contract.ARM_PLANNED_TRAJECTORY in result.message
        assert result.stages == PATH_STAGES and stages == ["plan", "dry_run"]
        assert result.planning_time_s > 0 and result.execution_time_s == 0.0

        # one display message: every stage, one after the other, as long as the real pick's paths together
        (shown,) = rec.shown
        assert shown.duration == pytest.approx(sum(p.duration for p in real_paths), rel=0.05)
        # the first stage is planned from the same measured state as the real one: the very same path
        first = real_paths[0]
        np.testing.assert_allclose(shown.times[:len(first)], first.times, atol=1e-12)
        np.testing.assert_allclose(shown.positions[:len(first)], first.positions, atol=1e-9)
        np.testing.assert_allclose(shown.positions[0], q0, atol=1e-9)

        # every later stage ends where the real one's plan ended (the real arm re-plans from the measured state;
        # its approach may stop on contact up to the 1 cm overshoot before the end of the planned line)
        plans = arm.plan_pick(arm.pose_in_base(box_grasp(obj)), BOX[0])
        assert tuple(p.name for p in plans) == PATH_STAGES
        for plan, sent in zip(plans, real_paths):
            gap = np.linalg.norm(arm.kin.fk(plan.path.end).position - arm.kin.fk(sent.end).position)
            assert gap < 0.015, (plan.name, gap)
        np.testing.assert_allclose(shown.positions[-1], arm.home, atol=1e-9)
        ends = np.cumsum([p.path.duration for p in plans])
        for plan, t_end in zip(plans, ends):
            k = int(np.argmin(np.abs(shown.times - t_end)))
            np.testing.assert_allclose(shown.positions[k], plan.path.end, atol=1e-9)


def test_a_dry_run_place_back_plans_down_and_retreat(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=True)
        (obj,) = sim.object_states()
        result = arm.execute_grasp(box_grasp(obj), BOX[0], place_back=True)
        assert result.planned and not result.success, result.message
        assert result.stages == ("pregrasp", "approach", "lift", "place_back", "retreat", "home")
        assert rec.paths == [] and rec.gripper == [] and len(rec.shown) == 1


def test_a_dry_run_that_cannot_plan_fails_as_the_real_pick_would_and_shows_nothing(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=True)
        far = StampedPose(np.array([1.5, 0.0, 0.05]), np.array([1.0, 0.0, 0.0, 0.0]), "world")  # outside the box
        result = arm.execute_grasp(far, 0.04)
        assert not result.success and not result.planned and result.dry_run
        assert result.failure_reason == failures.REASON_UNREACHABLE
        assert result.message.startswith("dry run: ") and "workspace" in result.message
        bad = arm.execute_grasp(dataclasses.replace(far, frame_id="nowhere"), 0.04)
        assert bad.failure_reason == failures.REASON_INVALID_GOAL and bad.message.startswith("dry run: ")
        assert rec.paths == [] and rec.gripper == [] and rec.shown == []


def test_a_plan_only_check_of_a_real_arm_plans_the_pick_and_moves_nothing(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=False)
        q0 = arm.io.joint_state()[1]
        (obj,) = sim.object_states()
        ok = arm.check_pick(box_grasp(obj), BOX[0])
        assert ok.success and ok.planned and ok.failure_reason == "" and ok.stages == PATH_STAGES
        assert ok.planning_time_s > 0
        # beside the base, out of every reach tilt's reach: refused as the pick would refuse it
        behind = StampedPose(np.array([-0.05, 0.85, 0.03]), np.array([1.0, 0.0, 0.0, 0.0]), "world")
        refused = arm.check_pick(behind, 0.04)
        assert not refused.success and refused.failure_reason in (failures.REASON_NO_IK, failures.REASON_UNREACHABLE)
        assert arm.check_pick(dataclasses.replace(behind, frame_id="nowhere"), 0.04).failure_reason == \
            failures.REASON_INVALID_GOAL
        assert rec.paths == [] and rec.gripper == [] and rec.shown == []
        np.testing.assert_allclose(arm.io.joint_state()[1], q0, atol=1e-9)


def test_a_dry_run_camera_move_and_go_home_are_planned_and_shown_not_sent(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=True)
        q0 = arm.io.joint_state()[1]
        camera = arm.kin.camera_pose(q0)
        target = StampedPose(camera.position + np.array([0.05, 0.0, -0.05]), camera.quaternion, "world")
        moved = arm.move_camera(target)
        assert moved.planned and moved.dry_run and not moved.success and moved.reached is None
        assert moved.message.startswith("dry run: ")
        (shown,) = rec.shown
        reached = arm.kin.camera_pose(shown.end)
        assert np.linalg.norm(reached.position - target.position) < 0.005
        home = arm.go_home()
        assert not home.success and home.message.startswith("dry run: ")
        assert len(rec.shown) == 2 and rec.paths == [] and rec.gripper == []
        np.testing.assert_allclose(arm.io.joint_state()[1], q0, atol=1e-9)


def test_in_a_dry_run_the_arm_refuses_to_send_anything(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        arm, rec = make_arm(sim, dry_run=True)
        with pytest.raises(RuntimeError, match="dry run"):
            arm.grip(0.04, 10.0)
        with pytest.raises(RuntimeError, match="dry run"):
            arm.hold()
        assert rec.paths == [] and rec.gripper == []


def test_the_dry_run_setting_is_off_by_default_and_a_parameter():
    from graspseg_ros.arm.config import arm_configs
    from graspseg_ros.paths import node_parameters

    assert ArmConfig().dry_run is False
    assert node_parameters("arm_execution")["dry_run"] is False  # config/arm_execution.yaml: the sim graphs move
    assert arm_configs({"dry_run": True})[0].dry_run is True


# ---------------------------------------------------------------------------------------------- the launched node
@pytest.mark.integration
def test_the_node_in_a_dry_run_publishes_the_plan_and_no_command(module_domain_id, tmp_path_factory, launch_graph):
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from trajectory_msgs.msg import JointTrajectory

    from graspseg_interfaces.action import ExecuteGrasp
    from graspseg_interfaces.msg import Grasp
    from graspseg_nodes.capture_client import SimClient, spin_until
    from graspseg_nodes.conversions import pose_arrays, pose_msg

    objects = tmp_path_factory.mktemp("objects")
    (objects / "box.urdf").write_text(box_urdf(BOX))
    overrides = {"sim_bridge": {"capture_rate_hz": 0.0, "real_time_factor": 0.0, "scene.num_objects": 1,
                                "scene.source": "dir", "scene.objects_dir": str(objects), "scene.split": "all",
                                "scene.type": "packed", "scene.settle_time_s": 0.5, "camera.width_px": 160,
                                "camera.height_px": 120},
                 "arm_execution": {"dry_run": True}}
    with launch_graph("pick", module_domain_id, overrides, tmp_path_factory.mktemp("dry_logs"), "dry_test") as s:
        node, executor = s.node, s.executor
        sim = SimClient(node, executor)
        planned: list[JointTrajectory] = []
        node.create_subscription(JointTrajectory, contract.ARM_PLANNED_TRAJECTORY, planned.append, 10)
        pick = ActionClient(node, ExecuteGrasp, contract.EXECUTE_GRASP)
        assert pick.wait_for_server(timeout_sec=60.0), "arm_execution did not come up"
        # the sim subscribes to the command topics; in a dry run arm_execution publishes on neither
        for topic in (contract.ARM_TRAJECTORY, contract.GRIPPER_COMMAND):
            assert all(info.node_name != "arm_execution" for info in node.get_publishers_info_by_topic(topic)), topic
        assert sim.reset(seed=1).success
        (obj,) = sim.capture().messages["objects"].objects
        position, quaternion = pose_arrays(obj.pose)
        box_x = Pose(position, quaternion).rotation()[:, 0]
        closing = np.array([box_x[0], box_x[1], 0.0]) / np.linalg.norm(box_x[:2])
        approach = np.array([0.0, 0.0, -1.0])
        pose = Pose.from_rotation(position, np.column_stack([np.cross(closing, approach), closing, approach]))
        grasp = Grasp(pose=pose_msg(pose.position, pose.quaternion), width=BOX[0], quality=1.0)
        grasp.header.frame_id = contract.WORLD_FRAME

        deadline = time.monotonic() + 60.0
        while True:  # the action server can be up before the node's /joint_states subscription has matched
            future = pick.send_goal_async(ExecuteGrasp.Goal(grasp=grasp, place_back=False))
            assert spin_until(None, future.done, 30.0, executor)
            handle = future.result()
            assert handle.accepted
            done = handle.get_result_async()
            assert spin_until(None, done.done, 60.0, executor), "no result"
            result = done.result()
            if result.result.failure_reason != failures.REASON_TIMEOUT or time.monotonic() > deadline:
                break
        assert result.status == GoalStatus.STATUS_SUCCEEDED, result.result.message
        assert not result.result.success and result.result.failure_reason == ""
        assert result.result.message.startswith("dry run: "), result.result.message
        assert spin_until(None, lambda: len(planned) >= 1, 10.0, executor), "no plan on /arm/planned_trajectory"
        msg = planned[-1]
        assert msg.joint_names[:1] == ["panda_joint1"] and len(msg.points) > 10
        (after,) = sim.capture().messages["objects"].objects  # nothing moved: the box is still on the table
        assert abs(after.pose.position.x - obj.pose.position.x) < 1e-3 and after.pose.position.z > 0.0
