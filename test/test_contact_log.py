"""ContactLog: where the first touch since a stamp began, from readings polled at any rate."""
from __future__ import annotations

from graspseg_ros.arm.contact_log import KEEP_RUNS, ContactLog


def test_no_contact_is_none():
    log = ContactLog()
    for t in (0.0, 0.01, 0.02):
        log.add(t, False)
    assert log.first_since(0.0) is None


def test_first_touch_after_the_stamp_is_where_it_began():
    log = ContactLog()
    for t, touching in [(0.00, False), (0.01, True), (0.02, True), (0.03, False), (0.05, True)]:
        log.add(t, touching)
    assert log.first_since(0.0) == 0.01
    assert log.first_since(0.025) == 0.05  # the first run ended before the stamp
    assert log.first_since(0.06) is None  # the last run is one reading, at 0.05


def test_contact_going_on_at_the_stamp_counts_from_the_stamp():
    log = ContactLog()
    for t in (0.0, 0.1, 0.2):
        log.add(t, True)
    assert log.first_since(0.15) == 0.15
    assert log.first_since(0.3) is None  # nothing read at or after 0.3 yet


def test_a_contact_that_ended_between_polls_is_kept():
    log = ContactLog()
    log.add(0.0, False)
    log.add(0.01, True)   # the pick loop never saw this reading: it polled at 0.0 and 0.03
    log.add(0.02, False)
    log.add(0.03, False)
    assert log.first_since(0.0) == 0.01


def test_time_going_backwards_restarts_the_log():
    log = ContactLog()
    log.add(5.0, True)
    log.add(0.5, False)  # the sim was reset
    assert log.first_since(0.0) is None


def test_a_reading_a_little_out_of_order_keeps_the_log_and_its_touch_counts():
    log = ContactLog()
    for t, touching in [(10.0, False), (10.02, True), (10.01, False), (10.03, True)]:  # 10.01 came late
        log.add(t, touching)
    assert log.first_since(10.0) == 10.02
    late = ContactLog()
    for t, touching in [(10.0, False), (10.02, False), (10.01, True), (10.03, False)]:  # the only touch came late
        late.add(t, touching)
    assert late.first_since(10.0) == 10.01 and late.first_since(10.015) is None


def test_only_the_newest_runs_are_kept():
    log = ContactLog()
    for i in range(KEEP_RUNS + 10):
        log.add(2.0 * i, True)
        log.add(2.0 * i + 1.0, False)
    assert log.first_since(0.0) == 20.0  # the ten oldest runs were dropped
