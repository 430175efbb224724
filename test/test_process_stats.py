"""The process sampler (/proc of this process and a child, /dev/shm-like folders) and the soak summaries (synthetic
series: growth per process lifetime, restarts, latency drift)."""
from __future__ import annotations

import math
import mmap
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from graspseg_ros.runtime import process_stats as ps


def test_this_process_has_memory_fds_and_threads_and_an_open_file_or_thread_more_shows(tmp_path: Path) -> None:
    before = ps.read_process(os.getpid())
    assert before is not None and before.pid == os.getpid()
    assert before.rss_kb > 1000 and before.rss_anon_kb > 0 and before.threads >= 1 and before.fds >= 3
    handle = open(tmp_path / "f", "w")
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        during = ps.read_process(os.getpid())
        assert during is not None
        assert during.fds == before.fds + 1 and during.threads == before.threads + 1
    finally:
        stop.set()
        worker.join()
        handle.close()


def test_a_gone_process_reads_as_none() -> None:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert ps.read_process(child.pid) is None and ps.read_tree(child.pid) is None
    assert ps.child_pids(child.pid) == []


def test_a_tree_counts_the_children_of_a_process() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert child.pid in ps.child_pids(os.getpid())
        assert ps.tree_pids(os.getpid())[0] == os.getpid() and child.pid in ps.tree_pids(os.getpid())
        alone, tree = ps.read_process(os.getpid()), ps.read_tree(os.getpid())
        assert alone is not None and tree is not None
        assert tree.pid == os.getpid() and tree.processes >= 2 and tree.rss_kb > alone.rss_kb
    finally:
        child.kill()
        child.wait()


def test_status_text_is_parsed_and_missing_fields_are_zero() -> None:
    text = "Name:\tpython\nVmRSS:\t  20480 kB\nRssAnon:\t 10240 kB\nRssShmem:\t 512 kB\nThreads:\t7\nVmPeak:\tx kB\n"
    assert ps.parse_status(text) == {"rss_kb": 20480, "rss_anon_kb": 10240, "rss_shmem_kb": 512, "threads": 7}
    assert ps.parse_status("Name:\tzombie\nThreads:\t1\n")["rss_kb"] == 0


def test_shm_usage_counts_files_sizes_and_allocated_bytes(tmp_path: Path) -> None:
    (tmp_path / "dense").write_bytes(b"x" * 8192)
    with open(tmp_path / "sparse", "wb") as handle:  # a segment: large, mostly untouched
        handle.truncate(1 << 20)
    usage = ps.shm_usage(ps.shm_files(tmp_path) + [tmp_path / "gone"])
    assert usage.files == 2 and usage.size_bytes == 8192 + (1 << 20)
    assert 8192 <= usage.allocated_bytes < usage.size_bytes
    assert ps.shm_files(tmp_path / "nowhere") == []


def test_the_segments_a_process_maps_or_holds_open_are_found(tmp_path: Path) -> None:
    mapped, opened, other = tmp_path / "seg_mapped", tmp_path / "seg_open", tmp_path / "left_behind"
    for path in (mapped, opened, other):
        path.write_bytes(b"\0" * 4096)
    with open(mapped, "r+b") as handle:
        view = mmap.mmap(handle.fileno(), 4096)
    held = open(opened, "rb")
    try:
        found = ps.shm_files_of([os.getpid(), 999_999_999], root=tmp_path)
        assert found == {mapped, opened}
    finally:
        view.close()
        held.close()


# ------------------------------------------------------------------------------------------------ summaries
def sample(t: float, attempts: int, pid: int = 10, rss: int = 100_000, fds: int = 50, threads: int = 20,
           anon: int = 80_000) -> ps.Sample:
    return ps.Sample(t, attempts, ps.ProcessStats(pid, rss, anon, 4000, fds, threads))


