"""The optimisation loop both trainers share: schedule, validation and best checkpoint, time limit, resume state."""
from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from graspseg_ros.training_loop import (LoopSettings, TrainingState, cosine_factor, last_checkpoint_path,
                                        run_training)


def test_cosine_factor_runs_from_one_to_zero():
    assert cosine_factor(0, 10) == 1.0 and cosine_factor(10, 10) == pytest.approx(0.0, abs=1e-12)
    assert cosine_factor(5, 10) == pytest.approx(0.5) and cosine_factor(20, 10) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        cosine_factor(1, 0)


def test_settings_are_checked(tmp_path):
    for bad in (dict(steps=0), dict(lr=0.0), dict(eval_every=0), dict(minutes=-1.0)):
        with pytest.raises(ValueError):
            LoopSettings(**{"steps": 5, "lr": 0.1, "out": tmp_path / "m.pt", **bad})


class _Fit:
    """A one-weight regression the loop can train; remembers what it was asked to do."""

    def __init__(self):
        torch.manual_seed(0)
        self.model = nn.Linear(1, 1)
        self.optimizer = torch.optim.SGD(self.model.parameters(), lr=0.1)
        self.saved: list[tuple[str, dict]] = []
        self.lrs: list[float] = []
        self.modes: list[bool] = []
        self.losses: list[float] = []

    def batch_loss(self):
        self.lrs.append(self.optimizer.param_groups[0]["lr"])
        self.modes.append(self.model.training)
        x = torch.linspace(-1, 1, 8)[:, None]
        loss = ((self.model(x) - 3 * x) ** 2).mean()
        self.losses.append(float(loss.detach()))
        return loss, {"mse": self.losses[-1]}

    def save(self, path, meta):
        self.saved.append((path.name, meta))
        path.write_text("checkpoint")


def test_loop_trains_keeps_the_best_checkpoint_and_records_history(tmp_path):
    fit = _Fit()
    scores = iter([0.2, 0.5, 0.4])

    def evaluate():
        fit.model.eval()  # the loop must put the model back in train mode
        return {"score": next(scores)}

    out = tmp_path / "m.pt"
    state = run_training(fit.model, fit.optimizer, fit.batch_loss, fit.save,
                         LoopSettings(steps=6, lr=1.0, out=out, eval_every=2, progress=False), evaluate=evaluate,
                         metadata=lambda: {"command": "test"}, log=lambda line: None)
    assert state.step == 6 and state.best == 0.5 and [h["step"] for h in state.history] == [2, 4, 6]
    assert all(fit.modes) and fit.lrs[0] == pytest.approx(1.0) and fit.lrs == sorted(fit.lrs, reverse=True)
    kept = [meta for name, meta in fit.saved if name == "m.pt"]
    assert [m["val"]["score"] for m in kept] == [0.2, 0.5]  # only improvements replace the kept checkpoint
    assert kept[-1]["steps"] == 4 and kept[-1]["command"] == "test" and kept[-1]["best_val"] == 0.5
    last = [meta for name, meta in fit.saved if name == last_checkpoint_path(out).name]
    assert last[-1]["steps"] == 6 and len(last[-1]["history"]) == 3
    assert fit.losses[-1] < 0.5 * fit.losses[0]  # it did learn
    # the state a resume reads back from the last checkpoint's metadata
    resumed = TrainingState.from_metadata(last[-1], "best_val")
    assert resumed.step == 6 and resumed.best == 0.5 and len(resumed.history) == 3


def test_time_limit_and_no_validation(tmp_path):
    fit = _Fit()
    out = tmp_path / "m.pt"
    state = run_training(fit.model, fit.optimizer, fit.batch_loss, fit.save,
                         LoopSettings(steps=100, lr=0.1, out=out, minutes=1e-9, progress=False),
                         log=lambda line: None)
    assert state.step <= 1 and out.exists() and last_checkpoint_path(out).exists()
    assert math.isinf(state.best) and fit.saved[-1][1]["best_val"] is None


def test_a_non_finite_loss_stops_the_run(tmp_path):
    model = nn.Linear(1, 1)
    with pytest.raises(FloatingPointError, match="step 0"):
        run_training(model, torch.optim.SGD(model.parameters(), lr=0.1),
                     lambda: (torch.tensor(float("nan"), requires_grad=True), {}), lambda p, m: None,
                     LoopSettings(steps=3, lr=0.1, out=tmp_path / "m.pt", progress=False), log=lambda line: None)


def test_resume_continues_the_schedule(tmp_path):
    fit = _Fit()
    state = TrainingState(step=3, best=0.1, history=[{"step": 3}], seconds=5.0)
    run_training(fit.model, fit.optimizer, fit.batch_loss, fit.save,
                 LoopSettings(steps=6, lr=0.1, out=tmp_path / "m.pt", progress=False), state,
                 log=lambda line: None)
    assert len(fit.lrs) == 3 and fit.lrs[0] == pytest.approx(0.1 * cosine_factor(3, 6))
    assert fit.saved[-1][1]["train_seconds"] >= 5.0


def test_an_interrupted_run_writes_its_resumable_checkpoint(tmp_path):
    fit = _Fit()
    calls = []

    def batch_loss():
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C (or SIGTERM made SystemExit) in the middle of step 3
        return fit.batch_loss()

    out = tmp_path / "m.pt"
    lines = []
    with pytest.raises(KeyboardInterrupt):
        run_training(fit.model, fit.optimizer, batch_loss, fit.save,
                     LoopSettings(steps=10, lr=0.1, out=out, progress=False), log=lines.append)
    assert fit.saved[-1][0] == last_checkpoint_path(out).name and fit.saved[-1][1]["steps"] == 2
    assert any("interrupted at step 2" in line for line in lines)
