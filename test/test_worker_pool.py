"""The generators' worker pools leave no process behind when the generator is killed."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from graspseg_ros.runtime.signals import exit_on_sigterm
from sim_bridge.datasets.worker_pool import die_with_parent

ROOT = Path(__file__).resolve().parents[1]

PARENT = textwrap.dedent("""
    import sys, time
    from sim_bridge.datasets.worker_pool import exit_on_sigterm, spawn_pool
    exit_on_sigterm()
    with spawn_pool(2, time.sleep, (0.0,)) as pool:
        pool.map(time.sleep, [0.0, 0.0])
        time.sleep(3.0)  # both workers have started and run their initialiser by now
        print(" ".join(str(p.pid) for p in pool._pool), flush=True)
        pool.map(time.sleep, [60.0, 60.0])
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has exited; whoever adopted it has not reaped it yet


def _start_parent() -> tuple[subprocess.Popen, list[int]]:
    proc = subprocess.Popen([sys.executable, "-c", PARENT], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    line = proc.stdout.readline()
    workers = [int(pid) for pid in line.split()]
    assert len(workers) == 2 and all(_alive(pid) for pid in workers), line
    return proc, workers


def _wait_gone(pids: list[int], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(_alive(pid) for pid in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
def test_workers_die_with_a_killed_parent():
    proc, workers = _start_parent()
    try:
        proc.kill()  # SIGKILL: no clean-up in the parent at all
        proc.wait(10)
        assert _wait_gone(workers), "pool workers outlived their parent"
    finally:
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_sigterm_unwinds_the_parent_and_terminates_the_pool():
    proc, workers = _start_parent()
    try:
        # let the parent reach its wait for the results (where a generator spends its time): a signal that lands
        # inside multiprocessing's own bookkeeping of map() can leave Pool.terminate() waiting
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 128 + signal.SIGTERM
        assert _wait_gone(workers)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_helpers_report_where_they_cannot_act():
    assert die_with_parent() is sys.platform.startswith("linux")
    result = []
    thread = threading.Thread(target=lambda: result.append(exit_on_sigterm()))
    thread.start()
    thread.join()
    assert result == [False]
