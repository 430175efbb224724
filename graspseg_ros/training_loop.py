"""The optimisation loop both trainers share (`graspseg-train-uois`, `graspseg-train-grasps`).

A trainer supplies the model and its optimiser, a ``batch_loss()`` that draws one batch and returns the loss tensor
and its named parts, an optional ``evaluate()`` that scores the model on validation data (a dict of figures) and a
``save(path, metadata)`` that writes a checkpoint; `run_training` does the rest. `TrainingState` is what a resume
needs; it lives in the checkpoint metadata under the keys ``steps``, ``history``, ``train_seconds`` and the trainer's
``best_key``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

import torch
from torch import nn

if TYPE_CHECKING:
    import numpy as np

EMA_FACTOR = 0.98


def add_run_arguments(parser: Any) -> None:
    """The options both trainers take: threads, seed, resume, no progress bar."""
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue from <out>.last.pt")
    parser.add_argument("--no-progress", action="store_true")


def start_run(args: Any) -> "np.random.Generator":
    """Set the process up for training as both trainers do (SIGTERM unwinds, numpy's BLAS on one thread, torch's
    threads and seed) and return the run's random generator."""
    import numpy as np

    from graspseg_ros.runtime.cpu_threads import limit_blas_threads
    from graspseg_ros.runtime.signals import exit_on_sigterm

    exit_on_sigterm()
    limit_blas_threads(1)  # numpy's spinning BLAS workers would take a core from torch
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    return np.random.default_rng(args.seed)


def last_checkpoint_path(out: Path) -> Path:
    """Where the resumable checkpoint of a run writing ``out`` goes: ``<out stem>.last.pt``."""
    return Path(out).with_suffix(".last.pt")


def cosine_factor(step: int, total: int) -> float:
    """Learning-rate factor of a cosine decay from 1 at step 0 to 0 at ``total`` (0 after it)."""
    if total <= 0:
        raise ValueError(f"total steps must be > 0, got {total}")
    return 0.5 * (1.0 + math.cos(math.pi * min(max(step, 0), total) / total))


@dataclass
class LoopSettings:
    """steps: total optimiser steps (a resume counts the earlier ones); lr: peak learning rate; out: kept
    checkpoint; score_key: the ``evaluate()`` figure to maximise; best_key: its metadata key; eval_every: steps
    between validations; minutes: wall-time limit of this call (0 = none); clip_grad_norm: None = no clipping."""

    steps: int
    lr: float
    out: Path
    score_key: str = "score"
    best_key: str = "best_val"
    eval_every: int = 500
    minutes: float = 0.0
    clip_grad_norm: float | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if self.steps < 1 or self.eval_every < 1:
            raise ValueError(f"steps and eval_every must be >= 1, got {self.steps}, {self.eval_every}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.minutes < 0:
            raise ValueError(f"minutes must be >= 0, got {self.minutes}")
        self.out = Path(self.out)


@dataclass
class TrainingState:
    """Progress of a run: steps done, best validation score (-inf before any), validation history, seconds of
    training (`run_training` adds those of its call when it returns)."""

    step: int = 0
    best: float = -math.inf
    history: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0

    def best_or_none(self) -> float | None:
        """The best validation score, None before any (for JSON)."""
        return None if math.isinf(self.best) else self.best

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any], best_key: str) -> "TrainingState":
        best = metadata.get(best_key)
        return cls(int(metadata.get("steps", 0)), -math.inf if best is None else float(best),
                   list(metadata.get("history", [])), float(metadata.get("train_seconds", 0.0)))

    def to_metadata(self, best_key: str, seconds_since: float) -> dict[str, Any]:
        """The metadata keys of the state, ``seconds_since`` of this call's training added to the seconds."""
        return {"steps": self.step, best_key: self.best_or_none(), "history": self.history,
                "train_seconds": self.seconds + seconds_since}


BatchLoss = Callable[[], "tuple[torch.Tensor, Mapping[str, float]]"]
Evaluate = Callable[[], "dict[str, float]"]
Save = Callable[[Path, "dict[str, Any]"], None]


