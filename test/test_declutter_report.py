"""The declutter run's records, metric arithmetic, run folder, contact sheet and benchmark report."""
from __future__ import annotations

import dataclasses

import csv
import json
import math
import warnings

import cv2
import numpy as np
import pytest

from graspseg_ros.tasks.declutter.figures import attempt_caption, build_contact_sheet, save_attempt_images
from graspseg_ros.tasks.declutter.records import AttemptRecord, EpisodeRecord, episode_metrics, score_or_nan
from graspseg_ros.tasks.declutter.report import load_run_folder, write_benchmark_report, write_run_folder
from graspseg_ros.tasks.declutter.tables import markdown_table

RUN_FILES = ("summary.json", "attempts.csv", "summary.md", "success_per_attempt.png", "stage_times.png",
             "contact_sheet.png")


def _attempt(ep: int, n: int, ok: bool, reason: str = "", os_s: float = -1.0, oe_s: float = -1.0,
             wall: float = 10.0, plan: float = 1.0, **kw) -> AttemptRecord:
    return AttemptRecord(episode=ep, attempt=n, instance_id=n, object_name=f"obj{n}", grasp_quality=0.8,
                         grasp_width_m=0.05, success=ok, failure_reason="" if ok else reason,
                         os_score=score_or_nan(os_s), oe_score=score_or_nan(oe_s), planning_time_s=plan,
                         execution_time_s=5.0, wall_time_s=wall,
                         stage_times_s={"capture": 0.5, "segmentation": 1.0, "execution": 6.0}, **kw)


@pytest.fixture
def log() -> tuple[list[EpisodeRecord], list[AttemptRecord]]:
    """2 episodes, 7 attempts, 5 successes; 4 of 5 and 1 of 3 objects removed."""
    attempts = [
        _attempt(1, 1, True, os_s=0.9, oe_s=0.95, wall=10.0),
        _attempt(1, 2, False, "empty_grasp", wall=12.0),
        _attempt(1, 3, True, os_s=0.7, oe_s=-1.0, wall=8.0),
        _attempt(1, 4, True, os_s=-1.0, oe_s=0.85, wall=9.0),
        _attempt(1, 5, True, wall=11.0, plan=float("nan")),
        _attempt(2, 1, False, "no_ik", wall=4.0),
        _attempt(2, 2, True, os_s=0.8, oe_s=0.75, wall=6.0),
    ]
    attempts[1].stage_times_s = {"capture": 0.5, "detection": 2.0}
    episodes = [
        EpisodeRecord(1, {"name": "pile5", "seed": 1}, {"grasping": "ggcnn"}, objects_present=5, objects_removed=4,
                      attempts=5, successes=4, stop_reason="max_attempts", wall_time_s=50.0),
        EpisodeRecord(2, {"name": "pile3", "seed": 2}, {"grasping": "ggcnn"}, objects_present=3, objects_removed=1,
                      attempts=2, successes=1, stop_reason="no_grasp", wall_time_s=10.0,
                      objects_left=[{"name": "slab", "footprint_width_m": 0.14, "x": 0.5, "y": -0.25}]),
    ]
    return episodes, attempts


# --------------------------------------------------------------------------------------------- records
def test_score_or_nan() -> None:
    assert math.isnan(score_or_nan(-1.0)) and math.isnan(score_or_nan(None)) and math.isnan(score_or_nan(math.inf))
    assert score_or_nan(0.0) == 0.0 and score_or_nan(0.5) == 0.5


