"""The pick sequence (graspseg_ros.arm.pick) in-process over the pybullet sim (sim_bridge.inprocess.arm), no ROS."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from graspseg_ros.arm import failures
from graspseg_ros.arm.config import ArmConfig, arm_configs
from graspseg_ros.arm.kinematics import Pose
from graspseg_ros.arm.pick import Arm, RobotModel, StampedPose
from graspseg_ros.arm.pick_planning import PickConfig
from graspseg_ros.settings import to_parameters
from sim_bridge.inprocess.arm import in_process_arm, nanosecond_time
from sim_bridge.objects import box_urdf
from sim_bridge.scene import SceneConfig
from sim_bridge.simulation import SimConfig, Simulation

BOX = (0.04, 0.06, 0.05)  # full size (m); the jaws close along the 4 cm side
BIN_CENTER, BIN_INNER = (-0.06, 0.55), (0.30, 0.30)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> SceneConfig:
    objects = tmp_path_factory.mktemp("objects")
    (objects / "box.urdf").write_text(box_urdf(BOX))
    return SceneConfig(scene_type="packed", num_objects=1, seed=0, source="dir", objects_dir=str(objects),
                       split="all", settle_time=0.5)


@pytest.fixture(scope="module")
def cell(scene):
    with Simulation(SimConfig(scene=scene)) as sim:
        yield sim, in_process_arm(sim)


def reset(cell, scene, seed: int):
    sim, arm = cell
    sim.reset(SceneConfig(**{**scene.__dict__, "seed": seed}))
    arm.io.record()
    (obj,) = sim.object_states()
    return sim, arm, obj


def box_grasp(obj) -> Pose:
    """A top-down grasp across the box's narrow side (world frame)."""
    box_x = Pose(obj.position, obj.quaternion_xyzw).rotation()[:, 0]
    closing = np.array([box_x[0], box_x[1], 0.0]) / np.linalg.norm(box_x[:2])
    approach = np.array([0.0, 0.0, -1.0])
    return Pose.from_rotation(obj.position, np.column_stack([np.cross(closing, approach), closing, approach]))


def world(pose: Pose, frame: str = "world", stamp: float = 0.0) -> StampedPose:
    return StampedPose(pose.position, pose.quaternion, frame, stamp)


def test_pick_a_box_into_the_bin(cell, scene):
    sim, arm, obj = reset(cell, scene, 1)
    stages: list[str] = []
    result = arm.execute_grasp(world(box_grasp(obj)), BOX[0], feedback=stages.append)
    assert result.success, (result.failure_reason, result.message)
    assert stages == ["open", "pregrasp", "approach", "close", "lift", "to_bin", "release", "home"]
    assert result.planning_time_s > 0 and result.execution_time_s > result.planning_time_s
    assert result.os_score == result.oe_score == -1.0  # measured in place-back mode only
    (after,) = sim.object_states()
    assert abs(after.position[0] - BIN_CENTER[0]) < BIN_INNER[0] / 2
    assert abs(after.position[1] - BIN_CENTER[1]) < BIN_INNER[1] / 2 and after.position[2] < 0.0
    np.testing.assert_allclose(arm.io.joint_state()[1], arm.home, atol=0.01)


def test_a_pick_is_deterministic(scene):
    runs = []
    for _ in range(2):
        with Simulation(SimConfig(scene=SceneConfig(**{**scene.__dict__, "seed": 1}))) as sim:
            arm = in_process_arm(sim)
            (obj,) = sim.object_states()
            arm.execute_grasp(world(box_grasp(obj)), BOX[0])
            runs.append((sim.time, sim.object_states()[0].position, arm.io.joint_state()[1]))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def test_place_back_scores_a_box_high(cell, scene):
    sim, arm, obj = reset(cell, scene, 2)
    result = arm.execute_grasp(world(box_grasp(obj)), BOX[0], place_back=True)
    assert result.success and result.message == "object placed back", result.message
    assert result.os_score > 0.9 and result.oe_score > 0.9, (result.os_score, result.oe_score)
    (after,) = sim.object_states()
    assert np.linalg.norm(after.position[:2] - obj.position[:2]) < 0.01


def test_closing_on_nothing_is_an_empty_grasp(cell, scene):
    sim, arm, obj = reset(cell, scene, 3)
    grasp = box_grasp(obj)
    beside = Pose(grasp.position + np.array([0.0, -0.2 if obj.position[1] > 0 else 0.2, 0.0]), grasp.quaternion)
    stages: list[str] = []
    result = arm.execute_grasp(world(beside), BOX[0], feedback=stages.append)
    assert not result.success and result.failure_reason == failures.REASON_EMPTY_GRASP, result.message
    assert stages[-2:] == ["close", "retreat"]
    assert sim.gripper_status().width > 0.07  # opened again before backing off


