"""Which process runs each node of a graph, from the ROS graph alone: a node that was killed and respawned is a new
DDS participant at once, while the dead one stays listed until its lease runs out (`NodeWatch`)."""
from __future__ import annotations

import math
import time
from typing import Iterable, Sequence

from rclpy.node import Node

from graspseg_ros.tasks.declutter.io import node_changes

ROSOUT = "/rosout"  # every rclpy node writes it: its writer tells which process runs the node
WATCH_PERIOD_S = 0.2  # how often the graph is looked at while waiting


def participant(gid: Sequence[int]) -> str:
    """The DDS participant (one per node process) of an endpoint: the GUID prefix, the first 12 bytes of its gid."""
    return bytes(gid[:12]).hex()


def reply_topic(service: str) -> str:
    """The DDS topic that a service's server writes its replies on (rmw_fastrtps' naming)."""
    return f"rr{service}Reply"


class NodeWatch:
    """Which process runs each of ``names``: the participants of the node's /rosout writers. A respawned node is a
    new participant at once, while a killed one stays listed until its lease runs out (about 20 s), so the node's
    name alone says nothing for that long. ``known``: the processes taken as the working ones."""

    def __init__(self, node: Node, names: Iterable[str]) -> None:
        self.node, self.names = node, tuple(n for n in names if n)
        self.known: dict[str, frozenset[str]] = {}
        self._seen: dict[str, frozenset[str]] = {}
        self._seen_at = -math.inf

    def now(self) -> dict[str, frozenset[str]]:
        """The processes running each node (looked up at most every ``WATCH_PERIOD_S``)."""
        if time.monotonic() - self._seen_at >= WATCH_PERIOD_S:
            found: dict[str, set[str]] = {n: set() for n in self.names}
            for info in self.node.get_publishers_info_by_topic(ROSOUT):
                if info.node_name in found:
                    found[info.node_name].add(participant(info.endpoint_gid))
            self._seen, self._seen_at = {n: frozenset(p) for n, p in found.items()}, time.monotonic()
        return self._seen

    def accept(self, names: Iterable[str] | None = None) -> None:
        """The processes running ``names`` (all) now are the known ones."""
        now = self.now()
        for name in self.names if names is None else names:
            if name in now:
                self.known[name] = now[name]

    def changes(self, names: Iterable[str] | None = None) -> dict[str, str]:
        """`io.node_changes` of ``names`` (all watched ones); a node seen for the first time becomes known."""
        now = self.now()
        names = [n for n in (self.names if names is None else names) if n in now]
        for name in names:
            if not self.known.get(name):
                self.known[name] = now[name]
        return node_changes({n: self.known[n] for n in names}, now)

    def serves(self, processes: frozenset[str], services: Sequence[str]) -> bool:
        """Whether one of ``processes`` serves each of ``services``. A service whose reply topic shows no writer at
        all (another middleware's naming) is not held against it."""
        for service in services:
            writers = {participant(i.endpoint_gid)
                       for i in self.node.get_publishers_info_by_topic(reply_topic(service), no_mangle=True)}
            if writers and not writers & processes:
                return False
        return True
