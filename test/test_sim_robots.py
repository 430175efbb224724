"""Robot descriptions (graspseg_ros.arm.robot_models: URDF generation, the cache) and sim_bridge.robots.SimRobot
(pinocchio/pybullet agreement, control, grasping)."""

from __future__ import annotations

import threading
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from graspseg_ros.arm.robot_models import (HAND_TO_TCP_Z, ROBOT_KINDS, RobotDescription, build_robot_description,
                                           default_cache_dir, joint_limits, panda_source_dir)
from graspseg_ros.gripper import PANDA_HAND
from sim_bridge.robots import SimRobot
from sim_bridge.trajectory import JointTrajectorySpec, TrajectoryFollower, TrajectoryPoint, validate_trajectory

DT = 1.0 / 240.0
HOME_TCP_POSITION = np.array([0.45, 0.0, 0.50])


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("robots")


@pytest.fixture(scope="module", params=ROBOT_KINDS)
def description(request: pytest.FixtureRequest, cache_dir: Path) -> RobotDescription:
    return build_robot_description(request.param, cache_dir)


@pytest.fixture()
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    p.setTimeStep(DT, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


@pytest.fixture()
def robot(client: int, description: RobotDescription) -> SimRobot:
    return SimRobot(client, description)


def step(client: int, n: int) -> None:
    for _ in range(n):
        p.stepSimulation(physicsClientId=client)


def rotation(quaternion: np.ndarray) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quaternion.tolist())).reshape(3, 3)


# ------------------------------------------------------------------------------------------------ URDF generation


def test_unknown_kind_is_rejected(cache_dir: Path) -> None:
    with pytest.raises(ValueError, match="unknown robot kind 'kuka'"):
        build_robot_description("kuka", cache_dir)


def test_default_cache_dir_honours_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("GRASPSEG_CACHE_DIR", str(tmp_path))
    assert default_cache_dir() == tmp_path / "robots"
    monkeypatch.delenv("GRASPSEG_CACHE_DIR")
    assert default_cache_dir() == Path.home() / ".cache" / "graspseg_ros" / "robots"