def test_records_validate_and_round_trip_dicts() -> None:
    att = AttemptRecord(1, 2, os_score=-1.0, stage_times_s={"capture": np.float32(0.25)}, images={"rgb": "a.png"})
    assert math.isnan(att.os_score)  # -1 from the action means not measured
    d = att.to_dict()
    json.dumps(d, allow_nan=False)  # strict JSON: NaN became None
    assert d["os_score"] is None and d["stage_times_s"] == {"capture": 0.25}
    assert AttemptRecord.from_dict(d).to_dict() == d
    with pytest.raises(ValueError, match="1-based"):
        AttemptRecord(1, 0)
    with pytest.raises(ValueError, match="failure_reason"):
        AttemptRecord(1, 1, success=True, failure_reason="no_ik")
    with pytest.raises(ValueError, match="unknown keys"):
        AttemptRecord.from_dict({"episode": 1, "attempt": 1, "bogus": 3})
    slab = {"name": "slab", "footprint_width_m": np.float32(0.125), "x": 0.5, "y": -0.1}
    episode = EpisodeRecord(1, objects_present=2, stop_reason="no_grasp", objects_left=[slab])
    assert episode.to_dict()["objects_left"] == [{"name": "slab", "footprint_width_m": 0.125, "x": 0.5, "y": -0.1, "why": ""}]
    assert EpisodeRecord.from_dict(episode.to_dict()) == episode
    with pytest.raises(ValueError, match="stop_reason"):
        EpisodeRecord(1, stop_reason="bored")
    with pytest.raises(ValueError, match="objects_removed"):
        EpisodeRecord(1, objects_present=2, objects_removed=3, stop_reason="table_clear")


# --------------------------------------------------------------------------------------------- metrics
def test_metrics_arithmetic(log) -> None:
    episodes, attempts = log
    m = episode_metrics(episodes, attempts)
    assert m["episodes"] == 2 and m["attempts"] == 7 and m["successes"] == 5
    assert m["gsr"] == pytest.approx(5 / 7)
    assert m["planning_failures"] == 1 and m["gsr_executed"] == pytest.approx(5 / 6)  # the no_ik never moved
    assert m["objects_present"] == 8 and m["objects_removed"] == 5
    assert m["dr"] == pytest.approx(5 / 8)  # pooled
    assert m["dr_mean_per_episode"] == pytest.approx((4 / 5 + 1 / 3) / 2)
    assert math.isnan(m["dr_graspable"])  # no episode says what graspable objects were left
    known = [dataclasses.replace(episodes[0], objects_left_graspable=1), episodes[1]]
    assert episode_metrics(known, attempts)["dr_graspable"] == pytest.approx(4 / 5)  # episode 2 does not count
    assert m["os_mean"] == pytest.approx((0.9 + 0.7 + 0.8) / 3) and m["os_count"] == 3
    assert m["oe_mean"] == pytest.approx((0.95 + 0.85 + 0.75) / 3) and m["oe_count"] == 3
    assert m["planning_time_s"]["mean"] == pytest.approx(1.0)  # the NaN is ignored
    walls = [10.0, 12.0, 8.0, 9.0, 11.0, 4.0, 6.0]
    assert m["wall_time_per_attempt_s"]["mean"] == pytest.approx(np.mean(walls))
    assert m["wall_time_per_attempt_s"]["median"] == pytest.approx(9.0)
    assert m["wall_time_per_attempt_s"]["p90"] == pytest.approx(np.percentile(walls, 90))
    assert list(m["stage_time_s"]) == ["capture", "segmentation", "detection", "execution"]
    assert m["stage_time_s"]["detection"] == pytest.approx(2.0)
    assert m["stage_time_s"]["segmentation"] == pytest.approx(1.0)
    assert m["failure_reasons"] == {"empty_grasp": 1, "no_ik": 1}
    assert m["stop_reasons"] == {"max_attempts": 1, "no_grasp": 1}
    assert m["episode_wall_time_s"]["total"] == pytest.approx(60.0)


def test_failure_reasons_sorted_by_count() -> None:
    attempts = [_attempt(1, i + 1, False, r) for i, r in enumerate(["no_ik", "slip_while_carrying", "no_ik", ""])]
    m = episode_metrics([], attempts)
    assert list(m["failure_reasons"].items()) == [("no_ik", 2), ("slip_while_carrying", 1), ("unknown", 1)]
    assert m["gsr"] == 0.0 and math.isnan(m["dr"])


def test_empty_log_gives_nan() -> None:
    m = episode_metrics([], [])
    assert m["attempts"] == 0 and m["episodes"] == 0
    for key in ("gsr", "gsr_executed", "dr", "dr_mean_per_episode", "os_mean", "oe_mean"):
        assert math.isnan(m[key]), key
    assert math.isnan(m["wall_time_per_attempt_s"]["p90"]) and m["failure_reasons"] == {}


