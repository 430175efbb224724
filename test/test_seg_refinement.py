"""The region refinement stage: crops and pasting, the training perturbations, a few training steps, the
``fast_uois_refined`` method through the registry, its checkpoint and what it does with bad input."""
from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from graspseg_ros import registry
from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.perception.frame import Frame
from graspseg_ros.segmentation.methods import FastUOISConfig
from graspseg_ros.segmentation.refined import FastUOISRefinedConfig
from graspseg_ros.segmentation.refinement import (PasteRules, RefinementConfig, RefinementNet, RegionRefiner,
                                                  crop_box, extract_crops, input_channels, load_refiner, paste_masks,
                                                  save_refiner)
from graspseg_ros.segmentation.refinement_data import (add_blobs, cut_blobs, matched_instances, merge_neighbour,
                                                       morphology, perturb_mask, rotate, split_part, translate)
from graspseg_ros.settings import settings_of

TINY = RefinementConfig(crop_size=16, channels=(8, 8), groups=4)


def ellipse_labels(shape=(60, 80)) -> np.ndarray:
    """Three ellipses, the last two touching."""
    rows, cols = np.mgrid[:shape[0], :shape[1]]
    labels = np.zeros(shape, np.int64)
    for k, (cy, cx, ry, rx) in enumerate([(15, 15, 8, 10), (40, 45, 10, 7), (40, 61, 9, 9)], start=1):
        labels[((rows - cy) / ry) ** 2 + ((cols - cx) / rx) ** 2 <= 1] = k
    return labels


def plane_cloud(shape=(60, 80), z=0.8) -> np.ndarray:
    rows, cols = np.mgrid[:shape[0], :shape[1]].astype(np.float32)
    return np.stack([(cols - shape[1] / 2) * z / 100, (rows - shape[0] / 2) * z / 100,
                     np.full(shape, z, np.float32)], axis=2).astype(np.float32)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# ------------------------------------------------------------------------------------------------- crops
def test_crop_and_paste_round_trip_gives_the_labels_back():
    labels = ellipse_labels()
    xyz = plane_cloud()
    rgb = np.zeros(labels.shape + (3,), np.uint8)
    config = RefinementConfig()
    inputs, ids, boxes = extract_crops(config, labels, xyz, rgb)
    assert ids == [1, 2, 3] and inputs.shape == (3, config.in_channels, 64, 64)
    assert input_channels(config)[-1] == "mask" and inputs[:, input_channels(config).index("rgb_flag")].min() == 1
    box = boxes[0]  # square, centred on the mask's box, padded by 30 % of its longer side per side
    assert box.side == int(np.ceil(21 * 1.6)) and box.x0 <= 5 and box.x0 + box.side >= 26
    masks = inputs[:, -1]
    # a net that returns the mask it was given changes nothing: exact with the edge detail put back ...
    out, info = paste_masks(labels, ids, boxes, masks, PasteRules(), masks)
    assert np.array_equal(out, labels) and info.refined == 3 and info.kept_initial == 0
    # ... and close without it (the crop resampling blurs the edges a little)
    coarse, _ = paste_masks(labels, ids, boxes, masks, PasteRules())
    assert all(iou(coarse == k, labels == k) > 0.9 for k in ids)


def test_crop_windows_reach_outside_the_image_and_pad():
    labels = np.zeros((40, 40), np.int64)
    labels[:6, :6] = 1  # in the corner: the window sticks out of the image
    config = RefinementConfig()
    inputs, ids, boxes = extract_crops(config, labels, plane_cloud((40, 40)), None)
    assert boxes[0].x0 < 0 and boxes[0].y0 < 0 and boxes[0].side == config.min_crop_px
    valid = inputs[0, input_channels(config).index("valid")]
    assert valid[0, 0] == 0 and valid[-1, -1] == 1  # outside the image: no point
    assert inputs[0, :4].max() == 0  # no colour: colour and flag channels 0
    mask = inputs[0, -1]
    out, _ = paste_masks(labels, ids, boxes, mask[None], PasteRules(), mask[None])
    assert np.array_equal(out, labels)


