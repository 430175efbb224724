"""graspseg_ros.arm.joint_history: joint positions at a stamp, stale and future stamps, pruning, restarts."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.arm.failures import REASON_INVALID_GOAL, StageFailure
from graspseg_ros.arm.joint_history import JointHistory


def history(samples, tolerance=30.0) -> JointHistory:
    h = JointHistory(tolerance)
    for stamp, q in samples:
        h.add(stamp, np.asarray(q, float))
    return h


def test_positions_between_samples_are_linear():
    h = history([(1.0, [0.0, 1.0]), (2.0, [1.0, 3.0]), (4.0, [3.0, 3.0])])
    np.testing.assert_allclose(h.q_at(1.5), [0.5, 2.0])
    np.testing.assert_allclose(h.q_at(3.0), [2.0, 3.0])
    np.testing.assert_array_equal(h.q_at(2.0), [1.0, 3.0])
    np.testing.assert_array_equal(h.q_at(1.0), [0.0, 1.0])


def test_a_stamp_a_little_past_the_newest_sample_is_the_newest():
    h = history([(1.0, [0.0]), (2.0, [1.0])])
    np.testing.assert_array_equal(h.q_at(2.4), [1.0])
    with pytest.raises(StageFailure, match="in the future") as info:
        h.q_at(2.6)
    assert info.value.reason == REASON_INVALID_GOAL


def test_stale_stamps_are_refused():
    h = history([(10.0, [0.0]), (50.0, [1.0])], tolerance=30.0)
    with pytest.raises(StageFailure, match="stale"):
        h.q_at(15.0)  # inside the history, but older than the tolerance
    with pytest.raises(StageFailure, match="stale"):
        history([(10.0, [0.0]), (11.0, [1.0])]).q_at(9.0)  # before the first sample


def test_no_samples_no_positions():
    h = JointHistory(30.0)
    assert h.latest() is None
    with pytest.raises(StageFailure, match="no joint states") as info:
        h.q_at(0.0)
    assert info.value.reason == REASON_INVALID_GOAL


def test_one_sample_answers_for_its_stamp():
    np.testing.assert_array_equal(history([(3.0, [0.2, 0.4])]).q_at(3.0), [0.2, 0.4])


def test_old_samples_are_dropped():
    h = history([(t, [t]) for t in np.arange(0.0, 20.0, 0.5)], tolerance=2.0)
    stamp, q = h.latest()
    assert stamp == 19.5 and q[0] == 19.5
    assert len(h) == 13  # 5 s kept at least (MIN_KEEP_S) plus a second: 13.5 .. 19.5
    with pytest.raises(StageFailure, match="stale"):
        h.q_at(16.0)  # kept, but older than the 2 s tolerance


def test_time_going_backwards_restarts_the_history():
    h = history([(100.0, [1.0]), (101.0, [2.0]), (0.5, [7.0])])
    assert len(h) == 1 and h.latest()[0] == 0.5
    np.testing.assert_array_equal(h.q_at(0.5), [7.0])


def test_a_sample_a_little_out_of_order_takes_its_place_and_keeps_the_history():
    # two joint-state callbacks of a multi-threaded executor may finish in the other order: 399.85 came after 400.0
    h = history([(399.80, [0.0]), (399.90, [1.0]), (400.0, [2.0]), (399.95, [1.5]), (400.05, [2.5])])
    assert len(h) == 5 and h.latest()[0] == 400.05
    np.testing.assert_allclose(h.q_at(399.85), [0.5])
    np.testing.assert_allclose(h.q_at(399.925), [1.25])
