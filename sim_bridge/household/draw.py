"""Random numbers of one household object, drawn in order from the SHA-256 stream of its key (stable everywhere)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, TypeVar

from sim_bridge.household.mesh import Mesh
from sim_bridge.object_keys import unit_floats

T = TypeVar("T")


class Draw:
    """Uniform numbers in [0, 1) from ``unit_floats(stream)``, handed out one after the other."""

    def __init__(self, stream: str) -> None:
        self._stream = stream
        self._values: list[float] = []
        self._used = 0

    def unit(self) -> float:
        if self._used >= len(self._values):
            self._values = unit_floats(self._stream, len(self._values) + 32)
        value = self._values[self._used]
        self._used += 1
        return value

    def uniform(self, low: float, high: float) -> float:
        return low + self.unit() * (high - low)

    def integer(self, low: int, high: int) -> int:
        """An integer in low..high, both included."""
        return min(low + int(self.unit() * (high - low + 1)), high)

    def choice(self, options: Sequence[T]) -> T:
        return options[self.integer(0, len(options) - 1)]

    def chance(self, probability: float) -> bool:
        return self.unit() < probability


@dataclass(frozen=True)
class Shape:
    """What a category builder makes: the mesh (metres, z up, in its resting pose), the variant's name and the
    widths (m) of the parts a parallel gripper can close on, by part name."""

    mesh: Mesh
    variant: str
    grasp_widths: tuple[tuple[str, float], ...]

