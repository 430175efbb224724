"""Robot models for the pybullet simulation: URDF generation and a position-controlled robot wrapper.

Two robots are supported, both carrying the same parallel-jaw gripper (the Franka hand and fingers from
``pybullet_data/franka_panda``):

* ``'panda'``: ``pybullet_data/franka_panda/panda.urdf`` with its hand.
* ``'ur5'``: ``example-robot-data``'s ``ur_description/urdf/ur5_robot.urdf`` with the Franka hand mounted on
  ``tool0`` (hand +z = tool0 +z, no rotation about z).

Every generated URDF gains a fixed link ``graspseg_tcp`` on the hand, located midway between the finger pads:
the finger pads (inner faces of ``finger.obj``) span 0.0362..0.0538 m along the finger's z axis, the finger
joints sit 0.0584 m out along the hand's z axis, so the pad centre is 0.0584 + 0.045 = 0.1034 m from the hand
origin (``panda_grasptarget`` at 0.105 m is 1.6 mm further out). The TCP frame has the hand's orientation:
+z is the approach direction (out of the gripper), +y is the axis the jaws close along (the finger joints move
along +/-y), x = y cross z.

The flange link (where the gripper and an eye-in-hand camera are attached) is the hand link on both robots:
``panda_hand`` for the Panda and ``gripper_hand`` for the UR5, so the flange-to-TCP transform is identical for
both robots (a pure translation of 0.1034 m along +z).

Frames: world z up, robot base at the world origin unless given otherwise. Units: m, rad, s, N, N m.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.metadata
import os
import site
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

ROBOT_KINDS: tuple[str, ...] = ("panda", "ur5")

TCP_LINK = "graspseg_tcp"
# Distance (m) along the hand's +z from the hand origin to the centre of the finger pads (see module docstring).
HAND_TO_TCP_Z = 0.1034
# Full opening (m) of the jaws: each finger travels 0..0.04 m.
MAX_OPENING = 0.08
# Length (m) of a finger from its base (the finger joint origin) to the tip of its pad.
FINGER_LENGTH = 0.054
# Contact friction applied to the finger links at load (pybullet coefficients).
FINGER_LATERAL_FRICTION = 1.2
FINGER_SPINNING_FRICTION = 0.1

# Home (observation) configurations: TCP at about (0.45, 0.0, 0.50) in the robot base frame, approach straight
# down, jaws closing along the base y axis, elbow up. Both give the same TCP orientation, rotation matrix
# diag(1, -1, -1) (TCP x = base x, y = -base y, z = -base z). Computed once with damped least-squares IK
# (pinocchio) on the generated URDFs; test/test_sim_robots.py checks the resulting TCP pose.
PANDA_HOME: tuple[float, ...] = (0.0, -0.3391, 0.0, -1.9889, 0.0, 1.6498, 0.7854)
UR5_HOME: tuple[float, ...] = (-0.245, -1.5961, 1.1431, -1.1178, -1.5708, -1.8158)

_PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
_UR5_ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
_UR5_FINGER_JOINTS = ("gripper_finger_joint1", "gripper_finger_joint2")
# Name mapping from the Franka hand in panda.urdf to the gripper composed onto the UR5.
_UR5_GRIPPER_RENAMES = {
    "panda_hand": "gripper_hand",
    "panda_leftfinger": "gripper_leftfinger",
    "panda_rightfinger": "gripper_rightfinger",
    "panda_finger_joint1": "gripper_finger_joint1",
    "panda_finger_joint2": "gripper_finger_joint2",
}
_CACHE_ENV = "GRASPSEG_CACHE_DIR"


@dataclass(frozen=True)
class RobotDescription:
    """Everything needed to load and drive one robot model.

    ``urdf_path`` is a generated URDF with absolute mesh paths, loadable by pybullet and pinocchio.
    ``home`` is the arm configuration (rad, order = ``arm_joints``) of the observation pose.
    ``max_opening`` (m) is the full jaw opening; ``finger_length`` (m) runs from finger base to pad tip.
    ``finger_links`` are the links of the two fingers (order = ``finger_joints``).
    """

    kind: str
    urdf_path: Path
    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, ...]
    base_link: str
    flange_link: str
    tcp_link: str
    home: tuple[float, ...]
    max_opening: float
    finger_length: float
    finger_links: tuple[str, ...] = ()


# --------------------------------------------------------------------------------------------------------------
# Source model lookup
# --------------------------------------------------------------------------------------------------------------


def panda_source_dir() -> Path:
    """Directory of pybullet_data's Franka Panda model (``panda.urdf`` and ``meshes/``)."""
    return Path(pybullet_data.getDataPath()) / "franka_panda"


