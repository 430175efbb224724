"""Checkpoint files of every model here: ``{'state_dict', 'config', 'metadata'}``, loadable with weights_only=True.

The model modules (segmentation U-Net, grasp net) only turn the config dict into their config class and build the
network; writing, reading and checking the file lives here once.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

import torch
from torch import nn

CHECKPOINT_KEYS = ("state_dict", "config", "metadata")
M = TypeVar("M", bound=nn.Module)
C = TypeVar("C")


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (unreadable, wrong keys, config or weights that do not fit)."""


def check_metadata(value: Any, where: str = "metadata") -> None:
    """Metadata must survive ``torch.load(weights_only=True)``: str/int/float/bool/None, lists/tuples and dicts
    with str keys."""
    if value is None or isinstance(value, (str, int, float, bool)):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            check_metadata(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{where} keys must be str, got {key!r}")
            check_metadata(item, f"{where}[{key!r}]")
        return
    raise ValueError(f"{where} holds a {type(value).__name__}; only str/int/float/bool/None, lists and dicts are "
                     f"allowed so the checkpoint loads with weights_only=True")


def config_from_dict(cls: type[C], data: Mapping[str, Any]) -> C:
    """A model config dataclass from the dict a checkpoint stores (lists back to tuples where the field holds a
    tuple); ValueError names unknown keys."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {sorted(unknown)}; known: {sorted(fields)}")
    values = {k: tuple(v) if isinstance(v, list) and isinstance(fields[k].default, tuple) else v
              for k, v in data.items()}
    return cls(**values)


def save_checkpoint(path: str | Path, model: nn.Module, config: Mapping[str, Any],
                    metadata: Mapping[str, Any] | None = None) -> None:
    """Write the model's weights (on the CPU, floating point as float32), its config dict and the metadata to
    ``path`` atomically (parent directories are created)."""
    metadata = dict(metadata or {})
    check_metadata(metadata)
    check_metadata(dict(config), "config")
    state = {k: v.detach().to("cpu", torch.float32) if v.is_floating_point() else v.detach().cpu()
             for k, v in model.state_dict().items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"state_dict": state, "config": dict(config), "metadata": metadata}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, build: Callable[[dict], M], what: str,
                    map_location: str | torch.device = "cpu") -> tuple[M, dict]:
    """``(model in eval mode, metadata)`` from a checkpoint; ``build(config_dict)`` makes the empty network.

    FileNotFoundError when ``path`` does not exist; CheckpointError when it is not a torch checkpoint, lacks a key,
    has an invalid config (``build`` raised TypeError / ValueError) or weights that do not fit the network.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # pickle / zip errors of many kinds
        raise CheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path}: expected a dict with keys {CHECKPOINT_KEYS}, got {type(checkpoint).__name__}")
    missing = [k for k in CHECKPOINT_KEYS if k not in checkpoint]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks keys {missing} (has {sorted(map(str, checkpoint))})")
    if not isinstance(checkpoint["config"], dict) or not isinstance(checkpoint["metadata"], dict):
        raise CheckpointError(f"{path}: 'config' and 'metadata' must be dicts")
    try:
        model = build(checkpoint["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid {what} config: {exc}") from exc
    try:
        model.load_state_dict(checkpoint["state_dict"], strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{path}: weights do not match the config {checkpoint['config']}: {exc}") from exc
    model.eval()
    return model, dict(checkpoint["metadata"])