def test_a_lift_that_cannot_be_planned_lets_go_of_the_object_first(cell, scene, monkeypatch):
    from graspseg_ros.arm import pick as pick_module
    from graspseg_ros.arm.pick_planning import REASON_NO_IK, StagePlan

    sim, arm, obj = reset(cell, scene, 1)
    monkeypatch.setattr(pick_module, "plan_lift", lambda *args: StagePlan("lift", None, REASON_NO_IK, "lift: no way up"))
    stages: list[str] = []
    result = arm.execute_grasp(world(box_grasp(obj)), BOX[0], feedback=stages.append)
    assert not result.success and result.failure_reason == REASON_NO_IK and "opened again" in result.message
    assert stages[-1] == "close" and sim.gripper_status().width > 0.07  # not left clamped on the box
    monkeypatch.undo()
    arm.go_home()  # and the arm can leave it
    np.testing.assert_allclose(arm.io.joint_state()[1], arm.home, atol=0.01)


def test_fingers_landing_on_the_box_are_a_collision_on_approach(cell, scene):
    sim, arm, obj = reset(cell, scene, 4)
    # close across the 6 cm side with a 2 cm opening (+2 cm margin): the fingers come down on the box top
    turned = box_grasp(obj) @ Pose.from_xyz_rpy((0, 0, 0), (0, 0, math.pi / 2))
    lowered = Pose(turned.position - np.array([0.0, 0.0, 0.015]), turned.quaternion)
    result = arm.execute_grasp(world(lowered), 0.02)
    assert not result.success and result.failure_reason == failures.REASON_COLLISION, result.message
    (after,) = sim.object_states()
    assert abs(after.position[2] - obj.position[2]) < 0.01  # the box was not picked up


def test_a_contact_seen_late_is_still_a_collision_where_it_began(cell, scene, monkeypatch):
    sim, arm, obj = reset(cell, scene, 4)
    turned = box_grasp(obj) @ Pose.from_xyz_rpy((0, 0, 0), (0, 0, math.pi / 2))
    lowered = Pose(turned.position - np.array([0.0, 0.0, 0.015]), turned.quaternion)
    # the polled reading never shows the touch (as when gripper states arrive late); the stamped log does
    reading = arm.io.gripper_state
    monkeypatch.setattr(arm.io, "gripper_state", lambda: dataclasses.replace(reading(), contact=False))
    result = arm.execute_grasp(world(lowered), 0.02)
    assert not result.success and result.failure_reason == failures.REASON_COLLISION, result.message
    shortfall_cm = float(result.message.split("contact ")[1].split(" cm")[0])
    assert 3.0 < shortfall_cm < 5.5  # the box top, 4 cm above the lowered grasp, not where the push ended


def test_a_grasp_in_the_camera_frame_is_resolved_at_its_stamp(cell, scene):
    sim, arm, obj = reset(cell, scene, 6)
    camera = Pose(*sim.camera_pose())
    in_camera = camera.inverse() @ box_grasp(obj)
    stamp = nanosecond_time(sim.time)
    arm.io.sleep(0.5)  # the arm holds still: the joint states after the capture say the same
    result = arm.execute_grasp(world(in_camera, arm.camera_frame, stamp), BOX[0])
    assert result.success, (result.failure_reason, result.message)
    assert sim.object_states()[0].position[2] < 0.0  # in the bin


@pytest.mark.parametrize("case", ["out_of_reach", "nan", "unknown_frame", "stale", "future", "negative_width"])
def test_bad_goals_fail_before_anything_moves(cell, scene, case):
    sim, arm, obj = reset(cell, scene, 5)
    grasp = StampedPose(np.array([0.5, 0.0, 0.05]), np.array([1.0, 0.0, 0.0, 0.0]), "world")
    width = 0.03
    if case == "out_of_reach":
        grasp = StampedPose(np.array([2.0, 0.0, 0.05]), grasp.quaternion_xyzw, "world")
    elif case == "nan":
        grasp = StampedPose(np.array([0.5, math.nan, 0.05]), grasp.quaternion_xyzw, "world")
    elif case == "unknown_frame":
        grasp = StampedPose(grasp.position, grasp.quaternion_xyzw, "moon")
    elif case in ("stale", "future"):
        stamp = 0.001 if case == "stale" else sim.time + 5.0
        grasp = StampedPose(grasp.position, grasp.quaternion_xyzw, arm.camera_frame, stamp)
    else:
        width = -0.01
    before, steps = arm.io.joint_state()[1], sim.steps
    result = arm.execute_grasp(grasp, width)
    expected = failures.REASON_UNREACHABLE if case == "out_of_reach" else failures.REASON_INVALID_GOAL
    assert not result.success and result.failure_reason == expected, result.message
    assert sim.steps == steps  # refused before any motion
    np.testing.assert_array_equal(arm.io.joint_state()[1], before)