def test_overlaps_go_to_the_more_probable_instance_and_bad_masks_keep_the_initial():
    labels = ellipse_labels()
    config = RefinementConfig()
    inputs, ids, boxes = extract_crops(config, labels, plane_cloud(), None)
    masks = inputs[:, -1].copy()
    grown = masks.copy()
    grown[1] = np.where(F.max_pool2d(torch.from_numpy(masks[1:2]), 15, 1, 7)[0].numpy() > 0.5, 0.9, 0.0)
    out, info = paste_masks(labels, ids, boxes, grown, PasteRules(min_iou=0.0, min_kept=0.0))
    # instance 2 grew into instance 3: it takes the pixels where its probability (0.9) beats 3's mask
    assert (out == 2).sum() > (labels == 2).sum() and (out == 3).sum() < (labels == 3).sum()
    assert info.refined == 3
    gone = masks.copy()
    gone[0] = 0.0  # the refiner lost instance 1 entirely
    moved = np.roll(masks[2], 40, axis=1)  # and put instance 3 somewhere else
    gone[2] = moved
    out, info = paste_masks(labels, ids, boxes, gone, PasteRules(), masks)
    assert np.array_equal(out == 1, labels == 1) and np.array_equal(out == 3, labels == 3)
    assert info.kept_initial == 2 and info.refined == 1


def test_refined_masks_that_overlap_strongly_merge():
    labels = np.zeros((40, 60), np.int64)
    labels[10:30, 10:28] = 1
    labels[10:30, 28:50] = 2  # one object split in two
    config = RefinementConfig()
    inputs, ids, boxes = extract_crops(config, labels, plane_cloud((40, 60)), None)
    whole = (labels > 0).astype(np.float32)
    from graspseg_ros.segmentation.refinement import crop_mask

    probabilities = np.stack([crop_mask(whole, box, config.crop_size) for box in boxes])
    rules = PasteRules(min_iou=0.0, merge_overlap=0.4)
    out, info = paste_masks(labels, ids, boxes, probabilities, rules)
    assert info.merged == 1 and out.max() == 1 and iou(out == 1, labels > 0) > 0.9
    split, info = paste_masks(labels, ids, boxes, probabilities, dataclasses.replace(rules, merge_overlap=0.0))
    assert info.merged == 0 and split.max() == 2


# ------------------------------------------------------------------------------------------------- perturbations
@pytest.mark.parametrize("perturb", [translate, rotate, add_blobs, cut_blobs, morphology, split_part])
def test_perturbations_change_a_mask_but_keep_it_near(perturb):
    labels = ellipse_labels((120, 160)) * 0
    rows, cols = np.mgrid[:120, :160]
    mask = ((rows - 60) / 25.0) ** 2 + ((cols - 80) / 15.0) ** 2 <= 1
    labels[mask] = 1
    changed = 0
    for seed in range(8):
        out = perturb(mask, np.random.default_rng(seed))
        assert out.dtype == bool and out.shape == mask.shape
        assert iou(out, mask) > 0.2, seed  # still about the object
        ys, xs = np.nonzero(out)
        assert abs(ys.mean() - 60) < 20 and abs(xs.mean() - 80) < 15
        changed += not np.array_equal(out, mask)
    assert changed >= 6


def test_merge_neighbour_takes_part_of_a_touching_instance_only():
    labels = ellipse_labels()
    rng = np.random.default_rng(0)
    out = merge_neighbour(labels == 2, rng, labels, 2)
    extra = out & ~(labels == 2)
    assert extra.any() and (labels[extra] == 3).all() and extra.sum() < (labels == 3).sum()
    alone = merge_neighbour(labels == 1, rng, labels, 1)  # instance 1 has no neighbour: unchanged
    assert np.array_equal(alone, labels == 1)


def test_split_part_keeps_a_piece_and_perturb_mask_stays_on_the_instance():
    labels = ellipse_labels()
    for seed in range(5):
        piece = split_part(labels == 2, np.random.default_rng(seed))
        assert piece.any() and not (piece & (labels != 2)).any() and piece.sum() < (labels == 2).sum()
        mask, applied = perturb_mask(labels, 2, np.random.default_rng(seed))
        assert (mask & (labels == 2)).any() and 1 <= len(applied) <= 3 or applied == []


