"""Robot descriptions: the URDFs of the Panda and the UR5 (each with the Franka hand), their joints, TCP and home.

``'panda'`` is ``pybullet_data/franka_panda/panda.urdf`` with its hand; ``'ur5'`` is ``example-robot-data``'s
``ur_description/urdf/ur5_robot.urdf`` with the Franka hand mounted on ``tool0`` (hand +z = tool0 +z, no rotation
about z); the hand's sizes are :data:`graspseg_ros.gripper.PANDA_HAND`. Every generated URDF gains a fixed link
``graspseg_tcp`` midway between the finger pads (`HAND_TO_TCP_Z`) and is cached, content-addressed
(:func:`default_cache_dir`). Reads URDF and mesh files only: no simulation. Frames: world z up, robot base at the
world origin unless given otherwise. Units: m, rad.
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
import pybullet_data

from graspseg_ros.gripper import PANDA_HAND

ROBOT_KINDS: tuple[str, ...] = ("panda", "ur5")

TCP_LINK = "graspseg_tcp"
# Distance (m) along the hand's +z from the hand origin to the centre of the finger pads: the pads (inner faces of
# finger.obj) span 0.0362..0.0538 m along the finger's z axis and the finger joints sit 0.0584 m out along the hand's
# z axis, so 0.0584 + 0.045 (panda_grasptarget at 0.105 m is 1.6 mm further out). The TCP frame has the hand's
# orientation: +z the approach direction (out of the gripper), +y the axis the jaws close along (the finger joints
# move along +/-y), x = y cross z. The flange link (where the gripper and an eye-in-hand camera are attached) is the
# hand link on both robots (panda_hand, gripper_hand), so the flange-to-TCP transform is this translation on both.
HAND_TO_TCP_Z = 0.1034
# Full opening (m) of the jaws: each finger travels 0..half of it.
MAX_OPENING = PANDA_HAND.max_opening_m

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
# per robot kind: the joints and links of its generated URDF and its home
_MODELS = {
    "panda": dict(arm_joints=_PANDA_ARM_JOINTS, finger_joints=_PANDA_FINGER_JOINTS, base_link="panda_link0",
                  flange_link="panda_hand", home=PANDA_HOME, finger_links=("panda_leftfinger", "panda_rightfinger")),
    "ur5": dict(arm_joints=_UR5_ARM_JOINTS, finger_joints=_UR5_FINGER_JOINTS, base_link="base_link",
                flange_link="gripper_hand", home=UR5_HOME, finger_links=("gripper_leftfinger", "gripper_rightfinger")),
}


@dataclass(frozen=True)
class RobotDescription:
    """Everything needed to load and drive one robot model.

    ``urdf_path`` is a generated URDF with absolute mesh paths, loadable by pybullet and pinocchio.
    ``home`` is the arm configuration (rad, order = ``arm_joints``) of the observation pose.
    ``max_opening`` (m) is the full jaw opening.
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


def add_tcp(robot: ET.Element, hand_link: str) -> None:
    """Append the ``graspseg_tcp`` link, fixed at :data:`HAND_TO_TCP_Z` along ``hand_link``'s +z."""
    robot.append(_massless_link(TCP_LINK))
    robot.append(_fixed_joint(f"{TCP_LINK}_joint", hand_link, TCP_LINK, f"0 0 {HAND_TO_TCP_Z}"))


def _find(robot: ET.Element, tag: str, name: str) -> ET.Element:
    for element in robot.findall(tag):
        if element.get("name") == name:
            return element
    raise ValueError(f"<{tag} name={name!r}> not found in URDF")


def urdf_text(robot: ET.Element) -> str:
    """The URDF document of a ``<robot>`` element (indented, with an XML declaration)."""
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
    add_tcp(robot, "panda_hand")
    return urdf_text(robot)


def gripper_elements(renames: Mapping[str, str]) -> list[ET.Element]:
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
    for element in gripper_elements(_UR5_GRIPPER_RENAMES):
        robot.append(element)
    add_tcp(robot, "gripper_hand")
    return urdf_text(robot)


def default_cache_dir() -> Path:
    """``$GRASPSEG_CACHE_DIR/robots`` if the variable is set, else ``~/.cache/graspseg_ros/robots``."""
    root = os.environ.get(_CACHE_ENV)
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "graspseg_ros"
    return base / "robots"


def write_content_addressed(directory: Path, stem: str, text: str) -> Path:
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
    text = panda_urdf_text() if kind == "panda" else ur5_urdf_text()
    return RobotDescription(kind=kind, urdf_path=write_content_addressed(directory, kind, text), tcp_link=TCP_LINK,
                            max_opening=MAX_OPENING, **_MODELS[kind])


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
