"""Message <-> array conversions shared by the nodes, and the checks every depth consumer applies."""
from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo

from graspseg_nodes.conversions import (ImageConversionError, InputError, camera_info_msg, depth_frame, header,
                                        image_array, image_msg, intrinsics_from_camera_info, time_msg, time_seconds)
from graspseg_ros.camera_model import CameraIntrinsics

INTR = CameraIntrinsics.realsense_d435(64, 48)


def info() -> CameraInfo:
    return camera_info_msg(INTR, header("cam", 1.0))


@pytest.mark.parametrize("encoding, array", [
    ("rgb8", np.arange(48 * 64 * 3, dtype=np.uint8).reshape(48, 64, 3)),
    ("32FC1", np.linspace(0.2, 2.0, 48 * 64, dtype=np.float32).reshape(48, 64)),
    ("16UC1", np.arange(48 * 64, dtype=np.uint16).reshape(48, 64)),
])
def test_image_round_trip(encoding, array):
    msg = image_msg(array, encoding, header("cam", 2.5))
    assert msg.step == array.strides[0] and msg.header.frame_id == "cam"
    np.testing.assert_array_equal(image_array(msg), array)


def test_padded_rows_and_bad_messages():
    msg = image_msg(np.ones((4, 5), np.float32), "32FC1", header("cam", 0.0))
    msg.step, msg.data = 24, b"".join(bytes(msg.data[i * 20:(i + 1) * 20]) + b"\0\0\0\0" for i in range(4))
    np.testing.assert_array_equal(image_array(msg), np.ones((4, 5), np.float32))
    msg.data = msg.data[:-10]
    with pytest.raises(ImageConversionError, match="bytes"):
        image_array(msg)
    msg.encoding = "yuv422"
    with pytest.raises(ImageConversionError, match="unsupported"):
        image_array(msg)


def test_stamps_and_intrinsics_round_trip():
    assert time_seconds(time_msg(12.345678901)) == pytest.approx(12.345678901, abs=1e-9)
    with pytest.raises(ValueError):
        time_msg(-1.0)
    assert intrinsics_from_camera_info(info()) == INTR
    with pytest.raises(ValueError, match="no valid intrinsics"):
        intrinsics_from_camera_info(CameraInfo())


def test_depth_frame_accepts_metres_and_millimetres():
    metres = np.full((48, 64), 0.5, np.float32)
    metres[0, 0] = np.nan
    m, intr = depth_frame(image_msg(metres, "32FC1", header("cam", 1.0)), info(), 10**6)
    mm = metres.copy()
    mm = np.nan_to_num(mm * 1000).astype(np.uint16)
    m2, _ = depth_frame(image_msg(mm, "16UC1", header("cam", 1.0)), info(), 10**6)
    np.testing.assert_allclose(m, m2, equal_nan=True)
    assert np.isnan(m2[0, 0]) and intr == INTR


@pytest.mark.parametrize("case, words", [("no_info", "camera_info"), ("size", "camera_info says"),
                                         ("nan", "no valid pixel"), ("zero", "no valid pixel"),
                                         ("huge", "max_image_pixels"), ("encoding", "encoding")])
def test_depth_frame_refuses_unusable_frames(case, words):
    depth = np.full((48, 64), 0.5, np.float32)
    msg, cam, limit = image_msg(depth, "32FC1", header("cam", 1.0)), info(), 10**6
    if case == "no_info":
        cam = None
    elif case == "size":
        msg = image_msg(np.full((24, 32), 0.5, np.float32), "32FC1", header("cam", 1.0))
    elif case == "nan":
        msg = image_msg(np.full((48, 64), np.nan, np.float32), "32FC1", header("cam", 1.0))
    elif case == "zero":
        msg = image_msg(np.zeros((48, 64), np.uint16), "16UC1", header("cam", 1.0))
    elif case == "huge":
        limit = 100
    else:
        msg = image_msg(np.zeros((48, 64, 3), np.uint8), "rgb8", header("cam", 1.0))
    with pytest.raises(InputError, match=words):
        depth_frame(msg, cam, limit)


def test_printed_stamps_are_found_again_among_the_headers():
    from graspseg_nodes.conversions import match_stamp, printed_stamp

    printed = printed_stamp("capture published with stamp 58.866667")
    headers = [58.8625, round(58 + 0.8666666666, 9), 58.870833333]  # 1/240 s physics steps, ns headers
    assert match_stamp(headers, printed) == headers[1]
    assert match_stamp(headers, 58.9) is None
    with pytest.raises(ValueError):
        printed_stamp("capture failed")
