"""The one `main()` every graspseg_ros node shares: init, spin, clean shutdown, exit codes."""
from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node

from graspseg_ros.cpu_threads import limit_blas_threads


def run_node(factory: Callable[[], Node], name: str, argv: list[str] | None = None, threads: int = 1,
             cleanup: Callable[[Node], None] | None = None) -> int:
    """Build the node with ``factory`` and spin it until Ctrl-C / SIGTERM.

    Returns 0 on a clean stop and 2 when the node refuses its configuration (ValueError / FileNotFoundError from
    the factory, printed as one line). ``threads`` > 1 spins a MultiThreadedExecutor (nodes that block in action
    callbacks need one); ``cleanup`` runs before the node is destroyed.
    """
    limit_blas_threads(1)  # numpy's spinning BLAS workers would take a core from torch (graspseg_ros.cpu_threads)
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, FileNotFoundError) as exc:
        print(f"{name}: cannot start: {exc}", file=sys.stderr)
        return 2
    except RCLError:
        # Ctrl-C / SIGTERM during start-up: rclpy's signal handler shut the context down while the node or its
        # executor was being built, so creating the next entity fails. That is a requested stop, not a crash.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            if cleanup is not None:
                try:
                    cleanup(node)
                except Exception as exc:  # a failing clean-up must not hide how the node ended
                    print(f"{name}: clean-up failed: {exc}", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def declare_parameters(node: Node, parameters: dict[str, Any]) -> dict[str, Any]:
    """Declare every (name, default) of ``parameters`` on ``node`` and return the values in effect (defaults
    overridden by params files / --ros-args)."""
    for name, default in parameters.items():
        node.declare_parameter(name, default)
    return {name: node.get_parameter(name).value for name in parameters}


class ThrottledWarnings:
    """At most one warning every ``period`` s per kind of message (its first 48 characters)."""

    def __init__(self, node: Node, period: float = 5.0) -> None:
        self._node, self._period, self._last = node, period, {}

    def __call__(self, message: str) -> None:
        key = message[:48]
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self._period:
            self._last[key] = now
            self._node.get_logger().warn(message)
