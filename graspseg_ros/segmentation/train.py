"""`graspseg-train-uois`: train the Fast UOIS U-Net on the synthetic tabletop views (CPU, resumable).

All four losses of the paper (`graspseg_ros.segmentation.losses`) with weights 3, 5, 1, 1. To fit a 2-core CPU the
net trains on random crops of the views (the net being fully convolutional, objects keep the pixel scale of the
inference resolution) and the data is kept decompressed in memory after the first pass. Every ``--eval-every`` steps
the whole segmenter is scored on validation views (overlap / boundary F) and the best checkpoint kept; checkpoints
are state_dict-only (``weights_only=True``) with metadata saying how they were made. ``--input-size`` and
``--teacher`` (`graspseg_ros.segmentation.distill`): the flags' help; how the shipped weights were made:
docs/segmentation.md.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import ConcatDataset

from graspseg_ros.segmentation.distill import distillation_loss, shrink_unet
from graspseg_ros.segmentation.losses import LossConfig, total_loss
from graspseg_ros.segmentation.metrics import evaluate, mean_metrics
from graspseg_ros.segmentation.model import SegmentationUNet, UNetConfig, count_parameters, load_model, save_model
from graspseg_ros.segmentation.segmenter import FastUOISSegmenter
from graspseg_ros.segmentation.data import UOISDataset
from graspseg_ros.training_loop import (LoopSettings, TrainingState, add_run_arguments, last_checkpoint_path,
                                        run_training, start_run)

BEST_KEY = "best_val_f"  # metadata key of the best validation overlap F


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


def parse_size(text: str, multiple: int = 1) -> tuple[int, int]:
    """'WxH' -> (W, H): positive multiples of ``multiple`` (the U-Net's: it pads other sizes, and a padded border
    costs accuracy, docs/segmentation.md)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"expected a size WxH, got {text!r}") from None
    if width < 1 or height < 1 or width % multiple or height % multiple:
        raise ValueError(f"size {text!r}: width and height must be positive multiples of {multiple}")
    return width, height


def resample_batch(batch: dict[str, torch.Tensor], size: tuple[int, int]) -> dict[str, torch.Tensor]:
    """Every [B, ..., H, W] map of a batch resampled to ``size = (width, height)`` by nearest neighbour (as the
    segmenter's `resize_cloud` does at inference: no mixed points at object edges; the centre offsets are metric, so
    they carry over unchanged)."""
    width, height = size
    full_h, full_w = batch["semantic"].shape[-2:]
    if (width, height) == (full_w, full_h):
        return batch
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor) and value.dim() >= 3 and tuple(value.shape[-2:]) == (full_h, full_w):
            as_4d = value if value.dim() == 4 else value.unsqueeze(1)
            resized = F.interpolate(as_4d.float(), size=(height, width), mode="nearest").to(value.dtype)
            out[key] = (resized if value.dim() == 4 else resized.squeeze(1)).contiguous()
        else:
            out[key] = value
    return out


def collate(items: list[dict]) -> dict[str, torch.Tensor]:
    return {key: torch.stack([item[key] for item in items]) for key in ("xyz", "semantic", "instances", "offsets",
                                                                         "valid")}


