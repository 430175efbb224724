"""MCIGP's view alignment in-process: the aligner's camera I/O over the sim and the arm, and the declutter task's
`ViewAligner` over the aligner, answering as the monozone_view_alignment node does.

`SimCameraIO` (`graspseg_ros.mcigp.aligner.CameraIO`) captures through `camera.SimCamera` (the instances from the
segmentation stage when asked for) and moves the camera with the arm. `SimViewAligner` runs one
`MonozoneAligner.align_and_detect` per request and turns its outcome into the task's `Observation`: the target as the
one object seen, its ISGD candidates and the chosen grasp; a failed request is a `NodeFailure`, as over ROS.
"""
from __future__ import annotations

import logging
from typing import Any, Callable

import numpy as np

from graspseg_ros import contract
from graspseg_ros.arm.pick import Arm, StampedPose
from graspseg_ros.mcigp.aligner import AlignmentOutcome, MonozoneAligner
from graspseg_ros.perception.frame import Frame
from graspseg_ros.tasks.declutter.io import Capture, NodeFailure, Observation, SeenObject
from sim_bridge.inprocess.camera import SimCamera
from sim_bridge.inprocess.grasps import carried, task_grasp
from sim_bridge.inprocess.perception import Perceived, SimPerception, seen_object

LOG = logging.getLogger(__name__)
DEFAULT_POSITION_TOLERANCE_M = 0.01


class SimCameraIO:
    """The aligner's camera: captures of ``camera`` (instances by ``segment``), moves by ``arm`` within
    ``position_tolerance_m`` (a move that ends short is looked from where it ended, as over ROS)."""

    def __init__(self, camera: SimCamera, arm: Arm, segment: Callable[[Frame], np.ndarray],
                 position_tolerance_m: float = DEFAULT_POSITION_TOLERANCE_M) -> None:
        self.camera, self.arm, self.segment = camera, arm, segment
        self.position_tolerance_m = float(position_tolerance_m)
        self.labels: dict[float, np.ndarray] = {}

    def capture(self, with_labels: bool) -> tuple[Frame, np.ndarray | None]:
        frame = self.camera.capture().frame
        labels = self.segment(frame) if with_labels else None
        if labels is not None:
            self.labels = {frame.stamp: labels}
        return frame, labels

    def move_camera(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        goal = StampedPose(np.asarray(position, float), np.asarray(quaternion, float), contract.WORLD_FRAME)
        self.arm.move_camera(goal, self.position_tolerance_m)


def target_object(outcome: AlignmentOutcome) -> SeenObject | None:
    """The aligned target as the alignment node reports it: instance id (at least 1), the mean of its mask's valid
    points (camera frame) and its candidates carried; None without a target mask."""
    target = outcome.target()
    if target is None:
        return None
    return seen_object(target.instance_id, target.centroid_m,
                       [task_grasp(carried(g, target.instance_id)) for g in target.candidates])


class SimViewAligner:
    """`graspseg_ros.tasks.declutter.io.ViewAligner` over ``aligner``, whose camera is ``camera_io``; what it saw goes
    to ``perception`` (the capture's images and its alignment time on the loop ``clock``)."""

    def __init__(self, aligner: MonozoneAligner, camera_io: SimCameraIO, perception: SimPerception,
                 clock: Callable[[], float], log: Any = LOG) -> None:
        self.aligner, self.camera_io, self.perception, self.clock, self.log = (aligner, camera_io, perception,
                                                                                clock, log)

    def align_and_observe(self) -> Observation:
        started = self.clock()
        try:
            outcome = self.aligner.align_and_detect()
        except Exception as exc:  # the node answers a failed request with success false
            raise NodeFailure(f"view alignment failed: {type(exc).__name__}: {exc}") from exc
        self.log.info(f"view alignment: {outcome.message(self.clock() - started)}")
        frame = outcome.frame
        labels = outcome.labels if outcome.labels is not None else self.camera_io.labels.get(frame.stamp)
        self.perception.remember(frame.stamp, Perceived(labels, ends={"alignment": self.clock()},
                                                        debug_image=outcome.debug_image))
        target = target_object(outcome)
        selected = None
        if target is not None and target.grasps and outcome.grasp is not None:
            selected = task_grasp(carried(outcome.grasp, target.instance_id))
        return Observation(Capture(frame.stamp, frame), () if target is None else (target,), selected)

    def reset(self) -> None:
        self.aligner.reset_memory()

    def avoid_last_target(self) -> None:
        self.aligner.avoid_last_target()
