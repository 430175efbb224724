"""`graspseg-train-grasps`: train the grasp net on instance-masked depth crops of the physically labelled views.

Every sample is what the detector's instance mode feeds the net (`crops.CropMaker.instance_crop`) with the GG-CNN
maps of that object's *successful* trials, augmented with the 8 symmetries of the square; the loss is
`model.grasp_loss`, plus `distill.grasp_distillation_loss` with ``--teacher``. Every ``--eval-every`` steps the
detector (instance mode, as deployed) is scored with the rectangle metric on ``--val`` and the best top-1 kept;
``<out>.last.pt`` lets ``--resume`` go on (`graspseg_ros.training_loop`). The flags' help says the rest;
docs/grasping.md shows how the shipped nets were made.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from graspseg_ros.grasping.context import context_input, with_context
from graspseg_ros.grasping.configs import InstanceGraspConfig, stage_alone
from graspseg_ros.grasping.crops import CropWindow
from graspseg_ros.grasping.detector import GraspDetector
from graspseg_ros.grasping.distill import grasp_distillation_loss
from graspseg_ros.grasping.evaluation import rectangle_accuracy
from graspseg_ros.grasping.grasp_maps import encode_angle_classes, encode_grasp_maps, load_grasp_view
from graspseg_ros.grasping.model import (QUALITY_LOSSES, GraspNet, GraspNetConfig, grasp_loss, inference_copy,
                                         load_model, normalise_depth, save_model, valid_median)
from graspseg_ros.grasping.net_maps import GraspNetMaps
from graspseg_ros.grasping.rectangles import rectangles_from_array
from graspseg_ros.segmentation.data import MANIFEST_NAME, list_shards
from graspseg_ros.training_loop import (LoopSettings, TrainingState, add_run_arguments, last_checkpoint_path,
                                        run_training, start_run)

BEST_KEY = "best_val_top1"  # metadata key of the best validation top-1 rectangle accuracy


@dataclass
class Sample:
    depth: np.ndarray  # crop_size^2 float16 metres (before normalisation)
    rectangles: np.ndarray  # (G, 5) successful rectangles in crop pixels
    neighbours: np.ndarray | None = None  # crop_size^2 float16 metres, the other instances' depth (NaN elsewhere)
    unseen: np.ndarray | None = None  # crop_size^2 bool, the crop pixels outside the image (None: none)

    def context(self, median: float | None = None) -> np.ndarray:
        """The [2, S, S] context channels of the sample (`context.context_input`; ``median``: its depth's
        `model.valid_median`, if known)."""
        neighbours = None if self.neighbours is None else self.neighbours.astype(np.float32)
        return context_input(self.depth.astype(np.float32), neighbours, self.unseen, median)


def to_crop(rects: np.ndarray, window: CropWindow) -> np.ndarray:
    """Full-image rectangles (u, v, angle, width, height) -> crop pixel coordinates (inverse of CropWindow.to_full)."""
    out = rects.astype(np.float32).copy()
    s = window.scale
    out[:, 0] = (rects[:, 0] - window.x0 + 0.5) / s - 0.5
    out[:, 1] = (rects[:, 1] - window.y0 + 0.5) / s - 0.5
    out[:, 3:5] = rects[:, 3:5] / s
    return out


def load_samples(root: Path, crop_size: int, min_successes: int = 1, limit: int | None = None,
                 context: bool = False) -> list[Sample]:
    """One sample per (view, object with at least ``min_successes`` visible successful trials); ``context``: with
    the neighbours' depth and the unseen pixels of the crop (for a net with context channels)."""
    crops = InstanceGraspConfig(crop_size_px=crop_size).crop_maker()
    samples: list[Sample] = []
    for shard, count in list_shards(root):
        for index in range(count):
            stored = load_grasp_view(shard, index)
            view, labels = stored.view, stored.labels
            for label in np.unique(labels.labels):
                keep = labels.success & labels.visible & (labels.labels == label)
                if keep.sum() < min_successes or not np.any(view.instances == label):
                    continue
                crop = crops.instance_crop(view.depth.astype(np.float32, copy=False), view.instances.astype(np.int32),
                                           None, int(label), neighbours=context)
                if crop is None:  # no valid depth on the object
                    continue
                samples.append(Sample(crop.depth.astype(np.float16), to_crop(labels.rectangles[keep], crop.window),
                                      None if crop.neighbours is None else crop.neighbours.astype(np.float16),
                                      crop.unseen if context else None))
                if limit is not None and len(samples) >= limit:
                    return samples
    return samples


