"""`graspseg-train-refiner`: train the region refinement net on perturbed ground-truth masks (CPU, resumable).

Examples come from UOIS data sets with colour (`refinement_data.RefinementExamples`); the loss is the binary cross
entropy of the refined mask's logits against the ground-truth mask in the crop. Every ``--eval-every`` steps the
net refines a fixed set of validation examples and the mean IoU of the refined masks with the ground truth is
printed next to that of the initial (perturbed) masks, with colour and, for a net that can, without; the checkpoint
with the best refined IoU is kept (`graspseg_ros.training_loop`). docs/segmentation.md and weights/README.md say how
the shipped weights were made.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from graspseg_ros.segmentation.model import count_parameters
from graspseg_ros.segmentation.refinement import RefinementConfig, RefinementNet, load_refiner, save_refiner
from graspseg_ros.segmentation.refinement_data import ExampleBatch, RefinementExamples, mask_iou
from graspseg_ros.training_loop import (LoopSettings, TrainingState, add_run_arguments, last_checkpoint_path,
                                        run_training, start_run)

BEST_KEY = "best_val_refined_iou"


def predict(model: RefinementNet, inputs: np.ndarray, batch: int = 128) -> np.ndarray:
    """Refined-mask probabilities [N, S, S] of crop inputs [N, C, S, S] (eval mode, no gradients)."""
    model.eval()
    out = []
    with torch.inference_mode():
        for start in range(0, len(inputs), batch):
            out.append(torch.sigmoid(model(torch.from_numpy(inputs[start:start + batch])))[:, 0].numpy())
    return np.concatenate(out)


def without_colour(config: RefinementConfig, inputs: np.ndarray) -> np.ndarray:
    """The inputs as a frame without colour gives them: colour channels (and flag) 0."""
    if not config.rgb:
        return inputs
    out = inputs.copy()
    out[:, :4 if config.rgb_flag else 3] = 0.0
    return out


def example_scores(model: RefinementNet, examples: ExampleBatch, prefix: str = "") -> dict[str, float]:
    """Mean IoU with the ground truth of the initial and the refined masks, the shares refined better / worse by
    more than 0.01 and, for a net with the colour flag, the IoU of the masks refined without colour."""
    initial = mask_iou(examples.initial, examples.targets)
    refined = mask_iou(predict(model, examples.inputs), examples.targets)
    scores = {"initial_iou": float(initial.mean()), "refined_iou": float(refined.mean()),
              "improved_share": float(np.mean(refined > initial + 0.01)),
              "worsened_share": float(np.mean(refined < initial - 0.01))}
    if model.config.rgb and model.config.rgb_flag:
        depth = mask_iou(predict(model, without_colour(model.config, examples.inputs)), examples.targets)
        scores["refined_iou_no_colour"] = float(depth.mean())
    return {prefix + key: value for key, value in scores.items()}


def validation_scores(model: RefinementNet, perturbed: ExampleBatch, segmenter: ExampleBatch | None
                      ) -> dict[str, float]:
    """`example_scores` of the perturbed validation masks and (``seg_`` keys) of the segmenter's own masks."""
    scores = example_scores(model, perturbed)
    if segmenter is not None and len(segmenter):
        scores.update(example_scores(model, segmenter, "seg_"))
    return scores


