"""A few-step smoke run of the training command on a tiny generated data set (the real run is documented in
weights/README.md); the checkpoint it writes loads with weights_only=True and drives the segmenter."""
from __future__ import annotations

import json

import numpy as np
import torch

from graspseg_ros.segmentation.model import load_model
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.train import main as train_main
from sim_bridge.uois_data import generate


def test_training_smoke_run_writes_a_loadable_checkpoint(tmp_path, capsys):
    small = dict(num_scenes=4, views_per_scene=2, width=96, height=64, shard_size=4, workers=1, progress=False)
    generate(tmp_path / "train", seed=0, **small)
    generate(tmp_path / "val", seed=1, split="val", **dict(small, num_scenes=2))
    out = tmp_path / "fu.pt"
    code = train_main(["--train", str(tmp_path / "train"), "--val", str(tmp_path / "val"), "--out", str(out),
                       "--steps", "4", "--batch", "2", "--crop", "64x48", "--eval-every", "2", "--eval-views", "2",
                       "--base-channels", "8", "--depth", "3", "--no-progress", "--threads", "1"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 4
    checkpoint = torch.load(out, weights_only=True)
    assert set(checkpoint) == {"state_dict", "config", "metadata"}
    model, meta = load_model(out)
    assert meta["steps"] in (2, 4) and meta["input_size"] == [96, 64] and len(meta["history"]) >= 1
    assert "val" in meta and 0.0 <= meta["val"]["overlap_F"] <= 1.0
    result = FastUOISSegmenter(model, inference_size=(96, 64), threads=1).segment(
        np.full((64, 96, 3), 0.5, np.float32))
    assert result.labels.shape == (64, 96)
    # resume continues from the last checkpoint
    assert train_main(["--train", str(tmp_path / "train"), "--val", str(tmp_path / "val"), "--out", str(out),
                       "--steps", "6", "--batch", "2", "--crop", "64x48", "--eval-every", "3", "--eval-views", "1",
                       "--base-channels", "8", "--depth", "3", "--no-progress", "--threads", "1", "--resume"]) == 0
    assert load_model(out.with_suffix(".last.pt"))[1]["steps"] == 6
