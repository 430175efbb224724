"""The sim bridge's settings as typed configs (the ``sim_bridge`` node's parameters) and their `SimConfig`.

`SimBridgeConfig` nests one config per group (``camera.``, ``hand_eye.``, ``scene.`` ...); `sim_config` turns it
into the `sim_bridge.simulation.SimConfig` the simulation runs with (the pacing takes the rates: sim_bridge.pacing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from graspseg_ros.arm.robot_models import ROBOT_KINDS
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.depth_noise import DepthNoiseParams
from graspseg_ros.settings import setting
from sim_bridge.scene import SceneConfig, TableConfig
from sim_bridge.simulation import OBJECT_SOURCES, SCENE_TYPES, SPLITS, CameraMount, SimConfig

RENDERERS = ("tiny", "opengl")
MAX_IMAGE_PIXELS = 4096 * 4096


def _check_pose(name: str, xyz: tuple[float, ...], rpy: tuple[float, ...]) -> None:
    for key, value in (("xyz_m", xyz), ("rpy_rad", rpy)):
        if len(value) != 3 or not all(math.isfinite(float(x)) for x in value):
            raise ValueError(f"parameter {name}.{key} must be 3 finite numbers, got {list(value)}")


@dataclass(frozen=True)
class CameraSettings:
    """The eye-in-hand camera's image (the overhead camera uses the same)."""

    width_px: int = setting(640, "image width")
    height_px: int = setting(480, "image height")
    fx_px: float = setting(0.0, "focal length along x; 0 = the RealSense-D435-colour-like value for the size")
    fy_px: float = setting(0.0, "focal length along y; 0 = the D435-like value")
    cx_px: float = setting(0.0, "principal point x; 0 = the D435-like value (the image centre)")
    cy_px: float = setting(0.0, "principal point y; 0 = the D435-like value (the image centre)")
    min_depth_m: float = setting(0.1, "nearer is invalid (NaN)")
    max_depth_m: float = setting(3.0, "farther is invalid (NaN)")

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0 or self.width_px * self.height_px > MAX_IMAGE_PIXELS:
            raise ValueError(f"camera size {self.width_px}x{self.height_px} is not sensible")
        if not 0.0 < self.min_depth_m < self.max_depth_m:
            raise ValueError(f"need 0 < camera.min_depth_m < camera.max_depth_m, got {self.min_depth_m}, "
                             f"{self.max_depth_m}")

    def intrinsics(self) -> CameraIntrinsics:
        """D435-like intrinsics for the size, with any of fx, fy, cx, cy given (> 0) taking their place."""
        base = CameraIntrinsics.realsense_d435(self.width_px, self.height_px)
        given = {"fx": self.fx_px, "fy": self.fy_px, "cx": self.cx_px, "cy": self.cy_px}
        return CameraIntrinsics(width=self.width_px, height=self.height_px,
                                **{k: v if v > 0 else getattr(base, k) for k, v in given.items()})


@dataclass(frozen=True)
class HandEyeSettings:
    """Pose of camera_color_optical_frame in the robot's flange link."""

    xyz_m: tuple[float, ...] = setting((0.065, 0.0, 0.04), "position in the hand link (panda_hand, or gripper_hand "
                                       "on the UR5)")
    rpy_rad: tuple[float, ...] = setting((0.0, 0.0, math.pi / 2), "roll, pitch, yaw (fixed axes x, y, z); image "
                                         "\"up\" points away from the robot at the home pose")

    def __post_init__(self) -> None:
        _check_pose("hand_eye", self.xyz_m, self.rpy_rad)


@dataclass(frozen=True)
class OverheadSettings:
    """An optional fixed camera (/overhead_camera/...)."""

    enabled: bool = setting(False, "publish the overhead camera with every capture")
    xyz_m: tuple[float, ...] = setting((0.5, 0.0, 1.0), "position of its optical frame in world")
    rpy_rad: tuple[float, ...] = setting((math.pi, 0.0, -math.pi / 2), "orientation of its optical frame in world "
                                         "(roll, pitch, yaw)")

    def __post_init__(self) -> None:
        _check_pose("overhead", self.xyz_m, self.rpy_rad)


@dataclass(frozen=True)
class NoiseSettings:
    enabled: bool = setting(False, "UOIS-style multiplicative gamma + Gaussian-process depth noise")
    seed: int = setting(0, "seed of the noise")


@dataclass(frozen=True)
class TableSettings:
    size_x_m: float = setting(0.8, "along world x (top at z = 0, centre at x = 0.5)")
    size_y_m: float = setting(1.2, "along world y")