def test_segmenter_masks_are_matched_to_the_instance_they_mostly_cover():
    truth = ellipse_labels()
    found = np.zeros_like(truth)
    found[truth == 2] = 5
    found[truth == 3] = 5  # merged: mostly 2 or 3
    found[:5, :5] = 7  # on the table: no instance
    pairs = matched_instances(found, truth)
    assert [p[0] for p in pairs] == [5] and pairs[0][1] in (2, 3)


# ------------------------------------------------------------------------------------------------- the net
def synthetic_batch(config: RefinementConfig, rng: np.random.Generator, count: int):
    """Discs whose initial masks are shifted copies; the colour marks the true disc."""
    size = config.crop_size
    rows, cols = np.mgrid[:size, :size]
    inputs = np.zeros((count, config.in_channels, size, size), np.float32)
    targets = np.zeros((count, size, size), np.float32)
    for i in range(count):
        cy, cx, r = rng.uniform(5, size - 5, 2).tolist() + [rng.uniform(3, 5)]
        disc = (rows - cy) ** 2 + (cols - cx) ** 2 <= r * r
        dy, dx = rng.integers(-3, 4, 2)
        inputs[i, :3] = np.where(disc, 1.5, -1.0)
        inputs[i, 3] = 1.0
        inputs[i, -2] = 1.0
        inputs[i, -1] = np.roll(disc, (dy, dx), axis=(0, 1))
        targets[i] = disc
    return torch.from_numpy(inputs), torch.from_numpy(targets)


def test_a_tiny_net_learns_to_fix_masks():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    net = RefinementNet(TINY)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
    x_val, y_val = synthetic_batch(TINY, np.random.default_rng(99), 32)

    def val_loss() -> float:
        with torch.no_grad():
            return float(F.binary_cross_entropy_with_logits(net(x_val)[:, 0], y_val))

    before = val_loss()
    for _ in range(40):
        x, y = synthetic_batch(TINY, rng, 16)
        loss = F.binary_cross_entropy_with_logits(net(x)[:, 0], y)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert val_loss() < 0.6 * before
    with pytest.raises(ValueError, match="expected input"):
        net(torch.zeros(1, 3, 16, 16))


def test_checkpoint_loads_with_weights_only(tmp_path):
    net = RefinementNet(TINY)
    path = tmp_path / "refiner.pt"
    save_refiner(path, net, {"command": "test", "scores": {"refined_iou": 0.5}})
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"state_dict", "config", "metadata"} and tuple(raw["config"]["channels"]) == (8, 8)
    loaded, meta = load_refiner(path)
    assert loaded.config == TINY and meta["scores"]["refined_iou"] == 0.5
    x = torch.randn(2, TINY.in_channels, 16, 16)
    with torch.no_grad():
        assert torch.allclose(net.eval()(x), loaded(x))


# ------------------------------------------------------------------------------------------------- the method
def synthetic_frame(with_rgb: bool) -> Frame:
    """A table 0.7 m below the camera with three boxes on it, each its own colour."""
    intrinsics = CameraIntrinsics(160, 120, 150.0, 150.0, 79.5, 59.5)
    depth = np.full((120, 160), 0.7, np.float32)
    rgb = np.full((120, 160, 3), 120, np.uint8)
    for (r0, r1, c0, c1), colour in zip([(30, 55, 30, 60), (60, 90, 80, 105), (25, 50, 110, 140)],
                                        [(200, 40, 40), (40, 200, 40), (40, 40, 200)]):
        depth[r0:r1, c0:c1] = 0.64
        rgb[r0:r1, c0:c1] = colour
    return Frame(depth, intrinsics, rgb if with_rgb else None)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    folder = tmp_path_factory.mktemp("refiner")
    torch.manual_seed(1)
    paths = {}
    for name, config in (("flag", RefinementConfig(channels=(8, 16))),
                         ("colour_only", RefinementConfig(channels=(8, 16), rgb_flag=False))):
        paths[name] = folder / f"{name}.pt"
        save_refiner(paths[name], RefinementNet(config))
    return paths


