"""`graspseg-bench-grasping` runs end to end on a tiny labelled set and writes its figures (the real runs are under
benchmarks/results/grasping)."""
from __future__ import annotations

import json

import pytest

from graspseg_benchmarks.grasping import main as bench_main


def test_rectangle_figures_for_the_net_and_the_model_free_baseline(tmp_path, one_box_grasp_labels):
    one_box_grasp_labels(tmp_path / "labels", scenes=1, width=320, height=240, seed=4, antipodal=8, perturbed=0,
                         random=0)
    out = tmp_path / "figures.json"
    assert bench_main(["--labels", str(tmp_path / "labels"), "--scenes", "0", "--top1-scenes", "0", "--threads", "1",
                       "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    for key in ("rectangle", "rectangle_gco", "rectangle_net_checked_first", "rectangle_mask_geometry",
                "rectangle_mask_geometry_checked_first"):
        r = figures[key]
        assert r["objects"] == 1 and 0.0 <= r["top1"] <= r["top5"] <= 1.0
        # the box lies alone in the middle: isolated and in view; the labels' manifest gives the jaw opening
        assert r["isolated_objects"] == r["in_view_objects"] == 1 and r["jaw_opening"]
        assert r["isolated_top1"] == r["in_view_top1"] == r["top1"]
    assert figures["net_ms_per_crop"]["n"] == 30 and figures["net_ms_per_crop"]["median"] > 0
    assert "physical" not in figures  # --scenes 0: no trials


def test_no_rectangle_needs_no_labels_and_records_the_precision(tmp_path):
    out = tmp_path / "figures.json"
    assert bench_main(["--labels", str(tmp_path / "missing"), "--no-rectangle", "--scenes", "0", "--top1-scenes", "0",
                       "--threads", "1", "--precision", "fp32", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert "rectangle" not in figures and figures["labels"] is None
    assert figures["precision"] == {"segmentation": "fp32", "grasp_net": "fp32"} and "bf16" in figures["cpu"]
    # the nets it ran: the defaults, config/segmentation.yaml's weights ('' = the shipped low-resolution net)
    assert figures["weights"]["grasp_net"].endswith("grasp_net_lite_context.pt")
    assert figures["weights"]["segmentation"].endswith("fast_uois_household.pt")
    assert figures["net_ms_per_crop"]["n"] == 30
    assert "host_reference" not in figures  # timed with the physical trials only
    assert figures["test_time_flips"] == 1  # config/grasp_detection.yaml's
    assert figures["network_graph"] == "fused"  # config/grasp_detection.yaml's auto, in float32
    assert bench_main(["--no-rectangle", "--scenes", "0", "--top1-scenes", "0", "--threads", "1", "--precision",
                       "fp32", "--test-time-flips", "2", "--network-graph", "eager", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["test_time_flips"] == 2 and figures["network_graph"] == "eager"
    assert figures["pipeline"]["refine_width"] is True  # config/grasp_detection.yaml's
    assert bench_main(["--no-rectangle", "--scenes", "0", "--top1-scenes", "0", "--threads", "1", "--precision",
                       "fp32", "--no-refine-width", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["pipeline"]["refine_width"] is False


def test_physical_trials_run_the_node_configured_pipeline_and_time_its_stages(tmp_path):
    out = tmp_path / "figures.json"
    assert bench_main(["--no-rectangle", "--scenes", "1", "--top1-scenes", "0", "--physical-methods", "mask_geometry",
                       "--threads", "1", "--precision", "fp32", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["pipeline"] == {"collision_check": True, "max_instances": 12, "width_margin_m": 0.015,
                                   "refine_width": True}
    trials = figures["physical_mask_geometry"]
    assert trials["scenes"] == 1 and sum(trials["outcomes"].values()) == 1
    # the host's speed reference, timed before and after the pipeline, and the total in units of it
    reference = figures["host_reference"]
    assert reference["weights"].endswith("grasp_net_context.pt") and reference["ms_per_crop"]["n"] == 60
    assert trials["total_per_reference_crop"] == pytest.approx(
        trials["latency_ms"]["total"]["median"] / reference["ms_per_crop"]["median"])
    latency = trials["latency_ms"]
    assert set(latency) == {"segmentation", "grasp_detection", "matching", "total"}
    assert all(v["n"] == 1 and v["median"] > 0 for v in latency.values())
    assert latency["total"]["median"] >= latency["segmentation"]["median"] + latency["grasp_detection"]["median"]


def test_physical_trials_take_a_folder_of_objects(tmp_path, two_boxes_dir):
    objects = two_boxes_dir
    out = tmp_path / "figures.json"
    assert bench_main(["--no-rectangle", "--scenes", "1", "--top1-scenes", "0", "--physical-methods", "mask_geometry",
                       "--threads", "1", "--precision", "fp32", "--objects-dir", str(objects),
                       "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    # a user's own folder is not cut to the test split
    assert figures["physical_objects"] == {"source": "dir", "objects_dir": str(objects), "split": "all"}
    assert sum(figures["physical_mask_geometry"]["outcomes"].values()) == 1