@dataclass(frozen=True)
class SceneSettings:
    """The scene built at start-up; /sim/reset_scene builds others."""

    type: str = setting("pile", "dropped heap or upright and separated", choices=SCENE_TYPES)
    num_objects: int = setting(10, "objects asked for (1..100)")
    seed: int = setting(0, "object choice and placement")
    source: str = setting("mixed", "the object catalogue", choices=OBJECT_SOURCES)
    split: str = setting("train", "the catalogue's split", choices=SPLITS)
    objects_dir: str = setting("", "folder searched for *.urdf when source = dir")
    random_urdf_scale: float = setting(0.6, "scale of pybullet's random_urdfs")
    settle_time_s: float = setting(2.0, "sim time to let a pile come to rest")
    max_rest_width_m: float = setting(0.0, "> 0: only objects whose narrower side lying flat is at most this "
                                           "(0 = all)")
    max_reach_m: float = setting(0.78, "packed objects lie with their centre at most this far (horizontally) from "
                                       "the robot's base, where a top-down grasp reaches them; 0 = the whole table")

    def scene_config(self) -> SceneConfig:
        return SceneConfig(scene_type=self.type, num_objects=self.num_objects, seed=self.seed, source=self.source,
                           split=self.split, objects_dir=self.objects_dir or None,
                           random_urdf_scale=self.random_urdf_scale, settle_time=self.settle_time_s,
                           max_rest_width=self.max_rest_width_m, max_reach=self.max_reach_m)


@dataclass(frozen=True)
class SimBridgeConfig:
    """Every setting of the ``sim_bridge`` node."""

    robot: str = setting("panda", "pybullet_data's Franka with its hand, or example-robot-data's UR5 with the "
                                  "composed Panda gripper", choices=ROBOT_KINDS)
    gui: bool = setting(False, "pybullet GUI window (needs a display)")
    real_time_factor: float = setting(1.0, "sim seconds per wall second; 0 = as fast as the CPU allows")
    capture_rate_hz: float = setting(1.0, "captures per second of sim time; 0 = only on /sim/capture")
    state_rate_hz: float = setting(50.0, "/joint_states and /gripper/state per second of sim time")
    ground_truth_rate_hz: float = setting(5.0, "/sim/ground_truth/objects per second of sim time (also sent with "
                                               "every capture)")
    renderer: str = setting("tiny", "pybullet's TinyRenderer on the CPU, or OpenGL (needs the GUI or EGL)",
                           choices=RENDERERS)
    publish_tf: bool = setting(True, "/tf when tf2_msgs is importable (not with the PyPI wheels)")
    sleep_resting_objects: bool = setting(True, "Bullet stops simulating an object that has been still for 2 s "
                                                "until something touches it (a 100-object packed scene steps "
                                                "about 10x faster)")
    empty_bin: bool = setting(True, "an object that has rested in the bin for 1 s leaves the world and is reported "
                                    "where it lay: the bin never fills up and its pile costs no physics")
    camera: CameraSettings = field(default_factory=CameraSettings)
    hand_eye: HandEyeSettings = field(default_factory=HandEyeSettings)
    noise: NoiseSettings = field(default_factory=NoiseSettings)
    overhead: OverheadSettings = field(default_factory=OverheadSettings)
    table: TableSettings = field(default_factory=TableSettings)
    scene: SceneSettings = field(default_factory=SceneSettings)

    def __post_init__(self) -> None:
        if self.real_time_factor < 0:
            raise ValueError(f"real_time_factor must be >= 0 (0 = as fast as possible), got {self.real_time_factor}")


def sim_config(config: SimBridgeConfig) -> SimConfig:
    """The simulation's configuration from the node's settings; ValueError on a scene that cannot be built."""
    cam = config.camera
    intr = cam.intrinsics()
    depth_range = dict(min_depth=cam.min_depth_m, max_depth=cam.max_depth_m)
    eye = CameraMount(intrinsics=intr, xyz=tuple(config.hand_eye.xyz_m), rpy=tuple(config.hand_eye.rpy_rad),
                      **depth_range)
    overhead = (CameraMount(intrinsics=intr, xyz=tuple(config.overhead.xyz_m), rpy=tuple(config.overhead.rpy_rad),
                            **depth_range)
                if config.overhead.enabled else None)
    return SimConfig(robot=config.robot, gui=config.gui, eye_in_hand=eye, overhead=overhead,
                     noise=DepthNoiseParams() if config.noise.enabled else None, noise_seed=config.noise.seed,
                     table=TableConfig(size_x=config.table.size_x_m, size_y=config.table.size_y_m),
                     scene=config.scene.scene_config(), renderer=config.renderer,
                     sleep_resting_objects=config.sleep_resting_objects,
                     empty_bin=config.empty_bin)