def evaluate_segmenter(model: SegmentationUNet, dataset: UOISDataset, count: int, size: tuple[int, int]) -> dict:
    """Mean overlap / boundary P/R/F of the whole segmenter (network at ``size``, labels upsampled to the view's
    size by nearest neighbour) on the first ``count`` views of ``dataset``."""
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
    parser.add_argument("--input-size", default="",
                        help="WxH: resample every view to this size (nearest) before cropping, i.e. train for that "
                             "inference resolution (multiples of 16); the checkpoint's input_size then says it. "
                             "Default: the data's own size (320x240)")
    parser.add_argument("--inference-size", default="",
                        help="WxH the segmenter should run the net at (the checkpoint's inference_size; default: "
                             "its input size); validation runs at it too")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--loss-weights", default="3,5,1,1", help="semantic, offset, clustering, separation")
    parser.add_argument("--base-channels", type=int, default=16)
    parser.add_argument("--depth", type=int, default=4)
    parser.add_argument("--max-channels", type=int, default=128)
    parser.add_argument("--groups", type=int, default=4, help="GroupNorm groups")
    parser.add_argument("--teacher", type=Path, default=None,
                        help="trained segmentation weights: a fresh run starts from their strongest channels "
                             "(segmentation/distill.py) and, with --distill-weight > 0, learns their outputs too")
    parser.add_argument("--distill-weight", type=float, default=1.0,
                        help="weight of the distillation loss next to the four losses (needs --teacher)")
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--eval-views", type=int, default=40)
    parser.add_argument("--stereo-noise", type=float, default=0.0,
                        help="share of training views that first get an active-stereo camera's holes and noise")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    if not 0.0 <= args.stereo_noise <= 1.0:
        parser.error("--stereo-noise must be in [0, 1]")
    rng = start_run(args)
    weights = tuple(float(w) for w in args.loss_weights.split(","))
    loss_config = LossConfig(weights=weights)  # validates the four weights
    train_set = ConcatDataset([UOISDataset(root, train=True, seed=args.seed, cache_size=10_000,
                                             stereo_prob=args.stereo_noise) for root in args.train])
    val_set = UOISDataset(args.val, train=False, cache_size=10_000)
    config = UNetConfig(base_channels=args.base_channels, depth=args.depth, groups=args.groups,
                        max_channels=args.max_channels)
    data_h, data_w = train_set[0]["semantic"].shape
    try:
        full_w, full_h = (data_w, data_h) if not args.input_size else parse_size(args.input_size, config.multiple)
        crop = (full_w, full_h) if args.crop == "full" else parse_size(args.crop)
        working = (full_w, full_h) if not args.inference_size else parse_size(args.inference_size)
    except ValueError as error:
        parser.error(str(error))
    if crop[0] > full_w or crop[1] > full_h:
        parser.error(f"--crop {crop[0]}x{crop[1]} is larger than the input size {full_w}x{full_h}")
    if args.distill_weight < 0:
        parser.error("--distill-weight must be >= 0")
    teacher = None
    if args.teacher is not None:
        teacher, _ = load_model(args.teacher)
        for p in teacher.parameters():
            p.requires_grad_(False)
        teacher = teacher.to(memory_format=torch.channels_last)  # inference only: the faster layout on a CPU
    model = SegmentationUNet(config) if teacher is None else shrink_unet(teacher, config)
    if teacher is not None and args.distill_weight == 0:
        teacher = None  # used for the start only
    last_path = last_checkpoint_path(args.out)
    state = TrainingState()
    if args.resume and last_path.exists():
        model, meta = load_model(last_path)
        state = TrainingState.from_metadata(meta, BEST_KEY)
        print(f"resumed from {last_path} at step {state.step}")
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    print(f"model: {count_parameters(model) / 1e6:.2f} M parameters, train {len(train_set)} views, val "
          f"{len(val_set)}, crop {crop[0]}x{crop[1]}, batch {args.batch}, {args.steps} steps", flush=True)

    def metadata() -> dict:
        return {"batch": args.batch, "crop": list(crop), "lr": args.lr, "loss_weights": list(weights),
                "input_size": [full_w, full_h], "inference_size": list(working), "train_views": len(train_set), "val_views": len(val_set),
                "train_data": [str(root) for root in args.train], "seed": args.seed, "stereo_noise": args.stereo_noise,
                "teacher": None if args.teacher is None else str(args.teacher),
                "distill_weight": args.distill_weight if args.teacher is not None else 0.0,
                "command": "graspseg-train-uois " + " ".join(argv if argv is not None else sys.argv[1:])}

    order = rng.permutation(len(train_set))
    cursor = 0

    def batch_loss() -> tuple[torch.Tensor, dict[str, float]]:
        nonlocal order, cursor
        if cursor + args.batch > len(order):
            order, cursor = rng.permutation(len(train_set)), 0
        batch = collate([train_set[int(i)] for i in order[cursor:cursor + args.batch]])
        cursor += args.batch
        batch = random_crop(resample_batch(batch, (full_w, full_h)), crop, rng)
        targets = {"xyz": batch["xyz"], "semantic": batch["semantic"], "instance": batch["instances"],
                   "offsets": batch["offsets"], "valid": batch["valid"]}
        outputs = model(batch["xyz"])
        loss, report = total_loss(outputs, targets, config=loss_config)
        if teacher is not None:
            with torch.no_grad():
                teacher_outputs = teacher(batch["xyz"].contiguous(memory_format=torch.channels_last))
            extra, extra_report = distillation_loss(outputs, teacher_outputs, batch["valid"], batch["semantic"])
            loss = loss + args.distill_weight * extra
            report.update(extra_report)
            report["total"] = float(loss.detach())
        return loss, report

    settings = LoopSettings(steps=args.steps, lr=args.lr, out=args.out, score_key="overlap_F", best_key=BEST_KEY,
                            eval_every=args.eval_every, minutes=args.minutes, clip_grad_norm=5.0,
                            progress=not args.no_progress)
    state = run_training(model, optimizer, batch_loss, lambda path, meta: save_model(path, model, metadata=meta),
                         settings, state,
                         evaluate=lambda: evaluate_segmenter(model, val_set, args.eval_views, working),
                         metadata=metadata)
    summary = {"steps": state.step, "minutes": state.seconds / 60, "best_val_f": state.best_or_none()}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
