"""Which objects have come to rest in the bin: the sim takes them out of the world (a bin that is emptied).

A pile of convex hulls in the bin never stays asleep: each drop wakes it and its contacts jitter on, so with 50 objects
in the bin a physics step costs 7x one of the settled table, and a 30 cm bin overflows long before 100 objects are
in it. An object that has not moved for ``still_s`` inside the bin's footprint, out of the hand's reach, is at rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim_bridge.scene import BinConfig

CHECK_EVERY_STEPS = 60  # 0.25 s of sim time at 240 Hz


@dataclass(frozen=True)
class BinRestRule:
    """An object in the bin is at rest when it moved less than ``max_move_m`` and turned less than
    ``max_turn_rad`` between every two checks of the last ``still_s`` seconds and touches no robot link."""

    still_s: float = 1.0
    max_move_m: float = 0.001
    max_turn_rad: float = 0.01
    margin_m: float = 0.02  # around the bin's inner footprint (an object leaning on a wall's top)
    height_m: float = 0.20  # above the bin floor: below the hand's release height


def in_bin_footprint(position: np.ndarray, bin: BinConfig, rule: BinRestRule = BinRestRule()) -> bool:
    cx, cy = bin.center_xy
    hx, hy = bin.inner_size[0] / 2.0 + rule.margin_m, bin.inner_size[1] / 2.0 + rule.margin_m
    x, y, z = (float(v) for v in position)
    return abs(x - cx) <= hx and abs(y - cy) <= hy and bin.floor_z - 0.02 <= z <= bin.floor_z + rule.height_m


def _turn(q0: np.ndarray, q1: np.ndarray) -> float:
    return 2.0 * float(np.arccos(min(1.0, abs(float(np.dot(q0, q1))))))


class BinRestWatch:
    """Tracks the objects inside the bin's footprint between checks (call :meth:`check` every few steps)."""

    def __init__(self, client: int, bin: BinConfig, robot_body: int, rule: BinRestRule = BinRestRule()) -> None:
        self.client, self.bin, self.robot_body, self.rule = client, bin, robot_body, rule
        self._last: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}  # body -> (position, quaternion, still since)

    def check(self, bodies: list[int], now: float) -> list[int]:
        """The bodies that have rested in the bin for ``still_s`` by ``now`` (sim s); they are then forgotten."""
        c, resting = self.client, []
        for body in bodies:
            pos, quat = (np.asarray(v, float) for v in p.getBasePositionAndOrientation(body, physicsClientId=c))
            if not in_bin_footprint(pos, self.bin, self.rule):
                self._last.pop(body, None)
                continue
            last = self._last.get(body)
            still = (last is not None and float(np.linalg.norm(pos - last[0])) <= self.rule.max_move_m
                     and _turn(quat, last[1]) <= self.rule.max_turn_rad)
            since = last[2] if still else now
            self._last[body] = (pos, quat, since)
            if now - since >= self.rule.still_s - 1e-9 and not self._touches_robot(body):
                resting.append(body)
                del self._last[body]
        return resting

    def _touches_robot(self, body: int) -> bool:
        return bool(p.getContactPoints(bodyA=body, bodyB=self.robot_body, physicsClientId=self.client))
