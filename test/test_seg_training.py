"""A few-step smoke run of the training command on a tiny generated data set (the real run is documented in
weights/README.md); the checkpoint it writes loads with weights_only=True and drives the segmenter."""
from __future__ import annotations

import json

import numpy as np
import torch

from graspseg_ros.segmentation.model import load_model
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.train import main as train_main
from sim_bridge.datasets.uois import generate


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


def test_resample_batch_is_nearest_and_keeps_dtypes():
    from graspseg_ros.segmentation.train import resample_batch

    h, w = 8, 12
    labels = torch.arange(h * w, dtype=torch.int64).reshape(1, h, w)
    batch = {"xyz": torch.rand(1, 3, h, w), "semantic": labels % 3, "instances": labels,
             "offsets": torch.rand(1, 3, h, w), "valid": (labels % 2 == 0), "intrinsics": torch.ones(1, 4)}
    out = resample_batch(batch, (6, 4))
    assert out["xyz"].shape == (1, 3, 4, 6) and out["instances"].shape == (1, 4, 6)
    assert out["instances"].dtype == torch.int64 and out["valid"].dtype == torch.bool
    # a factor of two picks every second pixel: values are copied, never blended
    assert torch.equal(out["instances"], labels[:, ::2, ::2])
    assert torch.equal(out["offsets"], batch["offsets"][:, :, ::2, ::2])
    assert torch.equal(out["valid"], batch["valid"][:, ::2, ::2])
    assert out["intrinsics"] is batch["intrinsics"]  # not a map: left alone
    assert resample_batch(batch, (w, h)) is batch


def test_input_size_trains_for_another_inference_resolution(tmp_path, capsys):
    small = dict(num_scenes=2, views_per_scene=2, width=96, height=64, shard_size=4, workers=1, progress=False)
    generate(tmp_path / "train", seed=0, **small)
    generate(tmp_path / "val", seed=1, split="val", **dict(small, num_scenes=1))
    out = tmp_path / "small.pt"
    common = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "val"), "--out", str(out), "--steps", "2",
              "--batch", "2", "--crop", "full", "--eval-every", "2", "--eval-views", "1", "--base-channels", "8",
              "--depth", "3", "--no-progress", "--threads", "1"]
    assert train_main(common + ["--input-size", "64x48"]) == 0
    meta = load_model(out)[1]
    assert meta["input_size"] == [64, 48] and meta["crop"] == [64, 48]
    # the segmenter runs a checkpoint at the size it was trained for unless told otherwise
    assert FastUOISSegmenter(out, threads=1).inference_size == (64, 48)
    capsys.readouterr()
    for bad in ("60x48", "64", "128x48"):  # not a multiple of 2 ** depth = 8; not WxH; crop 'full' is fine but ...
        if bad == "128x48":
            args = common + ["--input-size", "64x48", "--crop", "128x48"]  # a crop larger than the input
        else:
            args = common + ["--input-size", bad]
        try:
            train_main(args)
        except SystemExit as error:
            assert error.code == 2
        else:
            raise AssertionError(f"{bad!r} was accepted")
        assert "size" in capsys.readouterr().err