def build(weights, **extra):
    values = {"segmentation.method": "fast_uois_refined", "segmentation.refiner_weights": str(weights),
              "segmentation.threads": 1, "segmentation.precision": "fp32", "segmentation.network_graph": "eager"}
    values.update({f"segmentation.{k}": v for k, v in extra.items()})
    return registry.choice("segmentation", values).build()


def test_the_config_reuses_every_fast_uois_setting():
    base = {i.name: i for i in settings_of(FastUOISConfig)}
    mine = {i.name: i for i in settings_of(FastUOISRefinedConfig)}
    assert all(mine[n].default == base[n].default and mine[n].kind is base[n].kind for n in base)
    assert {"refiner_weights", "refine_min_iou"} <= set(mine) - set(base)
    registry.stage_settings("segmentation")  # shared fields agree between the methods
    with pytest.raises(ValueError, match="refine_min_iou"):
        registry.choice("segmentation", {"segmentation.method": "fast_uois_refined",
                                         "segmentation.refine_min_iou": 1.5})


def test_the_method_refines_a_frame_with_and_without_colour(checkpoints, restore_torch_threads):
    segmenter = build(checkpoints["flag"])
    plain = segmenter.base.segment_frame(synthetic_frame(True))
    for with_rgb in (True, False):
        result = segmenter.segment_frame(synthetic_frame(with_rgb))
        assert result.labels.shape == (120, 160) and result.labels.dtype == np.uint16
        t = result.timings
        assert t["refinement"] > 0 and t["total"] >= t["refinement"] + t["network"]
        assert result.info["refined"] + result.info["kept_initial"] == plain.num_instances > 0
        assert result.num_instances == int(result.labels.max())
        # Fast UOIS's stage and counts are untouched
        assert {"num_seeds", "num_modes", "num_votes"} <= set(result.info)


def test_without_colour_a_colour_only_refiner_leaves_fast_uois_alone_and_says_so_once(checkpoints, caplog,
                                                                                    restore_torch_threads):
    segmenter = build(checkpoints["colour_only"])
    assert any("needs colour" in note for note in segmenter.notes)
    frame = synthetic_frame(False)
    plain = segmenter.base.segment_frame(frame)
    with caplog.at_level(logging.WARNING, logger="graspseg_ros.segmentation.refined"):
        first = segmenter.segment_frame(frame)
        second = segmenter.segment_frame(frame)
    assert np.array_equal(first.labels, plain.labels) and np.array_equal(second.labels, plain.labels)
    assert "refinement" in first.timings and "refined" not in first.info
    assert sum("no colour" in r.getMessage() for r in caplog.records) == 1
    # with depth-only refinement switched off a flag-trained refiner does the same
    off = build(checkpoints["flag"], refine_depth_only=False)
    assert np.array_equal(off.segment_frame(frame).labels, plain.labels)


def test_bad_input_gives_the_initial_result(checkpoints, restore_torch_threads):
    refiner = RegionRefiner(checkpoints["flag"])
    labels = ellipse_labels()
    xyz = plane_cloud()
    rgb = np.zeros(labels.shape + (3,), np.uint8)
    empty = refiner.refine(np.zeros_like(labels), xyz, rgb)
    assert not empty.refined and not empty.labels.any() and empty.note == "nothing to refine"
    nan = refiner.refine(labels, np.full(xyz.shape, np.nan, np.float32), rgb)
    assert not nan.refined and np.array_equal(nan.labels, labels) and "valid point" in nan.note
    for bad in (rgb[..., :1], rgb[:, :-1], rgb.astype(np.float32), np.zeros(labels.shape + (4,), np.uint8), "rgb"):
        out = refiner.refine(labels, xyz, bad)
        assert not out.refined and np.array_equal(out.labels, labels) and "colour" in out.note
    with pytest.raises(ValueError, match="does not match"):
        refiner.refine(labels, xyz[:10], rgb)
    # through the method: an all-NaN depth image and a frame whose colour has 4 channels
    segmenter = build(checkpoints["flag"])
    frame = synthetic_frame(True)
    nan_frame = Frame(np.full_like(frame.depth_m, np.nan), frame.intrinsics, frame.rgb)
    assert segmenter.segment_frame(nan_frame).labels.shape == (120, 160)
    rgba = Frame(frame.depth_m, frame.intrinsics, np.zeros((120, 160, 4), np.uint8))
    plain = segmenter.base.segment_frame(frame)
    assert np.array_equal(segmenter.segment_frame(rgba).labels, plain.labels)