def test_urdf_is_content_addressed_and_concurrency_safe(tmp_path: Path) -> None:
    paths: list[Path] = []
    threads = [threading.Thread(target=lambda: paths.append(build_robot_description("ur5", tmp_path).urdf_path))
               for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(set(paths)) == 1
    assert sorted(f.name for f in tmp_path.iterdir()) == [paths[0].name]  # no temp files left behind
    mtime = paths[0].stat().st_mtime_ns
    assert build_robot_description("ur5", tmp_path).urdf_path == paths[0]
    assert paths[0].stat().st_mtime_ns == mtime  # reused, not rewritten


def test_urdf_meshes_are_absolute_and_exist(description: RobotDescription) -> None:
    meshes = [m.get("filename") for m in ET.parse(description.urdf_path).getroot().iter("mesh")]
    assert meshes
    for mesh in meshes:
        assert Path(mesh).is_absolute() and Path(mesh).is_file(), mesh


def test_description_fields(description: RobotDescription) -> None:
    assert description.tcp_link == "graspseg_tcp"
    assert len(description.home) == len(description.arm_joints)
    assert len(description.finger_joints) == 2
    assert description.max_opening == PANDA_HAND.max_opening_m
    lower, upper, vmax = joint_limits(description)
    assert lower.shape == upper.shape == vmax.shape == (len(description.arm_joints),)
    assert np.all(vmax > 0)
    home = np.array(description.home)
    assert np.all(home > lower + 0.2) and np.all(home < upper - 0.2)  # comfortably inside the limits


def test_tcp_offset_is_the_finger_pad_centre() -> None:
    vertices = np.array([[float(x) for x in line.split()[1:4]]
                         for line in (panda_source_dir() / "meshes" / "collision" / "finger.obj").open()
                         if line.startswith("v ")])
    pad = vertices[vertices[:, 1] < 0.002]  # inner (gripping) face of the finger
    finger_joint_z = 0.0584
    assert finger_joint_z + (pad[:, 2].min() + pad[:, 2].max()) / 2 == pytest.approx(HAND_TO_TCP_Z, abs=1e-3)


# ------------------------------------------------------------------------------------------------ kinematics


def test_robot_loads_at_home(robot: SimRobot, description: RobotDescription) -> None:
    assert robot.joint_names == description.arm_joints + description.finger_joints
    np.testing.assert_allclose(robot.arm_positions(), description.home, atol=1e-9)
    assert robot.gripper_width() == pytest.approx(description.max_opening, abs=1e-6)
    base_position, base_orientation = robot.link_pose(description.base_link)
    np.testing.assert_allclose(base_position, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(base_orientation), [0, 0, 0, 1], atol=1e-9)


def test_home_tcp_pose(robot: SimRobot, description: RobotDescription) -> None:
    position, orientation = robot.link_pose(description.tcp_link)
    assert np.linalg.norm(position - HOME_TCP_POSITION) < 0.01
    axes = rotation(orientation)
    max_angle = np.deg2rad(2.0)
    assert np.arccos(np.clip(axes[:, 2] @ [0, 0, -1], -1, 1)) < max_angle  # approach straight down
    assert np.arccos(np.clip(abs(axes[:, 1] @ [0, 1, 0]), -1, 1)) < max_angle  # jaws close along world y


def test_tcp_midway_between_fingers(robot: SimRobot, description: RobotDescription) -> None:
    robot.reset_joints(description.home, gripper_width=0.05)
    tcp_position, tcp_orientation = robot.link_pose(description.tcp_link)
    left, right = (robot.link_pose(link)[0] for link in description.finger_links)
    axes = rotation(tcp_orientation)
    np.testing.assert_allclose((left + right) / 2 + 0.045 * axes[:, 2], tcp_position, atol=1e-6)
    np.testing.assert_allclose(abs((left - right) @ axes[:, 1]), 0.05, atol=1e-6)
    flange_position, flange_orientation = robot.link_pose(description.flange_link)
    np.testing.assert_allclose(flange_position + HAND_TO_TCP_Z * axes[:, 2], tcp_position, atol=1e-6)
    np.testing.assert_allclose(rotation(flange_orientation), axes, atol=1e-6)


def test_pinocchio_fk_matches_pybullet(robot: SimRobot, description: RobotDescription) -> None:
    model = pin.buildModelFromUrdf(str(description.urdf_path))
    data = model.createData()
    q_index = {name: model.joints[model.getJointId(name)].idx_q for name in robot.joint_names}
    lower, upper, _ = joint_limits(description)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q_arm = rng.uniform(lower, upper)
        width = float(rng.uniform(0.0, description.max_opening))
        robot.reset_joints(q_arm, gripper_width=width)
        q = pin.neutral(model)
        for name, value in zip(robot.joint_names, robot.joint_state()[0]):
            q[q_index[name]] = value
        pin.framesForwardKinematics(model, data, q)
        for link in (description.tcp_link, description.flange_link, *description.finger_links):
            expected = data.oMf[model.getFrameId(link)]
            position, orientation = robot.link_pose(link)
            np.testing.assert_allclose(position, expected.translation, atol=1e-4, err_msg=link)
            np.testing.assert_allclose(rotation(orientation), expected.rotation, atol=1e-4, err_msg=link)


# ------------------------------------------------------------------------------------------------ control


def test_follows_trajectory_to_goal(client: int, robot: SimRobot, description: RobotDescription) -> None:
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    lower, upper, vmax = joint_limits(description)
    home = np.array(description.home)
    offsets = np.array([0.3, -0.2, 0.25, 0.3, -0.3, 0.3, 0.3])[: len(home)]
    middle, goal = home + offsets / 2, home + offsets
    traj = JointTrajectorySpec(description.arm_joints, (TrajectoryPoint(0.5, tuple(middle)),
                                                        TrajectoryPoint(1.0, tuple(goal))))
    names = description.arm_joints
    validate_trajectory(traj, names, dict(zip(names, lower)), dict(zip(names, upper)), dict(zip(names, vmax)))
    follower = TrajectoryFollower()
    t = 2.0
    follower.start(traj, t, dict(zip(names, robot.arm_positions())))
    while not follower.done(t - 0.1):  # run 0.1 s past the end
        targets, velocities = follower.sample_state(t)
        robot.set_joint_targets(targets, velocities)
        step(client, 1)
        t += DT
        if abs(t - 2.5) < DT / 2:  # the waypoint is passed on time
            assert np.abs(robot.arm_positions() - middle).max() < 0.01
    assert np.abs(robot.arm_positions() - goal).max() < 0.01
    robot.hold_current()
    step(client, 60)
    assert np.abs(robot.arm_positions() - goal).max() < 0.01


def test_reset_teleports_and_holds(client: int, robot: SimRobot, description: RobotDescription) -> None:
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    target = np.array(description.home) + 0.2
    robot.reset_joints(target, gripper_width=0.03)
    step(client, 120)
    positions, velocities, efforts = robot.joint_state()
    assert positions.shape == velocities.shape == efforts.shape == (len(robot.joint_names),)
    np.testing.assert_allclose(robot.arm_positions(), target, atol=5e-3)
    assert robot.gripper_width() == pytest.approx(0.03, abs=1e-3)
    assert np.any(np.abs(efforts) > 0.1)  # gravity is being held


def test_bad_targets_are_rejected(robot: SimRobot, description: RobotDescription) -> None:
    with pytest.raises(ValueError, match="unknown joint 'nope'"):
        robot.set_joint_targets({"nope": 0.0})
    with pytest.raises(ValueError, match="non-finite"):
        robot.set_joint_targets({description.arm_joints[0]: float("nan")})
    with pytest.raises(ValueError, match="q_arm needs"):
        robot.reset_joints([0.0])
    with pytest.raises(ValueError, match="max_effort"):
        robot.set_gripper(0.02, -1.0)
    with pytest.raises(ValueError, match="unknown link"):
        robot.link_pose("nope")


def test_gripper_opens_and_closes_empty(client: int, robot: SimRobot, description: RobotDescription) -> None:
    robot.set_gripper(0.0, 20.0)
    step(client, 240)
    assert robot.gripper_width() == pytest.approx(0.0, abs=1e-3)
    robot.set_gripper(1.0, 20.0)  # clamped to max_opening
    step(client, 240)
    assert robot.gripper_width() == pytest.approx(description.max_opening, abs=1e-3)
    assert robot.finger_contact_bodies() == set()


def test_a_body_within_the_contact_margin_is_not_a_finger_contact(client: int, robot: SimRobot,
                                                                    description: RobotDescription) -> None:
    # a thin plate 0.5 mm below the finger tips: pybullet lists the pair (within its margin) but nothing touches
    robot.set_gripper(description.max_opening, 20.0)
    step(client, 120)
    finger = robot._finger_link_indices()[0]
    aabb = p.getAABB(robot.body_id, finger, physicsClientId=client)
    lower = aabb[0][2]
    centre = [(aabb[0][0] + aabb[1][0]) / 2.0, (aabb[0][1] + aabb[1][1]) / 2.0]
    plate_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.03, 0.03, 0.002], physicsClientId=client)
    plate = p.createMultiBody(0.0, plate_shape, physicsClientId=client)
    # the plate well below the finger, then moved up to 0.5 mm short of it
    p.resetBasePositionAndOrientation(plate, centre + [lower - 0.05], [0, 0, 0, 1], physicsClientId=client)
    gap = min(c[8] for c in p.getClosestPoints(robot.body_id, plate, 1.0, linkIndexA=finger, physicsClientId=client))
    p.resetBasePositionAndOrientation(plate, centre + [lower - 0.05 + gap - 0.0005], [0, 0, 0, 1],
                                      physicsClientId=client)
    step(client, 1)
    listed = [c for c in p.getContactPoints(bodyA=robot.body_id, bodyB=plate, physicsClientId=client)]
    assert listed and min(c[8] for c in listed) > 0.0  # pybullet lists it, half a millimetre apart
    assert plate not in robot.finger_contact_bodies()
    p.resetBasePositionAndOrientation(plate, centre + [lower - 0.05 + gap + 0.0005], [0, 0, 0, 1],
                                      physicsClientId=client)  # now 0.5 mm into the finger
    step(client, 1)
    assert plate in robot.finger_contact_bodies()


def test_grasps_a_box(client: int, robot: SimRobot, description: RobotDescription) -> None:
    tcp_position, tcp_orientation = robot.link_pose(description.tcp_link)
    box_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.02] * 3, physicsClientId=client)
    box = p.createMultiBody(0.1, box_shape, basePosition=tcp_position.tolist(),
                            baseOrientation=tcp_orientation.tolist(), physicsClientId=client)
    step(client, 10)
    assert robot.finger_contact_bodies() == set()
    robot.set_gripper(0.0, 20.0)
    step(client, 240)
    assert box in robot.finger_contact_bodies()
    assert robot.gripper_width() == pytest.approx(0.04, abs=2e-3)
    # with gravity on, friction holds the box in the hand
    start_height = p.getBasePositionAndOrientation(box, physicsClientId=client)[0][2]
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    step(client, 120)
    end_height = p.getBasePositionAndOrientation(box, physicsClientId=client)[0][2]
    assert abs(end_height - start_height) < 3e-3
    assert box in robot.finger_contact_bodies()
