"""GR-ConvNet-style pixelwise grasp network on depth crops (optionally RGB-D), its loss and checkpoints.

Input ``[B, C, H, W]``: depth in metres minus the crop's valid median and RGB (`prepare_depth_input`), then the
context channels (`graspseg_ros.grasping.context`); output maps at the input resolution (`GraspNetOutput`,
`BinnedGraspNetOutput`). The architecture is in `GraspNet`'s docstring, the loss in `grasp_loss`'s; checkpoints as
the segmentation model's (`save_model`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from graspseg_ros.checkpoints import (CHECKPOINT_KEYS, CheckpointError, config_from_dict, load_checkpoint,
                                      save_checkpoint)
from graspseg_ros.grasping.grasp_maps import angle_bin_centres
from graspseg_ros.segmentation.model import count_parameters

__all__ = [
    "CHECKPOINT_KEYS", "CheckpointError", "GraspNet", "GraspNetConfig", "GraspNetOutput", "LossTerms",
    "count_parameters", "grasp_loss", "inference_copy", "load_model", "normalise_depth", "prepare_depth_input",
    "quality_logits", "save_model", "QUALITY_LOSSES", "binned_output", "BinnedGraspNetOutput", "valid_median",
    "CONTEXT_CHANNELS",
]

HEAD_NAMES = ("quality", "cos2", "sin2", "width")
CONTEXT_CHANNELS = (0, 2)  # allowed values of GraspNetConfig.context_channels


@dataclass(frozen=True)
class GraspNetConfig:
    """Size of the grasp net.

    in_channels: 1 (depth) or 4 (depth + RGB).
    context_channels: 0, or 2 more input channels after those: the neighbours' depth and the pixels outside the image
        (`graspseg_ros.grasping.context`); the net takes ``input_channels`` = in_channels + context_channels.
    channels: channels of the full-resolution level and of the three downsampled levels (1/2, 1/4, 1/8).
    num_residual: residual blocks at 1/8 resolution (GR-ConvNet: 5).
    skips: additive encoder -> decoder skip connections at 1/4, 1/2 and full resolution.
    max_width_px: the width head predicts opening width / max_width_px (px of the network input).
    angle_bins: 0 = GR-ConvNet's cos 2θ / sin 2θ regression; k (even) = the angle as k classes of pi / k each (the
        keypoint paper's form): a softmax over k logits per pixel instead of the cos / sin heads.
    """

    in_channels: int = 1
    channels: tuple[int, int, int, int] = (16, 32, 64, 96)
    num_residual: int = 5
    skips: bool = True
    max_width_px: float = 150.0
    angle_bins: int = 0
    context_channels: int = 0

    def __post_init__(self) -> None:
        if self.in_channels not in (1, 4):
            raise ValueError(f"in_channels must be 1 (depth) or 4 (RGB-D), got {self.in_channels!r}")
        if self.context_channels not in CONTEXT_CHANNELS or isinstance(self.context_channels, bool):
            raise ValueError(f"context_channels must be one of {CONTEXT_CHANNELS}, got {self.context_channels!r}")
        chans = tuple(self.channels)
        if len(chans) != 4 or any(not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in chans):
            raise ValueError(f"channels must be 4 positive ints (full, 1/2, 1/4, 1/8 resolution), "
                             f"got {self.channels!r}")
        object.__setattr__(self, "channels", chans)
        if not isinstance(self.num_residual, int) or isinstance(self.num_residual, bool) or self.num_residual < 0:
            raise ValueError(f"num_residual must be an int >= 0, got {self.num_residual!r}")
        if not (isinstance(self.max_width_px, (int, float)) and math.isfinite(self.max_width_px)
                and self.max_width_px > 0):
            raise ValueError(f"max_width_px must be a positive number of pixels, got {self.max_width_px!r}")
        if (not isinstance(self.angle_bins, int) or isinstance(self.angle_bins, bool) or self.angle_bins < 0
                or self.angle_bins == 1 or self.angle_bins % 2):
            raise ValueError(f"angle_bins must be 0 (cos / sin regression) or an even number >= 2, got "
                             f"{self.angle_bins!r}")

    multiple = 8  # H and W are padded to a multiple of 2 ** 3

    @property
    def input_channels(self) -> int:
        """Channels of the net's input: depth (+ RGB) + context."""
        return self.in_channels + self.context_channels

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, not tuples) for a checkpoint."""
        data = dataclasses.asdict(self)
        data["channels"] = list(self.channels)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "GraspNetConfig":
        """Config from a dict (as stored in a checkpoint); unknown keys are an error."""
        return config_from_dict(cls, data)


class GraspNetOutput(NamedTuple):
    """The four output maps, each ``[B, 1, H, W]`` float32:

    * ``quality``: **logits**; the grasp quality in [0, 1] is ``sigmoid(quality)`` (`quality_prob`). The loss applies
      the same sigmoid, so training and inference agree.
    * ``cos2``, ``sin2``: cos 2θ and sin 2θ of the angle θ of the jaw-closing axis (rad, image +u towards +v). Linear
      heads (no tanh), as GR-ConvNet; θ = atan2(sin2, cos2) / 2 does not depend on the vector's length.
    * ``width``: opening width along the closing axis divided by the config's ``max_width_px`` (0..1 in the labels,
      linear head; clamp before use).
    """

    quality: Tensor  # logits
    cos2: Tensor
    sin2: Tensor
    width: Tensor  # opening / max_width_px

    def quality_prob(self) -> Tensor:
        """Grasp quality in [0, 1] (sigmoid of the logits)."""
        return torch.sigmoid(self.quality)

    def angle(self) -> Tensor:
        """Angle of the closing axis (rad, in (-pi/2, pi/2]) from cos 2θ and sin 2θ."""
        return 0.5 * torch.atan2(self.sin2, self.cos2)


class BinnedGraspNetOutput(NamedTuple):
    """Output of an angle-class net (``angle_bins`` = k > 0): the four maps of `GraspNetOutput` in the same places
    (cos 2θ / sin 2θ of the centre angle of the most likely class) and the angle-class logits ``[B, k, H, W]``
    (a softmax over k: which closing direction worked at the pixel)."""

    quality: Tensor
    cos2: Tensor
    sin2: Tensor
    width: Tensor
    angle_logits: Tensor

    def quality_prob(self) -> Tensor:
        return torch.sigmoid(self.quality)

    def angle(self) -> Tensor:
        return 0.5 * torch.atan2(self.sin2, self.cos2)


def _conv_bn_relu(in_ch: int, out_ch: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True))


def _up_bn_relu(in_ch: int, out_ch: int) -> nn.Sequential:
    """4x4 stride-2 transposed conv: exactly doubles H and W."""
    return nn.Sequential(nn.ConvTranspose2d(in_ch, out_ch, 4, stride=2, padding=1, bias=False),
                         nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    """conv3x3-BN-ReLU-conv3x3-BN + identity, then ReLU (GR-ConvNet's residual block)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels),
                                  nn.ReLU(inplace=True),
                                  nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels))

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(x + self.body(x))


