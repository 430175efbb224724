"""Node output of a running graph: whole `[node] line` lines, optional colour, per-node log files, a line history.

Lines come from one reader thread per node; `OutputSink` never interleaves two lines mid-line.
"""
from __future__ import annotations

import collections
import os
import re
import threading
import time
from pathlib import Path
from typing import TextIO

_COLOURS = ("32", "36", "33", "35", "34", "92", "96", "93", "95", "94")


class OutputSink:
    """Writes whole prefixed lines from many threads and keeps the last `history` of them."""

    def __init__(self, stream: TextIO | None, messages: TextIO | None, colour: bool | None, history: int) -> None:
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stream = stream
        self._messages = messages
        self._colour = _use_colour(stream) if colour is None else colour
        self._colours: dict[str, str] = {}
        self._logs: dict[str, TextIO] = {}
        self.history: collections.deque[tuple[str, str]] = collections.deque(maxlen=history)
        self.total_lines = 0

    def set_names(self, names: list[str]) -> None:
        self._colours = {name: _COLOURS[i % len(_COLOURS)] for i, name in enumerate(names)}

    def open_logs(self, log_dir: Path, names: list[str]) -> None:
        log_dir.mkdir(parents=True, exist_ok=True)
        for name in names:
            self._logs[name] = open(log_dir / f"{name}.log", "w", encoding="utf-8")

    def close_logs(self) -> None:
        with self._lock:
            for handle in self._logs.values():
                handle.close()
            self._logs.clear()

    def _prefix(self, name: str) -> str:
        if self._colour:
            return f"\x1b[{self._colours.get(name, '37')}m[{name}]\x1b[0m "
        return f"[{name}] "

    def line(self, name: str, text: str) -> None:
        """Record and print one output line of node `name` (text without its newline)."""
        with self._changed:
            self.history.append((name, text))
            self.total_lines += 1
            self._stream = _safe_write(self._stream, f"{self._prefix(name)}{text}\n")
            log = self._logs.get(name)
            if log is not None and not log.closed:
                log.write(text + "\n")
                log.flush()
            self._changed.notify_all()

    def message(self, text: str) -> None:
        """Print a launcher message `[launcher] text` on the message stream."""
        with self._lock:
            prefix = "\x1b[1m[launcher]\x1b[0m " if self._colour and _use_colour(self._messages) else "[launcher] "
            self._messages = _safe_write(self._messages, f"{prefix}{text}\n")

    def lines(self, node: str | None = None) -> list[str]:
        """The kept lines (without prefix), of one node or of all nodes."""
        with self._lock:
            return [text for name, text in self.history if node is None or name == node]

    def wait_for(self, pattern: re.Pattern[str], node: str | None, timeout: float, ended: threading.Event) -> str:
        """First kept line (of `node`, or any) matching `pattern`, waiting up to `timeout` s;
        gives up early once `ended` is set (all output has then been read)."""
        deadline = time.monotonic() + timeout
        seen = 0  # value of total_lines up to which lines have been checked
        with self._changed:
            while True:
                fresh = min(self.total_lines - seen, len(self.history))
                for name, text in list(self.history)[len(self.history) - fresh:]:
                    if (node is None or name == node) and pattern.search(text):
                        return text
                seen = self.total_lines
                remaining = deadline - time.monotonic()
                source = f" from {node}" if node else ""
                if ended.is_set():
                    raise TimeoutError(f"graph ended without an output line{source} matching {pattern.pattern!r}")
                if remaining <= 0:
                    raise TimeoutError(f"no output line{source} matching {pattern.pattern!r} within {timeout:g} s")
                self._changed.wait(min(remaining, 0.1))


def _use_colour(stream: TextIO | None) -> bool:
    if stream is None or os.environ.get("NO_COLOR"):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _safe_write(stream: TextIO | None, text: str) -> TextIO | None:
    """Write+flush; on a closed/broken stream stop writing to it (returns None)."""
    if stream is None:
        return None
    try:
        stream.write(text)
        stream.flush()
        return stream
    except (OSError, ValueError):
        return None
