"""The Simulation facade: reset, stepping, trajectories, gripper, eye-in-hand camera — without ROS."""
from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from graspseg_ros.camera_model import CameraIntrinsics, backproject, transform_points
from sim_bridge.scene import SceneConfig
from sim_bridge.simulation import CameraMount, SimConfig, Simulation, scene_config_with
from sim_bridge.trajectory import JointTrajectorySpec, TrajectoryError, TrajectoryPoint

SMALL = SceneConfig(scene_type="pile", num_objects=3, seed=3, source="primitives", settle_time=1.0)


@pytest.fixture(scope="module", params=["panda", "ur5"])
def sim(request):
    mount = CameraMount(intrinsics=CameraIntrinsics.realsense_d435(320, 240))
    with Simulation(SimConfig(robot=request.param, scene=SMALL, eye_in_hand=mount)) as s:
        yield s


def rotation(quaternion_xyzw) -> np.ndarray:
    return np.asarray(p.getMatrixFromQuaternion(list(quaternion_xyzw))).reshape(3, 3)


def test_eye_in_hand_camera_looks_down_on_the_table_with_image_up_away_from_the_robot(sim):
    position, quaternion = sim.camera_pose()
    r = rotation(quaternion)
    assert r[:, 2] @ np.array([0, 0, -1.0]) > math.cos(math.radians(5))  # optical z down
    assert r[:, 1] @ np.array([-1.0, 0, 0]) > math.cos(math.radians(5))  # image down = towards the robot
    assert 0.3 < position[2] < 0.8 and 0.2 < position[0] < 0.7


def test_capture_is_consistent_with_the_camera_pose(sim):
    cap = sim.capture()
    assert cap.rgb.shape == (240, 320, 3) and cap.depth.shape == (240, 320) and cap.instances.shape == (240, 320)
    assert cap.depth.dtype == np.float32 and cap.instances.dtype == np.uint16
    np.testing.assert_allclose(cap.position, sim.camera_pose()[0])
    # table pixels back-projected to world land on the table top (z = 0) to a few mm
    xyz = backproject(cap.depth, cap.intrinsics).reshape(-1, 3)
    table = (cap.instances.reshape(-1) == 0) & np.isfinite(xyz[:, 2])
    world = transform_points(xyz[table], cap.position, cap.quaternion_xyzw)
    on_top = np.abs(world[:, 2]) < 0.01
    assert on_top.mean() > 0.9
    assert np.median(np.abs(world[on_top, 2])) < 0.002
    assert set(np.unique(cap.instances)) - {0} <= {o.label for o in sim.objects}


def test_trajectory_is_followed_and_a_bad_one_leaves_the_motion_alone(sim):
    names, q0, _, _ = sim.joint_state()
    arm = sim.description.arm_joints
    goal = [q0[names.index(n)] + 0.1 for n in arm]
    sim.start_trajectory(JointTrajectorySpec(arm, (TrajectoryPoint(1.0, tuple(goal), None),)))
    with pytest.raises(TrajectoryError, match="unknown"):
        sim.start_trajectory(JointTrajectorySpec(("nope",), (TrajectoryPoint(1.0, (0.0,), None),)))
    sim.step(int(1.5 * 240))
    _, q1, _, _ = sim.joint_state()
    np.testing.assert_allclose([q1[names.index(n)] for n in arm], goal, atol=0.01)
    home = JointTrajectorySpec(arm, (TrajectoryPoint(1.0, tuple(sim.description.home), None),))
    sim.start_trajectory(home)
    sim.step(int(1.5 * 240))


def test_gripper_command_is_clamped_and_bad_values_refused(sim):
    assert sim.set_gripper(1.0, 20.0) == pytest.approx(sim.description.max_opening)
    with pytest.raises(ValueError):
        sim.set_gripper(math.nan, 20.0)
    with pytest.raises(ValueError):
        sim.set_gripper(0.02, 0.0)
    sim.set_gripper(0.0, 20.0)
    sim.step(240)
    status = sim.gripper_status()
    assert status.width < 0.005 and status.target_width == 0.0
    sim.set_gripper(sim.description.max_opening, 20.0)
    sim.step(240)
    assert sim.gripper_status().width > sim.description.max_opening - 0.005


def test_time_keeps_running_across_resets_and_bad_requests_change_nothing(sim):
    t = sim.time
    names = [o.spec.key for o in sim.objects]
    with pytest.raises(ValueError, match="num_objects"):
        sim.reset(scene_config_with(SMALL, {"num_objects": 101}))
    assert [o.spec.key for o in sim.objects] == names
    sim.reset(scene_config_with(SMALL, {"seed": 4, "num_objects": 2}))
    assert sim.time >= t and len(sim.objects) == 2


def test_scene_config_with_keeps_fields_for_empty_request_values():
    merged = scene_config_with(SMALL, {"scene_type": "", "num_objects": 0, "seed": -1, "split": "test"})
    assert (merged.scene_type, merged.num_objects, merged.seed, merged.split) == ("pile", 3, 3, "test")


def test_object_states_carry_the_local_bounding_box(sim):
    for state, obj in zip(sim.object_states(), sim.objects):
        size = state.local_aabb_max - state.local_aabb_min
        assert np.all(size > 0.005) and np.all(size < 0.3)
        prim = obj.spec.primitive
        if prim is not None and prim.shape == "box":
            np.testing.assert_allclose(size, 2 * np.asarray(prim.dims), atol=0.003)