def example_robot_data_dir() -> Path:
    """``.../share/example-robot-data/robots`` of the installed ``example-robot-data`` package.

    Raises FileNotFoundError when the package (pip ``example-robot-data``) is not installed.
    """
    for candidate in _example_robot_data_candidates():
        if (candidate / "ur_description" / "urdf" / "ur5_robot.urdf").is_file():
            return candidate
    raise FileNotFoundError(
        "example-robot-data robots directory not found; install it with `pip install example-robot-data`"
    )


def _example_robot_data_candidates() -> Iterable[Path]:
    try:  # some distributions ship a python helper module
        import example_robot_data  # type: ignore[import-not-found]

        yield Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf"))
    except Exception:  # noqa: BLE001 - helper missing or failing: fall back to searching
        pass
    relative = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        yield Path(str(dist.locate_file(relative)))
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = list(sys.path)
    try:
        roots += site.getsitepackages() + [site.getusersitepackages()]
    except AttributeError:
        pass
    for root in roots:
        if root:
            yield Path(root) / relative
            yield Path(root) / "share" / "example-robot-data" / "robots"


# --------------------------------------------------------------------------------------------------------------
# URDF generation
# --------------------------------------------------------------------------------------------------------------


def _absolutize_meshes(robot: ET.Element, resolve: Callable[[str], Path]) -> None:
    """Replace every ``<mesh filename=...>`` with an absolute path; FileNotFoundError if a mesh is missing."""
    for mesh in robot.iter("mesh"):
        uri = mesh.get("filename", "")
        path = resolve(uri)
        if not path.is_file():
            raise FileNotFoundError(f"mesh {uri!r} resolved to {path}, which does not exist")
        mesh.set("filename", str(path.resolve()))


def _strip_package(uri: str) -> str:
    return uri[len("package://"):] if uri.startswith("package://") else uri


def _fixed_joint(name: str, parent: str, child: str, xyz: str, rpy: str = "0 0 0") -> ET.Element:
    joint = ET.Element("joint", name=name, type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=xyz, rpy=rpy)
    return joint


def _massless_link(name: str) -> ET.Element:
    link = ET.Element("link", name=name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value="0")
    ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    return link


def _add_tcp(robot: ET.Element, hand_link: str) -> None:
    robot.append(_massless_link(TCP_LINK))
    robot.append(_fixed_joint(f"{TCP_LINK}_joint", hand_link, TCP_LINK, f"0 0 {HAND_TO_TCP_Z}"))


def _find(robot: ET.Element, tag: str, name: str) -> ET.Element:
    for element in robot.findall(tag):
        if element.get("name") == name:
            return element
    raise ValueError(f"<{tag} name={name!r}> not found in URDF")


def _to_text(robot: ET.Element) -> str:
    ET.indent(robot, space="  ")
    return '<?xml version="1.0" ?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _panda_tree() -> ET.Element:
    """Parsed panda.urdf with absolute mesh paths."""
    source = panda_source_dir()
    robot = ET.parse(source / "panda.urdf").getroot()
    _absolutize_meshes(robot, lambda uri: source / _strip_package(uri))
    return robot


def panda_urdf_text() -> str:
    """URDF text of the Panda with its hand, absolute mesh paths and the ``graspseg_tcp`` link."""
    robot = _panda_tree()
    _add_tcp(robot, "panda_hand")
    return _to_text(robot)


def _gripper_elements(renames: Mapping[str, str]) -> list[ET.Element]:
    """Hand link, finger links and finger joints of the Franka hand, renamed with ``renames``."""
    panda = _panda_tree()
    elements = [copy.deepcopy(_find(panda, "link", old)) for old in ("panda_hand", "panda_leftfinger",
                                                                     "panda_rightfinger")]
    elements += [copy.deepcopy(_find(panda, "joint", old)) for old in _PANDA_FINGER_JOINTS]
    for element in elements:
        element.set("name", renames[element.get("name", "")])
        for ref in list(element.iter("parent")) + list(element.iter("child")):
            ref.set("link", renames[ref.get("link", "")])
        for mimic in element.iter("mimic"):
            mimic.set("joint", renames[mimic.get("joint", "")])
    return elements


