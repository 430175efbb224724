"""`graspseg-bench-segmentation` runs end to end on two rendered scenes and writes its figures for every clustering
mode (the real run is recorded in docs/results.md)."""
from __future__ import annotations

import json

from graspseg_ros.runtime.precision import use_bf16
from graspseg_benchmarks.segmentation import main as bench_main

MODES = ("adaptive", "adaptive_spaced", "adaptive_tuned", "tuned_depth", "node_default", "distance_300",
         "distance_300_spaced", "distance_300_tuned", "random_300")


def test_every_clustering_mode_is_scored_on_the_same_views(tmp_path):
    out = tmp_path / "segmentation.json"
    assert bench_main(["--scenes", "2", "--sizes", "320x240", "--threads", "1", "--json", str(out)]) == 0
    size = json.loads(out.read_text())["sizes"]["320x240"]
    assert set(size["modes"]) == set(MODES)
    assert size["instances_present"] >= 1
    for mode in MODES:
        metrics = size["modes"][mode]["metrics"]
        assert metrics["num_images"] == 2
        assert 0.0 <= metrics["overlap_F"] <= 1.0 and 0.0 <= metrics["boundary_F"] <= 1.0
    # the trained net on held-out objects: the node's configuration finds most of each object
    assert size["modes"]["adaptive_tuned"]["metrics"]["overlap_F"] > 0.5
    for key in ("adaptive_vs_distance_300", "adaptive_tuned_vs_distance_300_tuned"):
        assert size[f"clustering_speedup_{key}"] > 0
    assert json.loads(out.read_text())["inference_size"] == [192, 144]  # the default weights recommend it
    # float32 (no native bf16) -> the fused graph, as in the node; bf16 runs eagerly
    assert json.loads(out.read_text())["network_graph"] == ("eager" if use_bf16("auto") else "fused")
    # the node's own path, timed separately, segments exactly as the node_default mode
    node = size["node_pipeline"]
    for key in ("overlap_F", "boundary_F", "overlap_P"):
        assert node["metrics"][key] == size["modes"]["node_default"]["metrics"][key]
    assert set(node["stages_ms"]) == {"preprocess", "network", "clustering", "postprocess", "total"}
    assert node["stages_ms"]["total"]["median"] >= node["stages_ms"]["network"]["median"] > 0


def test_inference_size_overrides_the_weights_size(tmp_path, capsys):
    out = tmp_path / "small.json"
    assert bench_main(["--scenes", "1", "--sizes", "320x240", "--threads", "1", "--inference-size", "160x128",
                       "--json", str(out)]) == 0
    assert json.loads(out.read_text())["inference_size"] == [160, 128]
    assert "network at 160x128" in capsys.readouterr().out
    try:
        bench_main(["--inference-size", "160"])
    except SystemExit as error:
        assert error.code == 2
    else:
        raise AssertionError("a size without a height was accepted")
