"""Test-time mirroring of the grasp net: the net also sees its crops mirrored, and the maps are averaged back.

A grasp at pixel (u, v) with closing angle θ (rad, image +u towards +v) is, in the crop mirrored left-right, a grasp at
(S - 1 - u, v) with angle -θ; mirrored top-bottom, at (u, S - 1 - v) with angle -θ; turned by 180 degrees (both
mirrors), at (S - 1 - u, S - 1 - v) with angle θ (a closing axis has no sign). Undoing the mirror and averaging
cancels part of the net's errors, as test-time augmentation does for classifiers; ``flips`` copies per crop (1, 2 or
4: `flipped_batch`) cost the net on that many times as many crops. Everything runs on torch tensors.
"""
from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from graspseg_ros.grasping.grasp_maps import angle_bin_centres

__all__ = ["FLIP_COUNTS", "MergedMaps", "check_flips", "flipped_batch", "merge_flipped"]

FLIP_COUNTS: tuple[int, ...] = (1, 2, 4)
# per copy: (mirror left-right, mirror top-bottom); an odd number of mirrors turns θ into -θ
_COPIES: tuple[tuple[bool, bool], ...] = ((False, False), (True, False), (False, True), (True, True))


class MergedMaps(NamedTuple):
    """Averaged maps, each ``[B, H, W]`` float32: quality in [0, 1], cos 2θ, sin 2θ, width / max_width_px."""

    quality: Tensor
    cos2: Tensor
    sin2: Tensor
    width: Tensor


def check_flips(flips: int) -> int:
    """``flips`` as an int of `FLIP_COUNTS`; ValueError otherwise."""
    if isinstance(flips, bool) or int(flips) != flips or int(flips) not in FLIP_COUNTS:
        raise ValueError(f"test_time_flips must be one of {FLIP_COUNTS}, got {flips!r}")
    return int(flips)


def _mirror(x: Tensor, left_right: bool, top_bottom: bool, width_dim: int = -1, height_dim: int = -2,
            extra_dims: tuple[int, ...] = ()) -> Tensor:
    """``x`` flipped along its image width and / or height axes (and ``extra_dims``, if any axis is flipped)."""
    dims = [d for d, on in ((width_dim, left_right), (height_dim, top_bottom)) if on]
    return x.flip(dims + list(extra_dims)) if dims else x


def flipped_batch(batch: Tensor, flips: int) -> Tensor:
    """``[B, C, H, W]`` -> ``[flips * B, C, H, W]``: the batch, then (flips >= 2) the batch mirrored left-right, then
    (flips = 4) mirrored top-bottom and turned by 180 degrees."""
    flips = check_flips(flips)
    return torch.cat([_mirror(batch, *_COPIES[f]) for f in range(flips)], dim=0)


def merge_flipped(quality_logits: Tensor, cos2: Tensor, sin2: Tensor, width: Tensor, flips: int,
                  angle_logits: Tensor | None = None) -> MergedMaps:
    """The net's maps on a `flipped_batch` (each ``[flips * B, 1, H, W]``; ``angle_logits`` ``[flips * B, k, H, W]``
    for an angle-class net, then ``cos2`` / ``sin2`` are not used) -> the averaged maps of the B crops in their own
    frames.

    Averaged per pixel, in the crop's own frame: the grasp quality as a probability (sigmoid of the logits), the
    width, and the angle: for an angle-class net the class probabilities (softmax), with a mirrored copy's classes
    taken in reverse order (class i of centre θ_i is class k - 1 - i of centre -θ_i), then cos 2θ / sin 2θ of the
    most likely class's centre; for a regression net the (cos 2θ, sin 2θ) vectors, with sin 2θ negated for a
    mirrored copy."""
    flips = check_flips(flips)
    n = quality_logits.shape[0]
    if n % flips:
        raise ValueError(f"a batch of {n} maps is not {flips} copies of the same crops")
    b = n // flips

    def copies(t: Tensor) -> list[Tensor]:  # each copy mirrored back into the crop's frame
        return [_mirror(t[f * b:(f + 1) * b], *_COPIES[f]) for f in range(flips)]

    def mean(ts: list[Tensor]) -> Tensor:
        return torch.stack(ts).mean(dim=0)

    quality = mean(copies(torch.sigmoid(quality_logits.float())))[:, 0]
    width_mean = mean(copies(width.float()))[:, 0]
    odd = [lr != tb for lr, tb in _COPIES[:flips]]  # the copies whose angles come back negated
    if angle_logits is not None:
        # [N, H, W, k], the classes last: contiguous for a channels-last net's output, where softmax and argmax over
        # the classes are several times faster than over dim 1 of a contiguous [N, k, H, W]
        probs = torch.softmax(angle_logits.float().permute(0, 2, 3, 1), dim=-1)
        total = probs[:b].clone()
        for f in range(1, flips):  # mirrored back (height 1, width 2), an odd copy's classes reversed
            lr, tb = _COPIES[f]
            total += _mirror(probs[f * b:(f + 1) * b], lr, tb, width_dim=2, height_dim=1,
                             extra_dims=(3,) if odd[f] else ())
        index = total.argmax(dim=-1)
        centres = torch.from_numpy(angle_bin_centres(angle_logits.shape[1])).to(index.device)
        theta = centres[index]
        return MergedMaps(quality, torch.cos(2 * theta), torch.sin(2 * theta), width_mean)
    cos_mean = mean(copies(cos2.float()))[:, 0]
    sin_mean = mean([-s if o else s for s, o in zip(copies(sin2.float()), odd)])[:, 0]
    return MergedMaps(quality, cos_mean, sin_mean, width_mean)
