"""graspseg_nodes.runner: a node built by run_node stops cleanly on SIGINT / SIGTERM, in one thread, with rc 0 and its
clean-up run, also when the signal arrives while the node is still being built; declare_settings declares typed
settings as parameters and reads back what --ros-args give."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from graspseg_nodes.runner import InterruptOnStop, StopRequest

NODE = """
import sys, time
from rclpy.node import Node
from graspseg_nodes.runner import run_node

def factory():
    print("building", flush=True)
    time.sleep(float(sys.argv[1]))  # a slow start-up (weights, a fused graph)
    node = Node("runner_probe")
    node.create_timer(0.05, lambda: None)
    print("ready", flush=True)
    return node

code = run_node(factory, "runner_probe", argv=[], threads=int(sys.argv[2]),
                cleanup=lambda node: print("cleaned up", flush=True))
print("exit", code, flush=True)
sys.exit(code)
"""


def start(build_s: float, threads: int, domain_id: int) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")
    return subprocess.Popen([sys.executable, "-c", NODE, str(build_s), str(threads)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def read_until(proc: subprocess.Popen, word: str) -> list[str]:
    """The node's output lines up to the first one containing ``word`` (fails if the output ends first)."""
    lines: list[str] = []
    while not lines or word not in lines[-1]:
        line = proc.stdout.readline()
        assert line, "".join(lines)
        lines.append(line)
    return lines


@pytest.mark.integration
@pytest.mark.parametrize("number, threads", [(signal.SIGINT, 1), (signal.SIGTERM, 1), (signal.SIGINT, 4)])
def test_a_stop_signal_ends_the_node_cleanly(number, threads, domain_id):
    proc = start(0.0, threads, domain_id)
    try:
        lines = read_until(proc, "ready")
        sent = time.monotonic()
        proc.send_signal(number)
        rest, _ = proc.communicate(timeout=20)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(lines) + rest
    assert "cleaned up" in rest and "exit 0" in rest
    assert took < 10.0  # seen within one executor turn (0.1 s) plus the shutdown


@pytest.mark.integration
def test_a_stop_during_start_up_ends_the_node_once_built(domain_id):
    proc = start(1.5, 1, domain_id)
    try:
        lines = read_until(proc, "building")
        proc.send_signal(signal.SIGINT)  # while the factory sleeps: no KeyboardInterrupt, no half-built node
        rest, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(lines) + rest
    assert "ready" in rest and "cleaned up" in rest and "exit 0" in rest


def test_stop_request_is_a_flag_and_restores_the_handlers():
    before = signal.getsignal(signal.SIGTERM)
    with StopRequest() as stop:
        assert not stop.is_set()
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # the Python-level handler runs between bytecodes
        assert stop.is_set()
    assert signal.getsignal(signal.SIGTERM) is before


def test_interrupt_on_stop_raises_keyboard_interrupt_and_restores_the_handlers():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with InterruptOnStop():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
    assert signal.getsignal(signal.SIGTERM) is before


def test_declare_settings_types_defaults_help_and_overrides(domain_id):
    import rclpy
    from rcl_interfaces.msg import ParameterType

    from graspseg_nodes.runner import declare_settings
    from graspseg_ros.settings import SettingInfo

    infos = [SettingInfo("a.width_m", float, None, 0.5, "a width", None),
             SettingInfo("views_m", tuple, float, (), "views", None),
             SettingInfo("tilts_deg", tuple, float, (15.0, 30.0), "tilts", None),
             SettingInfo("mode", str, None, "fast", "how", ("fast", "slow"))]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               args=["x", "--ros-args", "-p", "a.width_m:=2", "-p", "views_m:=[0.1, -0.2]"])
    try:
        node = rclpy.create_node("settings_probe", context=context)
        values = declare_settings(node, infos)
        assert values == {"a.width_m": 2, "views_m": (0.1, -0.2), "tilts_deg": (15.0, 30.0), "mode": "fast"}
        descriptor = node.describe_parameter("mode")
        assert descriptor.type == ParameterType.PARAMETER_STRING and "One of: fast, slow." in descriptor.description
        assert node.describe_parameter("views_m").type == ParameterType.PARAMETER_DOUBLE_ARRAY
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
