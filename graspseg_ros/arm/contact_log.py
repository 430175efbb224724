"""Finger contact as intervals of the gripper readings' stamps.

The pick loop polls the jaws now and then; a contact it saw late (a sim running faster than real time, a slow
executor) is still placed where it began: `ContactLog.first_since` gives the stamp of the first touch.
"""
from __future__ import annotations

import threading
from collections import deque

from graspseg_ros.arm.joint_history import RESTART_JUMP_S

KEEP_RUNS = 64  # contact intervals kept (the oldest drop first)


class ContactLog:
    """Contact intervals [first, last stamp] from successive readings; a stamp more than `RESTART_JUMP_S` older
    than the newest restarts the log (time went backwards: a restarted sim); a slightly older one (callbacks that
    raced) adds its touch, if it saw one, in its place. Thread-safe: one thread adds while another reads."""

    def __init__(self) -> None:
        self._runs: deque[list[float]] = deque(maxlen=KEEP_RUNS)
        self._open = False
        self._newest = float("-inf")
        self._lock = threading.Lock()

    def add(self, stamp: float, contact: bool) -> None:
        with self._lock:
            if stamp < self._newest - RESTART_JUMP_S:
                self._runs.clear()
                self._open = False
            elif stamp < self._newest:  # a reading that raced a newer one: a touch it saw still counts
                if contact and not any(first <= stamp <= last for first, last in self._runs):
                    runs = sorted([*self._runs, [stamp, stamp]], key=lambda run: run[0])
                    self._runs.clear()
                    self._runs.extend(runs[-KEEP_RUNS:])
                return
            self._newest = stamp
            if contact and self._open:
                self._runs[-1][1] = stamp
            elif contact:
                self._runs.append([stamp, stamp])
            self._open = bool(contact)

    def first_since(self, stamp: float) -> float | None:
        """The stamp of the first contact at or after ``stamp`` (a contact going on at ``stamp`` counts from
        ``stamp``), None if there was none."""
        with self._lock:
            for first, last in self._runs:
                if last >= stamp:
                    return max(first, stamp)
        return None