def test_no_object_rests_on_the_robot_after_a_reset(sim):
    # this 20-object pile (test split, seed 0) stacks its last drop onto the hand at the home pose: such objects
    # are taken out of the scene, so an episode starts with the gripper free
    sim.reset(SceneConfig(scene_type="pile", num_objects=20, seed=0, source="mixed", split="test"))
    p.performCollisionDetection(physicsClientId=sim.client)
    ids = {o.body_id for o in sim.objects}
    touching = {c[2] for c in p.getContactPoints(bodyA=sim.robot.body_id, physicsClientId=sim.client)} & ids
    assert not touching
    assert 18 <= len(sim.objects) < 20  # the one on the hand is gone (and at most one fell off the table)
    assert not sim.robot.finger_contact_bodies()


# ------------------------------------------------------------------------------------- the node's settings, pacing
def test_node_settings_make_the_simulation_config():
    from graspseg_ros.depth_noise import DepthNoiseParams
    from graspseg_ros.settings import from_parameters
    from sim_bridge.config import SimBridgeConfig, sim_config

    config = sim_config(from_parameters(SimBridgeConfig, {
        "camera.width_px": 320, "camera.height_px": 240, "camera.fx_px": 300.0, "camera.max_depth_m": 2.0,
        "overhead.enabled": True, "noise.enabled": True, "noise.seed": 7, "table.size_x_m": 0.7,
        "scene.num_objects": 4, "scene.settle_time_s": 0.5, "scene.max_rest_width_m": 0.05, "robot": "ur5"}))
    d435 = CameraIntrinsics.realsense_d435(320, 240)
    assert config.eye_in_hand.intrinsics == CameraIntrinsics(320, 240, 300.0, d435.fy, d435.cx, d435.cy)
    assert (config.eye_in_hand.min_depth, config.eye_in_hand.max_depth) == (0.1, 2.0)
    assert config.eye_in_hand.xyz == (0.065, 0.0, 0.04) and config.eye_in_hand.rpy == (0.0, 0.0, math.pi / 2)
    assert config.overhead is not None and config.overhead.intrinsics == config.eye_in_hand.intrinsics
    assert config.overhead.xyz == (0.5, 0.0, 1.0)
    assert config.noise == DepthNoiseParams() and config.noise_seed == 7 and config.robot == "ur5"
    assert (config.table.size_x, config.table.size_y) == (0.7, 1.2)
    assert config.scene == SceneConfig(num_objects=4, settle_time=0.5, max_rest_width=0.05, objects_dir=None,
                                       max_reach=0.78)
    assert config.empty_bin and config.sleep_resting_objects
    plain = sim_config(SimBridgeConfig())
    assert plain.overhead is None and plain.noise is None and plain.eye_in_hand == CameraMount()


@pytest.mark.parametrize("values, words", [
    ({"hand_eye.xyz_m": [0.1, 0.0]}, "hand_eye.xyz_m"),
    ({"overhead.rpy_rad": [0.0, math.nan, 0.0]}, "overhead.rpy_rad"),
    ({"camera.min_depth_m": 3.0}, "min_depth_m"),
    ({"camera.width_px": 0}, "camera size"),
    ({"renderer": "vulkan"}, "renderer"),
    ({"real_time_factor": -1.0}, "real_time_factor"),
    ({"scene.split": "everything"}, "scene.split"),
])
def test_nonsense_node_settings_are_refused(values, words):
    from graspseg_ros.settings import from_parameters
    from sim_bridge.config import SimBridgeConfig, sim_config

    with pytest.raises(ValueError, match=words):
        sim_config(from_parameters(SimBridgeConfig, values))


def test_pacing_as_fast_as_possible_schedules_state_ground_truth_and_captures_in_sim_time(sim):
    from sim_bridge.pacing import Pacing

    pacing = Pacing(sim, real_time_factor=0.0, capture_rate_hz=2.0, state_rate_hz=50.0, ground_truth_rate_hz=0.0)
    start, ticks = sim.time, [pacing.tick() for _ in range(30)]  # 12 steps each: 1.5 s of sim time
    assert sim.time == pytest.approx(start + 1.5)
    assert all(t.state for t in ticks)  # 50 Hz is more often than a tick
    assert [t.ground_truth for t in ticks] == [True] + [False] * 29  # rate 0: only the first tick
    assert [i for i, t in enumerate(ticks) if t.capture] == [0, 10, 20]  # every 0.5 s
    pacing.capture_next_tick()
    assert pacing.tick().capture


def test_pacing_follows_the_wall_clock_and_drops_a_backlog(sim):
    from sim_bridge.pacing import MAX_CATCH_UP_S, Pacing

    wall = [100.0]
    pacing = Pacing(sim, real_time_factor=0.5, capture_rate_hz=0.0, state_rate_hz=50.0, ground_truth_rate_hz=5.0,
                    clock=lambda: wall[0])
    start = sim.time
    wall[0] += 0.2
    assert not pacing.tick().lagging and sim.time == pytest.approx(start + 0.1, abs=1 / 240)
    wall[0] += 4 * MAX_CATCH_UP_S
    before = sim.time
    assert pacing.tick().lagging and sim.time == pytest.approx(before + 1 / 240)  # re-anchored, no burst
    # two captures with no physics in between still get two stamps
    assert pacing.capture_stamp() < pacing.capture_stamp()
