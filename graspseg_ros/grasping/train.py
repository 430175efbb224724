"""`graspseg-train-grasps`: train the grasp net on instance-masked depth crops of the physically labelled views.

Every sample is what the detector's instance mode feeds the network (GraspDetector.masked_instance_depth: the depth
of one object, everything else replaced by the fitted table, in a crop_size square window around it) with the GG-CNN
maps of that object's *successful* trials in the crop's coordinates. Samples are augmented with the 8 symmetries of
the square (the map angles transform with them). Checkpoints are state_dict-only (``weights_only=True``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from graspseg_ros.grasping.detector import CropWindow, GraspDetector
from graspseg_ros.grasping.grasp_maps import encode_grasp_maps, load_grasp_view
from graspseg_ros.grasping.model import GraspNet, GraspNetConfig, grasp_loss, normalise_depth, save_model
from graspseg_ros.grasping.rectangles import rectangles_from_array
from graspseg_ros.segmentation_data import list_shards


@dataclass
class Sample:
    depth: np.ndarray  # crop_size^2 float16 metres (before normalisation)
    rectangles: np.ndarray  # (G, 5) successful rectangles in crop pixels


def to_crop(rects: np.ndarray, window: CropWindow) -> np.ndarray:
    """Full-image rectangles (u, v, angle, width, height) -> crop pixel coordinates (inverse of CropWindow.to_full)."""
    out = rects.astype(np.float32).copy()
    s = window.scale
    out[:, 0] = (rects[:, 0] - window.x0 + 0.5) / s - 0.5
    out[:, 1] = (rects[:, 1] - window.y0 + 0.5) / s - 0.5
    out[:, 3:5] = rects[:, 3:5] / s
    return out


def load_samples(root: Path, crop_size: int, min_successes: int = 1, limit: int | None = None) -> list[Sample]:
    """One sample per (view, object with at least ``min_successes`` visible successful trials)."""
    helper = GraspDetector(GraspNet(GraspNetConfig()), crop_size=crop_size, threads=None, warmup_runs=0)
    samples: list[Sample] = []
    for shard, count in list_shards(root):
        for index in range(count):
            stored = load_grasp_view(shard, index)
            view, labels = stored.view, stored.labels
            intr = view.intrinsics
            for label in np.unique(labels.labels):
                keep = labels.success & labels.visible & (labels.labels == label)
                if keep.sum() < min_successes or not np.any(view.instances == label):
                    continue
                try:
                    crop, window = helper.masked_instance_depth(view.depth, view.instances.astype(np.int32),
                                                                int(label), intr)
                except ValueError:
                    continue
                samples.append(Sample(crop.astype(np.float16), to_crop(labels.rectangles[keep], window)))
                if limit is not None and len(samples) >= limit:
                    return samples
    return samples


def symmetry(depth: np.ndarray, maps: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Apply symmetry k (0..7) of the square to a depth crop and its (quality, cos2, sin2, width) maps.

    Transpose swaps u and v: theta -> pi/2 - theta, so cos 2theta -> -cos 2theta, sin 2theta unchanged. A flip of
    the columns or of the rows maps theta -> pi - theta or -theta: sin 2theta changes sign.
    """
    d, m = depth, maps.copy()
    if k & 1:
        d, m = d.T, m.transpose(0, 2, 1).copy()
        m[1] = -m[1]
    if k & 2:
        d, m = d[:, ::-1], m[:, :, ::-1].copy()
        m[2] = -m[2]
    if k & 4:
        d, m = d[::-1, :], m[:, ::-1, :].copy()
        m[2] = -m[2]
    return np.ascontiguousarray(d), np.ascontiguousarray(m)


def make_batch(samples: list[Sample], indices: np.ndarray, crop_size: int, max_width_px: float,
               rng: np.random.Generator) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    xs, ys = [], []
    for i in indices:
        sample = samples[int(i)]
        maps = encode_grasp_maps(rectangles_from_array(sample.rectangles), (crop_size, crop_size), max_width_px)
        depth, stacked = symmetry(sample.depth.astype(np.float32), maps.stack(), int(rng.integers(8)))
        xs.append(normalise_depth(depth))
        ys.append(stacked)
    x = torch.from_numpy(np.stack(xs)[:, None].astype(np.float32))
    y = torch.from_numpy(np.stack(ys).astype(np.float32))
    return x, (y[:, 0:1], y[:, 1:2], y[:, 2:3], y[:, 3:4])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=Path, default=Path("data/grasps/train"))
    parser.add_argument("--out", type=Path, default=Path("weights/grasp_net.pt"))
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--minutes", type=float, default=0.0)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--crop-size", type=int, default=224)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=None, help="use at most this many samples")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

    started = time.monotonic()
    samples = load_samples(args.train, args.crop_size, limit=args.limit)
    if not samples:
        print(f"no training samples with successful grasps under {args.train}", file=sys.stderr)
        return 1
    print(f"{len(samples)} object crops with {sum(len(s.rectangles) for s in samples)} successful grasps, loaded in "
          f"{time.monotonic() - started:.0f} s", flush=True)
    config = GraspNetConfig()
    model = GraspNet(config).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    progress = None
    if not args.no_progress:
        from tqdm import tqdm
        progress = tqdm(total=args.steps, unit="step", dynamic_ncols=True)
    running: dict[str, float] = {}
    train_started = time.monotonic()
    step = 0
    while step < args.steps:
        if args.minutes and time.monotonic() - train_started > 60 * args.minutes:
            print(f"time limit reached at step {step}")
            break
        for group in optimizer.param_groups:
            group["lr"] = args.lr * 0.5 * (1 + math.cos(math.pi * step / args.steps))
        x, target = make_batch(samples, rng.integers(0, len(samples), args.batch), args.crop_size,
                               config.max_width_px, rng)
        terms = grasp_loss(model(x), target)
        optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        optimizer.step()
        step += 1
        for name, value in terms._asdict().items():
            value = float(value.detach()) if torch.is_tensor(value) else float(value)
            running[name] = 0.98 * running.get(name, value) + 0.02 * value
        if progress is not None:
            progress.update(1)
            progress.set_postfix({k: f"{v:.4f}" for k, v in running.items()})
        elif step % 100 == 0:
            print(f"step {step}: " + ", ".join(f"{k} {v:.4f}" for k, v in running.items()), flush=True)
    if progress is not None:
        progress.close()
    minutes = (time.monotonic() - train_started) / 60
    metadata = {"steps": step, "batch": args.batch, "lr": args.lr, "crop_size": args.crop_size,
                "samples": len(samples), "train_data": str(args.train), "train_minutes": minutes,
                "final_loss": {k: float(v) for k, v in running.items()}, "seed": args.seed,
                "command": "graspseg-train-grasps " + " ".join(argv if argv is not None else sys.argv[1:])}
    save_model(args.out, model.eval(), metadata)
    print(json.dumps({"steps": step, "minutes": minutes, "samples": len(samples), "out": str(args.out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
