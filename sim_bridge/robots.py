"""The simulated robot: a URDF robot description loaded into pybullet and driven by joint position control.

The descriptions (URDFs of the Panda and the UR5 with the Franka hand, joints, TCP, home) are the library's
:mod:`graspseg_ros.arm.robot_models`; this module re-exports them for the sim and adds :class:`SimRobot` and the
fingers' contact frictions.

Frames: world z up, robot base at the world origin unless given otherwise. Units: m, rad, s, N, N m.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from graspseg_ros.camera_model import matrix_to_quaternion, quaternion_to_matrix

from graspseg_ros.arm.robot_models import (HAND_TO_TCP_Z, MAX_OPENING, PANDA_HOME, ROBOT_KINDS, TCP_LINK, UR5_HOME,
                                           RobotDescription, add_tcp, build_robot_description, default_cache_dir,
                                           example_robot_data_dir, gripper_elements, joint_limits, panda_source_dir,
                                           panda_urdf_text, ur5_urdf_text, urdf_text, write_content_addressed)

__all__ = ["FINGER_LATERAL_FRICTION", "FINGER_SPINNING_FRICTION", "HAND_TO_TCP_Z", "MAX_OPENING", "PANDA_HOME",
           "ROBOT_KINDS", "TCP_LINK", "UR5_HOME", "FrameTransform", "RobotDescription", "SimRobot", "UrdfJoint",
           "add_tcp", "build_robot_description", "default_cache_dir", "example_robot_data_dir", "frame_transforms",
           "gripper_elements", "joint_limits", "panda_source_dir", "panda_urdf_text", "robot_frame_transforms",
           "ur5_urdf_text", "urdf_joints", "urdf_text", "urdf_with_file_uris", "write_content_addressed"]

# Contact friction applied to the finger links at load (pybullet coefficients).
FINGER_LATERAL_FRICTION = 1.2
FINGER_SPINNING_FRICTION = 0.1

# The URDF helpers under the names sim_bridge.floating_gripper uses.
_gripper_elements, _add_tcp, _to_text, _write_content_addressed = (gripper_elements, add_tcp, urdf_text,
                                                                   write_content_addressed)


# --------------------------------------------------------------------------------------------------------------
# The description as RViz reads it, and the robot's frames (ROS-free: the sim node puts them on topics)
# --------------------------------------------------------------------------------------------------------------

_MESH_FILENAME = re.compile(r'(<mesh\b[^>]*?\bfilename=")([^"]*)(")')


def urdf_with_file_uris(text: str) -> str:
    """``text`` with every absolute mesh path turned into a ``file://`` URI, the rest of the text unchanged.

    The generated URDFs name meshes by absolute paths (pybullet and Pinocchio read those); RViz resolves meshes
    through resource_retriever, which knows ``package://`` and ``file://`` URIs only. Other URIs stay as they are.
    """
    def to_uri(match: re.Match[str]) -> str:
        name = match.group(2)
        uri = Path(name).as_uri() if name.startswith("/") else name
        return match.group(1) + uri + match.group(3)

    return _MESH_FILENAME.sub(to_uri, text)


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` of a URDF: name, type (revolute, prismatic, fixed, ...), parent and child link."""

    name: str
    type: str
    parent: str
    child: str


def urdf_joints(text: str) -> tuple[UrdfJoint, ...]:
    """The joints of a URDF document in file order; ValueError for a joint without parent or child."""
    joints = []
    for joint in ET.fromstring(text).findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            raise ValueError(f"URDF joint {joint.get('name')!r} lacks <parent> or <child>")
        joints.append(UrdfJoint(joint.get("name", ""), joint.get("type", ""), parent.get("link", ""),
                                child.get("link", "")))
    return tuple(joints)


