"""Shared fixtures: every ROS test runs in a private domain with discovery kept on loopback."""
from __future__ import annotations

import itertools
import os
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator

import pytest

# Never domain 0 (other software on these machines uses it); spread by pid so parallel runs do not meet.
_DOMAINS = itertools.count(120 + (os.getpid() % 20) * 5)


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # the test's own client nodes use the same Fast DDS transport profile as the launched nodes
    from graspseg_ros.paths import config_dir

    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(config_dir() / "fastdds_shm.xml"))


def next_domain_id() -> int:
    domain = next(_DOMAINS)
    assert 1 <= domain <= 232, domain
    return domain


@pytest.fixture
def domain_id() -> int:
    """A fresh ROS domain id for one test."""
    return next_domain_id()


@pytest.fixture(scope="module")
def module_domain_id() -> int:
    """A fresh ROS domain id shared by the tests of one module."""
    return next_domain_id()


@dataclass
class RosSession:
    """A launched graph and a client node (with its own context and executor) in the graph's domain."""

    graph: Any
    node: Any
    executor: Any


@contextmanager
def _launched(graph_name: str, domain_id: int, overrides: dict | None = None, log_dir: Any = None,
              node_name: str = "test_client") -> Iterator[RosSession]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from graspseg_ros.launcher import GraphProcess

    graph = GraphProcess().start(graph_name, domain_id=domain_id, overrides=overrides, log_dir=log_dir)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node(node_name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield RosSession(graph, node, executor)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        graph.stop()


@pytest.fixture(scope="session")
def launch_graph():
    """``with launch_graph(name, domain_id, overrides, log_dir) as session:`` starts a graph file of config/ through
    the launcher and gives a client node in the same private domain; everything is stopped on exit."""
    return _launched
