"""Encoder-decoder U-Net of Fast UOIS: organised XYZ cloud -> 3-class semantics + 3D centre offsets.

Input: the organised point cloud P in the camera optical frame (REP-103: x right, y down, z forward), metres,
``[B, 3, H, W]``, invalid pixels 0 (`prepare_input`; a real point always has z > 0). Output at the input resolution:
class logits (`BACKGROUND`, `TABLE`, `OBJECT`) and centre offsets V (metres), the centre votes being ``U = P + V``
(`SegmentationUNet`). Checkpoints: `save_model` / `load_model`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from graspseg_ros.checkpoints import config_from_dict, load_checkpoint, save_checkpoint

BACKGROUND = 0
TABLE = 1
OBJECT = 2
NUM_CLASSES = 3

RESIZE_MODES = ("nearest", "area")


@dataclass(frozen=True)
class UNetConfig:
    """Size of the U-Net.

    base_channels: channels of the full-resolution level; level l has min(base * 2**l, max_channels).
    depth: number of stride-2 downsamplings (the bottleneck is at 1 / 2**depth of the input size).
    groups: GroupNorm groups in every block (must divide every level's channel count).
    in_channels: 3 (XYZ in metres, invalid = 0).
    num_classes: 3 (background, table, object).
    max_channels: cap on the channel count of the deep levels.
    offset_scale: factor on the raw offset head output (metres per unit).
    """

    base_channels: int = 16
    depth: int = 4
    groups: int = 4
    in_channels: int = 3
    num_classes: int = NUM_CLASSES
    max_channels: int = 128
    offset_scale: float = 0.1

    def __post_init__(self) -> None:
        for name in ("base_channels", "depth", "groups", "in_channels", "num_classes", "max_channels"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"UNetConfig.{name} must be a positive int, got {value!r}")
        if self.max_channels < self.base_channels:
            raise ValueError(f"max_channels ({self.max_channels}) must be >= base_channels ({self.base_channels})")
        for channels in self.channels():
            if channels % self.groups:
                raise ValueError(f"GroupNorm groups ({self.groups}) must divide every level's channels "
                                 f"{self.channels()}")
        if not (math.isfinite(self.offset_scale) and self.offset_scale > 0):
            raise ValueError(f"offset_scale must be a positive number, got {self.offset_scale}")

    def channels(self) -> tuple[int, ...]:
        """Channel count of every level, full resolution first (``depth + 1`` entries)."""
        return tuple(min(self.base_channels * 2 ** level, self.max_channels) for level in range(self.depth + 1))

    @property
    def multiple(self) -> int:
        """H and W are padded up to a multiple of this (2 ** depth)."""
        return 2 ** self.depth

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "UNetConfig":
        """Config from a dict (as stored in a checkpoint); unknown keys are an error."""
        return config_from_dict(cls, data)


class ConvGNReLU(nn.Sequential):
    """3x3 conv (no bias) -> GroupNorm -> ReLU; ``stride=2`` halves the resolution."""

    def __init__(self, in_channels: int, out_channels: int, groups: int, stride: int = 1) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=stride, padding=1, bias=False),
            nn.GroupNorm(groups, out_channels),
            nn.ReLU(inplace=True),
        )



def unet_features(x: Tensor, encoder: nn.ModuleList, decoder: nn.ModuleList) -> Tensor:
    """A U-Net pass: each encoder block's output is kept as a skip; each decoder block takes the coarser features,
    upsampled (nearest) to the next skip's size, concatenated with that skip (innermost skip first)."""
    skips: list[Tensor] = []
    for block in encoder:
        x = block(x)
        skips.append(x)
    x = skips.pop()
    for block in decoder:
        skip = skips.pop()
        x = block(torch.cat((F.interpolate(x, size=skip.shape[-2:], mode="nearest"), skip), dim=1))
    return x

class SegmentationUNet(nn.Module):
    """U-Net: ``forward(xyz [B,3,H,W]) -> (logits [B,3,H,W], offsets [B,3,H,W])``.

    ``logits``: class scores, 0 = background, 1 = table, 2 = object. ``offsets``: for every pixel the 3D vector
    (metres, camera frame) from its point to the centre of the object it belongs to.

    Architecture (paper Sec. 3.1 / Fig. 2, without the ESP modules): CGR blocks (3x3 conv, GroupNorm, ReLU). The
    encoder has ``depth + 1`` levels of two CGR blocks each; every level after the first starts with a stride-2 CGR
    (cheaper than max-pool + conv on a CPU). Channels double per level from ``base_channels`` up to
    ``max_channels``. The decoder upsamples (nearest), concatenates the skip connection and applies two CGR blocks.
    Both heads are single 1x1 convs (the paper's H_phi and M_gamma); the offset head's output is multiplied by
    ``offset_scale`` so an untrained net predicts offsets of a few centimetres. The heads always run in float32,
    also under bf16 autocast, so the offsets used for seeding keep full precision. H and W need not be divisible by
    ``2 ** depth``: the input is zero-padded at the bottom / right (zero = invalid point) and the outputs are
    cropped back.
    """

    def __init__(self, config: UNetConfig = UNetConfig()) -> None:
        super().__init__()
        self.config = config
        ch = config.channels()
        g = config.groups
        self.encoder = nn.ModuleList()
        self.encoder.append(nn.Sequential(ConvGNReLU(config.in_channels, ch[0], g), ConvGNReLU(ch[0], ch[0], g)))
        for level in range(1, config.depth + 1):
            self.encoder.append(nn.Sequential(ConvGNReLU(ch[level - 1], ch[level], g, stride=2),
                                              ConvGNReLU(ch[level], ch[level], g)))
        self.decoder = nn.ModuleList()
        for level in range(config.depth - 1, -1, -1):
            self.decoder.append(nn.Sequential(ConvGNReLU(ch[level + 1] + ch[level], ch[level], g),
                                              ConvGNReLU(ch[level], ch[level], g)))
        self.semantic_head = nn.Conv2d(ch[0], config.num_classes, kernel_size=1)
        self.offset_head = nn.Conv2d(ch[0], 3, kernel_size=1)

    def forward(self, xyz: Tensor) -> tuple[Tensor, Tensor]:
        if xyz.dim() != 4 or xyz.shape[1] != self.config.in_channels:
            raise ValueError(f"expected input [B, {self.config.in_channels}, H, W], got {tuple(xyz.shape)}")
        height, width = xyz.shape[-2:]
        m = self.config.multiple
        pad_h, pad_w = (-height) % m, (-width) % m
        x = unet_features(F.pad(xyz, (0, pad_w, 0, pad_h)) if (pad_h or pad_w) else xyz, self.encoder, self.decoder)
        with torch.autocast(device_type=x.device.type, enabled=False):
            features = x.float()
            logits = self.semantic_head(features)
            offsets = self.offset_head(features) * self.config.offset_scale
        if pad_h or pad_w:
            logits = logits[..., :height, :width]
            offsets = offsets[..., :height, :width]
        return logits, offsets


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def prepare_input(xyz: np.ndarray | Tensor) -> Tensor:
    """Organised cloud ``[H, W, 3]`` (metres, NaN = invalid) -> network input ``[1, 3, H, W]`` float32, invalid = 0.

    Also accepts a batch ``[B, H, W, 3]``. A pixel is invalid when any coordinate is non-finite.
    """
    t = torch.as_tensor(np.asarray(xyz, dtype=np.float32) if not isinstance(xyz, Tensor) else xyz,
                        dtype=torch.float32)
    if t.dim() == 3:
        t = t.unsqueeze(0)
    if t.dim() != 4 or t.shape[-1] != 3:
        raise ValueError(f"expected an organised cloud [H, W, 3] or [B, H, W, 3], got {tuple(t.shape)}")
    valid = torch.isfinite(t).all(dim=-1, keepdim=True)
    t = torch.where(valid, t, torch.zeros((), dtype=t.dtype))
    return t.permute(0, 3, 1, 2).contiguous()


def valid_mask(xyz: np.ndarray) -> np.ndarray:
    """``[H, W]`` bool: pixels whose three coordinates are finite."""
    return np.isfinite(np.asarray(xyz)).all(axis=-1)


def fill_invalid_nearest(xyz: np.ndarray, max_fraction: float = 0.5) -> np.ndarray:
    """An organised cloud ``[H, W, 3]`` whose invalid pixels take the point of their nearest valid pixel (a copy;
    unchanged when nothing is invalid, or when more than ``max_fraction`` is: then there is too little to fill from).

    The net was trained on complete rendered depth; a real stereo camera leaves holes at object edges and in the
    shadows beside them, and an invalid pixel reaches the net as a point at the camera centre."""
    xyz = np.asarray(xyz, dtype=np.float32)
    valid = valid_mask(xyz)
    missing = int(valid.size - np.count_nonzero(valid))
    if missing == 0 or missing > max_fraction * valid.size:
        return xyz
    _, nearest = cv2.distanceTransformWithLabels(np.where(valid, 0, 255).astype(np.uint8), cv2.DIST_L2, 3,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
    # labels number the valid (zero) pixels 1..N in row-major order
    source = np.flatnonzero(valid.ravel())
    out = xyz.reshape(-1, 3).copy()
    holes = np.flatnonzero(~valid.ravel())
    out[holes] = out[source[nearest.ravel()[holes] - 1]]
    return out.reshape(xyz.shape)


def resize_cloud(xyz: np.ndarray, size: tuple[int, int], mode: str = "nearest") -> np.ndarray:
    """Resample an organised cloud ``[H, W, 3]`` (NaN = invalid) to ``size = (width, height)``.

    ``nearest`` picks one source pixel per output pixel (for an integer factor f exactly ``xyz[::f, ::f]``): no
    mixed-depth points at object edges. ``area`` averages the valid points of each source block (a block without a
    valid point stays NaN); smoother but blends depths across object boundaries. Use the same mode for training data
    and inference.
    """
    xyz = np.asarray(xyz, dtype=np.float32)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"expected an organised cloud [H, W, 3], got shape {xyz.shape}")
    width, height = int(size[0]), int(size[1])
    if width <= 0 or height <= 0:
        raise ValueError(f"size must be positive (width, height), got {size}")
    if mode not in RESIZE_MODES:
        raise ValueError(f"resize mode must be one of {RESIZE_MODES}, got {mode!r}")
    if (xyz.shape[1], xyz.shape[0]) == (width, height):
        return xyz
    if mode == "nearest":
        src_h, src_w = xyz.shape[:2]
        if src_h % height == 0 and src_w % width == 0:
            return np.ascontiguousarray(xyz[:: src_h // height, :: src_w // width])
        return cv2.resize(xyz, (width, height), interpolation=cv2.INTER_NEAREST)
    valid = valid_mask(xyz)
    filled = np.where(valid[..., None], xyz, 0.0).astype(np.float32)
    sums = cv2.resize(filled, (width, height), interpolation=cv2.INTER_AREA)
    weight = cv2.resize(valid.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)
    out = np.full((height, width, 3), np.nan, dtype=np.float32)
    ok = weight > 1e-6
    out[ok] = sums[ok] / weight[ok, None]
    return out


def save_model(path: str | Path, model: SegmentationUNet, config: UNetConfig | None = None,
               metadata: Mapping[str, Any] | None = None) -> None:
    """Write ``{'state_dict', 'config', 'metadata'}`` to ``path`` (see graspseg_ros.checkpoints), readable with
    ``torch.load(weights_only=True)``.

    ``config`` defaults to ``model.config`` and must match it. Conventional metadata keys (all optional):
    ``'input_size': [W, H]`` (the resolution the net was trained at), ``'inference_size'`` (a recommended working
    size; the segmenter's default is this, else ``input_size``), ``'resize_mode'``, ``'train_steps'``.
    """
    config = model.config if config is None else config
    if config != model.config:
        raise ValueError(f"config {config} does not match the model's {model.config}")
    save_checkpoint(path, model, dataclasses.asdict(config), metadata)


def load_model(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[SegmentationUNet, dict]:
    """Load a checkpoint written by `save_model`: returns ``(model in eval mode, metadata dict)``.

    Raises FileNotFoundError when ``path`` does not exist and `CheckpointError` (a ValueError) when the file is not a
    torch checkpoint, lacks one of ``'state_dict'``, ``'config'``, ``'metadata'``, or its weights do not fit its config.
    """
    return load_checkpoint(path, lambda config: SegmentationUNet(UNetConfig.from_dict(config)), "segmentation",
                           map_location)