def segmenter_labels(overrides: list[str], threads: int):
    """``xyz -> labels`` of the segmentation node's ``fast_uois`` configuration (config/segmentation.yaml) with
    ``overrides`` (``segmentation.FIELD=VALUE``)."""
    from graspseg_ros import registry
    from graspseg_ros.paths import node_parameters

    values = {k: v for k, v in node_parameters("segmentation").items() if k.startswith("segmentation.")}
    values.update({"segmentation.method": "fast_uois", "segmentation.threads": threads})
    values.update({f"segmentation.{k}": v for k, v in registry.parse_overrides(overrides).get("segmentation",
                                                                                            {}).items()})
    segmenter = registry.choice("segmentation", values).build()
    return lambda xyz: segmenter.segment(xyz).labels


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspseg-train-refiner", description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=Path, nargs="+", required=True,
                        help="UOIS data set folders made with graspseg-gen-uois --rgb")
    parser.add_argument("--val", type=Path, nargs="+", required=True, help="validation sets (also with --rgb)")
    parser.add_argument("--out", type=Path, default=Path("weights/region_refiner.pt"))
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--minutes", type=float, default=0.0, help="stop after this wall time (0 = no limit)")
    parser.add_argument("--batch", type=int, default=32, help="crops per step")
    parser.add_argument("--per-view", type=int, default=4, help="crops drawn from each view of a batch")
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--crop-size", type=int, default=RefinementConfig.crop_size)
    parser.add_argument("--channels", type=int, nargs="+", default=list(RefinementConfig.channels))
    parser.add_argument("--padding", type=float, default=RefinementConfig.padding,
                        help="crop margin per side as a share of the mask box's longer side")
    parser.add_argument("--mask-prior", type=float, default=RefinementConfig.mask_prior,
                        help="logit added for the initial mask (+) and its outside (-): the net learns corrections")
    parser.add_argument("--no-rgb", action="store_true", help="a depth-only net (no colour channels)")
    parser.add_argument("--rgb-dropout", type=float, default=0.25,
                        help="share of training crops without colour (the flag channel says so), so the net also "
                             "refines frames that have none; 0 with --no-flag")
    parser.add_argument("--no-flag", action="store_true", help="no colour flag channel (colour always needed)")
    parser.add_argument("--segmenter-share", type=float, default=0.5,
                        help="share of training crops whose initial mask is the segmenter's own (fast_uois run once "
                             "per training view) rather than a perturbed ground-truth mask; 0: perturbations only")
    parser.add_argument("--segmenter", action="append", default=[],
                        help="segmentation.FIELD=VALUE,... for that fast_uois (default: the node's configuration)")
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--val-examples", type=int, default=600)
    add_run_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    rng = start_run(args)
    try:
        config = RefinementConfig(crop_size=args.crop_size, channels=tuple(args.channels), rgb=not args.no_rgb,
                                  rgb_flag=not (args.no_rgb or args.no_flag), padding=args.padding,
                                  mask_prior=args.mask_prior)
        dropout = args.rgb_dropout if config.rgb_flag else 0.0
        train = RefinementExamples(args.train, config, train=True, rgb_dropout=dropout)
        val = RefinementExamples(args.val, config, train=False)
    except ValueError as error:
        parser.error(str(error))
    val_examples = val.fixed_set(args.val_examples, seed=12345)
    val_segmenter = None
    if args.segmenter_share > 0:
        try:
            segment = segmenter_labels(args.segmenter, args.threads)
        except ValueError as error:
            parser.error(str(error))
        train.attach_segmenter(segment, args.segmenter_share, seed=args.seed)
        val.attach_segmenter(segment, 1.0)
        val_segmenter = val.segmenter_examples(args.val_examples)
        torch.set_num_threads(args.threads)
    model = RefinementNet(config)
    state = TrainingState()
    last_path = last_checkpoint_path(args.out)
    if args.resume and last_path.exists():
        model, meta = load_refiner(last_path)
        if model.config != config:
            parser.error(f"{last_path} holds a net of another config ({model.config}); drop --resume or match it")
        state = TrainingState.from_metadata(meta, BEST_KEY)
        print(f"resumed from {last_path} at step {state.step}")
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    print(f"refiner: {count_parameters(model) / 1e3:.1f} k parameters, {config.in_channels} input channels, crops "
          f"{config.crop_size}x{config.crop_size}; train {len(train.index)} views / {train.num_instances} instances, "
          f"val {len(val_examples)} examples of {len(val.index)} views; segmenter masks: "
          f"{train.num_segmenter_masks} train ({args.segmenter_share:g} of the crops), "
          f"{0 if val_segmenter is None else len(val_segmenter)} val", flush=True)

    def metadata() -> dict:
        return {"batch": args.batch, "per_view": args.per_view, "lr": args.lr, "rgb_dropout": dropout,
                "seed": args.seed, "train_data": [str(p) for p in args.train], "val_data": [str(p) for p in args.val],
                "train_views": len(train.index), "train_instances": train.num_instances,
                "val_examples": len(val_examples), "segmenter_share": args.segmenter_share,
                "segmenter_overrides": list(args.segmenter), "train_segmenter_masks": train.num_segmenter_masks,
                "command": "graspseg-train-refiner " + " ".join(argv if argv is not None else sys.argv[1:])}

    def batch_loss() -> tuple[torch.Tensor, dict[str, float]]:
        examples = train.batch(args.batch, rng, args.per_view)
        logits = model(torch.from_numpy(examples.inputs))[:, 0]
        loss = F.binary_cross_entropy_with_logits(logits, torch.from_numpy(examples.targets))
        return loss, {"bce": float(loss.detach())}

    settings = LoopSettings(steps=args.steps, lr=args.lr, out=args.out, score_key="refined_iou", best_key=BEST_KEY,
                            eval_every=args.eval_every, minutes=args.minutes, clip_grad_norm=5.0,
                            progress=not args.no_progress)
    state = run_training(model, optimizer, batch_loss, lambda path, meta: save_refiner(path, model, meta), settings,
                         state, evaluate=lambda: validation_scores(model, val_examples, val_segmenter),
                         metadata=metadata)
    print(json.dumps({"steps": state.step, "minutes": round(state.seconds / 60, 2),
                      "best_val_refined_iou": state.best_or_none(),
                      "last_val": state.history[-1]["val"] if state.history else None}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
