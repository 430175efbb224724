"""Conversions between ROS messages and the numpy / dataclass types of the graspseg_ros library.

Shared by every node. Image payloads are filled from ``bytes`` (assigning an ndarray or list costs tens of
milliseconds per frame, see shared/notes/ros2-from-wheels.md) and read zero-copy with ``np.frombuffer``.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from graspseg_ros.camera_model import CameraIntrinsics, depth_to_metres
from graspseg_ros.contract import DEPTH_ENCODINGS_ACCEPTED

_ENCODING_DTYPES: dict[str, tuple[np.dtype, int]] = {
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype(np.uint16), 1),
    "16UC1": (np.dtype(np.uint16), 1),
    "32FC1": (np.dtype(np.float32), 1),
}


class ImageConversionError(ValueError):
    """An image message that cannot be turned into an array (bad encoding, size or step)."""


def time_msg(seconds: float) -> Time:
    """A builtin_interfaces/Time from seconds (non-negative)."""
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"stamp must be finite and >= 0 s, got {seconds}")
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def time_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def header(frame_id: str, seconds: float) -> Header:
    return Header(stamp=time_msg(seconds), frame_id=frame_id)


def image_msg(array: np.ndarray, encoding: str, hdr: Header) -> Image:
    """Wrap a C-contiguous (H, W) or (H, W, C) array as a sensor_msgs/Image of ``encoding``."""
    if encoding not in _ENCODING_DTYPES:
        raise ImageConversionError(f"unsupported encoding {encoding!r}")
    dtype, channels = _ENCODING_DTYPES[encoding]
    arr = np.ascontiguousarray(array, dtype=dtype)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != channels) or (arr.ndim == 2 and channels != 1):
        raise ImageConversionError(f"array of shape {array.shape} does not fit encoding {encoding}")
    msg = Image()
    msg.header = hdr
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(arr.shape[1] * channels * dtype.itemsize)
    msg.data = arr.tobytes()
    return msg


def image_array(msg: Image) -> np.ndarray:
    """The pixels of an image message as an array view (H, W) or (H, W, C); raises ImageConversionError."""
    if msg.encoding not in _ENCODING_DTYPES:
        raise ImageConversionError(f"unsupported encoding {msg.encoding!r} (supported: {sorted(_ENCODING_DTYPES)})")
    dtype, channels = _ENCODING_DTYPES[msg.encoding]
    if msg.height == 0 or msg.width == 0:
        raise ImageConversionError("empty image (height or width is 0)")
    row = msg.width * channels * dtype.itemsize
    if msg.step < row:
        raise ImageConversionError(f"step {msg.step} is smaller than a row of {row} bytes")
    if len(msg.data) < msg.step * msg.height:
        raise ImageConversionError(f"data has {len(msg.data)} bytes, expected {msg.step * msg.height}")
    if msg.is_bigendian and dtype.itemsize > 1:
        dtype = dtype.newbyteorder(">")
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    arr = buf[:, :row].view(dtype)
    return arr.reshape(msg.height, msg.width, channels) if channels > 1 else arr.reshape(msg.height, msg.width)


def depth_image_metres(msg: Image) -> np.ndarray:
    """A depth image (32FC1 metres or 16UC1/mono16 millimetres) as float32 metres, NaN where invalid."""
    if msg.encoding not in DEPTH_ENCODINGS_ACCEPTED:
        raise ImageConversionError(f"depth encoding {msg.encoding!r} is not one of {DEPTH_ENCODINGS_ACCEPTED}")
    return depth_to_metres(image_array(msg), msg.encoding)


def camera_info_msg(intr: CameraIntrinsics, hdr: Header) -> CameraInfo:
    """CameraInfo for an undistorted pinhole camera (plumb_bob with zero coefficients)."""
    msg = CameraInfo()
    msg.header = hdr
    msg.width, msg.height = intr.width, intr.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def intrinsics_from_camera_info(msg: CameraInfo) -> CameraIntrinsics:
    """Pinhole intrinsics from CameraInfo.k; raises ValueError when the message carries none."""
    k = list(msg.k)
    if msg.width == 0 or msg.height == 0 or k[0] <= 0.0 or k[4] <= 0.0:
        raise ValueError(f"camera_info has no valid intrinsics (size {msg.width}x{msg.height}, fx={k[0]}, fy={k[4]})")
    return CameraIntrinsics(width=int(msg.width), height=int(msg.height), fx=float(k[0]), fy=float(k[4]),
                            cx=float(k[2]), cy=float(k[5]))


def pose_msg(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> Pose:
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in position)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (float(v) for v in quaternion_xyzw)
    return msg


def pose_stamped_msg(position: Sequence[float], quaternion_xyzw: Sequence[float], hdr: Header) -> PoseStamped:
    return PoseStamped(header=hdr, pose=pose_msg(position, quaternion_xyzw))


def pose_arrays(msg: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Position and xyzw quaternion of a Pose as float arrays."""
    return (np.array([msg.position.x, msg.position.y, msg.position.z]),
            np.array([msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w]))


class InputError(ValueError):
    """A frame a node cannot use (it logs a throttled warning, publishes nothing for it and keeps running)."""


