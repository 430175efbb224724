"""What the declutter loop talks to: a world, an arm, a perception source and, optionally, a view aligner.

The same loop (`graspseg_ros.tasks.declutter.episode`) runs under ROS (`graspseg_nodes.declutter_io`, over the
graph's services, actions and topics) and in-process (over the sim). Positions are metres; world poses are
(position (3,), quaternion (4,) xyzw) of the camera optical frame. Times (``after_s``, `PerceptionSource.stage_ends`)
are on the loop's clock, `time.monotonic` unless the loop is given another. A stage that does not answer raises
`NodeFailure`: the episode then ends with ``node_failure``. A node that died and came back is told apart
(`NodeRestarted`, `GoalLost`, `WorldLost`; docs/declutter.md, "When a node dies").
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.perception.frame import Frame
from graspseg_ros.tasks.declutter.rules import Scenario

CameraPose = tuple[np.ndarray, np.ndarray]

# Besides each stage's method, the settings that choose a variant of it (`PerceptionSource.methods` records them).
RECORDED_FIELDS: dict[str, tuple[str, ...]] = {"segmentation": ("seeding",), "view_alignment": ("cps", "gco")}


class NodeFailure(RuntimeError):
    """A stage did not answer in time (its node died or hangs); the message names it. ``reason``: the failure reason
    recorded for an attempt it cut short."""

    reason = "no_result"


class NodeRestarted(NodeFailure):
    """The arm died before it took the grasp goal and is back: no attempt was made; the task captures again."""

    reason = "node_restarted"


class GoalLost(NodeFailure):
    """The arm died while it executed the grasp and is back: the attempt was made, its outcome is unknown (recorded
    once, as failed); the episode goes on."""

    reason = "goal_lost"


class WorldLost(NodeFailure):
    """The world restarted (the sim node died and came back with a scene of its own): the episode's scene is gone,
    so the episode ends; the next episode's reset makes a new one."""

    reason = "world_lost"


# Which process runs a node: ids of its processes (e.g. DDS participants) seen now, per node name.
Incarnations = Mapping[str, frozenset[str]]
RESTARTED, GONE = "restarted", "gone"


def node_changes(known: Incarnations, now: Incarnations) -> dict[str, str]:
    """The nodes of ``known`` not run by a known process any more: ``restarted`` (a new process runs it, so the
    known one died, even while the dead one is still listed) or ``gone`` (none runs it). A node without a known
    process (never seen) has no change."""
    changes: dict[str, str] = {}
    for name, processes in known.items():
        current = now.get(name, frozenset())
        if not processes:
            continue
        if current - processes:
            changes[name] = RESTARTED
        elif not current:
            changes[name] = GONE
    return changes


def describe_changes(changes: Mapping[str, str]) -> str:
    """``'arm_execution restarted, sim_bridge gone'``."""
    return ", ".join(f"{name} {change}" for name, change in sorted(changes.items()))


@dataclass(frozen=True)
class Capture:
    """One capture: its ``stamp`` (s, which identifies it) and, where the source has it, the ``frame``."""

    stamp: float
    frame: Frame | None = None


@dataclass(frozen=True)
class TaskGrasp:
    """A grasp in the camera optical frame of its capture: TCP position (m) and orientation (xyzw, grasp-frame
    convention of docs/interfaces.md), pad opening, quality (0..1), the instance it is on, its rectangle in the
    capture's image (px) and ``source``, what the arm of the same I/O executes (a Grasp message, a detector's
    grasp)."""

    position_m: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    width_m: float
    quality: float
    instance_id: int
    rectangle: GraspRectangle
    source: Any = None


@dataclass(frozen=True)
class SeenObject:
    """An object instance of one capture: its id, the centroid of its points (camera frame, m; NaN unknown) and its
    grasps, best first."""

    instance_id: int
    centroid_m: tuple[float, float, float]
    grasps: tuple[TaskGrasp, ...] = ()


@dataclass(frozen=True)
class Observation:
    """The perception chain's answer for one capture: every object seen and the selected grasp (None: none)."""

    capture: Capture
    objects: tuple[SeenObject, ...]
    selected: TaskGrasp | None


