"""The one `main()` every graspseg_ros node shares: init, spin, clean shutdown, exit codes."""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from typing import Any, Callable, Self, Sequence, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from graspseg_ros.runtime.cpu_threads import limit_blas_threads
from graspseg_ros.settings import SettingInfo


T = TypeVar("T")
SPIN_PERIOD_S = 0.1  # s: the longest an executor turn waits, so a stop request is seen within this time
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """SIGINT / SIGTERM turned into a flag that the main thread polls between executor turns.

    rclpy's own signal handling shuts the context down from its signal-handler thread while the main thread is
    still waking up from ``spin``; the main thread then destroys the executor's guard conditions concurrently, and
    about one start-and-Ctrl-C in 25 ended in a segmentation fault (faulthandler: in
    ``SignalHandlerGuardCondition.destroy``). The nodes therefore init rclpy without its signal handlers and stop in
    one thread, in order: context, executor, clean-up, node. Used as a context manager; restores the previous
    handlers on exit."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Self:
        for number in STOP_SIGNALS:
            self._previous[number] = signal.signal(number, self._request)
        return self

    def __exit__(self, *exc: object) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)

    def _request(self, signum: int, frame: object) -> None:
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()


class InterruptOnStop(StopRequest):
    """SIGINT / SIGTERM raise KeyboardInterrupt in the main thread, for a node with its own main loop that spins with
    short timeouts (declutter); for the same reason as `StopRequest`, rclpy's signal handlers stay off. Restores the
    previous handlers on exit."""

    def _request(self, signum: int, frame: object) -> None:
        super()._request(signum, frame)
        raise KeyboardInterrupt(signal.Signals(signum).name)


def run_node(factory: Callable[[], Node], name: str, argv: list[str] | None = None, threads: int = 1,
             cleanup: Callable[[Node], None] | None = None) -> int:
    """Build the node with ``factory`` and spin it until Ctrl-C / SIGTERM (`StopRequest`).

    Returns 0 on a clean stop and 2 when the node refuses its configuration (ValueError / FileNotFoundError from
    the factory, printed as one line). ``threads`` > 1 spins a MultiThreadedExecutor (nodes that block in action
    callbacks need one); ``cleanup`` runs after the context and the executor have stopped, before the node is
    destroyed. A stop requested while the factory runs ends the node as soon as it is built.
    """
    # numpy's spinning BLAS workers would take a core from torch (graspseg_ros.runtime.cpu_threads)
    limit_blas_threads(1)
    with StopRequest() as stop:
        rclpy.init(args=argv if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
        node: Node | None = None
        executor: Executor | None = None
        try:
            node = factory()
            executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
            executor.add_node(node)
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except (ValueError, FileNotFoundError) as exc:
            print(f"{name}: cannot start: {exc}", file=sys.stderr)
            return 2
        finally:
            rclpy.try_shutdown()  # blocked callbacks that poll rclpy.ok() return
            if executor is not None:
                executor.shutdown(timeout_sec=3.0)  # waits for callbacks still running in worker threads (the launcher
                # sends SIGTERM 5 s after SIGINT)
            if node is not None:
                if cleanup is not None:
                    try:
                        cleanup(node)
                    except Exception as exc:  # a failing clean-up must not hide how the node ended
                        print(f"{name}: clean-up failed: {exc}", file=sys.stderr)
                node.destroy_node()
    return 0


_ARRAY_TYPES = {bool: ParameterType.PARAMETER_BOOL_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}
_SCALAR_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                 float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def declare_settings(node: Node, infos: Sequence[SettingInfo]) -> dict[str, Any]:
    """Declare each setting of ``infos`` (`graspseg_ros.node_settings.NodeSettings.infos`) as a parameter with its
    default, type and help line, and return the values in effect (defaults overridden by params files and
    --ros-args), lists as tuples. A double parameter also takes an integer value (``1`` for ``1.0``)."""
    values: dict[str, Any] = {}
    for info in infos:
        kind = _ARRAY_TYPES[info.item] if info.item is not None else _SCALAR_TYPES[info.kind]
        choices = f" One of: {', '.join(map(str, info.choices))}." if info.choices else ""
        descriptor = ParameterDescriptor(name=info.name, type=kind, description=info.help + choices,
                                         dynamic_typing=info.kind is float)
        default = list(info.default) if info.item is not None else info.default
        if info.item is not None and not default:  # an empty list has no type of its own: declare the type
            node.declare_parameter(info.name, Parameter.Type(kind), descriptor)
        else:
            node.declare_parameter(info.name, default, descriptor)
        value = node.get_parameter_or(info.name, Parameter(info.name, value=[])).value
        values[info.name] = tuple(value) if info.item is not None else value
    return values


class ThrottledWarnings:
    """At most one warning every ``period`` s per kind of message (its first 48 characters, or the ``key`` given
    for messages that begin with a number or a stamp)."""

    def __init__(self, node: Node, period: float = 5.0) -> None:
        self._node, self._period, self._last = node, period, {}

    def __call__(self, message: str, key: str | None = None) -> None:
        key = message[:48] if key is None else key
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self._period:
            self._last[key] = now
            self._node.get_logger().warn(message)


def frame_or_none(node: Node, warn: ThrottledWarnings, work: Callable[[], T]) -> T | None:
    """``work()``, or None after a throttled warning when the input is bad (`conversions.InputError`) or an error
    line when anything else fails: a frame never takes the node down."""
    from graspseg_nodes.conversions import InputError

    try:
        return work()
    except InputError as exc:
        warn(f"frame skipped: {exc}")
    except Exception as exc:  # a bug in one frame: report it and go on with the next
        node.get_logger().error(f"frame failed: {type(exc).__name__}: {exc}")
    return None
