"""Worker pools of the data generators that leave no process behind.

`spawn_pool` starts fresh interpreters (spawn: no inherited pybullet / torch / OpenMP state) that ask the kernel to
send them SIGTERM when their parent dies (Linux ``PR_SET_PDEATHSIG``; elsewhere nothing), so a generator that is
killed cannot leave orphaned workers spinning on the CPU. `exit_on_sigterm` (`graspseg_ros.runtime.signals`) turns
SIGTERM into ``SystemExit`` in the parent, so that ``kill`` unwinds it like Ctrl-C does: the pool is terminated and
finished shards stay on disk.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
from multiprocessing.pool import Pool
from typing import Any, Callable

from graspseg_ros.runtime.signals import exit_on_sigterm

__all__ = ["die_with_parent", "exit_on_sigterm", "spawn_pool"]

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Have the kernel send ``sig`` to this process when its parent exits; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _initialise(parent_pid: int, initializer: Callable[..., Any], initargs: tuple) -> None:
    die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before the request above: nobody would send the signal
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it terminates the pool
    initializer(*initargs)


def spawn_pool(processes: int, initializer: Callable[..., Any], initargs: tuple = ()) -> Pool:
    """A spawn-started ``multiprocessing`` pool whose workers run ``initializer(*initargs)`` and die with the
    parent (module docstring). Use it as a context manager."""
    return mp.get_context("spawn").Pool(processes=processes, initializer=_initialise,
                                        initargs=(os.getpid(), initializer, tuple(initargs)))