def ur5_urdf_text() -> str:
    """URDF text of the UR5 with the Franka hand on ``tool0``, absolute mesh paths and ``graspseg_tcp``.

    The ``world`` link of the source file is dropped so that ``base_link`` is the root; gazebo and
    transmission tags are dropped as well.
    """
    share = example_robot_data_dir().parent  # .../share/example-robot-data
    robot = ET.parse(example_robot_data_dir() / "ur_description" / "urdf" / "ur5_robot.urdf").getroot()

    def resolve(uri: str) -> Path:
        rest = _strip_package(uri)
        prefix = "example-robot-data/"
        return share / rest[len(prefix):] if rest.startswith(prefix) else share / rest

    _absolutize_meshes(robot, resolve)
    for element in list(robot):
        is_world = element.get("name") in ("world", "world_joint")
        if element.tag in ("gazebo", "transmission") or is_world:
            robot.remove(element)
    robot.append(_fixed_joint("gripper_mount_joint", "tool0", "gripper_hand", "0 0 0"))
    for element in _gripper_elements(_UR5_GRIPPER_RENAMES):
        robot.append(element)
    _add_tcp(robot, "gripper_hand")
    return _to_text(robot)


def default_cache_dir() -> Path:
    """``$GRASPSEG_CACHE_DIR/robots`` if the variable is set, else ``~/.cache/graspseg_ros/robots``."""
    root = os.environ.get(_CACHE_ENV)
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "graspseg_ros"
    return base / "robots"


def _write_content_addressed(directory: Path, stem: str, text: str) -> Path:
    """Write ``text`` to ``directory/<stem>_<hash>.urdf`` atomically (temp file + rename); reuse if present."""
    directory.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
    target = directory / f"{stem}_{digest}.urdf"
    if target.is_file() and target.read_text(encoding="utf-8") == text:
        return target
    fd, tmp_name = tempfile.mkstemp(prefix=f".{stem}_", suffix=".urdf.tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return target


def build_robot_description(kind: str, cache_dir: Path | None = None) -> RobotDescription:
    """Generate the URDF of robot ``kind`` ('panda' | 'ur5') into ``cache_dir`` and describe it.

    The file name contains a hash of the content and is written via an atomic rename, so concurrent
    processes never read a half-written file. ValueError for an unknown kind.
    """
    if kind not in ROBOT_KINDS:
        raise ValueError(f"unknown robot kind {kind!r}; expected one of {ROBOT_KINDS}")
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if kind == "panda":
        path = _write_content_addressed(directory, "panda", panda_urdf_text())
        return RobotDescription(
            kind="panda",
            urdf_path=path,
            arm_joints=_PANDA_ARM_JOINTS,
            finger_joints=_PANDA_FINGER_JOINTS,
            base_link="panda_link0",
            flange_link="panda_hand",
            tcp_link=TCP_LINK,
            home=PANDA_HOME,
            max_opening=MAX_OPENING,
            finger_length=FINGER_LENGTH,
            finger_links=("panda_leftfinger", "panda_rightfinger"),
        )
    path = _write_content_addressed(directory, "ur5", ur5_urdf_text())
    return RobotDescription(
        kind="ur5",
        urdf_path=path,
        arm_joints=_UR5_ARM_JOINTS,
        finger_joints=_UR5_FINGER_JOINTS,
        base_link="base_link",
        flange_link="gripper_hand",
        tcp_link=TCP_LINK,
        home=UR5_HOME,
        max_opening=MAX_OPENING,
        finger_length=FINGER_LENGTH,
        finger_links=("gripper_leftfinger", "gripper_rightfinger"),
    )


def joint_limits(description: RobotDescription) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower (rad), upper (rad) and maximum velocity (rad/s) of the arm joints, read from the URDF.

    Order = ``description.arm_joints``. ValueError if a joint or its ``<limit>`` is missing.
    """
    robot = ET.parse(description.urdf_path).getroot()
    lower, upper, velocity = [], [], []
    for name in description.arm_joints:
        limit = _find(robot, "joint", name).find("limit")
        if limit is None:
            raise ValueError(f"joint {name!r} has no <limit> in {description.urdf_path}")
        lower.append(float(limit.get("lower", "-inf")))
        upper.append(float(limit.get("upper", "inf")))
        velocity.append(float(limit.get("velocity", "inf")))
    return np.array(lower), np.array(upper), np.array(velocity)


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
        """Ids of bodies other than this robot in contact with either finger (as of the last step)."""
        bodies: set[int] = set()
        for link in self._finger_link_indices():
            for contact in p.getContactPoints(bodyA=self.body_id, linkIndexA=link, physicsClientId=self._client):
                if contact[2] != self.body_id:
                    bodies.add(contact[2])
        return bodies

    # ---------------------------------------------------------------- kinematics
    def link_index(self, link: str) -> int:
        """pybullet link index of ``link`` (-1 for the base link). ValueError for an unknown link."""
        try:
            return self._links[link]
        except KeyError:
            raise ValueError(f"unknown link {link!r}; known links: {sorted(self._links)}") from None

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
