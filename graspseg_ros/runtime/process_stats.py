"""Resource figures of running processes (Linux /proc) and their summary over a long run.

`read_tree` reads a process and its descendants: resident memory, open file descriptors, threads; `shm_usage` the
files of /dev/shm (all, or those some processes map or hold open). `lifetimes`, `lifetime_growth` and `drift` turn
time series of such samples into the soak figures of ``graspseg-bench-soak`` (docs/benchmarks-soak.md); they are pure.
"""
from __future__ import annotations

import math
import os
import statistics
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

PROC = Path("/proc")
SHM = Path("/dev/shm")
_STATUS_KB = {"VmRSS": "rss_kb", "RssAnon": "rss_anon_kb", "RssShmem": "rss_shmem_kb"}


@dataclass(frozen=True)
class ProcessStats:
    """One sample of a process tree: memory in kB, open fds and threads summed over ``processes`` processes."""

    pid: int
    rss_kb: int
    rss_anon_kb: int
    rss_shmem_kb: int
    fds: int
    threads: int
    processes: int = 1

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


def parse_status(text: str) -> dict[str, int]:
    """``rss_kb``, ``rss_anon_kb``, ``rss_shmem_kb`` and ``threads`` of a /proc/<pid>/status text (absent: 0)."""
    out = {name: 0 for name in (*_STATUS_KB.values(), "threads")}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        words = value.split()
        if not words or not words[0].isdigit():
            continue
        if key in _STATUS_KB:
            out[_STATUS_KB[key]] = int(words[0])
        elif key == "Threads":
            out["threads"] = int(words[0])
    return out


def read_process(pid: int, proc: Path = PROC) -> ProcessStats | None:
    """The figures of one process; None when it is gone (or a zombie: no memory left to read)."""
    try:
        status = parse_status((proc / str(pid) / "status").read_text())
        fds = len(os.listdir(proc / str(pid) / "fd"))
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    if status["rss_kb"] == 0 and status["threads"] <= 1 and fds == 0:
        return None
    return ProcessStats(pid, status["rss_kb"], status["rss_anon_kb"], status["rss_shmem_kb"], fds, status["threads"])


