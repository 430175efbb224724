"""Context channels of the grasp net: what lies around the masked instance (``GraspNetConfig.context_channels``).

A net fed only the masked depth of one instance cannot see where the neighbours stand, nor whether the image border
cut the instance (a sliver along the border looks like a thin object). A net with ``context_channels=2`` also gets
the neighbours' depth and the crop pixels outside the image (`context_input`); `with_context` widens a net without
them by zero weights. `grasp_net_context.pt` and `grasp_net_lite_context.pt` are such nets (weights/README.md,
docs/grasping.md).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

from graspseg_ros.grasping.model import CONTEXT_CHANNELS, GraspNet, valid_median

UNSEEN_VALUE = 0.1  # the unseen channel's value outside the image: a 10 cm step in the depth channel's units (m)


def context_input(depth_m: np.ndarray, neighbours_m: np.ndarray | None, unseen: np.ndarray | None,
                  median: float | None = None) -> np.ndarray:
    """The two context channels ``[2, S, S]`` float32 of one crop, after the masked depth (and the RGB, if any):

    1. **neighbours**: the depth of the other instances' pixels in the crop, centred on the same median as the depth
       channel (so a neighbour as tall as the target shows the target's values), 0 where there is no other
       instance (and everywhere where no other instances are known: MCIGP's instance-specific detection, scene mode);
    2. **unseen**: `UNSEEN_VALUE` where the crop pixel lies (partly) outside the camera image, 0 inside it.

    depth_m: the crop the depth channel is made of (``[S, S]`` m, NaN invalid), for its median; neighbours_m: the
    other instances' depth at crop resolution (NaN / <= 0 where there is none; None: no neighbours known); unseen:
    bool ``[S, S]``, the crop pixels outside the image (None: none); median: ``depth_m``'s `model.valid_median`
    where the caller has it already (None: computed here when needed).
    """
    d = np.asarray(depth_m, np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth crop must be 2-D [S, S], got shape {d.shape}")
    out = np.zeros((2,) + d.shape, np.float32)
    if neighbours_m is not None:
        nb = np.asarray(neighbours_m, np.float32)
        if nb.shape != d.shape:
            raise ValueError(f"neighbour depth {nb.shape} does not match the depth crop {d.shape}")
        there = np.isfinite(nb) & (nb > 0)
        if there.any():
            if median is None:
                median = valid_median(d)
            if median is not None:
                out[0][there] = nb[there] - np.float32(median)
    if unseen is not None:
        flags = np.asarray(unseen, bool)
        if flags.shape != d.shape:
            raise ValueError(f"unseen mask {flags.shape} does not match the depth crop {d.shape}")
        out[1][flags] = UNSEEN_VALUE
    return out


def context_tensor(depth_m: np.ndarray, neighbours_m: np.ndarray | None, unseen: np.ndarray | None,
                   median: float | None = None) -> Tensor:
    """`context_input` as a ``[1, 2, S, S]`` tensor, to concatenate after `model.prepare_depth_input`'s channels."""
    return torch.from_numpy(context_input(depth_m, neighbours_m, unseen, median))[None]


def with_context(model: GraspNet, context_channels: int = 2) -> GraspNet:
    """A copy of ``model`` (a net without context channels) that takes ``context_channels`` more input channels,
    with zero weights on them: on any context it returns the maps ``model`` gives on the other channels. The copy
    is in training mode if ``model`` is."""
    if context_channels not in CONTEXT_CHANNELS or context_channels == 0:
        raise ValueError(f"context_channels must be one of {CONTEXT_CHANNELS[1:]}, got {context_channels!r}")
    if model.config.context_channels:
        raise ValueError(f"the net already has {model.config.context_channels} context channels")
    config = dataclasses.replace(model.config, context_channels=context_channels)
    wider = GraspNet(config)
    state = {name: value.clone() for name, value in model.state_dict().items()}
    stem = state["stem.0.weight"]  # [c0, in_channels, 3, 3]
    extra = stem.new_zeros((stem.shape[0], context_channels) + tuple(stem.shape[2:]))
    state["stem.0.weight"] = torch.cat([stem, extra], dim=1)
    wider.load_state_dict(state)
    return wider.train(model.training)

