"""The shipped grasp-net checkpoints load with weights_only=True, say how they were made, and grasp a lone box across
its narrow side for most of the ways it can be turned. The benchmark (graspseg-bench-grasping) is the real measure;
this guards against a broken or swapped file (a net that ignores its input gets at most a few of the turns right)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.configs import InstanceGraspConfig, stage_alone
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.methods import DEFAULT_WEIGHTS
from graspseg_ros.grasping.model import load_model
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.paths import weights_file

ALONE = stage_alone(InstanceGraspConfig())  # the net's grasps as they come: no clearance check

# name -> (channels per level, residual blocks, distilled from, fine-tuned from)
SHIPPED = {"grasp_net.pt": ((16, 32, 64, 96), 5, None, None),
           # grasp_net.pt fine-tuned on dense labels
           "grasp_net_dense.pt": ((16, 32, 64, 96), 5, None, "weights/grasp_net.pt"),
           "grasp_net_lite.pt": ((8, 16, 32, 64), 3, "weights/grasp_net.pt", None),
           # grasp_net_lite.pt distilled again, from grasp_net_dense.pt on the dense training labels
           "grasp_net_lite_dense.pt": ((8, 16, 32, 64), 3, "weights/grasp_net_dense.pt", "weights/grasp_net_lite.pt"),
           # grasp_net_dense.pt widened by the two context channels and fine-tuned with them
           "grasp_net_context.pt": ((16, 32, 64, 96), 5, None, "weights/grasp_net_dense.pt"),
           # grasp_net_lite_dense.pt widened the same way and distilled from grasp_net_context.pt
           "grasp_net_lite_context.pt": ((8, 16, 32, 64), 3, "weights/grasp_net_context.pt",
                                         "weights/grasp_net_lite_dense.pt")}
CONTEXT = {"grasp_net_context.pt", "grasp_net_lite_context.pt"}
INTRINSICS = CameraIntrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)


def lone_box(turn_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (m) of a table 0.70 m below a top-down camera with a 3 x 11 x 5 cm box at the image centre (only its
    3 cm side fits the 8 cm hand), that side turned by ``turn_deg`` from image +u; the instance labels; the unit
    vector of the box's narrow side (u, v)."""
    depth = np.full((480, 640), 0.70, np.float32)
    scale = 615.0 / 0.65  # px per metre at the box's top
    corners = cv2.boxPoints(((319.5, 239.5), (0.03 * scale, 0.11 * scale), turn_deg))
    labels = np.zeros((480, 640), np.uint16)
    cv2.fillPoly(labels, [np.round(corners).astype(np.int32)], 1)
    depth[labels == 1] = 0.65
    v, u = np.nonzero(labels)
    spread = np.cov(np.stack([u, v]).astype(np.float64))
    narrow = np.linalg.eigh(spread)[1][:, 0]  # the mask's minor axis (u, v)
    return depth, labels, narrow


@pytest.mark.parametrize("name, flips", [(name, 1) for name in sorted(SHIPPED)] + [(DEFAULT_WEIGHTS, 2)])
def test_shipped_grasp_weights(name, flips):
    channels, residual, teacher, init = SHIPPED[name]
    path = weights_file(name)
    assert set(torch.load(path, weights_only=True)) == {"state_dict", "config", "metadata"}
    model, meta = load_model(path)
    assert model.config.channels == channels and model.config.num_residual == residual
    assert model.config.angle_bins == 12 and meta["crop_size"] == 224 and meta["steps"] > 0
    assert meta.get("teacher") == teacher and meta["label_open_margin_m"] == pytest.approx(0.02)
    assert meta.get("init") == init
    assert model.config.context_channels == (2 if name in CONTEXT else 0)
    if init is not None:
        assert meta["train_data"] == ["data/grasps/train_densest"]
    detector = GraspDetector(GraspNetMaps(path, threads=1, warmup_runs=0, bf16="fp32", test_time_flips=flips), ALONE)
    right = []
    for turn in range(0, 180, 15):
        depth, labels, narrow = lone_box(float(turn))
        grasps = detector.detect_instances(depth, labels, INTRINSICS)[1]
        if not grasps:
            continue
        best = grasps[0].rectangle
        closing = np.array([math.cos(best.angle), math.sin(best.angle)])
        on_box = labels[int(round(best.v)), int(round(best.u))] == 1
        if on_box and abs(float(closing @ narrow)) > math.cos(math.radians(30)):
            right.append(turn)
    # grasp_net.pt: 10 of the 12 turns (not 60 and 75 degrees), grasp_net_lite.pt 11 (not 75)
    assert len(right) >= 9, (name, right)
    # the quality map of the centre crop (the monozone node's Q-MVA; a context net gets empty context channels)
    # peaks on the box
    depth, labels, _ = lone_box(30.0)
    quality = detector.quality_map(depth[128:352, 208:432])
    row, col = np.unravel_index(int(np.argmax(quality)), quality.shape)
    assert labels[128 + row, 208 + col] == 1, (name, row, col)