def depth_frame(depth: Image, info: CameraInfo | None, max_pixels: int) -> tuple[np.ndarray, CameraIntrinsics]:
    """Validated depth (float32 m, NaN invalid) and intrinsics of one frame; InputError says what is wrong."""
    if info is None:
        raise InputError("no camera_info received yet")
    if depth.width * depth.height > max_pixels:
        raise InputError(f"image of {depth.width}x{depth.height} exceeds max_image_pixels={max_pixels}")
    try:
        intr = intrinsics_from_camera_info(info)
        metres = depth_image_metres(depth)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if (intr.width, intr.height) != (depth.width, depth.height):
        raise InputError(f"depth is {depth.width}x{depth.height} but camera_info says {intr.width}x{intr.height}")
    valid = np.isfinite(metres) & (metres > 0)
    if not valid.any():
        raise InputError("depth image has no valid pixel (all NaN / zero)")
    return metres, intr


def instance_labels(msg: Image, shape: tuple[int, int]) -> np.ndarray:
    """The instance image ``msg`` (mono16, 0 = no object) as int32 labels of the depth's ``shape`` (H, W); InputError
    says what is wrong."""
    try:
        labels = np.array(image_array(msg)).astype(np.int32)
    except ValueError as exc:
        raise InputError(f"instance image: {exc}") from None
    if labels.shape != tuple(shape):
        raise InputError(f"instances {labels.shape[::-1]} do not match the depth {tuple(shape)[::-1]}")
    return labels



# ----------------------------------------------------------------------------------------------------------- grasps
def grasp_msg(rect: Any, position: Sequence[float], quaternion_xyzw: Sequence[float], width_m: float, quality: float,
              instance_id: int, hdr: Header) -> Any:
    """graspseg_interfaces/Grasp from a rectangle (graspseg_ros.grasping.rectangles.GraspRectangle) and a 3D grasp."""
    from graspseg_interfaces.msg import Grasp

    msg = Grasp(header=hdr, pose=pose_msg(position, quaternion_xyzw), width=float(width_m), quality=float(quality),
                instance_id=int(instance_id))
    msg.center_u, msg.center_v, msg.angle = float(rect.u), float(rect.v), float(rect.angle)
    msg.rect_width, msg.rect_height = float(rect.width), float(rect.height)
    return msg


@dataclass
class GraspCandidate:
    """A Grasp message with its image rectangle, in the shape the matching / selection library functions read."""

    msg: Any
    rectangle: Any
    quality: float
    instance_id: int


def grasp_candidate(msg: Any) -> GraspCandidate:
    from graspseg_ros.grasping.rectangles import GraspRectangle

    rect = GraspRectangle(msg.center_u, msg.center_v, msg.angle, msg.rect_width, msg.rect_height, msg.quality)
    return GraspCandidate(msg, rect, float(msg.quality), int(msg.instance_id))


def grasp_candidates(msgs: Sequence[Any]) -> tuple[list[GraspCandidate], list[str]]:
    """The Grasp messages that can be matched and executed as candidates, and the reason each other one was left out
    for (`graspseg_ros.matching.validity.grasp_problem`)."""
    from graspseg_ros.matching.validity import grasp_problem

    kept, problems = [], []
    for msg in msgs:
        position, quaternion = pose_arrays(msg.pose)
        problem = grasp_problem(position, quaternion, msg.width, msg.quality,
                                (msg.center_u, msg.center_v, msg.angle, msg.rect_width, msg.rect_height))
        if problem is None:
            kept.append(grasp_candidate(msg))
        else:
            problems.append(problem)
    return kept, problems


# Services answer with the stamp of the capture they made as text ("... stamp 12.345678"): fewer digits than the
# header's nanoseconds, so the stamp is found again among the received headers within this tolerance (s).
PRINTED_STAMP_TOLERANCE = 2e-6


def printed_stamp(message: str) -> float:
    """The stamp (s) a service's response message ends with ('... stamp <s>'); ValueError if it does not."""
    return float(message.rsplit(" ", 1)[-1])


def match_stamp(stamps: Iterable[float], printed: float) -> float | None:
    """The first of ``stamps`` (header stamps, s) within PRINTED_STAMP_TOLERANCE of a printed one, or None."""
    return next((s for s in stamps if abs(s - printed) <= PRINTED_STAMP_TOLERANCE), None)


def stamp_of(msg: Any) -> float:
    """The header stamp of ``msg`` (s, rounded to ns): the key of the stamp-keyed stores."""
    return round(time_seconds(msg.header.stamp), 9)


def remember(store: "OrderedDict[float, Any]", msg: Any, keep: int = 4,
             dropped: Callable[[float, float], None] | None = None) -> float:
    """Keep ``msg`` in ``store`` under its header stamp (`stamp_of`), dropping the oldest beyond ``keep``;
    returns the stamp. Nodes pair messages of one capture (depth, instances, grasps) by it. ``dropped(stamp,
    newest)`` is told of each entry pushed out (it never met its partners) and of the newest stamp kept."""
    stamp = stamp_of(msg)
    store[stamp] = msg
    while len(store) > keep:
        old, _ = store.popitem(last=False)
        if dropped is not None:
            dropped(old, max(store))
    return stamp


def unpaired_warning(warn: Callable[..., None], topic: str, partners: str) -> Callable[[float, float], None]:
    """A ``dropped`` callback for `remember` that warns (throttled per topic) of a message of ``topic`` that aged
    out before ``partners`` with its stamp came."""
    def dropped(stamp: float, newest: float) -> None:
        warn(f"{topic}: message of stamp {stamp:.6f} dropped unpaired, {newest - stamp:.3f} s older than the newest; "
             f"no {partners} with its stamp came", key=f"unpaired {topic}")
    return dropped
