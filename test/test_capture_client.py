"""The test-side capture client keeps the capture it waits for, whatever else arrives on its topics."""
from __future__ import annotations

import types

import pytest
import rclpy
import rclpy.executors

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


def test_a_capture_with_a_lost_message_is_triggered_again_and_a_second_loss_names_the_missing_topic(domain_id):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("capture_client_retry_test", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = SimClient(node, executor)
        triggered: list[float] = []

        def trigger(_client, _request, _timeout):  # the sim's answer; the depth of the first capture is lost
            stamp = 10.0 + len(triggered)
            triggered.append(stamp)
            for key in _TOPICS:
                if key != "depth" or len(triggered) > 1:
                    client._callback(key)(types.SimpleNamespace(header=header("camera", stamp)))
            return types.SimpleNamespace(success=True, message=f"captured at stamp {stamp}")

        client.call = trigger
        got = client.capture(timeout=0.3)
        assert triggered == [10.0, 11.0] and got.stamp == 11.0
        assert client.missing(10.0) == ["depth"] and client.missing(11.0) == []

        triggered.clear()
        client._by_stamp.clear()
        with pytest.raises(TimeoutError, match="missing depth"):
            client.capture(timeout=0.3, tries=1)
        assert triggered == [10.0]
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