def test_crop_box_of_an_empty_mask_is_none():
    assert crop_box(np.zeros((5, 5), bool), 0.3, 16) is None


# ------------------------------------------------------------------------------------------------- training and shipped
def test_the_trainer_runs_resumes_and_writes_its_scores(tmp_path, capsys, restore_torch_threads):
    import json

    from graspseg_ros.segmentation.refinement_train import main as train_main
    from sim_bridge.datasets.uois import generate

    small = dict(views_per_scene=1, width=96, height=64, shard_size=2, workers=1, progress=False, save_rgb=True)
    generate(tmp_path / "train", num_scenes=2, seed=0, **small)
    generate(tmp_path / "val", num_scenes=2, seed=1, split="val", **small)
    out = tmp_path / "refiner.pt"
    args = ["--train", str(tmp_path / "train"), "--val", str(tmp_path / "val"), "--out", str(out), "--batch", "4",
            "--val-examples", "6", "--crop-size", "16", "--channels", "8", "8", "--threads", "1", "--no-progress"]
    assert train_main(args + ["--steps", "4", "--eval-every", "2"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 4 and 0 <= summary["last_val"]["refined_iou"] <= 1
    assert {"seg_initial_iou", "refined_iou_no_colour"} <= set(summary["last_val"])
    model, meta = load_refiner(out)
    assert meta["command"].startswith("graspseg-train-refiner") and meta["train_views"] == 2 and "val" in meta
    assert model.config.crop_size == 16 and model.config.depth_only
    assert train_main(args + ["--steps", "6", "--eval-every", "3", "--resume"]) == 0
    assert load_refiner(out.with_suffix(".last.pt"))[1]["steps"] == 6


def test_the_shipped_refiner_keeps_sim_scenes_as_good(restore_torch_threads):
    """The shipped weights load with weights_only=True, say how they were made and refine held-out sim scenes
    (test-split objects, with colour) without losing overlap F (the comparison on more scenes: weights/README.md)."""
    from graspseg_ros.paths import weights_file
    from graspseg_ros.segmentation.data import decode_depth
    from graspseg_ros.segmentation.metrics import evaluate
    from sim_bridge.datasets.uois import GenerationParams, SceneRenderer

    raw = torch.load(weights_file("region_refiner.pt"), weights_only=True)
    assert raw["metadata"]["steps"] > 0 and "graspseg-train-refiner" in raw["metadata"]["command"]
    params = GenerationParams(num_scenes=4, views_per_scene=1, width=320, height=240, seed=4242, split="test",
                              shard_size=1, save_rgb=True)
    renderer = SceneRenderer(params)
    try:
        views = [renderer.render_scene(scene)[0] for scene in range(4)]
    finally:
        renderer.close()
    base = registry.choice("segmentation", {"segmentation.threads": 1}).build()
    refined = registry.choice("segmentation", {"segmentation.method": "fast_uois_refined",
                                               "segmentation.threads": 1}).build()
    before, after = [], []
    for view in views:
        frame = Frame(decode_depth(view["depth"]), renderer.intrinsics, view["rgb"])
        truth = view["instances"].astype(np.int64)
        before.append(evaluate(base.segment_frame(frame).labels.astype(np.int64), truth)["overlap_F"])
        after.append(evaluate(refined.segment_frame(frame).labels.astype(np.int64), truth)["overlap_F"])
    assert np.mean(after) >= np.mean(before) - 0.01 and min(np.subtract(after, before)) > -0.05, (before, after)