@dataclass(frozen=True)
class FrameTransform:
    """The pose of frame ``child`` in frame ``parent``: translation (m) and rotation (quaternion xyzw)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


Pose = tuple[np.ndarray, np.ndarray]  # position (m), quaternion xyzw, of a frame in world


def frame_transforms(edges: Iterable[tuple[str, str]], world_poses: Mapping[str, Pose]) -> tuple[FrameTransform, ...]:
    """parent -> child transforms of a frame tree from the frames' poses in one common frame.

    ``edges`` are (parent, child) pairs; the transform of each is T_parent^-1 T_child. KeyError names a frame
    without a pose.
    """
    out = []
    for parent, child in edges:
        for frame in (parent, child):
            if frame not in world_poses:
                raise KeyError(f"no pose for frame {frame!r}")
        (tp, qp), (tc, qc) = world_poses[parent], world_poses[child]
        rp_t = quaternion_to_matrix(qp).T
        translation = rp_t @ (np.asarray(tc, dtype=float) - np.asarray(tp, dtype=float))
        rotation = matrix_to_quaternion(rp_t @ quaternion_to_matrix(qc))
        out.append(FrameTransform(parent, child, tuple(float(x) for x in translation),
                                  tuple(float(x) for x in rotation)))
    return tuple(out)


def robot_frame_transforms(joints: Iterable[UrdfJoint], base_link: str, link_poses: Mapping[str, Pose],
                           world_frame: str = "world") -> tuple[FrameTransform, ...]:
    """TF of a robot: ``world_frame`` -> ``base_link``, then parent -> child link of every URDF joint, from the
    links' poses in ``world_frame`` (what robot_state_publisher would send, computed from the simulated links)."""
    identity = (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    edges = [(world_frame, base_link)] + [(j.parent, j.child) for j in joints]
    return frame_transforms(edges, {world_frame: identity, **link_poses})


# --------------------------------------------------------------------------------------------------------------
# Simulated robot
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _JointInfo:
    index: int
    lower: float
    upper: float
    max_force: float
    max_velocity: float


class SimRobot:
    """A fixed-base robot in a pybullet client, driven by joint position control.

    All joints (arm and fingers) are under pybullet POSITION_CONTROL from construction on, which replaces the
    default velocity motors. Forces are limited to the URDF effort limits (fingers: the ``max_effort`` of the
    last ``set_gripper`` call). Poses are in the pybullet world frame; quaternions are xyzw.
    """

    # pybullet motor gains: the motor drives velocity kp * error / dt + kd * (v_target - v).
    POSITION_GAIN = 0.2
    VELOCITY_GAIN = 1.0
    DEFAULT_GRIPPER_EFFORT = 20.0  # N per finger

    def __init__(
        self,
        client: int,
        description: RobotDescription,
        base_position: Iterable[float] = (0.0, 0.0, 0.0),
        base_orientation: Iterable[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        self._client = client
        self.description = description
        self.body_id: int = p.loadURDF(
            str(description.urdf_path),
            basePosition=list(base_position),
            baseOrientation=list(base_orientation),
            useFixedBase=True,
            physicsClientId=client,
        )
        self._joints: dict[str, _JointInfo] = {}
        self._links: dict[str, int] = {self._body_info_base_link(): -1}
        self._read_model()
        self.joint_names: tuple[str, ...] = description.arm_joints + description.finger_joints
        missing = [name for name in self.joint_names + (description.tcp_link, description.flange_link)
                   if name not in self._joints and name not in self._links]
        if missing:
            raise ValueError(f"{description.urdf_path} lacks joints/links {missing}")
        self._gripper_effort = self.DEFAULT_GRIPPER_EFFORT
        self._gripper_target = description.max_opening
        self._set_finger_friction()
        self._couple_fingers()
        self.reset_joints(description.home, gripper_width=description.max_opening)

    # ---------------------------------------------------------------- model introspection
    def _body_info_base_link(self) -> str:
        return p.getBodyInfo(self.body_id, physicsClientId=self._client)[0].decode()

    def _read_model(self) -> None:
        for j in range(p.getNumJoints(self.body_id, physicsClientId=self._client)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=self._client)
            self._links[info[12].decode()] = j
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                self._joints[info[1].decode()] = _JointInfo(j, info[8], info[9], info[10], info[11])

    def _set_finger_friction(self) -> None:
        for link in self._finger_link_indices():
            p.changeDynamics(self.body_id, link, lateralFriction=FINGER_LATERAL_FRICTION,
                             spinningFriction=FINGER_SPINNING_FRICTION, frictionAnchor=True,
                             physicsClientId=self._client)

    def _couple_fingers(self) -> None:
        """Gear the two fingers together (equal opening on both sides), as the real hand's mechanism does.

        Without it each finger is an independent position servo: a held object and both fingers can slide as one
        along the closing axis whenever the arm accelerates, and an off-centre object is dragged to the centre.
        """
        left, right = self._finger_link_indices()
        constraint = p.createConstraint(self.body_id, left, self.body_id, right, jointType=p.JOINT_GEAR,
                                        jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0],
                                        childFramePosition=[0, 0, 0], physicsClientId=self._client)
        p.changeConstraint(constraint, gearRatio=-1, erp=0.1, maxForce=100, physicsClientId=self._client)

    def _finger_link_indices(self) -> list[int]:
        # the child link of a finger joint has the joint's index
        return [self._joints[name].index for name in self.description.finger_joints]

    def _joint(self, name: str) -> _JointInfo:
        try:
            return self._joints[name]
        except KeyError:
            raise ValueError(f"unknown joint {name!r}; known joints: {self.joint_names}") from None

    # ---------------------------------------------------------------- state
    def reset_joints(self, q_arm: Iterable[float], gripper_width: float | None = None) -> None:
        """Teleport the arm to ``q_arm`` (rad, order = arm joints) at zero velocity and hold it there.

        If ``gripper_width`` (m) is given the fingers are teleported to that opening (clamped to
        [0, max_opening]) and the gripper command becomes that opening; otherwise the fingers stay put.
        """
        q = _finite_vector(q_arm, "q_arm")
        if q.shape != (len(self.description.arm_joints),):
            raise ValueError(f"q_arm needs {len(self.description.arm_joints)} values, got {q.shape}")
        for name, value in zip(self.description.arm_joints, q):
            p.resetJointState(self.body_id, self._joints[name].index, float(value), 0.0,
                              physicsClientId=self._client)
        self.hold_current()
        if gripper_width is not None:
            width = self._clamp_width(gripper_width)
            for name in self.description.finger_joints:
                p.resetJointState(self.body_id, self._joints[name].index, width / 2.0, 0.0,
                                  physicsClientId=self._client)
            self.set_gripper(width, self._gripper_effort)
        else:
            self.set_gripper(self._gripper_target, self._gripper_effort)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (rad | m), velocities (rad/s | m/s) and applied motor efforts (N m | N), order = joint_names."""
        indices = [self._joints[name].index for name in self.joint_names]
        states = p.getJointStates(self.body_id, indices, physicsClientId=self._client)
        positions = np.array([s[0] for s in states])
        velocities = np.array([s[1] for s in states])
        efforts = np.array([s[3] for s in states])
        return positions, velocities, efforts

    def arm_positions(self) -> np.ndarray:
        """Arm joint positions (rad), order = ``description.arm_joints``."""
        return self.joint_state()[0][: len(self.description.arm_joints)]

    # ---------------------------------------------------------------- control
    def set_joint_targets(self, targets: Mapping[str, float],
                          velocities: Mapping[str, float] | None = None) -> None:
        """Position-control the named joints to ``targets`` (rad | m) with optional target velocities.

        Targets are clamped to the joint limits; forces are limited to the URDF effort limits and speeds to
        the URDF velocity limits. ValueError for an unknown joint or a non-finite value.
        """
        velocities = velocities or {}
        unknown = set(velocities) - set(targets)
        if unknown:
            raise ValueError(f"velocities given for joints without targets: {sorted(unknown)}")
        for name, target in targets.items():
            info = self._joint(name)
            velocity = float(velocities.get(name, 0.0))
            if not (np.isfinite(target) and np.isfinite(velocity)):
                raise ValueError(f"non-finite target for joint {name!r}: {target}, velocity {velocity}")
            self._command(info, float(target), velocity, info.max_force)

    def _command(self, info: _JointInfo, target: float, velocity: float, force: float) -> None:
        if info.lower < info.upper:
            target = min(max(target, info.lower), info.upper)
        p.setJointMotorControl2(
            self.body_id, info.index, p.POSITION_CONTROL,
            targetPosition=target, targetVelocity=velocity, force=force,
            positionGain=self.POSITION_GAIN, velocityGain=self.VELOCITY_GAIN,
            maxVelocity=info.max_velocity, physicsClientId=self._client,
        )

    def hold_current(self) -> None:
        """Position-control the arm joints to their current positions; the gripper command is unchanged."""
        positions = self.arm_positions()
        for name, value in zip(self.description.arm_joints, positions):
            info = self._joints[name]
            self._command(info, float(value), 0.0, info.max_force)

    def set_gripper(self, width: float, max_effort: float) -> None:
        """Command the jaw opening ``width`` (m, clamped to [0, max_opening]) with ``max_effort`` (N) per finger."""
        if not np.isfinite(max_effort) or max_effort < 0.0:
            raise ValueError(f"max_effort must be a finite force >= 0 N, got {max_effort}")
        self._gripper_target = self._clamp_width(width)
        self._gripper_effort = float(max_effort)
        for name in self.description.finger_joints:
            self._command(self._joints[name], self._gripper_target / 2.0, 0.0, self._gripper_effort)

    def _clamp_width(self, width: float) -> float:
        if not np.isfinite(width):
            raise ValueError(f"gripper width must be finite, got {width}")
        return float(min(max(width, 0.0), self.description.max_opening))

    def gripper_width(self) -> float:
        """Measured jaw opening (m): the sum of the two finger joint positions."""
        indices = [self._joints[name].index for name in self.description.finger_joints]
        states = p.getJointStates(self.body_id, indices, physicsClientId=self._client)
        return float(sum(s[0] for s in states))

    def finger_contact_bodies(self) -> set[int]:
        """Ids of bodies other than this robot touching either finger (as of the last step). pybullet also lists
        points up to its contact margin apart (about 1 mm, no force): those are not a touch a sensor would feel."""
        bodies: set[int] = set()
        for link in self._finger_link_indices():
            for contact in p.getContactPoints(bodyA=self.body_id, linkIndexA=link, physicsClientId=self._client):
                if contact[2] != self.body_id and contact[8] <= 0.0:
                    bodies.add(contact[2])
        return bodies

    # ---------------------------------------------------------------- kinematics
    def link_index(self, link: str) -> int:
        """pybullet link index of ``link`` (-1 for the base link). ValueError for an unknown link."""
        try:
            return self._links[link]
        except KeyError:
            raise ValueError(f"unknown link {link!r}; known links: {sorted(self._links)}") from None

    def link_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose (position, quaternion xyzw) of every link's URDF frame, the base link included."""
        return {link: self.link_pose(link) for link in self._links}

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and orientation (quaternion xyzw) of the URDF frame of ``link``."""
        index = self.link_index(link)
        if index == -1:
            com_pos, com_orn = p.getBasePositionAndOrientation(self.body_id, physicsClientId=self._client)
            local_pos, local_orn = p.getDynamicsInfo(self.body_id, -1, physicsClientId=self._client)[3:5]
            inv_pos, inv_orn = p.invertTransform(local_pos, local_orn)
            pos, orn = p.multiplyTransforms(com_pos, com_orn, inv_pos, inv_orn)
        else:
            state = p.getLinkState(self.body_id, index, computeForwardKinematics=True,
                                   physicsClientId=self._client)
            pos, orn = state[4], state[5]
        return np.array(pos), np.array(orn)


def _finite_vector(values: Iterable[float], what: str) -> np.ndarray:
    array = np.asarray(list(values), dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} contains non-finite values: {array}")
    return array
