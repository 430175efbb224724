"""Settings of the arm: which robot model, its frames, and the tolerances and timeouts of executing a motion.

The pick's own distances and speeds are `graspseg_ros.arm.pick_planning.PickConfig`; the hand's sizes
`graspseg_ros.gripper.GripperSpec`. The ``arm_execution`` node's parameters are these three configs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from graspseg_ros import contract, settings
from graspseg_ros.arm.pick_planning import PickConfig
from graspseg_ros.arm.robot_models import ROBOT_KINDS
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class HandEye:
    """Pose of the camera's optical frame in the flange link (the same as the sim's eye-in-hand mount)."""

    xyz_m: tuple[float, ...] = setting((0.065, 0.0, 0.04), "position of the optical frame in the flange link")
    rpy_rad: tuple[float, ...] = setting((0.0, 0.0, math.pi / 2), "its roll, pitch, yaw about the fixed x, y, z")


@dataclass(frozen=True)
class ArmConfig:
    robot: str = setting("panda", "robot model (URDF, joints, TCP and home of graspseg_ros.arm.robot_models)",
                         choices=ROBOT_KINDS)
    urdf_path: str = setting("", "a real robot's URDF instead of robot (then arm_joints, flange_frame and home_rad "
                                 "are needed too)")
    arm_joints: tuple[str, ...] = setting((), "with urdf_path: the arm's joints in command order")
    flange_frame: str = setting("", "with urdf_path: the link the hand and the camera are mounted on")
    home_rad: tuple[float, ...] = setting((), "with urdf_path: the observation pose, one value per arm joint")
    hand_eye: HandEye = field(default_factory=HandEye)
    base_frame: str = setting("", "frame name of the robot base ('' = the URDF's root link; 'world' is accepted as "
                                  "the same frame: the base at the origin)")
    camera_frame: str = setting(contract.CAMERA_OPTICAL_FRAME, "frame of grasps given in the camera, resolved with "
                                                                 "the joint states at their stamp")
    stamp_tolerance_s: float = setting(30.0, "camera-frame grasps older than this (by joint-state time) are stale")
    joint_tolerance_rad: float = setting(0.01, "a stage is reached when every joint is this close to its end")
    stage_timeout_s: float = setting(15.0, "time a stage may take beyond its path's own duration")
    state_timeout_s: float = setting(3.0, "wall time without joint states after which a stage fails")
    first_state_timeout_s: float = setting(20.0, "wall time a node that has had no joint state yet waits for its "
                                                 "first (its subscription may still be matching the driver's)")
    gripper_timeout_s: float = setting(3.0, "time the jaws get to settle")
    dry_run: bool = setting(False, "plan every pick, camera move and go-home exactly as usual from the measured joint "
                                   "states, publish the plan on /arm/planned_trajectory and send nothing to "
                                   "/arm/joint_trajectory or /gripper/command (the arm never moves); results say "
                                   "'dry run' and success stays false")


# parameter prefix -> config class: the arm's settings as the arm_execution node declares them
ARM_CONFIGS: Mapping[str, type] = {"": ArmConfig, "pick.": PickConfig, "gripper.": GripperSpec}


def arm_configs(values: Mapping[str, Any]) -> tuple[ArmConfig, PickConfig, GripperSpec]:
    """The three configs from flat parameter values (e.g. ``graspseg_ros.paths.node_parameters('arm_execution')``);
    missing values keep their defaults."""
    arm, pick, gripper = (settings.from_parameters(cls, values, prefix) for prefix, cls in ARM_CONFIGS.items())
    return arm, pick, gripper