class GraspNet(nn.Module):
    """``forward(x [B, C, H, W]) -> GraspNetOutput`` at the input resolution (`BinnedGraspNetOutput` with
    ``angle_bins`` = k > 0: k angle-class logits per pixel instead of the cos / sin heads).

    GR-ConvNet (Kumra et al.), made smaller for a 2-core CPU: 3x3 conv + BatchNorm + ReLU stem at full resolution;
    three stride-2 conv-BN-ReLU downsamplings; ``num_residual`` residual blocks (two 3x3 conv-BN, identity shortcut)
    at 1/8 resolution; three 4x4 stride-2 transposed conv-BN-ReLU upsamplings back to full resolution, each followed
    by an additive skip connection from the encoder level of the same size (``skips=True``; GR-ConvNet has none, they
    sharpen the peak positions for almost no cost); one 3x3 conv-BN-ReLU and four 1x1 heads. The heads run in
    float32 also under bf16 autocast. H and W need not be multiples of 8: the input is padded at the bottom / right
    with 0 (= the median depth) and the outputs cropped back.
    """

    def __init__(self, config: GraspNetConfig = GraspNetConfig()) -> None:
        super().__init__()
        self.config = config
        c0, c1, c2, c3 = config.channels
        self.stem = _conv_bn_relu(config.input_channels, c0)
        self.down1 = _conv_bn_relu(c0, c1, stride=2)
        self.down2 = _conv_bn_relu(c1, c2, stride=2)
        self.down3 = _conv_bn_relu(c2, c3, stride=2)
        self.residual = nn.Sequential(*[ResidualBlock(c3) for _ in range(config.num_residual)])
        self.up3 = _up_bn_relu(c3, c2)
        self.up2 = _up_bn_relu(c2, c1)
        self.up1 = _up_bn_relu(c1, c0)
        self.refine = _conv_bn_relu(c0, c0)
        # one 1x1 conv = all heads: quality, cos 2θ, sin 2θ, width; or quality, k angle-class logits, width
        outputs = len(HEAD_NAMES) if config.angle_bins == 0 else config.angle_bins + 2
        self.heads = nn.Conv2d(c0, outputs, kernel_size=1)
        self._init_heads()

    def _init_heads(self) -> None:
        nn.init.normal_(self.heads.weight, std=1e-2)
        nn.init.zeros_(self.heads.bias)
        with torch.no_grad():
            self.heads.bias[0] = -2.0  # untrained quality ~ sigmoid(-2) = 0.12: mostly "no grasp", like the labels

    def forward(self, x: Tensor) -> GraspNetOutput | BinnedGraspNetOutput:
        if x.dim() != 4 or x.shape[1] != self.config.input_channels:
            raise ValueError(f"expected input [B, {self.config.input_channels}, H, W], got {tuple(x.shape)}")
        height, width = x.shape[-2:]
        m = GraspNetConfig.multiple
        pad_h, pad_w = (-height) % m, (-width) % m
        if pad_h or pad_w:
            x = F.pad(x, (0, pad_w, 0, pad_h))
        out = self.decode(*self.encode(x))
        if pad_h or pad_w:
            out = out[..., :height, :width]
        return self.named_output(out)

    def encode(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The encoder on an input whose H and W are multiples of `GraspNetConfig.multiple` (`forward` pads to that):
        (the residual blocks' output at 1/8 of the resolution, and the stem's, first and second downsampling's
        features for the skips)."""
        f0 = self.stem(x)
        f1 = self.down1(f0)
        f2 = self.down2(f1)
        return self.residual(self.down3(f2)), f0, f1, f2

    def decode(self, y: Tensor, f0: Tensor, f1: Tensor, f2: Tensor) -> Tensor:
        """The decoder and the 1x1 heads on `encode`'s output: all head channels ``[B, outputs, H, W]`` float32."""
        y = self.up3(y)
        if self.config.skips:
            y = y + f2
        y = self.up2(y)
        if self.config.skips:
            y = y + f1
        y = self.up1(y)
        if self.config.skips:
            y = y + f0
        y = self.refine(y)
        with torch.autocast(device_type=y.device.type, enabled=False):
            return self.heads(y.float())

    def named_output(self, out: Tensor) -> GraspNetOutput | BinnedGraspNetOutput:
        """`decode`'s head channels as the named maps of `forward`."""
        if self.config.angle_bins:
            return binned_output(out[:, :1], out[:, 1:-1], out[:, -1:])
        q, c, s, w = out.split(1, dim=1)
        return GraspNetOutput(q, c, s, w)


def binned_output(quality: Tensor, angle_logits: Tensor, width: Tensor) -> BinnedGraspNetOutput:
    """The four maps of an angle-class net from its quality logits ``[B, 1, H, W]``, angle-class logits
    ``[B, k, H, W]`` and width: cos 2θ / sin 2θ of the most likely class's centre."""
    index = angle_logits.argmax(dim=1, keepdim=True)
    centres = torch.from_numpy(angle_bin_centres(angle_logits.shape[1])).to(angle_logits.device)
    theta = centres[index]
    return BinnedGraspNetOutput(quality, torch.cos(2 * theta), torch.sin(2 * theta), width, angle_logits)


# ----------------------------------------------------------------------------------------------------------------
# Input
# ----------------------------------------------------------------------------------------------------------------


def valid_median(depth_m: np.ndarray) -> float | None:
    """The median of a depth crop's valid pixels (finite, > 0; float32 arithmetic); None when it has none. The value
    `normalise_depth` subtracts."""
    d = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    return float(np.median(d[valid])) if valid.any() else None


def normalise_depth(depth_m: np.ndarray, median: float | None = None) -> np.ndarray:
    """Depth crop ``[H, W]`` (m, NaN / inf / <= 0 invalid) -> float32 depth minus its valid median, invalid -> 0.

    An all-invalid crop gives all zeros. ``median``: the crop's `valid_median`, where the caller has it already (the
    context channels need it too); None computes it.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth crop must be 2-D [H, W], got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return np.zeros(d.shape, dtype=np.float32)
    centre = np.float32(np.median(d[valid]) if median is None else median)
    return np.where(valid, d - centre, np.float32(0.0)).astype(np.float32)


def prepare_depth_input(depth_m: np.ndarray, rgb: np.ndarray | None = None,
                        median: float | None = None) -> Tensor:
    """Network input ``[1, C, H, W]`` float32 from a depth crop ``[H, W]`` (m) and optionally an RGB crop.

    Depth: `normalise_depth` (minus the valid median, invalid -> 0; ``median`` as there), so the net sees relative
    depth in metres (objects on a table come out negative) whatever the camera height. RGB ``[H, W, 3]`` uint8
    (0..255) or float (0..1): scaled to [0, 1] and shifted by -0.5; gives C = 4 (depth first). Also accepts a batch
    of depth crops ``[B, H, W]`` (without RGB, without ``median``).
    """
    d = np.asarray(depth_m)
    if d.ndim == 3 and rgb is None:
        if median is not None:
            raise ValueError("median is for one crop; a batch of crops takes none")
        return torch.cat([prepare_depth_input(crop) for crop in d], dim=0)
    depth = torch.from_numpy(normalise_depth(d, median))[None, None]
    if rgb is None:
        return depth
    colour = np.asarray(rgb)
    if colour.shape != (*d.shape, 3):
        raise ValueError(f"rgb must be [H, W, 3] matching the depth {d.shape}, got {colour.shape}")
    colour = colour.astype(np.float32) / (255.0 if np.issubdtype(colour.dtype, np.integer) else 1.0) - 0.5
    return torch.cat([depth, torch.from_numpy(np.ascontiguousarray(colour.transpose(2, 0, 1)))[None]], dim=1)


# ----------------------------------------------------------------------------------------------------------------
# Loss
# ----------------------------------------------------------------------------------------------------------------


class LossTerms(NamedTuple):
    """Total loss and its terms (scalars); ``angle`` is the angle-class cross-entropy (None for a cos / sin net)."""

    total: Tensor
    quality: Tensor
    cos2: Tensor
    sin2: Tensor
    width: Tensor
    angle: Tensor | None = None


def _as_target(t: Tensor, like: Tensor, name: str) -> Tensor:
    if t.dim() == 3:
        t = t.unsqueeze(1)
    if t.shape != like.shape:
        raise ValueError(f"target {name} has shape {tuple(t.shape)}, expected {tuple(like.shape)} (or without the "
                         f"channel dim)")
    return t.to(like.dtype)


QUALITY_LOSSES = ("smooth_l1", "bce")


def grasp_loss(pred: GraspNetOutput | BinnedGraspNetOutput, target: GraspNetOutput | Sequence[Tensor], *,
               geometry_where_quality: bool = True, beta: float = 1.0,
               weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0), quality_loss: str = "smooth_l1",
               positive_weight: float = 1.0, angle_weight: float = 1.0) -> LossTerms:
    """Loss of ``pred`` against ``target`` = (quality 0..1, cos 2θ, sin 2θ, width / max_width_px[, angle classes]).

    Quality term, on every pixel: ``'smooth_l1'`` (GR-ConvNet) compares ``sigmoid(pred.quality)`` with the target;
    ``'bce'`` is the binary cross-entropy of the logits, with the pixels of target quality > 0 weighted by
    ``positive_weight`` (the gradient of a smooth L1 on a probability vanishes where the net is sure, so a net that
    starts at "no grasp anywhere" learns the few grasp pixels slowly; cross-entropy does not have that plateau).
    The cos 2θ, sin 2θ and width terms are smooth L1 (``beta``); with ``geometry_where_quality`` they are means over
    the pixels whose target quality is > 0 (0 when there are none), otherwise means over every pixel. Targets may be
    ``[B, H, W]`` or ``[B, 1, H, W]``. ``weights`` multiply the four terms in the total.

    An angle-class net (``pred`` a `BinnedGraspNetOutput`) needs a fifth target, ``[B, k, H, W]``: 1 where a
    successful grasp of that angle class covers the pixel (several classes may be 1 at one pixel). Its cos 2θ /
    sin 2θ terms are 0; instead ``angle`` (weighted by ``angle_weight`` in the total) is the cross-entropy of the
    softmax over the classes against the classes' shares at the pixel, averaged over the grasp pixels.
    """
    if quality_loss not in QUALITY_LOSSES:
        raise ValueError(f"quality_loss must be one of {QUALITY_LOSSES}, got {quality_loss!r}")
    if not (math.isfinite(positive_weight) and positive_weight > 0):
        raise ValueError(f"positive_weight must be > 0, got {positive_weight}")
    target = tuple(target)
    if len(target) == 5 and target[4] is None:
        target = target[:4]
    binned = isinstance(pred, BinnedGraspNetOutput)
    if len(target) != (5 if binned else 4):
        raise ValueError(f"expected {'5 targets (with angle classes)' if binned else '4 targets'}, got {len(target)}")
    tq, tc, ts, tw = (_as_target(t, p, n) for t, p, n in zip(target[:4], pred[:4], HEAD_NAMES))

    def quality_term(logits: Tensor, wanted: Tensor) -> Tensor:
        logits = logits.float()
        if quality_loss == "bce":
            pixel_weight = 1.0 + (positive_weight - 1.0) * (wanted > 0).to(logits.dtype)
            return F.binary_cross_entropy_with_logits(logits, wanted, weight=pixel_weight)
        return F.smooth_l1_loss(torch.sigmoid(logits), wanted, beta=beta)

    quality = quality_term(pred.quality, tq)
    mask = (tq > 0).to(torch.float32)
    count = mask.sum()
    angle = None
    if binned:
        classes = target[4].to(torch.float32)
        if classes.shape != pred.angle_logits.shape:
            raise ValueError(f"angle-class target has shape {tuple(classes.shape)}, expected "
                             f"{tuple(pred.angle_logits.shape)}")
        # cross-entropy against the share of each class among the grasps that worked at the pixel
        share = classes / classes.sum(dim=1, keepdim=True).clamp(min=1e-6)
        per_pixel = -(share * F.log_softmax(pred.angle_logits.float(), dim=1)).sum(dim=1, keepdim=True)
        labelled = mask * (classes.sum(dim=1, keepdim=True) > 0)
        angle = (per_pixel * labelled).sum() / labelled.sum().clamp(min=1.0)

    def geometry_term(p: Tensor, t: Tensor) -> Tensor:
        if not geometry_where_quality:
            return F.smooth_l1_loss(p.float(), t, beta=beta)
        per_pixel = F.smooth_l1_loss(p.float(), t, beta=beta, reduction="none")
        return (per_pixel * mask).sum() / count.clamp(min=1.0)

    zero = torch.zeros((), dtype=torch.float32, device=tq.device)
    cos2, sin2 = (zero, zero) if binned else (geometry_term(pred.cos2, tc), geometry_term(pred.sin2, ts))
    width = geometry_term(pred.width, tw)
    total = weights[0] * quality + weights[1] * cos2 + weights[2] * sin2 + weights[3] * width
    if angle is not None:
        total = total + angle_weight * angle
    return LossTerms(total, quality, cos2, sin2, width, angle)


def quality_logits(probability: Tensor, eps: float = 1e-4) -> Tensor:
    """Inverse sigmoid (clamped to [eps, 1 - eps]): logits whose `GraspNetOutput.quality_prob` is ``probability``."""
    p = probability.clamp(eps, 1.0 - eps)
    return torch.log(p) - torch.log1p(-p)


# ----------------------------------------------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------------------------------------------


def save_model(path: str | Path, model: GraspNet, metadata: Mapping[str, Any] | None = None) -> None:
    """Write ``{'state_dict', 'config', 'metadata'}`` to ``path`` (see graspseg_ros.checkpoints), readable with
    ``torch.load(weights_only=True)``. Conventional metadata keys (optional): ``'crop_size'`` (px), ``'train_steps'``,
    ``'data'``."""
    save_checkpoint(path, model, model.config.to_dict(), metadata)


def load_model(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[GraspNet, dict]:
    """Load a checkpoint written by `save_model`: ``(model in eval mode, metadata dict)``.

    FileNotFoundError when ``path`` does not exist; `CheckpointError` (a ValueError) when it is not a torch
    checkpoint, lacks a key, has an invalid config or weights that do not fit the config.
    """
    return load_checkpoint(path, lambda config: GraspNet(GraspNetConfig.from_dict(config)), "grasp net",
                           map_location)


# ----------------------------------------------------------------------------------------------------------------
# Inference
# ----------------------------------------------------------------------------------------------------------------


def _fuse_sequential(seq: nn.Sequential) -> None:
    """Fold every (Conv2d | ConvTranspose2d, BatchNorm2d) pair of ``seq`` into the conv, in place."""
    mods = list(seq)
    for i in range(len(mods) - 1):
        conv, bn = mods[i], mods[i + 1]
        if isinstance(bn, nn.BatchNorm2d) and isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)):
            seq[i] = torch.nn.utils.fusion.fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, nn.ConvTranspose2d))
            seq[i + 1] = nn.Identity()


def inference_copy(model: GraspNet, dtype: torch.dtype = torch.float32, channels_last: bool = True) -> GraspNet:
    """A copy of ``model`` for fast CPU inference: eval mode, BatchNorm folded into the convolutions, weights cast to
    ``dtype`` (e.g. torch.bfloat16; the 1x1 heads stay float32), channels-last memory format. The original is not
    touched. Feed it inputs of the same dtype (and channels-last); outputs are float32 GraspNetOutput.
    """
    import copy

    fused = copy.deepcopy(model).eval()
    for module in list(fused.modules()):
        if isinstance(module, nn.Sequential):
            _fuse_sequential(module)
    fused = fused.to(dtype)
    fused.heads.float()
    if channels_last:
        fused = fused.to(memory_format=torch.channels_last)
    return fused
