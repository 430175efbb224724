"""graspseg_ros.arm.kinematics: Pose algebra, FK against pybullet, IK accuracy/success, top-down symmetry, hand-eye."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.arm.kinematics import IKResult, Pose, RobotKinematics, interpolate_pose, rotation_about_z
from graspseg_ros.arm.robot_models import ROBOT_KINDS, build_robot_description
from sim_bridge.scene import SceneConfig
from sim_bridge.simulation import CameraMount, SimConfig, Simulation

TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP x = base x, y = -base y, z = -base z (approach straight down)
HOME_TCP = np.array([0.45, 0.0, 0.50])
N_POSES = 200
MIN_SUCCESS = 0.995
MAX_POSITION_ERROR = 1e-3  # m
MAX_ORIENTATION_ERROR = math.radians(0.5)
TINY_SCENE = SceneConfig(scene_type="packed", num_objects=1, seed=0, source="primitives", settle_time=0.2)


def default_hand_eye() -> Pose:
    mount = CameraMount()
    return Pose.from_xyz_rpy(mount.xyz, mount.rpy)


@pytest.fixture(scope="module", params=ROBOT_KINDS)
def robot(request: pytest.FixtureRequest):
    description = build_robot_description(request.param)
    kin = RobotKinematics(description.urdf_path, description.arm_joints, tcp_frame=description.tcp_link,
                          flange_frame=description.flange_link, hand_eye=default_hand_eye())
    return description, kin


def top_down_pose(position, yaw: float) -> Pose:
    return Pose.from_rotation(position, TOP_DOWN) @ rotation_about_z(yaw)


def check_batch(kin: RobotKinematics, results: list[IKResult], targets: list[Pose]) -> None:
    """Success rate, residuals (reported and recomputed by FK) and joint limits of a batch of IK solves."""
    successes = [r.success for r in results]
    assert np.mean(successes) >= MIN_SUCCESS, f"IK success {np.mean(successes):.3f}"
    for result, target in zip(results, targets):
        assert kin.within_limits(result.q)
        if not result.success:
            continue
        solved = result.target if result.target is not None else target
        position_error, orientation_error = kin.fk(result.q).distance(solved)
        assert position_error < MAX_POSITION_ERROR and result.position_error < MAX_POSITION_ERROR
        assert orientation_error < MAX_ORIENTATION_ERROR and result.orientation_error < MAX_ORIENTATION_ERROR
        assert abs(position_error - result.position_error) < 1e-9


# --------------------------------------------------------------------------------------------------------- Pose


def test_pose_algebra_round_trips():
    rng = np.random.default_rng(0)
    a = Pose.from_xyz_rpy(rng.normal(size=3), rng.uniform(-3, 3, 3))
    b = Pose.from_xyz_rpy(rng.normal(size=3), rng.uniform(-3, 3, 3))
    assert np.allclose((a @ b).matrix(), a.matrix() @ b.matrix())
    assert np.allclose((a @ a.inverse()).matrix(), np.eye(4), atol=1e-12)
    assert np.allclose(Pose.from_matrix(a.matrix()).matrix(), a.matrix())
    assert np.allclose(Pose.from_xyz_rpy(a.position, a.rpy()).matrix(), a.matrix())
    points = rng.normal(size=(5, 3))
    assert np.allclose(a.transform_points(points), (a.matrix() @ np.c_[points, np.ones(5)].T).T[:, :3])
    half = interpolate_pose(a, b, 0.5)
    _, angle_ab = a.distance(b)
    assert a.distance(half)[1] == pytest.approx(angle_ab / 2, abs=1e-9)


def test_pose_rpy_matches_pybullet_convention():
    import pybullet as p

    rpy = (0.3, -0.7, 2.1)
    expected = np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)
    assert np.allclose(Pose.from_xyz_rpy((0, 0, 0), rpy).rotation(), expected)


def test_pose_rejects_bad_values():
    with pytest.raises(ValueError):
        Pose(np.array([np.nan, 0.0, 0.0]), np.array([0, 0, 0, 1.0]))
    with pytest.raises(ValueError):
        Pose(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        Pose(np.zeros(2), np.array([0, 0, 0, 1.0]))


# ------------------------------------------------------------------------------------------------------------ FK


def test_model_has_the_arm_joints_only(robot):
    description, kin = robot
    assert kin.arm_joints == description.arm_joints
    assert kin.dof == len(description.arm_joints) == kin.lower.size == kin.upper.size == kin.velocity_limits.size
    assert np.all(kin.lower < kin.upper) and np.all(kin.velocity_limits > 0)
    assert kin.jacobian(np.array(description.home)).shape == (6, kin.dof)


def test_home_tcp_is_over_the_table_pointing_down(robot):
    description, kin = robot
    tcp = kin.fk(description.home)
    assert np.allclose(tcp.position, HOME_TCP, atol=2e-3)
    assert np.allclose(tcp.rotation(), TOP_DOWN, atol=2e-3)


def test_jacobian_matches_finite_differences(robot):
    description, kin = robot
    q = np.array(description.home) + 0.1
    jac = kin.jacobian(q)
    h = 1e-6
    for i in range(kin.dof):
        dq = np.zeros(kin.dof)
        dq[i] = h
        a, b = kin.fk(q - dq), kin.fk(q + dq)
        assert np.allclose((b.position - a.position) / (2 * h), jac[:3, i], atol=1e-5)
        rotation_rate = b.rotation() @ a.rotation().T
        omega = np.array([rotation_rate[2, 1] - rotation_rate[1, 2], rotation_rate[0, 2] - rotation_rate[2, 0],
                          rotation_rate[1, 0] - rotation_rate[0, 1]]) / 2 / (2 * h)
        assert np.allclose(omega, jac[3:, i], atol=1e-5)


@pytest.fixture(scope="module")
def sim(robot):
    description, _ = robot
    with Simulation(SimConfig(robot=description.kind, scene=TINY_SCENE)) as simulation:
        yield simulation


def test_fk_and_camera_pose_match_pybullet(robot, sim):
    description, kin = robot
    rng = np.random.default_rng(1)
    configurations = [np.array(description.home)] + [kin.random_configuration(rng) for _ in range(5)]
    for q in configurations:
        sim.robot.reset_joints(q)
        for frame in (description.tcp_link, description.flange_link):
            position, quaternion = sim.robot.link_pose(frame)
            d_pos, d_rot = kin.fk(q, frame).distance(Pose(position, quaternion))
            assert d_pos < 1e-5 and d_rot < 1e-5, frame
        position, quaternion = sim.camera_pose()
        d_pos, d_rot = kin.camera_pose(q).distance(Pose(position, quaternion))
        assert d_pos < 1e-5 and d_rot < 1e-5
        d_pos, d_rot = kin.fk(q, kin.camera_frame).distance(Pose(position, quaternion))
        assert d_pos < 1e-5 and d_rot < 1e-5
    sim.robot.reset_joints(description.home)


def test_camera_pose_needs_a_hand_eye(robot):
    description, _ = robot
    bare = RobotKinematics(description.urdf_path, description.arm_joints)
    with pytest.raises(ValueError, match="hand_eye"):
        bare.camera_pose(description.home)


def test_constructor_rejects_unknown_joints_and_frames(robot):
    description, kin = robot
    with pytest.raises(ValueError, match="not in the URDF"):
        RobotKinematics(description.urdf_path, ("no_such_joint",))
    with pytest.raises(ValueError, match="unknown frame"):
        kin.fk(description.home, "no_such_frame")
    with pytest.raises(ValueError):
        kin.fk(np.zeros(kin.dof + 1))


def test_grasp_in_base_round_trip(robot):
    description, kin = robot
    rng = np.random.default_rng(2)
    q = np.array(description.home) + rng.normal(0, 0.1, kin.dof)
    grasp_in_base = top_down_pose([0.5, 0.1, 0.05], 0.4)
    grasp_in_camera = kin.camera_pose(q).inverse() @ grasp_in_base
    back = kin.grasp_in_base(grasp_in_camera, q)
    d_pos, d_rot = back.distance(grasp_in_base)
    assert d_pos < 1e-12 and d_rot < 1e-9
    # the grasp straight below the home camera lies along the optical axis
    home_camera = kin.camera_pose(description.home)
    ahead = kin.grasp_in_base(Pose(np.array([0.0, 0.0, 0.3]), np.array([0, 0, 0, 1.0])), description.home)
    assert np.allclose(ahead.position, home_camera.position + 0.3 * home_camera.rotation()[:, 2])


# ------------------------------------------------------------------------------------------------------------ IK


def test_ik_on_random_reachable_poses(robot):
    description, kin = robot
    rng = np.random.default_rng(3)
    home = np.array(description.home)
    results, targets = [], []
    for i in range(N_POSES):
        q = kin.random_configuration(rng)
        target = kin.fk(q)
        seed = home if i % 2 == 0 else kin.clamp(q + rng.normal(0.0, 0.2, kin.dof))
        results.append(kin.ik(target, seed, rng=rng))
        targets.append(target)
    check_batch(kin, results, targets)


def test_ik_on_top_down_grasps_over_the_table(robot):
    description, kin = robot
    rng = np.random.default_rng(4)
    results, targets = [], []
    for _ in range(N_POSES):
        position = [rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(0.02, 0.25)]
        target = top_down_pose(position, rng.uniform(-math.pi, math.pi))
        results.append(kin.ik_top_down(target, description.home, rng=rng))
        targets.append(target)
    check_batch(kin, results, targets)
    for result, target in zip(results, targets):
        if result.success:  # the solved pose is the request or its half-turn about the approach axis
            _, angle = target.distance(result.target)
            assert angle == pytest.approx(math.pi if result.flipped else 0.0, abs=1e-9)
            assert np.allclose(result.target.rotation()[:, 2], [0, 0, -1], atol=1e-9)


def test_ik_from_the_solution_returns_at_once(robot):
    description, kin = robot
    result = kin.ik(kin.fk(description.home), description.home)
    assert result.success and result.iterations == 0 and result.restarts == 0
    assert np.allclose(result.q, description.home)


def test_unreachable_target_fails_honestly(robot):
    description, kin = robot
    target = top_down_pose([2.0, 0.0, 0.3], 0.0)
    result = kin.ik(target, description.home, restarts=2)
    assert not result.success
    assert result.position_error > 0.5
    assert kin.within_limits(result.q)
    assert "did not converge" in result.message
    assert not kin.ik_top_down(target, description.home, restarts=1).success


def test_bad_ik_input_raises(robot):
    description, kin = robot
    with pytest.raises(ValueError):
        kin.ik(Pose(np.array([0.5, 0.0, np.nan]), np.array([1.0, 0, 0, 0])), description.home)
    with pytest.raises(ValueError):
        kin.ik(kin.fk(description.home), np.full(kin.dof, np.nan))
    with pytest.raises(ValueError):
        kin.ik(kin.fk(description.home), description.home, position_tolerance=0.0)


def test_ik_top_down_picks_the_yaw_with_less_wrist_motion(robot):
    description, kin = robot
    home = np.array(description.home)
    home_tcp = kin.fk(home)
    for yaw in (math.radians(150), math.radians(-150), math.radians(30)):
        target = Pose(home_tcp.position + np.array([0.05, 0.05, -0.2]), home_tcp.quaternion) @ rotation_about_z(yaw)
        chosen = kin.ik_top_down(target, home)
        as_given = kin.ik(target, home)
        flipped = kin.ik(target @ rotation_about_z(math.pi), home)
        assert chosen.success and as_given.success and flipped.success
        motion = {False: np.linalg.norm(as_given.q - home), True: np.linalg.norm(flipped.q - home)}
        assert chosen.flipped == (motion[True] < motion[False])
        assert chosen.flipped == (abs(yaw) > math.pi / 2)  # a 150-degree turn is a -30-degree turn of the jaws
        assert np.linalg.norm(chosen.q - home) == pytest.approx(min(motion.values()))


def test_from_description_and_joint_state_helpers(robot):
    description, kin = robot
    same = RobotKinematics.from_description(description, default_hand_eye())
    assert same.arm_joints == kin.arm_joints
    d_pos, d_rot = same.camera_pose(description.home).distance(kin.camera_pose(description.home))
    assert d_pos < 1e-12 and d_rot < 1e-9
    names = list(description.finger_joints) + list(reversed(description.arm_joints))
    positions = [0.04, 0.04] + list(reversed(description.home))
    assert np.allclose(kin.q_from_joint_state(names, positions), description.home)
    with pytest.raises(ValueError, match="lacks"):
        kin.q_from_joint_state(names[:-1], positions[:-1])
    with pytest.raises(ValueError):
        RobotKinematics.from_description(object())