def child_pids(pid: int, proc: Path = PROC) -> list[int]:
    """Direct children of ``pid`` (from every thread's ``children`` list); [] when it is gone."""
    out: list[int] = []
    try:
        tasks = os.listdir(proc / str(pid) / "task")
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return out
    for tid in tasks:
        try:
            out += [int(w) for w in (proc / str(pid) / "task" / tid / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError, PermissionError, ValueError):
            continue
    return sorted(set(out))


def tree_pids(pid: int, proc: Path = PROC) -> list[int]:
    """``pid`` and all its descendants, parents first."""
    order, todo, seen = [], [pid], set()
    while todo:
        current = todo.pop(0)
        if current in seen:
            continue
        seen.add(current)
        order.append(current)
        todo += child_pids(current, proc)
    return order


def sum_stats(pid: int, parts: Sequence[ProcessStats]) -> ProcessStats | None:
    """The figures of several processes as one tree led by ``pid`` (None for no parts). RSS adds up pages the
    processes share, so a tree's RSS is an upper bound; a node is one process in practice."""
    if not parts:
        return None
    return ProcessStats(pid, sum(p.rss_kb for p in parts), sum(p.rss_anon_kb for p in parts),
                        sum(p.rss_shmem_kb for p in parts), sum(p.fds for p in parts),
                        sum(p.threads for p in parts), len(parts))


def read_tree(pid: int, proc: Path = PROC) -> ProcessStats | None:
    """The figures of ``pid`` and its descendants; None when ``pid`` itself is gone."""
    pids = tree_pids(pid, proc)
    leader = read_process(pid, proc)
    if leader is None:
        return None
    rest = [s for s in (read_process(p, proc) for p in pids[1:]) if s is not None]
    return sum_stats(pid, [leader, *rest])


# ---------------------------------------------------------------------------------------------------- /dev/shm
@dataclass(frozen=True)
class ShmUsage:
    """Files of /dev/shm: how many, their sizes and the memory they hold (allocated blocks; segments are sparse)."""

    files: int
    size_bytes: int
    allocated_bytes: int

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


def shm_usage(paths: Iterable[Path]) -> ShmUsage:
    """Count, apparent size and allocated bytes of ``paths`` (files that vanished meanwhile are left out)."""
    files = size = allocated = 0
    for path in paths:
        try:
            st = path.stat()
        except (FileNotFoundError, PermissionError):
            continue
        files, size, allocated = files + 1, size + st.st_size, allocated + 512 * st.st_blocks
    return ShmUsage(files, size, allocated)


def shm_files(root: Path = SHM) -> list[Path]:
    """Every plain file of ``root`` ([] when there is none)."""
    try:
        return sorted(p for p in root.iterdir() if p.is_file())
    except (FileNotFoundError, PermissionError):
        return []


def shm_files_of(pids: Iterable[int], proc: Path = PROC, root: Path = SHM) -> set[Path]:
    """Files under ``root`` that the processes map (/proc/<pid>/maps) or hold open (/proc/<pid>/fd): the segments
    a graph uses, apart from those other programs (or dead runs) left behind."""
    prefix = str(root).rstrip("/") + "/"
    found: set[str] = set()
    for pid in pids:
        base = proc / str(pid)
        try:
            for line in (base / "maps").read_text().splitlines():
                parts = line.split(maxsplit=5)  # address perms offset dev inode [path]
                path = parts[5] if len(parts) == 6 else ""
                if path.startswith(prefix):
                    found.add(path.removesuffix(" (deleted)"))
            for fd in os.listdir(base / "fd"):
                try:
                    target = os.readlink(base / "fd" / fd)
                except OSError:
                    continue
                if target.startswith(prefix):
                    found.add(target.removesuffix(" (deleted)"))
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
    return {Path(p) for p in found}


# ---------------------------------------------------------------------------------------------------- summaries
@dataclass(frozen=True)
class Sample:
    """One sample of a node: seconds since the start, attempts done by then and the node's figures."""

    t_s: float
    attempts: int
    stats: ProcessStats


def lifetimes(samples: Sequence[Sample]) -> list[list[Sample]]:
    """The samples split where the pid changes (the node was restarted), in time order."""
    runs: list[list[Sample]] = []
    for sample in sorted(samples, key=lambda s: s.t_s):
        if runs and runs[-1][-1].stats.pid == sample.stats.pid:
            runs[-1].append(sample)
        else:
            runs.append([sample])
    return runs


def warm_index(run: Sequence[Sample], warmup_attempts: int) -> int | None:
    """Index of the first sample of a lifetime once ``warmup_attempts`` attempts have passed since it began
    (its first sample); None when it ended sooner."""
    if not run:
        return None
    start = run[0].attempts
    for i, sample in enumerate(run):
        if sample.attempts - start >= warmup_attempts:
            return i
    return None


def growth_pct(start: float, end: float) -> float:
    """(end - start) / start in %; NaN when start is not positive."""
    return 100.0 * (end - start) / start if start > 0 else math.nan


def lifetime_growth(run: Sequence[Sample], warmup_attempts: int) -> dict[str, Any]:
    """One process lifetime: pid, span, its figures after warm-up and at the end, RSS growth in % and fd / thread
    growth in counts (NaN / None where the lifetime ended before its warm-up did)."""
    first, last = run[0], run[-1]
    out: dict[str, Any] = {"pid": first.stats.pid, "start_s": first.t_s, "end_s": last.t_s,
                           "start_attempts": first.attempts, "end_attempts": last.attempts, "samples": len(run),
                           "end": last.stats.to_dict()}
    index = warm_index(run, warmup_attempts)
    warm = run[index] if index is not None else None
    out["warm"] = warm.stats.to_dict() if warm is not None else None
    out["warm_s"] = warm.t_s if warm is not None else math.nan
    out["warm_attempts"] = warm.attempts if warm is not None else -1
    for name in ("rss_kb", "rss_anon_kb", "rss_shmem_kb"):
        start = float(getattr(warm.stats, name)) if warm is not None else math.nan
        out[name.replace("_kb", "_growth_pct")] = growth_pct(start, float(getattr(last.stats, name)))
    for name in ("fds", "threads"):
        out[f"{name}_growth"] = getattr(last.stats, name) - getattr(warm.stats, name) if warm is not None else None
        after = [getattr(s.stats, name) for s in run[index:]] if index is not None else []
        out[f"{name}_max_after_warm"] = max(after) if after else None
    return out


def node_summary(samples: Sequence[Sample], warmup_attempts: int) -> dict[str, Any]:
    """A node's soak figures: every lifetime (a restart starts a new one, with its own warm-up), and the figures
    of the longest-measured lifetime (after its warm-up) at the top level."""
    runs = [lifetime_growth(run, warmup_attempts) for run in lifetimes(samples)]
    if not runs:
        return {"restarts": 0, "lifetimes": []}
    measured = [r for r in runs if r["warm"] is not None] or runs
    main = max(measured, key=lambda r: (r["end_s"] - (r["warm_s"] if r["warm"] is not None else r["start_s"]),
                                        r["end_s"]))  # the longest measured; of equals, the later
    top = {k: main[k] for k in ("pid", "warm", "end", "warm_s", "warm_attempts", "end_attempts", "rss_growth_pct",
                                "rss_anon_growth_pct", "rss_shmem_growth_pct", "fds_growth", "threads_growth",
                                "fds_max_after_warm", "threads_max_after_warm")}
    return {**top, "restarts": len(runs) - 1, "lifetimes": runs}


def window_medians(values: Sequence[float], window_fraction: float = 0.2) -> tuple[float, float, int]:
    """Median of the first and of the last ``window_fraction`` of ``values`` (NaNs dropped; at least one value
    each) and the window length; NaNs for fewer than two values."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if len(finite) < 2:
        return math.nan, math.nan, 0
    k = max(1, int(window_fraction * len(finite)))
    return statistics.median(finite[:k]), statistics.median(finite[-k:]), k


def drift(values: Sequence[float], skip: int = 0, window_fraction: float = 0.2) -> dict[str, float]:
    """Latency drift of a series in run order after its first ``skip`` values (warm-up): the medians of the first
    and last windows, and last vs first in %."""
    first, last, k = window_medians(list(values)[skip:], window_fraction)
    return {"first_median": first, "last_median": last, "window": k, "drift_pct": growth_pct(first, last)}


def stage_drift(stage_times: Sequence[dict[str, float]], skip: int, window_fraction: float = 0.2,
                stages: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """{stage: `drift`} over the attempts' stage times in run order (an attempt without a stage counts as NaN
    there); ``perception`` is the sum of the stages before execution where an attempt has them all."""
    names = list(stages) if stages is not None else sorted({k for times in stage_times for k in times})
    out = {name: drift([t.get(name, math.nan) for t in stage_times], skip, window_fraction) for name in names}
    perception = [n for n in names if n != "execution"]
    if perception:
        totals = [sum(t.get(n, math.nan) for n in perception) for t in stage_times]
        out["perception"] = drift(totals, skip, window_fraction)
    return out
