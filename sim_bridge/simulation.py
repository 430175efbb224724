"""The simulation facade: one pybullet world with a robot, an eye-in-hand camera, a table, a bin and objects.

This is the ROS-free core of the ``sim_bridge`` node (sim_bridge/node.py only converts messages). Everything runs on
the thread that created the :class:`Simulation`; pybullet is not thread-safe.

Time: physics runs at a fixed 240 Hz. :attr:`Simulation.time` is the simulation time in seconds since the simulation
was created; it keeps running across scene resets (so a /clock derived from it never jumps back) and is what every
published stamp is derived from.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np
import pybullet as p

from graspseg_ros import contract
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.depth_noise import DepthNoiseParams, noisy_depth
from sim_bridge.bin_rest import CHECK_EVERY_STEPS, BinRestWatch
from sim_bridge.objects import body_aabb
from sim_bridge.rendering import Capture, render
from sim_bridge.robots import RobotDescription, SimRobot, build_robot_description, joint_limits
from sim_bridge.scene import (BinConfig, PlacedObject, SceneConfig, StaticWorld, TableConfig, build_static_world,
                              catalog_for, object_poses, populate_scene)
from sim_bridge.trajectory import JointTrajectorySpec, TrajectoryFollower, validate_trajectory

LOG = logging.getLogger(__name__)

PHYSICS_RATE_HZ = 240.0
SCENE_TYPES = ("pile", "packed")
OBJECT_SOURCES = contract.OBJECT_SOURCES
SPLITS = contract.OBJECT_SPLITS
MAX_OBJECTS = 100


@dataclass(frozen=True)
class CameraMount:
    """A camera: intrinsics, depth range and where it sits.

    For the eye-in-hand camera ``xyz``/``rpy`` are the pose of the optical frame in the robot's flange link (the
    hand-eye transform); for the fixed overhead camera they are its pose in ``world``. ``rpy`` is roll-pitch-yaw in
    radians (fixed axes x, y, z), optical axes as REP-103 (x right, y down, z forward).
    """

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics.realsense_d435)
    xyz: tuple[float, float, float] = (0.065, 0.0, 0.04)
    rpy: tuple[float, float, float] = (0.0, 0.0, math.pi / 2)
    min_depth: float = 0.1
    max_depth: float = 3.0

    def quaternion(self) -> tuple[float, float, float, float]:
        return tuple(p.getQuaternionFromEuler(self.rpy))  # type: ignore[return-value]


@dataclass(frozen=True)
class SimConfig:
    """Everything that is fixed for the lifetime of a :class:`Simulation` (the scene itself changes on reset)."""

    robot: str = "panda"
    gui: bool = False
    eye_in_hand: CameraMount = field(default_factory=CameraMount)
    overhead: CameraMount | None = None
    noise: DepthNoiseParams | None = None  # None: noise-free depth
    noise_seed: int = 0
    table: TableConfig = field(default_factory=TableConfig)
    bin: BinConfig = field(default_factory=BinConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    renderer: str = "tiny"  # 'tiny' (CPU TinyRenderer) or 'opengl' (needs a GUI or EGL context)
    # Bullet deactivates an object that stays still for 2 s; a touch, a push or a moving neighbour in contact wakes it
    sleep_resting_objects: bool = True
    # an object that rests in the bin for 1 s leaves the world and is reported where it lay (sim_bridge.bin_rest)
    empty_bin: bool = True


@dataclass(frozen=True)
class GripperStatus:
    width: float
    target_width: float
    contact: bool
    moving: bool


@dataclass(frozen=True)
class ObjectState:
    body_id: int
    label: int
    name: str
    source: str
    split: str
    position: np.ndarray
    quaternion_xyzw: np.ndarray
    local_aabb_min: np.ndarray  # bounding box in the object's base frame (m)
    local_aabb_max: np.ndarray


def local_bounds(client: int, body_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of a body in its own base frame: measured with the body briefly at the identity pose."""
    position, orientation = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    velocity = p.getBaseVelocity(body_id, physicsClientId=client)
    p.resetBasePositionAndOrientation(body_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), physicsClientId=client)
    lower, upper = body_aabb(client, body_id)
    p.resetBasePositionAndOrientation(body_id, position, orientation, physicsClientId=client)
    p.resetBaseVelocity(body_id, *velocity, physicsClientId=client)
    return lower, upper