def test_the_default_is_shipped():
    assert DEFAULT_WEIGHTS in SHIPPED and weights_file(DEFAULT_WEIGHTS).exists()


def box_beside_a_block(turn_deg: float, block_side_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 3.5 x 3.5 cm box 5 cm tall at the image centre (it fits the hand both ways), turned by ``turn_deg``, and a
    block 4 x 10 cm, 12 cm tall, 1 cm beside it in the direction ``turn_deg + block_side_deg`` (0 or 90), too close
    for a finger between them; the labels (box 1, block 2) and the unit vector (u, v) towards the block."""
    depth = np.full((480, 640), 0.70, np.float32)
    labels = np.zeros((480, 640), np.uint16)
    scale = 615.0 / 0.65
    cv2.fillPoly(labels, [np.round(cv2.boxPoints(((319.5, 239.5), (0.035 * scale, 0.035 * scale), turn_deg)))
                          .astype(np.int32)], 1)
    depth[labels == 1] = 0.65
    direction = math.radians(turn_deg + block_side_deg)
    towards = np.array([math.cos(direction), math.sin(direction)])
    offset = (0.035 / 2 + 0.01 + 0.02) * scale
    centre = (319.5 + offset * towards[0], 239.5 + offset * towards[1])
    block = np.zeros_like(labels)
    cv2.fillPoly(block, [np.round(cv2.boxPoints((centre, (0.04 * scale, 0.10 * scale), turn_deg + block_side_deg)))
                         .astype(np.int32)], 1)
    labels[block == 1] = 2
    depth[block == 1] = 0.58
    return depth, labels, towards


def closings_towards_the_block(name: str) -> tuple[int, int]:
    """(top grasps of the box closing within 45 degrees of the block's direction, scenes with a grasp) over 6 turns
    and both sides of the block."""
    detector = GraspDetector(GraspNetMaps(weights_file(name), threads=1, warmup_runs=0, bf16="fp32"), ALONE)
    towards, found = 0, 0
    for turn in range(0, 90, 15):
        for side in (0.0, 90.0):
            depth, labels, direction = box_beside_a_block(float(turn), side)
            grasps = detector.detect_instances(depth, labels, INTRINSICS, [1])[1]
            if grasps:
                found += 1
                best = grasps[0].rectangle
                towards += abs(math.cos(best.angle) * direction[0] + math.sin(best.angle) * direction[1]) > 0.7071
    return towards, found


def test_the_context_net_closes_away_from_a_close_neighbour():
    """What the context channels are for: the net sees the block beside the masked box and keeps its fingers out of
    the 1 cm gap. The net it was fine-tuned from, which sees the box alone, closes into the gap about half the
    time (a square box looks the same both ways)."""
    towards, found = closings_towards_the_block("grasp_net_context.pt")
    assert found == 12 and towards <= 1, (towards, found)
    plain_towards, plain_found = closings_towards_the_block("grasp_net_dense.pt")
    assert plain_towards >= 4, (plain_towards, plain_found)