def run_training(model: nn.Module, optimizer: torch.optim.Optimizer, batch_loss: BatchLoss, save: Save,
                 settings: LoopSettings, state: TrainingState | None = None, evaluate: Evaluate | None = None,
                 metadata: Callable[[], dict[str, Any]] = dict, log: Callable[[str], None] = print) -> TrainingState:
    """Train until ``settings.steps`` or the time limit; returns the final state (its ``seconds`` include this
    call's).

    * a cosine learning rate from ``lr`` at step 0 to 0 at ``steps`` (set before every step; after a resume the
      schedule goes on where it was);
    * zero_grad / backward / optional gradient-norm clipping / step;
    * smoothed loss parts (exponential average, factor 0.98) for the progress bar and the history;
    * every ``eval_every`` steps and at the last step: ``evaluate()``, an entry in the history, the checkpoint kept
      at ``out`` when ``score_key`` improved (without ``evaluate``: the last one), and ``<out>.last.pt`` (to resume
      from) either way;
    * a wall-time limit (``minutes``; 0 = none), after which ``<out>.last.pt`` is written and the loop returns;
    * on Ctrl-C (or SIGTERM with `graspseg_ros.runtime.signals.exit_on_sigterm`) ``<out>.last.pt`` is written
      before the interruption goes on.

    ``metadata()`` gives the trainer's fixed metadata (command, data, sizes); the loop adds the state, the smoothed
    losses (``final_loss``) and, for the kept checkpoint, the validation figures (``val``). ``evaluate`` and ``save``
    may switch the model to eval mode; the loop puts it in train mode before every step.
    """
    state = state or TrainingState()
    started = time.monotonic()
    running: dict[str, float] = {}
    last_path = last_checkpoint_path(settings.out)

    def meta(extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        return {**metadata(), **state.to_metadata(settings.best_key, time.monotonic() - started),
                "final_loss": dict(running), **(extra or {})}

    progress = None
    if settings.progress:
        from tqdm import tqdm
        progress = tqdm(total=settings.steps, initial=state.step, unit="step", dynamic_ncols=True)
        log = progress.write
    evaluated_at = -1
    try:
        while state.step < settings.steps:
            if settings.minutes and time.monotonic() - started > 60.0 * settings.minutes:
                log(f"time limit of {settings.minutes:g} min reached at step {state.step}")
                break
            model.train()
            for group in optimizer.param_groups:
                group["lr"] = settings.lr * cosine_factor(state.step, settings.steps)
            loss, parts = batch_loss()
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss is {float(loss.detach())} at step {state.step} ({dict(parts)})")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if settings.clip_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), settings.clip_grad_norm)
            optimizer.step()
            state.step += 1
            for key, value in parts.items():
                running[key] = EMA_FACTOR * running.get(key, float(value)) + (1.0 - EMA_FACTOR) * float(value)
            if progress is not None:
                progress.update(1)
                progress.set_postfix({k: f"{v:.4f}" for k, v in running.items()})
            elif state.step % 100 == 0:
                log(f"step {state.step}: " + ", ".join(f"{k} {v:.4f}" for k, v in running.items()))
            if evaluate is not None and (state.step % settings.eval_every == 0 or state.step == settings.steps):
                scores = evaluate()
                evaluated_at = state.step
                minutes = (state.seconds + time.monotonic() - started) / 60.0
                state.history.append({"step": state.step, "minutes": minutes, "loss": dict(running), "val": scores})
                log(f"step {state.step} ({minutes:.1f} min): " + ", ".join(f"val {k} {v:.3f}" for k, v in
                                                                           scores.items()))
                if float(scores[settings.score_key]) > state.best:
                    state.best = float(scores[settings.score_key])
                    save(settings.out, meta({"val": scores}))
                save(last_path, meta())
    except (KeyboardInterrupt, SystemExit):
        save(last_path, meta())
        log(f"interrupted at step {state.step}: {last_path} written (--resume continues from it)")
        raise
    finally:
        if progress is not None:
            progress.close()
    if evaluated_at != state.step:
        save(last_path, meta())
    if evaluate is None or not settings.out.exists():
        save(settings.out, meta())
    state.seconds += time.monotonic() - started
    return state
