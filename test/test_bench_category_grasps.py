"""`graspseg-bench-category-grasps` tries the stack's selected grasp on objects of one category at a time."""
from __future__ import annotations

import json

import pytest

from graspseg_benchmarks.category_grasps import main as bench_main


def test_boxes_alone_are_picked_and_counted_per_category(tmp_path, two_boxes_dir):
    objects = two_boxes_dir
    out = tmp_path / "figures.json"
    assert bench_main(["--objects-dir", str(objects), "--scenes", "2", "--physical-methods", "mask_geometry",
                       "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["objects"]["split"] == "all" and figures["objects"]["objects_per_scene"] == 1
    assert "git_commit" in figures["run"]
    (category, tally), = figures["categories"]["mask_geometry"].items()
    assert category == "dir"  # a folder's objects have no category but their source
    assert tally["scenes"] == 2 and sum(tally["outcomes"].values()) == 2
    # a small box alone on the table is held: the hand fits around it and lifts it
    assert tally["successes"] == 2 and tally["success_rate"] == 1.0
    assert len(tally["widths_mm"]) == 2 and all(25.0 < w < 70.0 for w in tally["widths_mm"])


def test_an_unknown_category_is_a_usage_error(two_boxes_dir, capsys):
    with pytest.raises(SystemExit) as exc:
        bench_main(["--objects-dir", str(two_boxes_dir), "--categories", "bowl", "--scenes", "1"])
    assert exc.value.code == 2 and "no objects of categories ['bowl']" in capsys.readouterr().err
