"""Which CameraInfo belongs to a depth image, for the perception nodes: the last few CameraInfos by stamp.

A depth image takes the CameraInfo with its own stamp, else the newest one of its size. A node that processes a
depth image as it comes may hold it until its CameraInfo arrives: the two topics race, and the executor may run the
depth's callback first.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Callable

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from graspseg_nodes.conversions import InputError, remember, stamp_of

KEEP_INFOS = 8  # more than the depth frames a node keeps for pairing (conversions.remember keeps 4)


def camera_info_qos() -> QoSProfile:
    """Best effort (it connects to reliable and best-effort drivers alike), with a queue as long as the store, so a
    CameraInfo is not replaced in the queue before its depth image is paired."""
    return QoSProfile(depth=KEEP_INFOS, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)


class CameraInfoStore:
    """The last ``keep`` CameraInfos by stamp and at most one held depth image; ``warn(message, key=...)`` is a
    `runner.ThrottledWarnings`. False while no CameraInfo has come."""

    def __init__(self, warn: Callable[..., None], keep: int = KEEP_INFOS) -> None:
        self._infos: OrderedDict[float, CameraInfo] = OrderedDict()
        self._held: Image | None = None
        self._warn, self._keep = warn, keep

    def __bool__(self) -> bool:
        return bool(self._infos)

    def find(self, image: Image) -> CameraInfo | None:
        """The CameraInfo with the stamp of ``image``, else the newest of its width and height, else None."""
        own = self._infos.get(stamp_of(image))
        if own is not None:
            return own
        size = (image.width, image.height)
        return next((i for i in reversed(self._infos.values()) if (i.width, i.height) == size), None)

    def for_image(self, image: Image) -> CameraInfo:
        """`find`, or InputError saying why no CameraInfo fits."""
        info = self.find(image)
        if info is None:
            raise InputError(self.mismatch(image))
        return info

    def mismatch(self, image: Image) -> str:
        if not self._infos:
            return "no camera_info received yet"
        newest = next(reversed(self._infos.values()))
        return (f"size mismatch: the {image.width}x{image.height} depth of stamp {stamp_of(image):.6f} has no "
                f"camera_info of its stamp or size (newest: {newest.width}x{newest.height} of stamp "
                f"{stamp_of(newest):.6f})")

    def add(self, msg: CameraInfo) -> Image | None:
        """Keep ``msg``; returns the held image (`hold`) that now has its CameraInfo. A held image whose CameraInfo
        did not come before a newer one never gets one: it is dropped with a warning."""
        stamp = remember(self._infos, msg, self._keep)
        held = self._held
        if held is None:
            return None
        if self.find(held) is not None:
            self._held = None
            return held
        if stamp > stamp_of(held):
            self._drop_held()
        return None

    def hold(self, image: Image) -> None:
        """Keep ``image``, which has no CameraInfo yet (`find` is None), until `add` brings one; the image held
        before is dropped with a warning."""
        self._drop_held()
        self._held = image
        if not self._infos:
            self._warn("waiting for camera_info")
        else:
            self._warn(f"{self.mismatch(image)}; held until its camera_info comes", key="camera_info held")

    def _drop_held(self) -> None:
        if self._held is not None and self._infos:  # before the first CameraInfo: 'waiting for camera_info' says it
            self._warn(f"frame skipped: {self.mismatch(self._held)}", key="camera_info size mismatch")
        self._held = None