def test_growth_counts_from_the_first_sample_after_the_warm_up() -> None:
    run = [sample(0, 0, rss=50_000), sample(5, 2, rss=90_000), sample(10, 3, rss=100_000),
           sample(15, 10, rss=102_000, fds=50), sample(20, 30, rss=104_000, fds=52, threads=21)]
    g = ps.lifetime_growth(run, warmup_attempts=3)
    assert g["warm"]["rss_kb"] == 100_000 and g["warm_attempts"] == 3 and g["warm_s"] == 10
    assert g["rss_growth_pct"] == pytest.approx(4.0) and g["rss_anon_growth_pct"] == pytest.approx(0.0)
    assert g["fds_growth"] == 2 and g["threads_growth"] == 1
    assert g["fds_max_after_warm"] == 52 and g["end"]["rss_kb"] == 104_000 and g["samples"] == 5


def test_a_lifetime_that_ends_before_its_warm_up_has_no_growth() -> None:
    g = ps.lifetime_growth([sample(0, 0), sample(5, 1)], warmup_attempts=3)
    assert g["warm"] is None and math.isnan(g["rss_growth_pct"]) and g["fds_growth"] is None
    assert ps.growth_pct(0.0, 10.0) != ps.growth_pct(0.0, 10.0)  # NaN


def test_a_restart_splits_the_series_and_each_lifetime_warms_up_on_its_own() -> None:
    first = [sample(t, a, pid=10, rss=r) for t, a, r in [(0, 0, 1), (5, 3, 100_000), (10, 8, 150_000)]]
    second = [sample(t, a, pid=11, rss=r) for t, a, r in
              [(15, 9, 10_000), (20, 11, 60_000), (25, 12, 80_000), (40, 30, 82_000)]]
    shuffled = second[2:] + first + second[:2]
    runs = ps.lifetimes(shuffled)
    assert [[s.stats.pid for s in r] for r in runs] == [[10, 10, 10], [11, 11, 11, 11]]
    summary = ps.node_summary(shuffled, warmup_attempts=3)
    assert summary["restarts"] == 1 and len(summary["lifetimes"]) == 2
    one, two = summary["lifetimes"]
    assert one["rss_growth_pct"] == pytest.approx(50.0)
    assert two["warm_attempts"] == 12 and two["rss_growth_pct"] == pytest.approx(2.5)  # 3 attempts after pid 11 began
    assert summary["pid"] == 11 and summary["rss_growth_pct"] == pytest.approx(2.5)  # the longer-measured lifetime
    assert ps.node_summary([], 3) == {"restarts": 0, "lifetimes": []}


def test_drift_compares_the_medians_of_the_first_and_last_windows_after_the_warm_up() -> None:
    values = [9.0, 9.0] + [1.0, 1.1, 0.9, 1.0, 1.0] + [1.0] * 10 + [1.2, 1.3, 1.1, math.nan, 1.2, 1.2]
    d = ps.drift(values, skip=2, window_fraction=0.2)  # 24 finite values after the warm-up: windows of 4
    assert d["window"] == 4 and d["first_median"] == pytest.approx(1.0) and d["last_median"] == pytest.approx(1.2)
    assert d["drift_pct"] == pytest.approx(20.0)
    assert math.isnan(ps.drift([1.0], 0)["drift_pct"]) and ps.drift([], 0)["window"] == 0
    assert ps.drift([2.0, 1.0], 0)["drift_pct"] == pytest.approx(-50.0)


def test_stage_drift_per_stage_and_for_the_perception_chain() -> None:
    times = [{"capture": 0.5, "segmentation": 0.1, "execution": 5.0}] * 5
    times += [{"capture": 0.5, "segmentation": 0.2, "execution": 5.0}] * 5
    times += [{"capture": 0.5, "execution": 5.5}]  # a stage missing: NaN there
    d = ps.stage_drift(times, skip=0, window_fraction=0.2)
    assert set(d) == {"capture", "segmentation", "execution", "perception"}
    assert d["capture"]["drift_pct"] == pytest.approx(0.0)
    assert d["segmentation"]["drift_pct"] == pytest.approx(100.0)  # windows of 2 over the 10 attempts with it
    assert d["perception"]["last_median"] == pytest.approx(0.7) and d["perception"]["window"] == 2
    assert d["execution"]["window"] == 2 and d["execution"]["drift_pct"] == pytest.approx(5.0)
