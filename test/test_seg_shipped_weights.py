"""The shipped segmentation checkpoints load with weights_only=True, say how they were made, and segment held-out
sim scenes (test-split objects) well above chance. The benchmark (docs/results.md) is the real measure; this
guards against a broken or swapped file."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspseg_ros.paths import weights_file
from graspseg_ros.segmentation.clustering import TUNED_CLUSTERING
from graspseg_ros.segmentation.metrics import evaluate, mean_metrics
from graspseg_ros.segmentation.model import load_model
from graspseg_ros.segmentation.methods import DEFAULT_WEIGHTS
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.table_plane import TablePlaneConfig
from graspseg_benchmarks.segmentation import render_views

# name -> (channels per level, training size, working size, floor on the mean overlap F over the 3 scenes below). The
# nets' mean over 100 held-out scenes is in docs/results.md; three scenes of 1-25 objects vary more, so the floors sit
# well below it and still far above what a broken net gives (near 0).
SHIPPED = {"fast_uois.pt": ((16, 32, 64, 128, 128), [320, 240], (320, 240), 0.75),
           "fast_uois_lite.pt": ((8, 16, 32, 64, 64), [320, 240], (320, 240), 0.70),
           "fast_uois_lowres.pt": ((16, 32, 64, 128, 128), [240, 176], (192, 144), 0.75),
           "fast_uois_household.pt": ((16, 32, 64, 128, 128), [240, 176], (192, 144), 0.75)}


@pytest.fixture(scope="module")
def scenes():
    return render_views(3, (320, 240), 4242, "test", None)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_segmentation_weights(name, scenes):
    channels, trained_at, working_size, floor = SHIPPED[name]
    path = weights_file(name)
    checkpoint = torch.load(path, weights_only=True)
    assert set(checkpoint) == {"state_dict", "config", "metadata"}
    model, meta = load_model(path)
    assert model.config.channels() == channels
    assert meta["input_size"] == trained_at and "command" in meta and meta["steps"] > 0
    segmenter = FastUOISSegmenter(path, clustering=TUNED_CLUSTERING, threads=1, bf16="fp32",
                                  label_upsampling="depth", table_plane=TablePlaneConfig())  # the node's pipeline
    assert segmenter.inference_size == working_size
    scores = [evaluate(segmenter.segment(xyz).labels.astype(np.int64), truth) for xyz, truth in scenes]
    assert mean_metrics(scores)["overlap_F"] >= floor, [s["overlap_F"] for s in scores]


def test_the_default_is_shipped():
    assert DEFAULT_WEIGHTS in SHIPPED and weights_file(DEFAULT_WEIGHTS).exists()
