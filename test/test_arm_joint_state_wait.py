"""The arm node's joint state: a node that has had none yet waits for its first, a stale one fails after its timeout."""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from sensor_msgs.msg import JointState

from graspseg_nodes.arm_io import RosArmIO
from graspseg_nodes.conversions import header
from graspseg_ros.arm.failures import REASON_TIMEOUT, StageFailure

JOINTS = ["j1", "j2"]


@pytest.fixture
def io(domain_id: int):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("arm_io_test", context=context)
    try:
        yield RosArmIO(node, JOINTS, stamp_tolerance_s=30.0, state_timeout_s=0.4, group=ReentrantCallbackGroup(),
                       first_state_timeout_s=2.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _state(stamp: float, q: float) -> JointState:
    return JointState(header=header("base", stamp), name=["gripper", *JOINTS], position=[0.0, q, -q])


def _deliver_later(io: RosArmIO, delay_s: float, stamp: float, q: float) -> threading.Thread:
    thread = threading.Thread(target=lambda: (time.sleep(delay_s), io._on_joints(_state(stamp, q))))
    thread.start()
    return thread


def test_a_fresh_node_waits_for_its_first_joint_state(io: RosArmIO) -> None:
    thread = _deliver_later(io, 1.0, 5.0, 0.3)  # longer than state_timeout_s, within first_state_timeout_s
    started = time.monotonic()
    stamp, q = io.joint_state()
    thread.join()
    assert time.monotonic() - started >= 0.9
    assert stamp == pytest.approx(5.0) and q.tolist() == pytest.approx([0.3, -0.3])


def test_no_first_joint_state_fails_with_timeout_after_the_first_state_wait(io: RosArmIO) -> None:
    started = time.monotonic()
    with pytest.raises(StageFailure) as failure:
        io.joint_state()
    assert failure.value.reason == REASON_TIMEOUT and "no /joint_states within 2 s" in str(failure.value)
    assert 1.9 <= time.monotonic() - started < 3.0


def test_a_stale_joint_state_waits_state_timeout_for_a_fresh_one_then_fails(io: RosArmIO) -> None:
    io._on_joints(_state(1.0, 0.1))
    assert io.joint_state()[0] == pytest.approx(1.0)  # fresh: no wait
    time.sleep(0.5)
    thread = _deliver_later(io, 0.2, 1.5, 0.2)
    assert io.joint_state()[0] == pytest.approx(1.5)  # stale, and a fresh one came within state_timeout_s
    thread.join()
    time.sleep(0.5)
    started = time.monotonic()
    with pytest.raises(StageFailure, match="no recent /joint_states"):
        io.joint_state()
    assert 0.35 <= time.monotonic() - started < 1.5  # the short wait, not the first-state one
