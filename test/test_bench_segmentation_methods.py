"""`graspseg-bench-segmentation-methods` scores registered methods on the same views, fed as a RealSense driver
feeds the node (16UC1 depth with stereo noise, CameraInfo intrinsics, rgb8)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from graspseg_benchmarks.segmentation_methods import main as bench_main, object_outcomes
from sim_bridge.object_keys import category_of


def test_category_of_keys():
    assert category_of("household/bowl/0003") == "bowl"
    assert category_of("random_urdfs/042") == "random_urdfs"
    assert category_of("dir/cups/a.urdf") == "dir"


def test_object_outcomes_find_whole_and_split_objects():
    gt = np.zeros((10, 20), np.int64)
    gt[:, :10] = 1
    gt[:, 10:] = 2
    pred = np.zeros_like(gt)
    pred[:, :10] = 5  # object 1 found whole
    pred[:5, 10:] = 1  # object 2 cut in two halves
    pred[5:, 10:] = 2
    out = object_outcomes(pred, gt)
    assert out[1] == (1.0, 1)
    assert out[2][0] == pytest.approx(0.5) and out[2][1] == 2
    assert object_outcomes(np.zeros_like(gt), gt)[1] == (0.0, 0)


def test_methods_run_on_the_same_frames_and_write_their_figures(tmp_path):
    out = tmp_path / "methods.json"
    assert bench_main(["--compare", "fast_uois", "--variant", "no_table=segmentation.table_margin_m=0.0",
                       "--source", "mixed", "--scenes", "2", "--size", "320x240", "--threads", "1",
                       "--warmup", "0", "--no-progress", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert set(figures["methods"]) == {"fast_uois", "no_table"} and figures["noise"] == "stereo"
    assert figures["run"]["git_commit"] and figures["run"]["date"]
    for result in figures["methods"].values():
        assert result["metrics"]["num_images"] == 2 and result["frame_ms"]["median"] > 0
        assert set(result["categories"]) <= {"random_urdfs", "primitives"} and result["categories"]
    assert figures["methods"]["fast_uois"]["metrics"]["overlap_F"] > 0.5


def test_bad_arguments_are_refused(capsys):
    with pytest.raises(SystemExit):
        bench_main(["--compare", "no_such_method"])
    with pytest.raises(SystemExit):
        bench_main(["--variant", "broken"])
    with pytest.raises(SystemExit):
        bench_main(["--size", "big"])
