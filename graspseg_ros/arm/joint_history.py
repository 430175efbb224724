"""A short history of the arm's joint positions by stamp: where the arm was when an image was taken.

Stamps are the joint states' own (simulation time in the sim, robot time on a robot). A grasp in the camera frame is
resolved with the joint positions at its stamp, linear between the two nearest samples. Thread-safe: one thread
adds samples while another reads.
"""
from __future__ import annotations

import bisect
import threading
from collections import deque

import numpy as np

from graspseg_ros.arm.failures import REASON_INVALID_GOAL, StageFailure

FUTURE_TOLERANCE_S = 0.5  # a stamp up to this far past the newest sample is read as the newest
RESTART_JUMP_S = 1.0  # a sample this much older than the newest means time went back (a restarted sim)
MIN_KEEP_S = 5.0  # samples are kept for at least this long (plus a second), whatever the stamp tolerance


class JointHistory:
    """Joint positions by stamp; samples older than the newest by more than ``stamp_tolerance_s`` (at least
    `MIN_KEEP_S`) plus a second are dropped. A stamp more than `RESTART_JUMP_S` older than the newest sample restarts
    the history (time went backwards: a restarted sim); a slightly older one (two callbacks of a multi-threaded
    executor that raced) is put in its place."""

    def __init__(self, stamp_tolerance_s: float) -> None:
        self.stamp_tolerance_s = float(stamp_tolerance_s)
        self._samples: deque[tuple[float, np.ndarray]] = deque()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._samples)

    def add(self, stamp: float, q: np.ndarray) -> None:
        with self._lock:
            if self._samples and stamp < self._samples[-1][0]:
                if stamp < self._samples[-1][0] - RESTART_JUMP_S:
                    self._samples.clear()
                else:
                    self._samples.insert(bisect.bisect_right([s for s, _ in self._samples], stamp), (stamp, q))
                    return
            self._samples.append((stamp, q))
            keep_from = stamp - max(self.stamp_tolerance_s, MIN_KEEP_S) - 1.0
            while self._samples and self._samples[0][0] < keep_from:
                self._samples.popleft()

    def latest(self) -> tuple[float, np.ndarray] | None:
        """The newest (stamp, q), or None before the first sample."""
        with self._lock:
            return self._samples[-1] if self._samples else None

    def q_at(self, stamp: float) -> np.ndarray:
        """Joint positions at ``stamp`` (linear between the nearest samples). StageFailure(invalid_goal) before the
        first sample, for a stamp more than `FUTURE_TOLERANCE_S` past the newest, and for a stale one (before the
        oldest sample, or older than the newest by more than the stamp tolerance)."""
        with self._lock:
            if not self._samples:
                raise StageFailure(REASON_INVALID_GOAL, "no joint states received yet")
            stamps = np.array([s for s, _ in self._samples])
            qs = np.array([q for _, q in self._samples])
        latest = stamps[-1]
        if stamp > latest + FUTURE_TOLERANCE_S:
            raise StageFailure(REASON_INVALID_GOAL, f"grasp stamp {stamp:.3f} is in the future (now {latest:.3f})")
        if stamp < stamps[0] or latest - stamp > self.stamp_tolerance_s:
            raise StageFailure(REASON_INVALID_GOAL, f"grasp stamp {stamp:.3f} is stale (joint history "
                               f"{stamps[0]:.3f}..{latest:.3f}, tolerance {self.stamp_tolerance_s:g} s)")
        if len(stamps) == 1:
            return qs[0].copy()
        i = int(np.clip(np.searchsorted(stamps, stamp), 1, len(stamps) - 1))
        span = stamps[i] - stamps[i - 1]
        w = 0.0 if span <= 0 else float(np.clip((stamp - stamps[i - 1]) / span, 0.0, 1.0))
        return (1 - w) * qs[i - 1] + w * qs[i]