@dataclass(frozen=True)
class GraspOutcome:
    """The arm's result of one grasp: success, failure reason (rules.PLANNING_FAILURES, ...; '' on success),
    message, OS / OE (NaN: not measured), planning and execution time (s)."""

    success: bool
    failure_reason: str = ""
    message: str = ""
    os_score: float = math.nan
    oe_score: float = math.nan
    planning_time_s: float = math.nan
    execution_time_s: float = math.nan


@dataclass(frozen=True)
class WorldObject:
    """A ground-truth object (evaluation only): its label in the ground-truth instance image, name, world pose and
    bounding box in its own frame (m)."""

    label: int
    name: str
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    local_aabb_min: tuple[float, float, float]
    local_aabb_max: tuple[float, float, float]


class World(Protocol):
    """The scene: a new one per episode, and the ground truth for the records (never for decisions)."""

    def reset_scene(self, scenario: Scenario, seed: int) -> None:
        """A new scene of ``scenario`` with ``seed``; RuntimeError when refused."""

    def objects(self, after_s: float | None = None) -> Sequence[WorldObject] | None:
        """The ground-truth objects, from a state observed after the loop-clock time ``after_s`` where one comes
        soon (else the last known); ``after_s`` None: the last known at once. None: no ground truth. Never raises
        `WorldLost` (the last state of a lost world is what its last attempt is counted on)."""

    def instance_labels(self, capture: Capture) -> np.ndarray | None:
        """The ground-truth instance image ``[H, W]`` of ``capture`` (labels of `WorldObject`); None: unknown."""

    def clear_hand(self) -> list[str] | None:
        """Take whatever stays on the robot's fingers off them, as a person would: the names of what was taken
        (they leave the scene); None: this world cannot (a real robot's cell)."""


class Arm(Protocol):
    def go_home(self) -> None:
        """To the observation pose."""

    def move_camera(self, position: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[bool, str]:
        """Move the camera to the world pose: (reached, message); a move that ends short still leaves the camera
        somewhere to look from."""

    def execute_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        """Pick ``grasp`` (camera frame of ``capture``) into the bin, or lift it and put it back (``place_back``)."""

    def plan_grasp(self, grasp: TaskGrasp, capture: Capture, place_back: bool) -> GraspOutcome:
        """Whether `execute_grasp` could plan ``grasp`` from where the arm is; nothing moves. ``success`` True when
        it could, else the planning failure's reason and message."""


class PerceptionSource(Protocol):
    def observe(self) -> Observation:
        """A capture where the camera is and the perception chain's answer for it."""

    def camera_pose(self, capture: Capture) -> CameraPose | None:
        """The camera's world pose at ``capture`` (None: unknown)."""

    def current_camera_pose(self) -> CameraPose | None:
        """The camera's world pose now (None: unknown)."""

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        """The depth camera's intrinsics, from its latest CameraInfo (None: none came yet)."""

    def images(self, capture: Capture) -> dict[str, np.ndarray]:
        """Images of ``capture`` for the report, in the order to show them (e.g. depth, seg_overlay, grasp_overlay):
        RGB uint8 [H, W, 3] or depth [H, W] (m). Read after the attempt, so late images are in."""

    def stage_ends(self, capture: Capture) -> dict[str, float]:
        """Loop-clock time at which each stage's result for ``capture`` was in, in pipeline order (e.g. capture,
        segmentation, detection, matching; alignment); stages not known left out."""

    def methods(self) -> dict[str, str]:
        """The stage methods in effect, ``STAGE.FIELD`` -> value, for the records."""


class ViewAligner(Protocol):
    """View alignment (MCIGP's monozone alignment): moves the camera itself and remembers its targets per scene."""

    def align_and_observe(self) -> Observation:
        """Align the camera on a target, capture and detect there."""

    def reset(self) -> None:
        """Forget the targets: a new scene."""

    def avoid_last_target(self) -> None:
        """Do not hand out the last target again in this scene (the arm found no way to it)."""