@pytest.mark.parametrize("stage", ["pregrasp", "approach", "lift"])
def test_a_cancel_stops_the_arm_where_it_is(cell, scene, stage):
    sim, arm, obj = reset(cell, scene, 1)
    stages: list[str] = []
    polls_after = []

    def cancelled() -> bool:
        if stage in stages:
            polls_after.append(sim.time)
        return len(polls_after) > 3  # a few polls into the stage

    result = arm.execute_grasp(world(box_grasp(obj)), BOX[0], feedback=stages.append, cancelled=cancelled)
    assert not result.success and result.failure_reason == failures.REASON_CANCELED, result.message
    assert stages[-1] == stage and result.message == f"canceled during {stage}"
    assert sim.time - polls_after[-1] < 0.05  # answered at once, not at the end of the stage
    arm.io.sleep(0.2)
    stopped = arm.io.joint_state()[1]
    arm.io.sleep(0.5)
    np.testing.assert_allclose(arm.io.joint_state()[1], stopped, atol=2e-3)  # still within 0.2 s, and held there
    if stage == "lift":
        assert sim.gripper_status().width > 0.03  # the jaws kept the box


def test_a_camera_move_with_a_bad_tolerance_is_refused_before_moving(cell, scene):
    sim, arm, obj = reset(cell, scene, 1)
    position, quaternion = sim.camera_pose()
    steps = sim.steps
    for tolerance in (math.nan, -0.01, math.inf):
        result = arm.move_camera(StampedPose(position + np.array([0.05, 0.0, 0.0]), quaternion, "world"), tolerance)
        assert not result.success and result.message.startswith(failures.REASON_INVALID_GOAL), result.message
    assert sim.steps == steps


def test_a_canceled_camera_move_says_so(cell, scene):
    sim, arm, obj = reset(cell, scene, 1)
    position, quaternion = sim.camera_pose()
    result = arm.move_camera(StampedPose(position + np.array([0.05, 0.0, 0.0]), quaternion, "world"),
                             cancelled=lambda: True)
    assert not result.success and result.canceled, result.message
    assert arm.go_home().success


def test_move_camera_then_go_home(cell, scene):
    sim, arm, obj = reset(cell, scene, 1)
    position, quaternion = sim.camera_pose()
    target = position + np.array([0.05, -0.04, 0.0])
    result = arm.move_camera(StampedPose(target, quaternion, "world"))
    assert result.success and result.position_error_m < 0.005, result.message
    assert result.reached_frame == sim.description.base_link
    np.testing.assert_allclose(sim.camera_pose()[0], target, atol=0.005)
    assert arm.go_home().success
    np.testing.assert_allclose(sim.camera_pose()[0], position, atol=0.005)


def test_a_motion_that_never_starts_is_a_timeout(cell, scene, monkeypatch):
    sim, arm, obj = reset(cell, scene, 1)
    impatient = Arm(arm.io, RobotModel(arm.kin, arm.home + 0.3, sim.description.base_link),
                    ArmConfig(stage_timeout_s=0.5))
    monkeypatch.setattr(sim, "start_trajectory", lambda *args, **kwargs: None)  # the sim ignores the path
    result = impatient.go_home()
    assert not result.success and result.message.startswith(f"{failures.REASON_TIMEOUT}: home: not reached")


def test_a_clock_that_goes_back_mid_motion_fails_the_stage_at_once(cell, scene, monkeypatch):
    sim, arm, obj = reset(cell, scene, 1)
    real = arm.io.joint_state
    calls = []

    def restarted() -> tuple[float, np.ndarray]:  # after a few polls the stamps start again near 0
        stamp, q = real()
        calls.append(stamp)
        return (stamp if len(calls) < 5 else stamp - 1000.0), q

    monkeypatch.setattr(arm.io, "joint_state", restarted)
    result = arm.move_camera(StampedPose(sim.camera_pose()[0] + np.array([0.05, 0.0, 0.0]), sim.camera_pose()[1],
                                         "world"))
    assert not result.success and "clock went back" in result.message, result.message
    assert len(calls) < 20


def test_the_configs_come_from_flat_parameters():
    arm, pick, gripper = arm_configs({"robot": "ur5", "pick.reach_tilts_deg": [], "gripper.max_opening_m": 0.1})
    assert arm.robot == "ur5" and pick.reach_tilts_deg == () and gripper.max_opening_m == 0.1
    assert arm_configs(to_parameters(PickConfig(lift_height_m=0.2), "pick."))[1].lift_height_m == 0.2
    with pytest.raises(ValueError, match="robot must be one of"):
        arm_configs({"robot": "kuka"})


def test_the_failure_reasons_are_the_actions():
    action = pytest.importorskip("graspseg_interfaces.action")
    result = action.ExecuteGrasp.Result
    declared = {getattr(result, name) for name in dir(result) if name.startswith("REASON_")}
    assert declared == set(failures.REASONS)
