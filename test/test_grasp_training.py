"""A few-step smoke run of the grasp-net training on a tiny labelled set, and the crop/augmentation maths it uses."""
from __future__ import annotations

import json
import math

import numpy as np
import torch

from graspseg_ros.grasping.detector import CropWindow
from graspseg_ros.grasping.grasp_maps import encode_grasp_maps
from graspseg_ros.grasping.model import load_model
from graspseg_ros.grasping.rectangles import GraspRectangle
from graspseg_ros.grasping.train import main as train_main
from graspseg_ros.grasping.train import symmetry, to_crop
from sim_bridge.grasp_labels import CandidateParams, GraspSceneRandomization, generate
from sim_bridge.objects import box_urdf

BOX_URDF = box_urdf((0.04, 0.08, 0.05))


def test_to_crop_inverts_the_window_mapping():
    window = CropWindow(x0=100, y0=50, side=448, crop_size=224)
    rect = np.array([[300.0, 200.0, 0.3, 60.0, 20.0]])
    crop = to_crop(rect, window)
    u, v = window.to_full(crop[0, 0], crop[0, 1])
    assert np.allclose((u, v), (300.0, 200.0))
    assert np.allclose(crop[0, 3:], [30.0, 10.0]) and crop[0, 2] == np.float32(0.3)


def test_symmetries_transform_the_angle_maps_consistently():
    rect = GraspRectangle(40.0, 20.0, 0.4, 30.0, 10.0)
    maps = encode_grasp_maps([rect], (64, 64)).stack()
    depth = np.zeros((64, 64), np.float32)
    for k in range(8):
        _, m = symmetry(depth, maps, k)
        # the re-encoded rectangle of the transformed image must give the same maps
        u, v, a = rect.u, rect.v, rect.angle
        if k & 1:
            u, v, a = v, u, math.pi / 2 - a
        if k & 2:
            u, a = 63 - u, math.pi - a
        if k & 4:
            v, a = 63 - v, -a
        expected = encode_grasp_maps([GraspRectangle(u, v, a, 30.0, 10.0)], (64, 64)).stack()
        assert np.abs(m - expected).max() < 1e-5, k


def test_training_smoke_run_writes_a_loadable_checkpoint(tmp_path, capsys):
    objects = tmp_path / "objects"
    objects.mkdir()
    (objects / "box.urdf").write_text(BOX_URDF)
    generate(tmp_path / "train", num_scenes=2, views_per_scene=1, width=160, height=120, seed=1, shard_size=1,
             split="all", source="dir", objects_dir=str(objects), workers=1, progress=False,
             randomization=GraspSceneRandomization(num_objects=(1, 1), pile_probability=0.0, object_scale=(1.0, 1.0),
                                                   settle_time=0.5),
             candidates=CandidateParams(antipodal_per_object=6, perturbed_per_object=2, random_per_object=2))
    out = tmp_path / "g.pt"
    assert train_main(["--train", str(tmp_path / "train"), "--out", str(out), "--steps", "2", "--batch", "2",
                       "--crop-size", "64", "--threads", "1", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 2 and summary["samples"] >= 1
    assert set(torch.load(out, weights_only=True)) == {"state_dict", "config", "metadata"}
    model, meta = load_model(out)
    assert meta["steps"] == 2 and meta["crop_size"] == 64
