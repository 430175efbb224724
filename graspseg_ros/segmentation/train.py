"""`graspseg-train-uois`: train the Fast UOIS U-Net on the synthetic tabletop views (CPU, resumable).

All four losses of the paper (weighted cross-entropy, centre-offset Huber, clustering over unrolled mean shift,
separation) with weights 3, 5, 1, 1. To fit a 2-core CPU the net trains on random crops of the 320x240 views (the
pixel scale of objects stays that of the inference resolution, the net being fully convolutional) and the data is
kept decompressed in memory after the first pass. Every ``--eval-every`` steps the whole segmenter (network +
adaptive clustering + clean-up) is scored on validation views (overlap / boundary F); the best checkpoint is kept.

Checkpoints are state_dict-only (loadable with ``weights_only=True``) with a metadata dict that says how they were made.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import ConcatDataset

from graspseg_ros.segmentation.losses import LossConfig, total_loss
from graspseg_ros.segmentation.metrics import evaluate, mean_metrics
from graspseg_ros.segmentation.model import SegmentationUNet, UNetConfig, count_parameters, load_model, save_model
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation_data import UOISDataset


def random_crop(batch: dict[str, torch.Tensor], size: tuple[int, int], rng: np.random.Generator) -> dict:
    """The same random (width, height) window of every map in a batch of [B, ..., H, W] tensors."""
    width, height = size
    full_h, full_w = batch["semantic"].shape[-2:]
    if (width, height) == (full_w, full_h):
        return batch
    top = int(rng.integers(0, full_h - height + 1))
    left = int(rng.integers(0, full_w - width + 1))
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor) and value.dim() >= 3 and tuple(value.shape[-2:]) == (full_h, full_w):
            out[key] = value[..., top:top + height, left:left + width].contiguous()
        else:
            out[key] = value
    return out


def collate(items: list[dict]) -> dict[str, torch.Tensor]:
    return {key: torch.stack([item[key] for item in items]) for key in ("xyz", "semantic", "instances", "offsets",
                                                                         "valid")}


def evaluate_segmenter(model: SegmentationUNet, dataset: UOISDataset, count: int, size: tuple[int, int]) -> dict:
    """Mean overlap / boundary P/R/F of the whole segmenter on the first ``count`` views of ``dataset``."""
    model.eval()
    segmenter = FastUOISSegmenter(model, inference_size=size, threads=None, warmup_runs=0)
    results = []
    for index in range(min(count, len(dataset))):
        item = dataset[index]
        xyz = item["xyz"].permute(1, 2, 0).numpy().copy()
        xyz[~item["valid"].numpy()] = np.nan
        labels = segmenter.segment(xyz).labels
        results.append(evaluate(labels.astype(np.int64), item["instances"].numpy()))
    model.train()
    for p in model.parameters():
        p.requires_grad_(True)
    return mean_metrics(results)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=Path, nargs="+", default=[Path("data/uois/train")],
                        help="one or more data set folders (graspseg-gen-uois output)")
    parser.add_argument("--val", type=Path, default=Path("data/uois/val"))
    parser.add_argument("--out", type=Path, default=Path("weights/fast_uois.pt"))
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--minutes", type=float, default=0.0, help="stop after this wall time (0 = no limit)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--crop", default="160x128", help="training crop WxH (multiples of 16), or 'full'")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--loss-weights", default="3,5,1,1", help="semantic, offset, clustering, separation")
    parser.add_argument("--base-channels", type=int, default=16)
    parser.add_argument("--depth", type=int, default=4)
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--eval-views", type=int, default=40)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue from <out>.last.pt")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    weights = tuple(float(w) for w in args.loss_weights.split(","))
    loss_config = LossConfig(weights=weights)  # validates the four weights
    train_set = ConcatDataset([UOISDataset(root, train=True, seed=args.seed, cache_size=10_000) for root in args.train])
    val_set = UOISDataset(args.val, train=False, cache_size=10_000)
    full_h, full_w = train_set[0]["semantic"].shape
    crop = (full_w, full_h) if args.crop == "full" else tuple(int(v) for v in args.crop.lower().split("x"))
    config = UNetConfig(base_channels=args.base_channels, depth=args.depth)
    model = SegmentationUNet(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    last_path = args.out.with_suffix(".last.pt")
    step, best_f, history, elapsed_before = 0, -1.0, [], 0.0
    if args.resume and last_path.exists():
        model, meta = load_model(last_path)
        model.train()
        optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
        step, best_f = int(meta["steps"]), float(meta.get("best_val_f", -1.0))
        history, elapsed_before = list(meta.get("history", [])), float(meta.get("train_seconds", 0.0))
        print(f"resumed from {last_path} at step {step}")
    model.train()
    schedule = lambda s: 0.5 * (1 + math.cos(math.pi * min(s, args.steps) / args.steps))  # cosine to 0
    print(f"model: {count_parameters(model) / 1e6:.2f} M parameters, train {len(train_set)} views, val "
          f"{len(val_set)}, crop {crop[0]}x{crop[1]}, batch {args.batch}, {args.steps} steps", flush=True)

    def metadata(extra: dict) -> dict:
        return {"steps": step, "batch": args.batch, "crop": list(crop), "lr": args.lr, "loss_weights": list(weights),
                "input_size": [full_w, full_h], "train_views": len(train_set), "val_views": len(val_set),
                "train_data": [str(root) for root in args.train], "seed": args.seed, "history": history,
                "train_seconds": elapsed_before + (time.monotonic() - started), "best_val_f": best_f,
                "command": "graspseg-train-uois " + " ".join(argv if argv is not None else sys.argv[1:]), **extra}

    started = time.monotonic()
    progress = None
    if not args.no_progress:
        from tqdm import tqdm
        progress = tqdm(total=args.steps, initial=step, unit="step", dynamic_ncols=True)
    running: dict[str, float] = {}
    order = rng.permutation(len(train_set))
    cursor = 0
    while step < args.steps:
        if args.minutes and (time.monotonic() - started) > args.minutes * 60:
            print(f"time limit of {args.minutes:g} min reached at step {step}")
            break
        if cursor + args.batch > len(order):
            order, cursor = rng.permutation(len(train_set)), 0
        batch = collate([train_set[int(i)] for i in order[cursor:cursor + args.batch]])
        cursor += args.batch
        batch = random_crop(batch, crop, rng)
        for group in optimizer.param_groups:
            group["lr"] = args.lr * schedule(step)
        outputs = model(batch["xyz"])
        targets = {"xyz": batch["xyz"], "semantic": batch["semantic"], "instance": batch["instances"],
                   "offsets": batch["offsets"], "valid": batch["valid"]}
        loss, parts = total_loss(outputs, targets, config=loss_config)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        optimizer.step()
        step += 1
        for key, value in parts.items():
            running[key] = 0.98 * running.get(key, value) + 0.02 * value
        if progress is not None:
            progress.update(1)
            progress.set_postfix({k: f"{v:.3f}" for k, v in running.items()})
        if step % args.eval_every == 0 or step == args.steps:
            scores = evaluate_segmenter(model, val_set, args.eval_views, (full_w, full_h))
            history.append({"step": step, "loss": dict(running), "val": scores,
                            "minutes": (elapsed_before + time.monotonic() - started) / 60})
            line = (f"step {step}: loss {running['total']:.3f}, val overlap F {scores['overlap_F']:.3f}, "
                    f"boundary F {scores['boundary_F']:.3f}")
            (progress.write if progress is not None else print)(line)
            if scores["overlap_F"] > best_f:
                best_f = scores["overlap_F"]
                save_model(args.out, model, metadata={**metadata({}), "val": scores})
            save_model(last_path, model, metadata=metadata({}))
    if progress is not None:
        progress.close()
    save_model(last_path, model, metadata=metadata({}))
    if not args.out.exists():
        save_model(args.out, model, metadata=metadata({}))
    summary = {"steps": step, "minutes": (elapsed_before + time.monotonic() - started) / 60, "best_val_f": best_f}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
