"""Pacing of the simulation against the wall clock, and when the sim node publishes what.

`Pacing.tick` advances physics to the wall clock times ``real_time_factor`` (0: 12 steps a tick, as fast as the
CPU allows) and says which periodic outputs are due in sim time. Rendering costs wall time, so after a capture the
pacing re-anchors instead of bursting physics to catch up; so it does when physics falls behind.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from sim_bridge.simulation import PHYSICS_RATE_HZ, Simulation

MAX_CATCH_UP_S = 0.25  # wall-clock lag after which the pacing re-anchors instead of bursting physics
STEPS_PER_FREE_TICK = 12  # physics steps of one tick when not paced (real_time_factor 0)


def period_s(rate_hz: float) -> float:
    """Seconds between two events at ``rate_hz`` (0 or less: never)."""
    return 1.0 / rate_hz if rate_hz > 0 else math.inf


@dataclass(frozen=True)
class Due:
    """What one tick found due: joint and gripper state, ground-truth objects, a capture; ``lagging``: physics
    could not keep up and the backlog was dropped."""

    state: bool
    ground_truth: bool
    capture: bool
    lagging: bool


class Pacing:
    """Steps ``sim`` against ``clock`` (seconds) and schedules the periodic outputs in sim time."""

    def __init__(self, sim: Simulation, real_time_factor: float, capture_rate_hz: float, state_rate_hz: float,
                 ground_truth_rate_hz: float, clock: Callable[[], float] = time.monotonic) -> None:
        if real_time_factor < 0:
            raise ValueError(f"real_time_factor must be >= 0 (0 = as fast as possible), got {real_time_factor}")
        self.sim = sim
        self.real_time_factor = float(real_time_factor)
        self.capture_period = period_s(capture_rate_hz)
        self.state_period = 1.0 / max(float(state_rate_hz), 1e-3)
        self.ground_truth_period = period_s(ground_truth_rate_hz)
        self.clock = clock
        self._next_state = self._next_capture = self._next_ground_truth = sim.time
        self._last_capture_stamp = -1.0
        self.reanchor()

    @property
    def timer_period_s(self) -> float:
        """How often to tick: often when paced, back to back when not."""
        return 0.005 if self.real_time_factor > 0 else 0.0

    def reanchor(self) -> None:
        """Count wall time from now (after work that took wall time the physics must not burst to catch up)."""
        self._anchor_wall = self.clock()
        self._anchor_sim = self.sim.time

    def capture_next_tick(self) -> None:
        """After a scene reset: the next tick captures, and wall time counts from now."""
        self.reanchor()
        self._next_capture = self.sim.time

    def tick(self) -> Due:
        """Advance physics and return what is due; a due capture is scheduled on (the caller publishes it)."""
        sim, lagging = self.sim, False
        if self.real_time_factor > 0:
            target = self._anchor_sim + (self.clock() - self._anchor_wall) * self.real_time_factor
            if target - sim.time > MAX_CATCH_UP_S * self.real_time_factor:
                lagging = True
                self.reanchor()
                target = sim.time + 1.0 / PHYSICS_RATE_HZ
            sim.advance_to(target)
        else:
            sim.step(STEPS_PER_FREE_TICK)
        state = sim.time >= self._next_state
        if state:
            self._next_state = sim.time + self.state_period
        ground_truth = sim.time >= self._next_ground_truth
        if ground_truth:
            self._next_ground_truth = sim.time + self.ground_truth_period
        capture = sim.time >= self._next_capture
        if capture:
            self._next_capture = sim.time + self.capture_period
        return Due(state, ground_truth, capture, lagging)

    def capture_stamp(self) -> float:
        """The stamp of a capture taken now: the sim time, stepped once when a capture already has it, so that
        every capture gets its own stamp, even two requested back to back."""
        if self.sim.time <= self._last_capture_stamp:
            self.sim.step(1)
        self._last_capture_stamp = self.sim.time
        return self._last_capture_stamp
