"""A free-floating Panda hand in pybullet and the physical grasp trial that labels grasps.

:class:`FloatingGripper` is the Franka hand of ``sim_bridge.robots`` without an arm, driven kinematically through a
constraint with a bounded force; :class:`GraspTester` runs one trial after another from a saved world state. Frames:
world z up, table top at z = 0; every pose given to or returned by the gripper is the TCP's in the world (position m,
quaternion xyzw) with the grasp-frame convention of docs/interfaces.md: +z = approach direction, +y = the axis the
jaws close along, x = y cross z. The opening (m) is the distance between the finger pads (0 .. 0.08 m).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet as p

from graspseg_ros.camera_model import matrix_to_quaternion, quaternion_to_matrix
from sim_bridge import robots
from sim_bridge.scene import PHYSICS_DT

# Outcome of a trial, stored as its index (uint8) in the label files.
OUTCOMES: tuple[str, ...] = ("success", "pregrasp_collision", "fingers_on_target", "empty", "wrong_object",
                             "slipped_on_lift", "slipped_on_shake")
(SUCCESS, PREGRASP_COLLISION, FINGERS_ON_TARGET, EMPTY, WRONG_OBJECT, SLIPPED_ON_LIFT,
 SLIPPED_ON_SHAKE) = range(len(OUTCOMES))

_HAND = "panda_hand"
_FINGERS = ("panda_leftfinger", "panda_rightfinger")
_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
# Box-like inertias (kg m^2, about the link's centre of mass) for the hand (~6 x 20 x 9 cm, 0.81 kg) and a finger
# (~2 x 2.5 x 5.4 cm, 0.1 kg).
_HAND_INERTIA = (3.2e-3, 8.0e-4, 2.9e-3)
_FINGER_INERTIA = (3.0e-5, 2.8e-5, 1.0e-5)
PARK_POSITION = (0.0, 0.0, 3.0)  # m: where the hand waits, far above the table and behind every scene camera


@dataclass(frozen=True)
class GripperConfig:
    """The floating hand: opening range (m), finger force (N per finger) and speed (m/s per finger), the force (N)
    with which the constraint drives the hand, finger friction (pybullet coefficients, as on the robot)."""

    max_opening: float = robots.MAX_OPENING
    grip_force: float = 40.0
    finger_speed: float = 0.15
    hold_force: float = 300.0
    lateral_friction: float = robots.FINGER_LATERAL_FRICTION
    spinning_friction: float = robots.FINGER_SPINNING_FRICTION

    def __post_init__(self) -> None:
        for name in ("max_opening", "grip_force", "finger_speed", "hold_force"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GripperConfig.{name} must be a finite number > 0, got {value}")
        if self.lateral_friction < 0 or self.spinning_friction < 0:
            raise ValueError("friction coefficients must be >= 0")


@dataclass(frozen=True)
class TrialConfig:
    """The motions of a grasp trial. Distances in m, speeds in m/s, angles in degrees, times in s.

    pregrasp_distance: back along the approach; approach_speed; close_time: the longest the jaws close for (they stop
    earlier once still); lift_height / lift_speed: straight up; shake_angle_deg: each turn of the shake, done in
    shake_time; shake_shift: the sideways jerk; hold_time: still time at the end; empty_width: jaws closer than this
    hold nothing; min_lift_fraction: the target must have risen by this fraction of lift_height.
    """

    pregrasp_distance: float = 0.10
    approach_speed: float = 0.2
    close_time: float = 0.5
    lift_height: float = 0.15
    lift_speed: float = 0.3
    shake_angle_deg: float = 15.0
    shake_shift: float = 0.03
    shake_time: float = 0.06
    hold_time: float = 0.15
    empty_width: float = 0.002
    min_lift_fraction: float = 0.5
    finger_clearance: float = 0.001

    def __post_init__(self) -> None:
        for name in ("pregrasp_distance", "approach_speed", "close_time", "lift_height", "lift_speed", "shake_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TrialConfig.{name} must be a finite number > 0, got {value}")
        if min(self.shake_angle_deg, self.shake_shift, self.hold_time, self.empty_width, self.finger_clearance) < 0:
            raise ValueError("shake_angle_deg, shake_shift, hold_time, empty_width and finger_clearance must be >= 0")
        if not 0.0 < self.min_lift_fraction <= 1.0:
            raise ValueError(f"min_lift_fraction must be in (0, 1], got {self.min_lift_fraction}")


@dataclass(frozen=True)
class TrialResult:
    """What a trial did: success, outcome (one of OUTCOMES and its index), the body between the fingers at the end
    (-1 = none), the final opening (m), how far the target rose (m), physics steps simulated."""

    success: bool
    outcome: str
    held_body: int
    final_width: float
    target_rise: float
    steps: int

    @property
    def outcome_index(self) -> int:
        return OUTCOMES.index(self.outcome)


# ------------------------------------------------------------------------------------------------- the model
def _set_inertia(link: ET.Element, diagonal: Sequence[float]) -> None:
    inertia = link.find("inertial/inertia")
    if inertia is None:
        raise ValueError(f"link {link.get('name')!r} has no <inertia>")
    for key in ("ixy", "ixz", "iyz"):
        inertia.set(key, "0")
    for key, value in zip(("ixx", "iyy", "izz"), diagonal):
        inertia.set(key, repr(float(value)))


def floating_hand_urdf_text() -> str:
    """URDF of the Franka hand alone (root ``panda_hand``, two prismatic fingers, ``graspseg_tcp``), absolute mesh
    paths, box-like inertias: pybullet_data's panda.urdf gives the hand and fingers 0.1 kg m^2 about every axis
    (harmless on an arm whose joint motors are strong, but a floating hand would then need tens of N m to turn), so
    the masses stay (hand 0.81 kg, fingers 0.1 kg) and the inertias become those of boxes of their size."""
    robot = ET.Element("robot", name="graspseg_floating_hand")
    names = {n: n for n in (_HAND, *_FINGERS, *_FINGER_JOINTS)}
    for element in robots._gripper_elements(names):
        if element.tag == "link":
            _set_inertia(element, _HAND_INERTIA if element.get("name") == _HAND else _FINGER_INERTIA)
        robot.append(element)
    robots._add_tcp(robot, _HAND)
    return robots._to_text(robot)


def floating_hand_urdf(cache_dir: Path | None = None) -> Path:
    """Write :func:`floating_hand_urdf_text` content-addressed (atomic) into the robot cache; returns its path."""
    directory = Path(cache_dir) if cache_dir is not None else robots.default_cache_dir()
    return robots._write_content_addressed(directory, "floating_hand", floating_hand_urdf_text())


def _pose_matrix(position: Sequence[float], quaternion: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(quaternion)
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def _pose_of(T: np.ndarray) -> tuple[list[float], list[float]]:
    return T[:3, 3].tolist(), matrix_to_quaternion(T[:3, :3]).tolist()


def _check_pose(position: Sequence[float], quaternion: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(position, dtype=float).reshape(-1)
    quat = np.asarray(quaternion, dtype=float).reshape(-1)
    if pos.shape != (3,) or quat.shape != (4,) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
        raise ValueError(f"a TCP pose needs 3 + 4 finite numbers, got {position} and {quaternion}")
    norm = np.linalg.norm(quat)
    if norm < 1e-9:
        raise ValueError(f"quaternion {quaternion} has no usable norm")
    return pos, quat / norm


class FloatingGripper:
    """The Franka hand floating in a pybullet client, driven through a fixed constraint.

    The same collision meshes of ``pybullet_data/franka_panda``, finger joints, friction and gear coupling as the
    robot's hand, and the same ``graspseg_tcp`` link 0.1034 m out along the hand's +z. The base is held by a
    ``JOINT_FIXED`` constraint to the world whose child frame is moved step by step (``changeConstraint``), so the
    hand moves kinematically but with a bounded force (``GripperConfig.hold_force``): it pushes objects out of the
    way, stops on the table, and a held object feels the accelerations of a lift and a shake.

    Created parked at :data:`PARK_POSITION`, jaws open. ``resetSimulation`` deletes it: make a new one per world.
    """

    POSITION_GAIN = 0.2  # finger motor gains, as on the robot (robots.SimRobot)
    VELOCITY_GAIN = 1.0

    def __init__(self, client: int, config: GripperConfig = GripperConfig(), cache_dir: Path | None = None) -> None:
        self.client = client
        self.config = config
        self.body_id = p.loadURDF(str(floating_hand_urdf(cache_dir)), basePosition=list(PARK_POSITION),
                                  useFixedBase=False, physicsClientId=client)
        if self.body_id < 0:
            raise RuntimeError("pybullet could not load the floating hand")
        joints = {p.getJointInfo(self.body_id, j, physicsClientId=client)[1].decode(): j
                  for j in range(p.getNumJoints(self.body_id, physicsClientId=client))}
        self.finger_joints = tuple(joints[name] for name in _FINGER_JOINTS)  # == the finger link indices
        self.tcp_link = joints[f"{robots.TCP_LINK}_joint"]
        # TCP in the base's centre-of-mass frame (pybullet's base pose and constraint frames are COM frames).
        com_pos, com_orn = p.getDynamicsInfo(self.body_id, -1, physicsClientId=client)[3:5]
        self._T_com_tcp = np.linalg.inv(_pose_matrix(com_pos, com_orn)) @ _pose_matrix(
            (0.0, 0.0, robots.HAND_TO_TCP_Z), (0.0, 0.0, 0.0, 1.0))
        self._T_tcp_com = np.linalg.inv(self._T_com_tcp)
        parent_pos, parent_orn = _pose_of(self._T_com_tcp)
        self._target = (np.asarray(PARK_POSITION, float) + np.array([0.0, 0.0, robots.HAND_TO_TCP_Z]),
                        np.array([0.0, 0.0, 0.0, 1.0]))
        self.constraint = p.createConstraint(
            self.body_id, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0], parentFramePosition=parent_pos,
            childFramePosition=self._target[0].tolist(), parentFrameOrientation=parent_orn,
            childFrameOrientation=self._target[1].tolist(), physicsClientId=client)
        p.changeConstraint(self.constraint, maxForce=config.hold_force, physicsClientId=client)
        for link in (-1, *self.finger_joints):
            p.changeDynamics(self.body_id, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)
        for link in self.finger_joints:
            p.changeDynamics(self.body_id, link, lateralFriction=config.lateral_friction,
                             spinningFriction=config.spinning_friction, frictionAnchor=True, physicsClientId=client)
        gear = p.createConstraint(self.body_id, self.finger_joints[0], self.body_id, self.finger_joints[1],
                                  jointType=p.JOINT_GEAR, jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0],
                                  childFramePosition=[0, 0, 0], physicsClientId=client)
        p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=100, physicsClientId=client)
        self.teleport(self._target[0], self._target[1], config.max_opening)

    # ---------------------------------------------------------------- state
    def teleport(self, position: Sequence[float], quaternion: Sequence[float], opening: float) -> None:
        """Put the TCP at a world pose and the jaws at ``opening`` (m, clamped) at rest, and hold them there."""
        pos, quat = _check_pose(position, quaternion)
        width = self._clamp(opening)
        base_pos, base_orn = _pose_of(_pose_matrix(pos, quat) @ self._T_tcp_com)
        p.resetBasePositionAndOrientation(self.body_id, base_pos, base_orn, physicsClientId=self.client)
        p.resetBaseVelocity(self.body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.client)
        for j in self.finger_joints:
            p.resetJointState(self.body_id, j, width / 2.0, 0.0, physicsClientId=self.client)
        self._set_target(pos, quat)
        self.command_opening(width)

    def park(self) -> None:
        """Teleport out of the way (PARK_POSITION), jaws open."""
        self.teleport(np.asarray(PARK_POSITION) + [0.0, 0.0, robots.HAND_TO_TCP_Z], (0.0, 0.0, 0.0, 1.0),
                      self.config.max_opening)

    def _set_target(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        self._target = (np.asarray(position, float), np.asarray(quaternion, float))
        p.changeConstraint(self.constraint, jointChildPivot=self._target[0].tolist(),
                           jointChildFrameOrientation=self._target[1].tolist(), maxForce=self.config.hold_force,
                           physicsClientId=self.client)

    def _clamp(self, opening: float) -> float:
        if not math.isfinite(opening):
            raise ValueError(f"opening must be finite, got {opening}")
        return float(min(max(opening, 0.0), self.config.max_opening))

    def command_opening(self, opening: float, force: float | None = None) -> None:
        """Drive the jaws towards ``opening`` (m, clamped) with at most ``force`` N per finger (default grip_force)."""
        force = self.config.grip_force if force is None else float(force)
        if not (math.isfinite(force) and force >= 0):
            raise ValueError(f"finger force must be finite and >= 0 N, got {force}")
        for j in self.finger_joints:
            p.setJointMotorControl2(self.body_id, j, p.POSITION_CONTROL, targetPosition=self._clamp(opening) / 2.0,
                                    targetVelocity=0.0, force=force, positionGain=self.POSITION_GAIN,
                                    velocityGain=self.VELOCITY_GAIN, maxVelocity=self.config.finger_speed,
                                    physicsClientId=self.client)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured world pose of the TCP (position m, quaternion xyzw)."""
        state = p.getLinkState(self.body_id, self.tcp_link, computeForwardKinematics=True,
                               physicsClientId=self.client)
        return np.asarray(state[4]), np.asarray(state[5])

    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP pose the constraint currently pulls towards."""
        return self._target[0].copy(), self._target[1].copy()

    def opening(self) -> float:
        """Measured distance between the finger pads (m)."""
        states = p.getJointStates(self.body_id, list(self.finger_joints), physicsClientId=self.client)
        return float(sum(s[0] for s in states))

    def finger_speed(self) -> float:
        """Largest finger joint speed (m/s)."""
        states = p.getJointStates(self.body_id, list(self.finger_joints), physicsClientId=self.client)
        return float(max(abs(s[1]) for s in states))

    def finger_contacts(self) -> tuple[set[int], set[int]]:
        """Bodies (other than the hand) touching the left and the right finger, as of the last step."""
        out: list[set[int]] = []
        for link in self.finger_joints:
            contacts = p.getContactPoints(bodyA=self.body_id, linkIndexA=link, physicsClientId=self.client)
            out.append({c[2] for c in contacts if c[2] != self.body_id})
        return out[0], out[1]

    def fingers_near(self, body: int, distance: float) -> bool:
        """Whether either finger is within ``distance`` (m) of ``body`` (computed now, from the current poses)."""
        for link in self.finger_joints:
            if p.getClosestPoints(self.body_id, body, float(distance), linkIndexA=link, physicsClientId=self.client):
                return True
        return False

    def touching(self, max_distance: float = 0.0) -> set[int]:
        """Bodies within ``max_distance`` (m; 0 = touching or penetrating) of any part of the hand, computed now."""
        p.performCollisionDetection(physicsClientId=self.client)
        contacts = p.getContactPoints(bodyA=self.body_id, physicsClientId=self.client)
        return {c[2] for c in contacts if c[2] != self.body_id and c[8] <= max_distance}

    # ---------------------------------------------------------------- motion
    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.client)

    def move_to(self, position: Sequence[float], quaternion: Sequence[float], duration: float) -> int:
        """Move the constraint target in a straight line (and a slerp) to a TCP pose over ``duration`` s, stepping
        the physics; the hand follows as far as the forces allow. Returns the steps taken."""
        pos, quat = _check_pose(position, quaternion)
        if not (math.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration must be >= 0 s, got {duration}")
        start_pos, start_quat = self._target
        n = max(1, int(math.ceil(duration / PHYSICS_DT)))
        for i in range(1, n + 1):
            t = i / n
            q = p.getQuaternionSlerp(start_quat.tolist(), quat.tolist(), t)
            self._set_target(start_pos + t * (pos - start_pos), np.asarray(q))
            p.stepSimulation(physicsClientId=self.client)
        return n

    def move_by(self, translation: Sequence[float], rotation_axis: Sequence[float] = (0.0, 0.0, 1.0),
                angle: float = 0.0, duration: float = 0.1) -> int:
        """Move the target by a world translation (m) and a rotation by ``angle`` (rad) about a world axis through
        the TCP, over ``duration`` s. Returns the steps taken."""
        pos, quat = self._target
        axis = np.asarray(rotation_axis, dtype=float)
        axis = axis / max(np.linalg.norm(axis), 1e-12)
        turn = p.getQuaternionFromAxisAngle(axis.tolist(), float(angle))
        _, new_quat = p.multiplyTransforms([0, 0, 0], turn, [0, 0, 0], quat.tolist())
        return self.move_to(pos + np.asarray(translation, dtype=float), new_quat, duration)

    def close(self, max_time: float, force: float | None = None) -> int:
        """Close the jaws with ``force`` N per finger until they stop (after at least 0.1 s) or ``max_time`` s."""
        self.command_opening(0.0, force)
        n_max = max(1, int(math.ceil(max_time / PHYSICS_DT)))
        n_min = min(n_max, int(math.ceil(0.1 / PHYSICS_DT)))
        still = 0
        for i in range(1, n_max + 1):
            p.stepSimulation(physicsClientId=self.client)
            still = still + 1 if self.finger_speed() < 2e-3 else 0
            if i >= n_min and still >= 6:
                return i
        return n_max


# ------------------------------------------------------------------------------------------------- the trial
def _rise(client: int, body: int | None, z0: float) -> float:
    if body is None:
        return 0.0
    return float(p.getBasePositionAndOrientation(body, physicsClientId=client)[0][2]) - z0


class GraspTester:
    """Tries grasps in the current world with a floating hand, always from the same saved state.

    Creating it adds the hand (parked) and saves the world state; :meth:`test` restores that state, runs one trial
    and restores it again, so the world is the same before and after every call. Call :meth:`snapshot` again when
    the world was changed on purpose, :meth:`close` to free the saved state. Not for worlds that ``resetSimulation``
    since (the hand is gone then).
    """

    def __init__(self, client: int, trial: TrialConfig = TrialConfig(), gripper: GripperConfig = GripperConfig(),
                 cache_dir: Path | None = None) -> None:
        self.client = client
        self.trial = trial
        self.gripper = FloatingGripper(client, gripper, cache_dir)
        self._state: int | None = None
        self.trials = 0
        self.steps = 0
        self.snapshot()

    def snapshot(self) -> None:
        """Park the hand and save the world state that every trial starts from."""
        self.gripper.park()
        if self._state is not None:
            p.removeState(self._state, physicsClientId=self.client)
        self._state = p.saveState(physicsClientId=self.client)

    def close(self) -> None:
        if self._state is not None:
            p.removeState(self._state, physicsClientId=self.client)
            self._state = None

    def test(self, position: Sequence[float], quaternion: Sequence[float], opening: float,
             target_body: int | None = None) -> TrialResult:
        """Try the grasp with TCP world pose (position m, quaternion xyzw, grasp-frame convention) and pre-grasp
        opening (m). ``target_body`` None: success is holding any body; else it must be that body.

        1. open the jaws to ``opening`` and place the hand at the pre-grasp pose (``pregrasp_distance`` back along the
           approach); touching anything there fails as ``pregrasp_collision``; open fingers that, put at the grasp
           pose, come closer than ``finger_clearance`` to the target would land on it rather than around it
           (``fingers_on_target``: no real arm descends past a surface with no clearance);
        2. move in along the approach to the grasp pose (it may push objects or stop on them);
        3. close with ``grip_force`` per finger until the fingers stop; both fully closed -> ``empty``;
        4. lift ``lift_height`` straight up (world +z); the target not lifted or not between the fingers ->
           ``slipped_on_lift`` (or ``wrong_object`` when the fingers hold another body);
        5. shake: quick turns about the closing axis and the approach axis and a quick sideways jerk, then hold;
           success = the target is still lifted, both fingers touch it and the jaws are not closed.
        """
        if self._state is None:
            raise RuntimeError("GraspTester is closed")
        pos, quat = _check_pose(position, quaternion)
        if not (math.isfinite(opening) and 0.0 < opening <= self.gripper.config.max_opening + 1e-9):
            raise ValueError(f"opening must be in (0, {self.gripper.config.max_opening}] m, got {opening}")
        p.restoreState(self._state, physicsClientId=self.client)
        try:
            result = self._run(pos, quat, float(opening), target_body)
        finally:
            p.restoreState(self._state, physicsClientId=self.client)
            self.gripper.park()
        self.trials += 1
        self.steps += result.steps
        return result

    def _result(self, outcome: int, held: int, z0: float, target: int | None, steps: int) -> TrialResult:
        return TrialResult(success=outcome == SUCCESS, outcome=OUTCOMES[outcome], held_body=held,
                           final_width=self.gripper.opening(), target_rise=_rise(self.client, target, z0),
                           steps=steps)

    def _held(self, target: int | None = None) -> int:
        """The body both fingers touch (the target if it is one of several), -1 if none."""
        left, right = self.gripper.finger_contacts()
        both = left & right
        if target is not None and target in both:
            return target
        return min(both) if both else -1

    def _run(self, pos: np.ndarray, quat: np.ndarray, opening: float, target: int | None) -> TrialResult:
        cfg, hand = self.trial, self.gripper
        approach = quaternion_to_matrix(quat)[:, 2]
        z0 = 0.0 if target is None else float(
            p.getBasePositionAndOrientation(target, physicsClientId=self.client)[0][2])
        if target is not None:
            hand.teleport(pos, quat, opening)
            if hand.fingers_near(target, cfg.finger_clearance):
                return self._result(FINGERS_ON_TARGET, -1, z0, target, 0)
        hand.teleport(pos - cfg.pregrasp_distance * approach, quat, opening)
        if hand.touching():
            return self._result(PREGRASP_COLLISION, -1, z0, target, 0)
        steps = hand.move_to(pos, quat, cfg.pregrasp_distance / cfg.approach_speed)
        steps += hand.close(cfg.close_time)
        if hand.opening() < cfg.empty_width:
            return self._result(EMPTY, -1, z0, target, steps)
        start, orn = hand.target_pose()
        steps += hand.move_to(start + [0.0, 0.0, cfg.lift_height], orn, cfg.lift_height / cfg.lift_speed)
        outcome = self._check_hold(target, z0, after_shake=False)
        if outcome != SUCCESS:
            return self._result(outcome, self._held(target), z0, target, steps)
        steps += self._shake(quat)
        steps += int(math.ceil(cfg.hold_time / PHYSICS_DT))
        hand.step(int(math.ceil(cfg.hold_time / PHYSICS_DT)))
        outcome = self._check_hold(target, z0, after_shake=True)
        return self._result(outcome, self._held(target), z0, target, steps)

    def _check_hold(self, target: int | None, z0: float, after_shake: bool) -> int:
        cfg = self.trial
        slipped = SLIPPED_ON_SHAKE if after_shake else SLIPPED_ON_LIFT
        if self.gripper.opening() < cfg.empty_width:
            return slipped
        held = self._held(target)
        if held < 0:
            return slipped
        if target is None:
            return SUCCESS
        left, right = self.gripper.finger_contacts()
        if target not in left or target not in right:
            return WRONG_OBJECT
        if _rise(self.client, target, z0) < cfg.min_lift_fraction * cfg.lift_height:
            return slipped
        return SUCCESS

    def _shake(self, grasp_quat: np.ndarray) -> int:
        """Turn +-angle about the closing axis, then about the approach axis, then jerk sideways and back."""
        cfg, hand = self.trial, self.gripper
        R = quaternion_to_matrix(grasp_quat)
        a = math.radians(cfg.shake_angle_deg)
        t = cfg.shake_time
        steps = 0
        zero = (0.0, 0.0, 0.0)
        for axis in (R[:, 1], R[:, 2]):
            for angle in (a, -2.0 * a, a):
                steps += hand.move_by(zero, axis, angle, t if abs(angle) <= a else 2.0 * t)
        side = R[:, 0] * cfg.shake_shift
        for shift, duration in ((side, t), (-2.0 * side, 2.0 * t), (side, t)):
            steps += hand.move_by(shift, duration=duration)
        return steps
