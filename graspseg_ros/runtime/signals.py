"""SIGTERM handled like Ctrl-C by the long-running commands (data generators, trainers), so ``kill`` unwinds them:
``with`` blocks and ``finally`` clauses run (worker pools are terminated, a trainer writes its resumable checkpoint).

Note for scripts: a command started in the background by a non-interactive shell (``cmd &``) ignores SIGINT, so
stop it with SIGTERM (``kill PID``), not ``kill -INT``.
"""
from __future__ import annotations

import signal
import threading
from typing import Any


def exit_on_sigterm() -> bool:
    """SIGTERM raises ``SystemExit(143)`` from then on. Only the main thread can set a handler: elsewhere nothing
    is changed and False is returned."""
    if threading.current_thread() is not threading.main_thread():
        return False

    def handler(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    return True
