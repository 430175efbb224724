"""`graspseg-bench-soak`: its live attempt count and summaries (no ROS), and a few attempts through the launched
declutter graph (integration) that leave a JSON row per node with finite figures, the series and a plot."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from graspseg_benchmarks import soak
from graspseg_ros.runtime import process_stats as ps

NODES = {"sim_bridge", "segmentation", "grasp_detection", "object_grasp_matching", "arm_execution", "declutter"}


def test_only_the_task_nodes_attempt_lines_are_counted_even_split_across_writes() -> None:
    echoed: list[str] = []
    lines = soak.TaskLines(echoed.append)
    lines.write("[declutter] [INFO] [1.0] [declutter]: episode 0 attempt 1: box, quality 0.9: success, 2.0 s\n[decl")
    lines.write("utter] [INFO] [2.0] [declutter]: episode 0 attempt 2: box: failed (empty_grasp), 2.1 s\n")
    lines.write("[segmentation] episode 0 attempt 3: not the task node\n[declutter] episode 0: 3 object(s) seen\n")
    assert lines.attempts == 2 and len(echoed) == 2 and echoed[1].startswith("[declutter]")


def test_shm_summary_and_the_targets() -> None:
    usage = {"files": 10, "size_bytes": 100, "allocated_bytes": 50}
    grown = {"files": 12, "size_bytes": 120, "allocated_bytes": 80}
    samples = [{"t_s": 0.0, "attempts": 0, "all": usage, "graph": usage},
               {"t_s": 5.0, "attempts": 3, "all": usage, "graph": usage},
               {"t_s": 9.0, "attempts": 30, "all": grown, "graph": usage}]
    s = soak.shm_summary(samples, warmup_attempts=3)
    assert s["warm_s"] == 5.0 and s["all"]["files_growth"] == 2 and s["all"]["allocated_growth_bytes"] == 30
    assert s["graph"]["files_growth"] == 0 and soak.shm_summary([], 3) == {}
    run = [ps.Sample(t, a, ps.ProcessStats(7, rss, rss, 0, 20, 9)) for t, a, rss in [(0, 0, 10), (5, 3, 100),
                                                                                      (9, 30, 106)]]
    rows = [{"node": "segmentation", **ps.node_summary(run, 3)}]
    drift = {"capture": {"drift_pct": 3.0}, "execution": {"drift_pct": math.nan}}
    assert soak.checks(rows, drift) == {"segmentation.rss_growth_pct": False, "segmentation.fds_growth": True,
                                        "segmentation.threads_growth": True, "stage.capture.drift_pct": True}


def test_the_host_load_is_averaged_over_the_first_and_last_drift_windows() -> None:
    samples = [{"attempts": a, "load_1m": load} for a, load in [(0, 9.0), (3, 9.0), (4, 1.0), (5, 2.0), (20, 5.0),
                                                                (28, 3.0), (30, 4.0)]]
    load = soak.window_load(samples, warmup=3, done=30, window_fraction=0.2)  # windows of 5: (3, 8] and (25, 30]
    assert load == {"first_window": 1.5, "last_window": 3.5}
    assert math.isnan(soak.window_load([], 3, 30, 0.2)["first_window"])


def test_the_warm_up_is_a_fraction_of_the_attempts_and_at_least_the_first_episode() -> None:
    assert soak.warmup_attempts(30, 0.1, 0) == 3 and soak.warmup_attempts(500, 0.1, 0) == 50
    assert soak.warmup_attempts(30, 0.1, 5) == 6  # the first sample after the task node's first run-folder write
    assert soak.warmup_attempts(30, 0.1, 20) == 15  # at most half
    assert soak.warmup_attempts(1, 0.1, 0) == 1 and soak.warmup_attempts(0, 0.1, 0) == 0


def finite_numbers(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@pytest.mark.integration
@pytest.mark.timeout(150)
def test_a_short_soak_writes_a_row_per_node_with_finite_figures(tmp_path: Path, domain_id: int) -> None:
    out = tmp_path / "soak.json"
    code = soak.main(["--attempts", "4", "--interval", "2", "--warmup-fraction", "0.25", "--no-images",
                      "--timeout-min", "1.5", "--out", str(tmp_path), "--json", str(out),
                      "--domain-id", str(domain_id), "--quiet"])
    data = json.loads(out.read_text())
    assert code == 0, data["result"]
    r = data["result"]
    assert r["attempts"] >= 4 and r["stopped_by"] == "attempts_done" and 0.0 <= r["gsr"] <= 1.0
    assert 1 <= r["warmup_attempts"] <= max(1, r["attempts"] // 2) and r["wall_time_s"] > 0
    assert data["provenance"]["command"].startswith("graspseg-bench-soak --attempts 4")
    assert {"git_commit", "machine", "date"} <= set(data["provenance"])
    rows = {row["node"]: row for row in data["nodes"]}
    assert set(rows) == NODES
    for name, row in rows.items():
        assert row["restarts"] == 0 and row["warm"] is not None, name
        for key in ("rss_growth_pct", "rss_anon_growth_pct", "fds_growth", "threads_growth"):
            assert finite_numbers(row[key]), (name, key, row[key])
        assert row["warm"]["rss_kb"] > 10_000 and row["end"]["fds"] > 0 and row["end"]["threads"] > 0
        assert len(data["samples"]["nodes"][name]["rss_kb"]) >= 2
    assert data["shm"]["graph"]["end"]["files"] > 0  # Fast DDS's segments, found through the nodes' maps
    assert {"capture", "segmentation", "detection", "matching", "execution"} <= set(data["stage_drift"])
    assert all(finite_numbers(d["first_median"]) for d in data["stage_drift"].values())
    assert data["plot"] and Path(data["plot"]).is_file()