def symmetry(depth: np.ndarray, rects: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Apply symmetry k (0..7) of the square to a (S, S) depth crop (or a (C, S, S) stack of channels, each
    transformed alike) and its (G, 5) rectangles (u, v, angle, w, h).

    Bit 0 transposes (u <-> v, theta -> pi/2 - theta), bit 1 flips the columns (u -> S - 1 - u, theta -> pi - theta),
    bit 2 the rows (v -> S - 1 - v, theta -> -theta), in that order. Widths and heights do not change.
    """
    size = depth.shape[-1]
    if depth.ndim not in (2, 3) or depth.shape[-2:] != (size, size):
        raise ValueError(f"symmetry needs a square crop (S, S) or channels (C, S, S), got {depth.shape}")
    d, r = depth, np.array(rects, dtype=np.float32, copy=True).reshape(-1, 5)
    if k & 1:
        d = d.swapaxes(-1, -2)
        r[:, [0, 1]] = r[:, [1, 0]]
        r[:, 2] = np.pi / 2 - r[:, 2]
    if k & 2:
        d = d[..., :, ::-1]
        r[:, 0] = size - 1 - r[:, 0]
        r[:, 2] = np.pi - r[:, 2]
    if k & 4:
        d = d[..., ::-1, :]
        r[:, 1] = size - 1 - r[:, 1]
        r[:, 2] = -r[:, 2]
    return np.ascontiguousarray(d), r


def make_batch(samples: list[Sample], indices: np.ndarray, crop_size: int, max_width_px: float,
               rng: np.random.Generator, angle_bins: int = 0,
               context: bool = False) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    """Network input [B, 1, S, S] ([B, 3, S, S] with ``context``: the depth and the two context channels) and
    targets (quality, cos 2θ, sin 2θ, width: [B, 1, S, S] each; with ``angle_bins`` also the angle classes
    [B, k, S, S]) of randomly transformed samples."""
    xs, ys, classes = [], [], []
    for i in indices:
        sample = samples[int(i)]
        k = int(rng.integers(8))
        depth, rects = symmetry(sample.depth.astype(np.float32), sample.rectangles, k)
        truths = rectangles_from_array(rects)
        median = valid_median(depth)
        channels = [normalise_depth(depth, median)[None]]
        if context:
            channels.append(symmetry(sample.context(median), sample.rectangles[:0], k)[0])
        xs.append(np.concatenate(channels) if context else channels[0])
        ys.append(encode_grasp_maps(truths, (crop_size, crop_size), max_width_px).stack())
        if angle_bins:
            classes.append(encode_angle_classes(truths, (crop_size, crop_size), angle_bins))
    x = torch.from_numpy(np.stack(xs).astype(np.float32))
    y = torch.from_numpy(np.stack(ys).astype(np.float32))
    targets = (y[:, 0:1], y[:, 1:2], y[:, 2:3], y[:, 3:4])
    if angle_bins:
        targets += (torch.from_numpy(np.stack(classes)),)
    return x, targets


def load_training_samples(roots: Sequence[Path], crop_size: int, limit: int | None = None,
                          context: bool = False) -> list[Sample]:
    """`load_samples` of every folder in ``roots`` (at most ``limit`` samples in all)."""
    samples: list[Sample] = []
    for root in roots:
        left = None if limit is None else limit - len(samples)
        if left is not None and left <= 0:
            break
        samples.extend(load_samples(root, crop_size, limit=left, context=context))
    return samples


def label_open_margin(root: Path) -> float:
    """The margin (m) by which a labelled set's antipodal trials opened the jaws past the contact width (its
    manifest's ``params.candidates.open_margin``; 0 when unknown)."""
    try:
        info = json.loads((Path(root) / MANIFEST_NAME).read_text())
        return float(info["params"]["candidates"]["open_margin"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def evaluate_detector(model: GraspNet, root: Path, crop_size: int, max_views: int | None = None) -> dict[str, float]:
    """Rectangle accuracy (top-1 / top-5) of ``model`` in the detector's instance mode (an inference copy in bf16,
    as deployed) on the labelled views under ``root``. Leaves ``model`` in eval mode."""
    config = stage_alone(InstanceGraspConfig(crop_size_px=crop_size))
    detector = GraspDetector(GraspNetMaps(model, crop_size, threads=None, warmup_runs=0), config)
    result = rectangle_accuracy(detector, root, max_views=max_views)
    return {"top1": result.top1, "top5": result.top5, "objects": float(result.objects)}


def load_trained(path: Path, what: str, angle_bins: int) -> GraspNet | None:
    """The grasp net checkpoint at ``path`` (``what`` names it in messages); None, with the reason on stderr, when it
    cannot be loaded or codes the angle with other than ``angle_bins`` classes."""
    try:
        model, _ = load_model(path)
    except (OSError, ValueError) as exc:
        print(f"cannot load {what} {path}: {exc}", file=sys.stderr)
        return None
    if model.config.angle_bins != angle_bins:
        print(f"{what} has {model.config.angle_bins} angle classes, --angle-bins is {angle_bins}", file=sys.stderr)
        return None
    return model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=Path, nargs="+", default=[Path("data/grasps/train")],
                        help="one or more labelled sets (graspseg-gen-grasps output)")
    parser.add_argument("--val", type=Path, default=Path("data/grasps/val"),
                        help="labelled validation views (val-split objects); scored every --eval-every steps and the "
                             "best top-1 checkpoint kept; skipped when the folder does not exist")
    parser.add_argument("--out", type=Path, default=Path("weights/grasp_net.pt"))
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--minutes", type=float, default=0.0, help="stop after this wall time (0 = no limit)")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--crop-size", type=int, default=224)
    parser.add_argument("--angle-bins", type=int, default=12,
                        help="angle classes of 180 / k degrees, k even (0: GR-ConvNet's cos 2θ / sin 2θ regression)")
    parser.add_argument("--quality-loss", choices=QUALITY_LOSSES, default="bce")
    parser.add_argument("--positive-weight", type=float, default=1.0,
                        help="weight of the grasp pixels in the bce quality loss")
    parser.add_argument("--channels", type=int, nargs=4, default=None, metavar=("FULL", "HALF", "QUARTER", "EIGHTH"),
                        help="channels of the net's four resolution levels (default: "
                             f"{' '.join(map(str, GraspNetConfig.channels))}, or those of --init)")
    parser.add_argument("--num-residual", type=int, default=None,
                        help=f"residual blocks at 1/8 resolution (default: {GraspNetConfig.num_residual}, or that of "
                             "--init)")
    parser.add_argument("--teacher", type=Path, default=None,
                        help="trained grasp net checkpoint to distil from (its maps are extra dense targets)")
    parser.add_argument("--init", type=Path, default=None,
                        help="trained grasp net checkpoint to start from (its weights and size; a fresh optimiser "
                             "and schedule): fine-tuning")
    parser.add_argument("--context", action="store_true",
                        help="a net with the two context channels (the neighbours' depth, the pixels outside the "
                             "image; graspseg_ros.grasping.context); with --init, the starting net widened by zero "
                             "weights on them")
    parser.add_argument("--distill-weight", type=float, default=1.0, help="weight of the distillation loss")
    parser.add_argument("--label-weight", type=float, default=1.0, help="weight of the loss against the labels")
    parser.add_argument("--eval-every", type=int, default=250)
    parser.add_argument("--eval-views", type=int, default=None, help="validation views to score (default: all)")
    parser.add_argument("--limit", type=int, default=None, help="use at most this many samples")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    rng = start_run(args)

    if args.distill_weight < 0 or args.label_weight < 0 or (args.teacher is None and args.label_weight == 0):
        print("--distill-weight and --label-weight must be >= 0, and the label loss needs a weight > 0 without "
              "--teacher", file=sys.stderr)
        return 2
    teacher = None
    if args.teacher is not None:
        teacher_model = load_trained(args.teacher, "the teacher", args.angle_bins)
        if teacher_model is None:
            return 2
        teacher = inference_copy(teacher_model, channels_last=False)  # BatchNorm folded, eval mode, float32
    try:
        config = GraspNetConfig(channels=tuple(args.channels or GraspNetConfig.channels),
                                num_residual=GraspNetConfig.num_residual if args.num_residual is None
                                else args.num_residual, angle_bins=args.angle_bins,
                                context_channels=2 if args.context else 0)
    except ValueError as exc:
        print(f"invalid net size: {exc}", file=sys.stderr)
        return 2
    if args.init is None:
        model = GraspNet(config)
    else:  # its size, unless --channels / --num-residual ask for another one (run_training sets train mode)
        model = load_trained(args.init, "the starting weights", args.angle_bins)
        if model is None:
            return 2
        if ((args.channels is not None and tuple(args.channels) != model.config.channels)
                or (args.num_residual is not None and args.num_residual != model.config.num_residual)):
            print(f"the starting weights have channels {list(model.config.channels)} and "
                  f"{model.config.num_residual} residual blocks; --channels / --num-residual ask for another size",
                  file=sys.stderr)
            return 2
        if args.context and not model.config.context_channels:
            model = with_context(model)
        config = model.config
    state = TrainingState()
    last_path = last_checkpoint_path(args.out)
    if args.resume and last_path.exists():
        model, meta = load_model(last_path)
        config = model.config
        state = TrainingState.from_metadata(meta, BEST_KEY)
        print(f"resumed from {last_path} at step {state.step}")
    if args.context != bool(config.context_channels):
        print(f"the net has {config.context_channels} context channels, --context is {args.context}",
              file=sys.stderr)
        return 2
    if teacher is not None and teacher.config.context_channels and not config.context_channels:
        print("a teacher with context channels needs a student with them (--context)", file=sys.stderr)
        return 2
    started = time.monotonic()
    samples = load_training_samples(args.train, args.crop_size, limit=args.limit, context=args.context)
    if not samples:
        print(f"no training samples with successful grasps under {[str(r) for r in args.train]}", file=sys.stderr)
        return 1
    print(f"{len(samples)} object crops with {sum(len(s.rectangles) for s in samples)} successful grasps, loaded in "
          f"{time.monotonic() - started:.0f} s", flush=True)
    validate = args.val.is_dir()
    if not validate:
        print(f"no validation set at {args.val}: the last checkpoint is kept", file=sys.stderr)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)

    def batch_loss() -> tuple[torch.Tensor, dict[str, float]]:
        x, target = make_batch(samples, rng.integers(0, len(samples), args.batch), args.crop_size,
                               config.max_width_px, rng, config.angle_bins, context=args.context)
        pred = model(x)
        terms = grasp_loss(pred, target, quality_loss=args.quality_loss, positive_weight=args.positive_weight)
        logged = {name: float(value.detach()) for name, value in terms._asdict().items()
                  if value is not None and not (config.angle_bins and name in ("cos2", "sin2"))}
        if teacher is None:
            return terms.total, logged
        with torch.no_grad():
            # a teacher without context channels sees the depth (and RGB) only
            teacher_maps = teacher(x if teacher.config.context_channels else x[:, :teacher.config.input_channels])
        distilled = grasp_distillation_loss(pred, teacher_maps)
        logged.update({f"distill_{name}": float(value.detach()) for name, value in distilled._asdict().items()})
        return args.label_weight * terms.total + args.distill_weight * distilled.total, logged

    margins = {label_open_margin(root) for root in args.train}
    if len(margins) > 1:
        print(f"warning: the training sets were labelled with different jaw margins {sorted(margins)}", file=sys.stderr)

    def metadata() -> dict:
        return {"label_open_margin_m": max(margins), "batch": args.batch, "lr": args.lr, "crop_size": args.crop_size,
                "samples": len(samples), "train_data": [str(root) for root in args.train],
                "val_data": str(args.val) if validate else None,
                "quality_loss": args.quality_loss, "positive_weight": args.positive_weight, "seed": args.seed,
                "teacher": None if args.teacher is None else str(args.teacher),
                "init": None if args.init is None else str(args.init),
                "distill_weight": args.distill_weight if args.teacher is not None else 0.0,
                "label_weight": args.label_weight, "context_channels": config.context_channels,
                "command": "graspseg-train-grasps " + " ".join(argv if argv is not None else sys.argv[1:])}

    settings = LoopSettings(steps=args.steps, lr=args.lr, out=args.out, score_key="top1", best_key=BEST_KEY,
                            eval_every=args.eval_every, minutes=args.minutes, progress=not args.no_progress)
    evaluate = (lambda: evaluate_detector(model, args.val, args.crop_size, args.eval_views)) if validate else None
    state = run_training(model, optimizer, batch_loss, lambda path, meta: save_model(path, model, meta),
                         settings, state, evaluate=evaluate, metadata=metadata)
    print(json.dumps({"steps": state.step, "minutes": state.seconds / 60, "samples": len(samples),
                      "out": str(args.out), "best_val_top1": state.best_or_none()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
