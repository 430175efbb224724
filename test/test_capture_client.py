"""The test-side capture client keeps the capture it waits for, whatever else arrives on its topics."""
from __future__ import annotations

import types

import rclpy

from graspseg_nodes.capture_client import _TOPICS, SimClient
from graspseg_nodes.conversions import header


def _deliver(client: SimClient, stamp: float) -> None:
    for key in _TOPICS:
        client._callback(key)(types.SimpleNamespace(header=header("camera", stamp)))


def test_a_flood_of_other_stamps_neither_replaces_nor_evicts_the_wanted_capture(domain_id: int) -> None:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("capture_client_test", context=context)
    try:
        client = SimClient(node, keep=8)
        client._wanted = 24.000001  # printed with 6 decimals; the header carries nanoseconds
        _deliver(client, 24.0000012)
        for i in range(40):  # another graph's captures, all newer
            _deliver(client, 749.6 + 0.25 * i)
        mine = client.of_stamp(24.000001)
        assert mine is not None and abs(mine.stamp - 24.0000012) < 1e-9
        assert len(client._by_stamp) <= 9  # the store stays bounded: the others make room for each other
        assert client.of_stamp(30.0) is None
        assert client.complete(after=700.0).stamp > 749.0  # the plain "newest after" view sees the others
        client._wanted = None
        _deliver(client, 760.0)
        assert client.of_stamp(24.000001) is None  # no longer wanted: evicted like any old capture
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