def validate_scene_config(config: SceneConfig) -> None:
    """Raise ValueError when a scene request cannot be honoured (checked before anything is torn down)."""
    if config.scene_type not in SCENE_TYPES:
        raise ValueError(f"scene type {config.scene_type!r} is not one of {SCENE_TYPES}")
    if not 1 <= config.num_objects <= MAX_OBJECTS:
        raise ValueError(f"num_objects must be 1..{MAX_OBJECTS}, got {config.num_objects}")
    if config.source not in OBJECT_SOURCES:
        raise ValueError(f"object source {config.source!r} is not one of {OBJECT_SOURCES}")
    if config.split not in SPLITS:
        raise ValueError(f"split {config.split!r} is not one of {SPLITS}")
    if config.source == "dir" and not config.objects_dir:
        raise ValueError("object source 'dir' needs objects_dir")


class Simulation:
    """A pybullet world that can be reset to a new scene, stepped, commanded and rendered."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.client = p.connect(p.GUI if config.gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect (GUI needs a display; use gui:=false)")
        self.description: RobotDescription = build_robot_description(config.robot)
        lower, upper, vmax = joint_limits(self.description)
        self._arm_lower = dict(zip(self.description.arm_joints, lower))
        self._arm_upper = dict(zip(self.description.arm_joints, upper))
        self._arm_vmax = dict(zip(self.description.arm_joints, vmax))
        half_open = self.description.max_opening / len(self.description.finger_joints)
        for name in self.description.finger_joints:
            self._arm_lower[name], self._arm_upper[name] = 0.0, half_open
        self._noise_rng = np.random.default_rng(config.noise_seed)
        self._follower = TrajectoryFollower()
        self._gripper_target = self.description.max_opening
        self._gripper_effort = 20.0
        self._renderer = p.ER_BULLET_HARDWARE_OPENGL if config.renderer == "opengl" else p.ER_TINY_RENDERER
        self.time = 0.0
        self.steps = 0
        self.scene_config = config.scene
        self.world: StaticWorld
        self.robot: SimRobot
        self.objects: list[PlacedObject] = []
        self._local_bounds: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._bin_watch: BinRestWatch | None = None
        self.emptied: list[ObjectState] = []  # objects taken out of the bin, as they lay there
        self.reset(config.scene)

    # ----------------------------------------------------------------------------------------------- lifecycle
    def close(self) -> None:
        if self.client >= 0 and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = -1

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self, scene: SceneConfig) -> list[PlacedObject]:
        """Rebuild the world from scratch with a new scene; the robot goes home with the gripper open.

        The request is validated (and the object catalogue built) before the current world is torn down, so a bad
        request leaves the running scene untouched.
        """
        validate_scene_config(scene)
        catalog = catalog_for(scene)
        if not catalog.specs:
            raise ValueError(f"no objects in source {scene.source!r} split {scene.split!r}")
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / PHYSICS_RATE_HZ, physicsClientId=c)
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        self.world = build_static_world(c, self.config.table, self.config.bin)
        self.robot = SimRobot(c, self.description)
        self._follower.cancel()
        self._gripper_target = self.description.max_opening
        self.robot.set_gripper(self._gripper_target, self._gripper_effort)
        self.robot.hold_current()
        self.objects = populate_scene(c, scene, self.config.table, catalog, step_hook=self._count_step)
        self._local_bounds = {o.body_id: local_bounds(c, o.body_id) for o in self.objects}
        self.robot.reset_joints(self.description.home, self.description.max_opening)
        self.robot.hold_current()
        self._remove_objects_on_robot()
        if self.config.sleep_resting_objects:
            for o in self.objects:
                p.changeDynamics(o.body_id, -1, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
                                 physicsClientId=c)
        self._bin_watch = BinRestWatch(c, self.config.bin, self.robot.body_id) if self.config.empty_bin else None
        self.emptied = []
        self.scene_config = scene
        return self.objects

    def _remove_objects_on_robot(self) -> None:
        """Objects touching the robot once it is home (a pile object can end up resting on the hand) are taken out
        of the scene with a warning, as populate does with objects that fell off the table: an episode must start
        with the gripper free."""
        gone = self._take_off_robot()
        if gone:
            LOG.warning("%d object(s) removed from the scene (resting on the robot at home): %s", len(gone),
                        ", ".join(o.spec.key for o in gone))

    def clear_hand(self) -> list[str]:
        """What a person does for a robot that cannot let go: every object touching the robot is taken out of the
        scene (it is neither on the table nor in the bin from then on). Returns their keys."""
        gone = self._take_off_robot()
        if gone:
            LOG.warning("%d object(s) taken off the robot: %s", len(gone), ", ".join(o.spec.key for o in gone))
        return [o.spec.key for o in gone]

    def _take_off_robot(self) -> list[PlacedObject]:
        ids = {o.body_id for o in self.objects}
        touching = {c[2] for c in p.getContactPoints(bodyA=self.robot.body_id, physicsClientId=self.client)} & ids
        p.performCollisionDetection(physicsClientId=self.client)
        touching |= {c[2] for c in p.getContactPoints(bodyA=self.robot.body_id, physicsClientId=self.client)} & ids
        gone = [o for o in self.objects if o.body_id in touching]
        for o in gone:
            p.removeBody(o.body_id, physicsClientId=self.client)
        self.objects = [o for o in self.objects if o.body_id not in touching]
        return gone

    # ------------------------------------------------------------------------------------------------- stepping
    def _count_step(self) -> None:
        """Physics stepped outside :meth:`step` (scene settling) still advances simulation time."""
        self.steps += 1
        self.time = self.steps / PHYSICS_RATE_HZ

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps of 1/240 s, following the active trajectory."""
        for _ in range(n):
            targets = self._follower.sample(self.time)
            if targets is not None:
                self.robot.set_joint_targets(targets)
                if self._follower.done(self.time):
                    self._follower.cancel()
                    self.robot.set_joint_targets(targets)
            p.stepSimulation(physicsClientId=self.client)
            self._count_step()
            if self._bin_watch is not None and self.steps % CHECK_EVERY_STEPS == 0:
                self._empty_bin(self._bin_watch.check([o.body_id for o in self.objects], self.time))

    def _empty_bin(self, bodies: list[int]) -> None:
        if not bodies:
            return
        leaving = set(bodies)
        self.emptied += self._states_of([o for o in self.objects if o.body_id in leaving])
        for body in bodies:
            p.removeBody(body, physicsClientId=self.client)
            del self._local_bounds[body]
        self.objects = [o for o in self.objects if o.body_id not in leaving]

    def advance_to(self, t: float, max_steps: int | None = None) -> int:
        """Step until the simulation time reaches ``t`` (at most ``max_steps`` steps); returns the steps taken."""
        n = max(0, int(math.floor((t - self.time) * PHYSICS_RATE_HZ + 1e-9)))
        if max_steps is not None:
            n = min(n, max_steps)
        self.step(n)
        return n

    # -------------------------------------------------------------------------------------------------- commands
    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names

    def start_trajectory(self, trajectory: JointTrajectorySpec, start_time: float | None = None) -> None:
        """Validate and start following a joint trajectory (replaces the one in progress).

        Raises ``TrajectoryError`` (a ValueError) and leaves the current motion untouched when the trajectory is bad.
        Finger joints may be part of a trajectory; they then override the gripper command until it ends.
        """
        validate_trajectory(trajectory, self.robot.joint_names, self._arm_lower, self._arm_upper, self._arm_vmax)
        positions, _, _ = self.robot.joint_state()
        current = dict(zip(self.robot.joint_names, positions.tolist()))
        self._follower.start(trajectory, self.time if start_time is None else max(start_time, self.time), current)

    @property
    def trajectory_active(self) -> bool:
        return self._follower.active

    def cancel_trajectory(self) -> None:
        self._follower.cancel()
        self.robot.hold_current()

    def set_gripper(self, width: float, max_effort: float) -> float:
        """Command the jaw opening (m) with a per-finger force limit (N); returns the clamped target."""
        if not (math.isfinite(width) and math.isfinite(max_effort)):
            raise ValueError(f"gripper command must be finite, got width={width}, max_effort={max_effort}")
        if max_effort <= 0.0:
            raise ValueError(f"gripper max_effort must be > 0 N, got {max_effort}")
        clamped = float(min(max(width, 0.0), self.description.max_opening))
        self._gripper_target = clamped
        self._gripper_effort = float(max_effort)
        self.robot.set_gripper(clamped, max_effort)
        return clamped

    # ----------------------------------------------------------------------------------------------------- state
    def joint_state(self) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
        positions, velocities, efforts = self.robot.joint_state()
        return self.robot.joint_names, positions, velocities, efforts

    def gripper_status(self) -> GripperStatus:
        _, _, velocities, _ = self.joint_state()
        finger_idx = [self.robot.joint_names.index(n) for n in self.description.finger_joints]
        moving = bool(np.any(np.abs(velocities[finger_idx]) > 1e-3))
        return GripperStatus(width=self.robot.gripper_width(), target_width=self._gripper_target,
                             contact=bool(self.robot.finger_contact_bodies()), moving=moving)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose (position, quaternion xyzw) of the eye-in-hand camera's optical frame."""
        mount = self.config.eye_in_hand
        flange_pos, flange_quat = self.robot.link_pose(self.description.flange_link)
        pos, quat = p.multiplyTransforms(flange_pos.tolist(), flange_quat.tolist(), mount.xyz, mount.quaternion())
        return np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)

    def object_states(self) -> list[ObjectState]:
        """Every object of the scene: those in the world, then those taken out of the bin (their last pose)."""
        return self._states_of(self.objects) + self.emptied

    def _states_of(self, objects: list[PlacedObject]) -> list[ObjectState]:
        states = []
        for obj, (pos, quat) in zip(objects, object_poses(self.client, objects)):
            lower, upper = self._local_bounds[obj.body_id]
            states.append(ObjectState(obj.body_id, obj.label, obj.spec.key, obj.spec.source, obj.spec.split,
                                      np.asarray(pos, dtype=float), np.asarray(quat, dtype=float), lower, upper))
        return states

    def remove_fallen_objects(self, min_z: float = -0.5) -> list[int]:
        """Drop bookkeeping of objects below ``min_z`` (fell off the world); returns their labels."""
        gone = [o for o, (pos, _) in zip(self.objects, object_poses(self.client, self.objects)) if pos[2] < min_z]
        self.objects = [o for o in self.objects if o not in gone]
        return [o.label for o in gone]

    # ---------------------------------------------------------------------------------------------------- render
    def capture(self, camera: str = "eye_in_hand") -> Capture:
        """Render RGB, metric depth (with the configured noise) and ground-truth instances from one camera."""
        if camera == "eye_in_hand":
            mount = self.config.eye_in_hand
            position, quaternion = self.camera_pose()
        elif camera == "overhead":
            if self.config.overhead is None:
                raise ValueError("the overhead camera is disabled")
            mount = self.config.overhead
            position, quaternion = np.asarray(mount.xyz, float), np.asarray(mount.quaternion(), float)
        else:
            raise ValueError(f"unknown camera {camera!r} (eye_in_hand or overhead)")
        labels = {o.body_id: o.label for o in self.objects}
        cap = render(self.client, mount.intrinsics, position, quaternion, labels, min_depth=mount.min_depth,
                     max_depth=mount.max_depth, renderer=self._renderer)
        if self.config.noise is not None:
            cap = replace(cap, depth=noisy_depth(cap.depth, self._noise_rng, self.config.noise).astype(np.float32))
        return cap


def scene_config_with(base: SceneConfig, overrides: Mapping[str, object]) -> SceneConfig:
    """A copy of ``base`` with the non-empty request fields applied (empty string / 0 / -1 mean 'keep')."""
    changes: dict[str, object] = {}
    for key, value in overrides.items():
        if value is None or value == "" or (key in ("num_objects",) and value == 0) or (key == "seed" and value == -1):
            continue
        changes[key] = value
    return replace(base, **changes)