# --------------------------------------------------------------------------------------------- run folder
def _rgb(h: int, w: int, value: int) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = value  # red channel: checks the RGB <-> BGR handling
    return img


def test_save_attempt_images(tmp_path) -> None:
    depth = np.linspace(0.5, 1.0, 12 * 16, dtype=np.float32).reshape(12, 16)
    depth[0, 0] = np.nan
    rel = save_attempt_images(tmp_path, 3, 4, {"rgb": _rgb(12, 16, 200), "depth": depth})
    assert rel == {"rgb": "attempts/ep03_att04_rgb.png", "depth": "attempts/ep03_att04_depth.png"}
    bgr = cv2.imread(str(tmp_path / rel["rgb"]))
    assert bgr.shape == (12, 16, 3) and bgr[0, 0, 2] == 200 and bgr[0, 0, 0] == 0
    assert cv2.imread(str(tmp_path / rel["depth"])).shape == (12, 16, 3)
    with pytest.raises(ValueError, match="key"):
        save_attempt_images(tmp_path, 1, 1, {"bad/key": _rgb(4, 4, 1)})
    with pytest.raises(ValueError, match="expected"):
        save_attempt_images(tmp_path, 1, 1, {"rgb": np.zeros((4, 4, 3), np.float32)})


def test_write_and_load_run_folder(tmp_path, log) -> None:
    episodes, attempts = log
    for att in attempts:
        att.images = save_attempt_images(tmp_path, att.episode, att.attempt,
                                         {"rgb": _rgb(20, 30, 50 * att.attempt), "seg": _rgb(20, 20, 90)})
    metrics = write_run_folder(tmp_path, episodes, attempts, title="unit run")
    assert metrics["gsr"] == pytest.approx(5 / 7)
    for name in RUN_FILES:
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0, name
    with open(tmp_path / "attempts.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 7
    assert rows[1]["stage_detection_s"] == "2.0" and rows[0]["stage_detection_s"] == ""
    assert rows[0]["images"] == "rgb=attempts/ep01_att01_rgb.png;seg=attempts/ep01_att01_seg.png"
    summary = json.loads((tmp_path / "summary.json").read_text())  # strict JSON (NaN written as null)
    assert summary["title"] == "unit run" and summary["metrics"]["successes"] == 5
    md = (tmp_path / "summary.md").read_text()
    assert "| GSR % | 71.4 |" in md and "| DR % (pooled) | 62.5 |" in md
    assert "| 2 | 2 | no_grasp | 2 | 1 | 1 / 3 | slab 14.0 cm at (0.50, -0.25) |" in md  # what was left, and where
    assert "| 1 | 1 | max_attempts | 5 | 4 | 4 / 5 | - |" in md
    attempt_section = md.split("## Attempts")[1]
    assert sum(1 for ln in attempt_section.splitlines() if ln.startswith(("| 1 |", "| 2 |"))) == 7
    eps2, atts2 = load_run_folder(tmp_path)
    assert [e.to_dict() for e in eps2] == [e.to_dict() for e in episodes]
    assert [a.to_dict() for a in atts2] == [a.to_dict() for a in attempts]
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet.shape[0] >= 7 * 160  # one row of 160 px images per attempt


def test_empty_run_folder(tmp_path) -> None:
    metrics = write_run_folder(tmp_path / "run", [], [])
    assert metrics["attempts"] == 0
    for name in RUN_FILES:
        assert (tmp_path / "run" / name).is_file(), name
    assert load_run_folder(tmp_path / "run") == ([], [])
    with pytest.raises(FileNotFoundError):
        load_run_folder(tmp_path / "nowhere")


def test_contact_sheet_skips_missing_images(tmp_path) -> None:
    a1 = _attempt(1, 1, True)
    a1.images = save_attempt_images(tmp_path, 1, 1, {"rgb": _rgb(10, 20, 255), "seg": _rgb(10, 10, 128)})
    a2 = _attempt(1, 2, False, "slip_while_carrying", images={"rgb": "attempts/missing.png"})
    (tmp_path / "attempts" / "broken.png").write_bytes(b"not a png")
    a3 = _attempt(1, 3, False, "no_ik", images={"rgb": "attempts/broken.png"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sheet = build_contact_sheet(tmp_path, [a1, a2, a3], row_height=40)
    assert sum("missing.png" in str(w.message) for w in caught) == 1
    assert sum("broken.png" in str(w.message) for w in caught) == 1
    assert sheet is not None and sheet.dtype == np.uint8 and sheet.ndim == 3
    # row 1: the two images scaled to 40 px high (80 + 40 px wide); rows 2 and 3: captions only
    assert sheet.shape[0] == 4 + (24 + 44) + 24 + 24
    red = (sheet[..., 0] == 255) & (sheet[..., 1] == 0) & (sheet[..., 2] == 0)
    assert red.sum() > 0.8 * 40 * 80  # the first image (pure red) made it in, not colour-swapped
    assert attempt_caption(a1) == "ep 1 #1: obj1, q=0.80, success"
    assert attempt_caption(a2).endswith("slip_while_carrying")
    assert build_contact_sheet(tmp_path, []) is None


# --------------------------------------------------------------------------------------------- benchmark
def test_write_benchmark_report(tmp_path, log) -> None:
    episodes, attempts = log
    rows = [{"label": "ggcnn", "scenario": "pile", "robot": "panda", "methods": {"grasping": "ggcnn"},
             "metrics": episode_metrics(episodes, attempts)},
            {"label": "empty", "scenario": "pile", "robot": "ur5", "methods": {}, "metrics": episode_metrics([], [])}]
    write_benchmark_report(tmp_path, rows)
    for name in ("benchmark.json", "benchmark.csv", "benchmark.md", "benchmark.png"):
        assert (tmp_path / name).is_file(), name
    md = (tmp_path / "benchmark.md").read_text()
    assert md == "# Declutter benchmark\n\n" + markdown_table(rows) + md.split(markdown_table(rows))[1]
    lines = [ln for ln in markdown_table(rows).splitlines() if ln.startswith("| ggcnn")]
    cells = [c.strip() for c in lines[0].strip("|").split("|")]
    assert cells[:8] == ["ggcnn", "pile", "panda", "2", "7", "71.4", "83.3", "62.5"]
    assert cells[8] == "n/a"  # no episode of this log knows which graspable objects were left
    assert cells[9] == "0.800" and cells[-1] == "empty_grasp (1), no_ik (1)"
    assert "| empty | pile | ur5 | 0 | 0 | n/a | n/a | n/a |" in md
    data = json.loads((tmp_path / "benchmark.json").read_text())
    assert data["rows"][1]["metrics"]["gsr"] is None
    with open(tmp_path / "benchmark.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == 2 and float(csv_rows[0]["gsr"]) == pytest.approx(5 / 7)
    assert float(csv_rows[0]["gsr_executed"]) == pytest.approx(5 / 6) and csv_rows[0]["planning_failures"] == "1"
    assert csv_rows[0]["methods"] == "grasping=ggcnn"
    with pytest.raises(ValueError, match="label"):
        write_benchmark_report(tmp_path, [{"metrics": {}}])


def test_contact_sheets_come_in_pages_and_full_pages_are_not_built_again(tmp_path, monkeypatch) -> None:
    import graspseg_ros.tasks.declutter.figures as figures

    attempts = [_attempt(0, n, n % 3 != 0) for n in range(1, 61)]
    built: list[int] = []
    real = figures.write_contact_sheet
    monkeypatch.setattr(figures, "write_contact_sheet",
                        lambda path, folder, page, *args: (built.append(len(page)), real(path, folder, page, *args)))
    paths = figures.write_contact_sheets(tmp_path, attempts)
    assert [p.name for p in paths] == ["contact_sheet.png", "contact_sheet_p02.png", "contact_sheet_p03.png"]
    assert built == [25, 25, 10] and all(p.is_file() for p in paths)
    built.clear()
    figures.write_contact_sheets(tmp_path, attempts + [_attempt(1, 1, True)])
    assert built == [11]  # only the last page, which changed
