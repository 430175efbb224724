"""The sim's eye-in-hand camera for the in-process task: captures as the sim node publishes them, kept by stamp.

A capture is stamped as ``/sim/capture`` stamps it (the sim time, stepped once when a capture already has it) in
whole nanoseconds, and the arm's joint state at that stamp goes into the arm's history, so a grasp in the capture's
camera frame resolves as over ROS. The perception stages see what the perception nodes get from the topics: metric
depth with NaN where invalid and the intrinsics (no colour); the colour image and the ground-truth instances are
kept beside it for the report and the records.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from graspseg_ros import contract
from graspseg_ros.camera_model import depth_to_metres
from graspseg_ros.perception.frame import Frame
from sim_bridge.inprocess.arm import InProcessArmIO, nanosecond_time
from sim_bridge.simulation import Simulation

CameraPose = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Shot:
    """One capture: the ``frame`` the perception stages take (depth, intrinsics, stamp, camera pose; no colour),
    the colour image (RGB uint8) and the ground-truth instance labels [H, W] (0 = none)."""

    frame: Frame
    rgb: np.ndarray
    instances: np.ndarray

    @property
    def stamp(self) -> float:
        return self.frame.stamp

    @property
    def camera_pose(self) -> CameraPose:
        assert self.frame.camera_pose is not None
        return self.frame.camera_pose


class SimCamera:
    """Captures of ``sim``'s eye-in-hand camera; the last ``keep`` by stamp. ``arm_io`` gets the joint state of
    each capture."""

    def __init__(self, sim: Simulation, arm_io: InProcessArmIO | None = None, keep: int = 12) -> None:
        self.sim, self.arm_io, self.keep = sim, arm_io, int(keep)
        self.shots: OrderedDict[float, Shot] = OrderedDict()
        self._last_stamp = -1.0

    def capture(self) -> Shot:
        """Render a capture now (module docstring)."""
        if self.sim.time <= self._last_stamp:
            self.sim.step(1)
        self._last_stamp = self.sim.time
        stamp = nanosecond_time(self.sim.time)
        if self.arm_io is not None:
            self.arm_io.record()
        cap = self.sim.capture("eye_in_hand")
        frame = Frame(depth_to_metres(cap.depth, "32FC1"), cap.intrinsics, stamp=stamp,
                      frame_id=contract.CAMERA_OPTICAL_FRAME,
                      camera_pose=(np.asarray(cap.position, float), np.asarray(cap.quaternion_xyzw, float)))
        shot = Shot(frame, np.asarray(cap.rgb), np.asarray(cap.instances).astype(np.int32))
        self.shots[stamp] = shot
        while len(self.shots) > self.keep:
            self.shots.popitem(last=False)
        return shot

    def shot(self, stamp: float) -> Shot | None:
        return self.shots.get(stamp)
