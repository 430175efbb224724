"""A few-step smoke run of the grasp-net training on a tiny labelled set, and the crop/augmentation maths it uses."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from graspseg_ros.grasping.detector import CropWindow
from graspseg_ros.grasping.grasp_maps import angle_bin_of, rectangle_mask
from graspseg_ros.grasping.model import load_model
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.grasping.train import main as train_main
from graspseg_ros.grasping.train import Sample, make_batch, symmetry, to_crop


def test_to_crop_inverts_the_window_mapping():
    window = CropWindow(x0=100, y0=50, side=448, crop_size=224)
    rect = np.array([[300.0, 200.0, 0.3, 60.0, 20.0]])
    crop = to_crop(rect, window)
    u, v = window.to_full(crop[0, 0], crop[0, 1])
    assert np.allclose((u, v), (300.0, 200.0))
    assert np.allclose(crop[0, 3:], [30.0, 10.0]) and crop[0, 2] == np.float32(0.3)


def test_symmetries_move_rectangles_with_the_image():
    rect = GraspRectangle(40.0, 20.0, 0.4, 30.0, 10.0)
    drawn = rectangle_mask(rect, (64, 64)).astype(np.float32)  # the rectangle painted into the "depth" image
    for k in range(8):
        image, rects = symmetry(drawn, rect.as_array()[None], k)
        moved = GraspRectangle(*rects[0])
        # the transformed rectangle covers exactly the transformed painting (position and angle)
        assert np.array_equal(rectangle_mask(moved, (64, 64)), image > 0.5), k
        assert (moved.width, moved.height) == (30.0, 10.0)
    with pytest.raises(ValueError, match="square"):
        symmetry(np.zeros((4, 6), np.float32), rect.as_array()[None], 1)


def test_batches_carry_angle_classes_that_agree_with_the_maps():
    rects = np.array([[32.0, 30.0, 0.3, 24.0, 8.0], [20.0, 40.0, -1.2, 18.0, 8.0]], np.float32)
    samples = [Sample(np.zeros((64, 64), np.float16), rects)]
    x, targets = make_batch(samples, np.array([0, 0, 0]), 64, 150.0, np.random.default_rng(0), angle_bins=12)
    assert x.shape == (3, 1, 64, 64) and len(targets) == 5 and targets[4].shape == (3, 12, 64, 64)
    quality, cos2, sin2, _, classes = (t.numpy() for t in targets)
    # every grasp pixel is positive in one class at least, nothing else is
    assert np.array_equal(classes.max(axis=1) > 0, quality[:, 0] > 0)
    # the class of a pixel holds the angle of its cos 2θ / sin 2θ (the pixels of the rectangle drawn last)
    b, r, c = np.argwhere(quality[:, 0] > 0)[0]
    angle = 0.5 * np.arctan2(sin2[b, 0, r, c], cos2[b, 0, r, c])
    assert classes[b, angle_bin_of(angle, 12), r, c] == 1.0
    _, plain = make_batch(samples, np.array([0]), 64, 150.0, np.random.default_rng(0))
    assert len(plain) == 4


def test_training_smoke_run_writes_a_loadable_checkpoint(tmp_path, capsys, one_box_grasp_labels):
    one_box_grasp_labels(tmp_path / "train")
    out = tmp_path / "g.pt"
    common = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "train"), "--out", str(out), "--batch", "2",
              "--crop-size", "64", "--threads", "1", "--no-progress", "--eval-every", "2"]
    assert train_main(common + ["--steps", "2"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 2 and summary["samples"] >= 1 and 0.0 <= summary["best_val_top1"] <= 1.0
    assert set(torch.load(out, weights_only=True)) == {"state_dict", "config", "metadata"}
    model, meta = load_model(out)
    assert meta["steps"] == 2 and meta["crop_size"] == 64 and model.config.angle_bins == 12
    assert meta["history"][0]["step"] == 2 and "top1" in meta["val"]
    # resume continues the run from <out>.last.pt; --angle-bins 0 trains the GR-ConvNet form
    assert train_main(common + ["--steps", "3", "--resume"]) == 0
    assert load_model(out.with_suffix(".last.pt"))[1]["steps"] == 3
    plain = tmp_path / "plain.pt"
    assert train_main(common[:4] + ["--out", str(plain)] + common[6:] + ["--steps", "1", "--angle-bins", "0",
                                                                          "--quality-loss", "smooth_l1"]) == 0
    assert load_model(plain)[0].config.angle_bins == 0


def test_distillation_smoke_run_trains_a_smaller_student(tmp_path, capsys, one_box_grasp_labels):
    one_box_grasp_labels(tmp_path / "train")
    teacher = tmp_path / "teacher.pt"
    common = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "missing"), "--batch", "2",
              "--crop-size", "64", "--threads", "1", "--no-progress", "--steps", "2"]
    assert train_main(common + ["--out", str(teacher)]) == 0
    student = tmp_path / "student.pt"
    assert train_main(common + ["--out", str(student), "--teacher", str(teacher), "--channels", "8", "16", "32", "64",
                                "--num-residual", "3", "--distill-weight", "2"]) == 0
    model, meta = load_model(student)
    assert model.config.channels == (8, 16, 32, 64) and model.config.num_residual == 3
    assert meta["teacher"] == str(teacher) and meta["distill_weight"] == 2.0
    assert {"distill_quality", "distill_angle", "quality"} <= set(meta["final_loss"])
    capsys.readouterr()
    # refused before any data is read: a teacher of another angle coding, a missing teacher, a bad size
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--teacher", str(teacher), "--angle-bins", "0"]) == 2
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--teacher", str(tmp_path / "none.pt")]) == 2
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--channels", "8", "0", "32", "64"]) == 2
    assert "invalid net size" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_init_fine_tunes_from_a_trained_checkpoint(tmp_path, capsys, one_box_grasp_labels):
    one_box_grasp_labels(tmp_path / "train")
    common = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "missing"), "--batch", "2",
              "--crop-size", "64", "--threads", "1", "--no-progress", "--steps", "1"]
    small = ["--channels", "8", "16", "32", "64", "--num-residual", "3"]
    start = tmp_path / "start.pt"
    assert train_main(common + ["--out", str(start)] + small) == 0
    # a learning rate too small to move the weights: the fine-tuned net is the starting one, of the starting size
    tuned = tmp_path / "tuned.pt"
    assert train_main(common + ["--out", str(tuned), "--init", str(start), "--lr", "1e-12"]) == 0
    fresh = tmp_path / "fresh.pt"
    assert train_main(common + ["--out", str(fresh), "--lr", "1e-12"] + small + ["--seed", "1"]) == 0
    start_model, tuned_model, fresh_model = (load_model(p)[0] for p in (start, tuned, fresh))
    assert tuned_model.config == start_model.config
    assert load_model(tuned)[1]["init"] == str(start)

    def conv_weights(model):
        return [t for name, t in model.state_dict().items() if name.endswith("weight") and t.dim() == 4]

    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(conv_weights(start_model), conv_weights(tuned_model)))
    assert not all(torch.allclose(a, b, atol=1e-6) for a, b in zip(conv_weights(start_model),
                                                                    conv_weights(fresh_model)))
    capsys.readouterr()
    # refused before any data is read: another size, another angle coding, a missing file
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--init", str(start), "--num-residual", "5"]) == 2
    assert "another size" in capsys.readouterr().err
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--init", str(start), "--angle-bins", "0"]) == 2
    assert train_main(common + ["--out", str(tmp_path / "x.pt"), "--init", str(tmp_path / "none.pt")]) == 2
    assert "cannot load the starting weights" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()
