"""Region refinement of instance masks (the Region Refinement Network stage of UOIS-Net-3D), ROS-free.

For every initial mask of a label image: a square crop around the mask's box (``padding`` of the box side on each
side) of the colour image, the organised cloud and the mask itself, resized to ``crop_size`` x ``crop_size``
(`extract_crops`); a small encoder-decoder (`RefinementNet`) predicts the refined mask in the crop; the refined masks
go back into a label image (`paste_masks`): the initial mask's full-resolution edge is kept wherever the net kept it,
overlaps go to the more probable instance, and a refined mask that is too small or has drifted away from its
initial mask is replaced by the initial one. `RegionRefiner` does it for all
instances of a frame in one batched forward pass. Training data: `refinement_data`; trainer: `refinement_train`;
the registered method: `refined`.

Input channels of the net, in this order (`input_channels`):

* colour (``rgb``): R, G, B as ``(value / 255 - 0.5) / 0.25``, then (``rgb_flag``) a flag channel, 1 where the colour
  is real, 0 when the frame has none, the colour channels then being 0. A net trained with colour dropout
  (``graspseg-train-refiner --rgb-dropout``) therefore refines depth-only frames too (`RefinementConfig.depth_only`);
* X, Y, Z minus the median of the initial mask's valid points, divided by ``xyz_scale_m`` and clipped to
  +-``XYZ_CLIP``, 0 where invalid; then a validity channel (1 = finite point);
* the initial mask (1 inside).

The colour is resized by area averaging (shrinking) or bilinearly (enlarging), the cloud by nearest neighbour (no
mixed-depth points at edges), the mask bilinearly (a soft edge at the crop's scale).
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
from scipy import ndimage
from torch import Tensor, nn

from graspseg_ros.checkpoints import config_from_dict, load_checkpoint, save_checkpoint
from graspseg_ros.segmentation.model import unet_features

RGB_MEAN = 0.5
RGB_STD = 0.25
XYZ_CLIP = 4.0
STEM_FACTOR = 2  # the net works at crop_size / 2 (pixel unshuffle in, pixel shuffle out)


@dataclass(frozen=True)
class RefinementConfig:
    """The refinement net and the crops it reads (stored in its checkpoint: the crops must match the training).

    crop_size: side of the square crop in pixels (a multiple of 2 * 2 ** (len(channels) - 1)).
    channels: widths of the encoder levels; level 0 works at crop_size / 2, each further level at half the previous.
    groups: GroupNorm groups (must divide every width).
    rgb: colour channels are inputs; rgb_flag: plus the flag channel that says whether the colour is real.
    padding: crop margin on each side as a share of the mask box's longer side.
    min_crop_px: the smallest crop side in image pixels (tiny masks get some context).
    xyz_scale_m: metres per unit of the centred XYZ channels.
    mask_prior: the net's output is a correction: ``mask_prior * (2 m - 1)`` (m: the initial mask channel) is added
    to its logits, so an untrained net returns the initial mask and training learns where to change it (0: off).
    """

    crop_size: int = 64
    channels: tuple[int, ...] = (16, 32, 64, 64)
    groups: int = 4
    rgb: bool = True
    rgb_flag: bool = True
    padding: float = 0.3
    min_crop_px: int = 16
    xyz_scale_m: float = 0.05
    mask_prior: float = 0.0

    def __post_init__(self) -> None:
        if not self.channels or any(not isinstance(c, int) or c < 1 for c in self.channels):
            raise ValueError(f"channels must be positive ints, got {self.channels!r}")
        if any(c % self.groups for c in self.channels) or self.groups < 1:
            raise ValueError(f"groups ({self.groups}) must divide every width of {self.channels}")
        if self.crop_size < 8 or self.crop_size % self.multiple:
            raise ValueError(f"crop_size must be a multiple of {self.multiple} (>= 8), got {self.crop_size}")
        if self.rgb_flag and not self.rgb:
            raise ValueError("rgb_flag needs rgb (the flag says whether the colour channels are real)")
        if not (math.isfinite(self.padding) and 0 <= self.padding <= 2):
            raise ValueError(f"padding must be in [0, 2], got {self.padding}")
        if self.min_crop_px < 1:
            raise ValueError(f"min_crop_px must be >= 1, got {self.min_crop_px}")
        if not (math.isfinite(self.xyz_scale_m) and self.xyz_scale_m > 0):
            raise ValueError(f"xyz_scale_m must be > 0, got {self.xyz_scale_m}")
        if not (math.isfinite(self.mask_prior) and self.mask_prior >= 0):
            raise ValueError(f"mask_prior must be >= 0, got {self.mask_prior}")

    @property
    def multiple(self) -> int:
        return STEM_FACTOR * 2 ** (len(self.channels) - 1)

    @property
    def in_channels(self) -> int:
        return len(input_channels(self))

    @property
    def depth_only(self) -> bool:
        """Whether the net can refine without colour: it has no colour input, or it has the flag channel."""
        return not self.rgb or self.rgb_flag

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RefinementConfig":
        return config_from_dict(cls, data)


def input_channels(config: RefinementConfig) -> tuple[str, ...]:
    """The names of the net's input channels in order."""
    colour = ("r", "g", "b") + (("rgb_flag",) if config.rgb_flag else ()) if config.rgb else ()
    return colour + ("x", "y", "z", "valid", "mask")


# ------------------------------------------------------------------------------------------------- the net
def _block(in_channels: int, out_channels: int, groups: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False),
                         nn.GroupNorm(groups, out_channels), nn.ReLU(inplace=True))


class RefinementNet(nn.Module):
    """``forward(x [B, C, S, S]) -> logits [B, 1, S, S]`` of the refined mask.

    A small U-Net: a 2x2 pixel unshuffle makes the first level work at S / 2 (cheaper on a CPU than full-resolution
    convolutions of few channels), then per level two 3x3 conv-GroupNorm-ReLU blocks (the first of each deeper level
    with stride 2); the decoder upsamples (nearest), concatenates the skip and applies two blocks; a 1x1 conv gives
    4 logits per S / 2 pixel that a pixel shuffle turns into the S x S map, plus ``mask_prior`` x (2 x the initial
    mask channel - 1).
    """

    def __init__(self, config: RefinementConfig = RefinementConfig()) -> None:
        super().__init__()
        self.config = config
        ch, g = config.channels, config.groups
        stem = config.in_channels * STEM_FACTOR ** 2
        self.encoder = nn.ModuleList([nn.Sequential(_block(stem, ch[0], g), _block(ch[0], ch[0], g))])
        for previous, width in zip(ch[:-1], ch[1:]):
            self.encoder.append(nn.Sequential(_block(previous, width, g, stride=2), _block(width, width, g)))
        self.decoder = nn.ModuleList([nn.Sequential(_block(ch[level + 1] + ch[level], ch[level], g),
                                                    _block(ch[level], ch[level], g))
                                      for level in range(len(ch) - 2, -1, -1)])
        self.head = nn.Conv2d(ch[0], STEM_FACTOR ** 2, kernel_size=1)

    def forward(self, x: Tensor) -> Tensor:
        size = self.config.crop_size
        if x.dim() != 4 or tuple(x.shape[1:]) != (self.config.in_channels, size, size):
            raise ValueError(f"expected input [B, {self.config.in_channels}, {size}, {size}], got {tuple(x.shape)}")
        prior = x[:, -1:] * (2.0 * self.config.mask_prior) - self.config.mask_prior
        x = unet_features(F.pixel_unshuffle(x, STEM_FACTOR), self.encoder, self.decoder)
        logits = F.pixel_shuffle(self.head(x), STEM_FACTOR)
        return logits + prior if self.config.mask_prior > 0 else logits


def save_refiner(path: str | Path, model: RefinementNet, metadata: Mapping[str, Any] | None = None) -> None:
    """Write the net as ``{'state_dict', 'config', 'metadata'}`` (`graspseg_ros.checkpoints`)."""
    save_checkpoint(path, model, dataclasses.asdict(model.config), metadata)


def load_refiner(path: str | Path) -> tuple[RefinementNet, dict]:
    """``(net in eval mode, metadata)`` of a checkpoint written by `save_refiner` (weights_only=True);
    FileNotFoundError / `CheckpointError` as `graspseg_ros.checkpoints.load_checkpoint`."""
    return load_checkpoint(path, lambda config: RefinementNet(RefinementConfig.from_dict(config)),
                           "region refinement")


# ------------------------------------------------------------------------------------------------- crops
@dataclass(frozen=True)
class CropBox:
    """A square window of the image: top-left pixel (x0, y0) and side in image pixels (it may reach outside)."""

    x0: int
    y0: int
    side: int

    def clipped(self, height: int, width: int) -> tuple[slice, slice, slice, slice]:
        """(image rows, image cols, crop rows, crop cols) of the part inside an image of that size, in image
        pixels (the crop slices index a side x side window)."""
        r0, c0 = max(self.y0, 0), max(self.x0, 0)
        r1, c1 = min(self.y0 + self.side, height), min(self.x0 + self.side, width)
        return (slice(r0, r1), slice(c0, c1), slice(r0 - self.y0, r1 - self.y0), slice(c0 - self.x0, c1 - self.x0))


def crop_box(mask: np.ndarray, padding: float, min_side: int) -> CropBox | None:
    """The square window centred on the box of ``mask`` [H, W] bool (`square_box`); None for an empty mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return square_box((slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)), padding,
                      min_side)


def square_box(bounds: tuple[slice, slice], padding: float, min_side: int) -> CropBox:
    """The square window centred on the box ``bounds`` (rows, cols), of side ``(1 + 2 padding)`` x the box's
    longer side, at least ``min_side``."""
    rows, cols = bounds
    y0, y1, x0, x1 = rows.start, rows.stop, cols.start, cols.stop
    side = max(int(math.ceil(max(y1 - y0, x1 - x0) * (1.0 + 2.0 * padding))), int(min_side))
    return CropBox(int(math.floor((x0 + x1 - side) / 2.0)), int(math.floor((y0 + y1 - side) / 2.0)), side)


def window(image: np.ndarray, box: CropBox, fill: float = 0.0) -> np.ndarray:
    """The ``box.side`` x ``box.side`` window of ``image`` [H, W, ...], ``fill`` outside the image."""
    out = np.full((box.side, box.side) + image.shape[2:], fill, dtype=image.dtype)
    rows, cols, crop_rows, crop_cols = box.clipped(*image.shape[:2])
    out[crop_rows, crop_cols] = image[rows, cols]
    return out


def resize_square(image: np.ndarray, size: int, nearest: bool = False) -> np.ndarray:
    """``image`` [s, s, ...] to [size, size, ...]: nearest, else area averaging when shrinking and bilinear
    when enlarging."""
    if image.shape[0] == size:
        return image
    if nearest:
        interpolation = cv2.INTER_NEAREST
    else:
        interpolation = cv2.INTER_AREA if image.shape[0] > size else cv2.INTER_LINEAR
    out = cv2.resize(image, (size, size), interpolation=interpolation)
    return out.reshape((size, size) + image.shape[2:])


def crop_inputs(config: RefinementConfig, box: CropBox, xyz: np.ndarray, labels: np.ndarray, label: int,
                rgb: np.ndarray | None) -> np.ndarray:
    """The net's input [C, S, S] float32 for the window ``box`` of the initial mask ``labels == label``
    (`input_channels`); ``rgb`` None: no colour (the colour channels and the flag 0)."""
    size = config.crop_size
    points = resize_square(window(xyz, box, np.nan), size, nearest=True)
    valid = np.isfinite(points).all(axis=2)
    initial = resize_square((window(labels, box) == label).astype(np.float32), size)
    inside = valid & (initial >= 0.5)
    chosen = points[inside] if inside.any() else points[valid]
    centre = np.median(chosen, axis=0) if len(chosen) else np.zeros(3, np.float32)
    centred = np.clip((points - centre) / config.xyz_scale_m, -XYZ_CLIP, XYZ_CLIP)
    centred[~valid] = 0.0
    planes = []
    if config.rgb:
        if rgb is None:
            planes.append(np.zeros((size, size, 3), np.float32))
        else:
            colour = resize_square(window(rgb, box).astype(np.float32), size)
            planes.append((colour / 255.0 - RGB_MEAN) / RGB_STD)
        if config.rgb_flag:
            planes.append(np.full((size, size, 1), 0.0 if rgb is None else 1.0, np.float32))
    planes += [centred.astype(np.float32), valid[..., None].astype(np.float32), initial[..., None]]
    return np.ascontiguousarray(np.concatenate(planes, axis=2).transpose(2, 0, 1), dtype=np.float32)


def check_rgb(rgb: Any, shape: tuple[int, int]) -> str | None:
    """Why ``rgb`` cannot be used as the colour of an image of ``shape`` (None: it can): it must be [H, W, 3] uint8."""
    if not isinstance(rgb, np.ndarray):
        return f"colour is a {type(rgb).__name__}, not an array"
    if rgb.shape != (shape[0], shape[1], 3):
        return f"colour has shape {rgb.shape}, expected {(shape[0], shape[1], 3)}"
    if rgb.dtype != np.uint8:
        return f"colour has dtype {rgb.dtype}, expected uint8"
    return None


def extract_crops(config: RefinementConfig, labels: np.ndarray, xyz: np.ndarray, rgb: np.ndarray | None
                  ) -> tuple[np.ndarray, list[int], list[CropBox]]:
    """(inputs [N, C, S, S], label ids, windows) for every label > 0 of ``labels`` [H, W] that has a valid point in
    ``xyz`` [H, W, 3]; the others are left out (they keep their initial mask)."""
    inputs, ids, boxes = [], [], []
    for index, bounds in enumerate(ndimage.find_objects(labels.astype(np.int32, copy=False)), start=1):
        if bounds is None or not (np.isfinite(xyz[bounds]).all(axis=2) & (labels[bounds] == index)).any():
            continue
        box = square_box(bounds, config.padding, config.min_crop_px)
        inputs.append(crop_inputs(config, box, xyz, labels, index, rgb))
        ids.append(index)
        boxes.append(box)
    size = config.crop_size
    stacked = np.stack(inputs) if inputs else np.zeros((0, config.in_channels, size, size), np.float32)
    return stacked, ids, boxes


def crop_mask(mask: np.ndarray, box: CropBox, size: int) -> np.ndarray:
    """A full-image mask's window resized to [size, size] float32 (bilinear: soft at the edges)."""
    return resize_square(window(mask.astype(np.float32), box), size)


def uncrop(probability: np.ndarray, box: CropBox, shape: tuple[int, int]) -> tuple[tuple[slice, slice], np.ndarray]:
    """A crop's probability map back at image scale: (image slices, the values there) of the part inside the
    image."""
    full = cv2.resize(probability.astype(np.float32), (box.side, box.side), interpolation=cv2.INTER_LINEAR)
    rows, cols, crop_rows, crop_cols = box.clipped(*shape)
    return (rows, cols), full[crop_rows, crop_cols]


# ------------------------------------------------------------------------------------------------- pasting
@dataclass(frozen=True)
class PasteRules:
    """When a refined mask is used and how overlaps go.

    threshold: probability above which a pixel is in the refined mask. min_pixels: a refined mask smaller than
    this (image pixels) keeps the initial one. min_iou: so does one whose IoU with its initial mask is below this,
    and min_kept: one that keeps less than this share of its initial mask. merge_overlap: two refined masks sharing
    more than this share of the smaller one become one instance (the split-object case; 0 = never).
    """

    threshold: float = 0.5
    min_pixels: int = 20
    min_iou: float = 0.3
    min_kept: float = 0.5
    merge_overlap: float = 0.0

    def __post_init__(self) -> None:
        for name in ("threshold", "min_iou", "min_kept", "merge_overlap"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 1):
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        if self.min_pixels < 0:
            raise ValueError(f"min_pixels must be >= 0, got {self.min_pixels}")


@dataclass
class PasteInfo:
    """How the pasting went: instances refined, kept initial (failed a rule), merged away and lost entirely to
    overlapping neighbours."""

    refined: int = 0
    kept_initial: int = 0
    merged: int = 0
    vanished: int = 0


def paste_masks(labels: np.ndarray, ids: list[int], boxes: list[CropBox], probabilities: np.ndarray,
                rules: PasteRules = PasteRules(), initial_crops: np.ndarray | None = None
                ) -> tuple[np.ndarray, PasteInfo]:
    """The label image [H, W] uint16 (1..K) with the refined masks of ``ids`` (their crop ``probabilities``
    [N, S, S] in ``boxes``) in place of their initial ones.

    ``initial_crops`` [N, S, S] (the mask channel the net saw), when given, put back the detail of the initial
    mask's edge that the crop's resampling lost: the probability at image scale gets ``initial - resampled
    initial`` added, which is 0 away from the initial edge, so where the net moved the edge its choice stands, and
    where it kept it the edge is the initial one at full resolution (a crop is smaller than the mask's box at
    image scale for large objects).

    A refined mask failing one of ``rules`` (shrunk below ``min_pixels`` and below its initial size, too little IoU
    with its initial mask, too little of it kept) is replaced by the initial mask, its probability there raised to
    just over the threshold. Instances of ``labels`` not in ``ids`` keep their mask and win their pixels. Every
    pixel goes to the instance of highest probability above the threshold; refined masks sharing more than
    ``rules.merge_overlap`` of the smaller one are merged first.
    """
    shape = labels.shape
    info = PasteInfo()
    regions: list[tuple[tuple[slice, slice], np.ndarray]] = []
    for number, (label, box, probability) in enumerate(zip(ids, boxes, probabilities)):
        where, values = uncrop(probability, box, shape)
        initial = labels[where] == label
        if initial_crops is not None:
            values = np.clip(values + initial - uncrop(initial_crops[number], box, shape)[1], 0.0, 1.0)
        refined = values > rules.threshold
        area, total = int(refined.sum()), int(initial.sum())
        kept = int((refined & initial).sum())
        union = area + total - kept
        too_small = area < rules.min_pixels and area < total
        if too_small or kept < rules.min_kept * total or kept < rules.min_iou * union:
            values = np.where(initial, np.maximum(values, np.nextafter(np.float32(rules.threshold), 1)), 0)
            info.kept_initial += 1
        else:
            info.refined += 1
        regions.append((where, values.astype(np.float32)))
    groups = _merge_groups(regions, rules) if rules.merge_overlap > 0 else list(range(len(regions)))
    info.merged = len(regions) - len(set(groups))
    best = np.zeros(shape, np.float32)
    out = np.zeros(shape, np.int32)
    for (where, values), group in zip(regions, groups):
        current = best[where]
        take = (values > rules.threshold) & (values > current)
        best[where] = np.where(take, values, current)
        out[where] = np.where(take, group + 1, out[where])
    present_before = np.flatnonzero(np.bincount(labels.ravel())[1:]) + 1
    if len(present_before) > len(ids):  # instances without a valid point: their pixels stay theirs
        others = np.isin(labels, np.setdiff1d(present_before, ids))
        out[others] = labels[others].astype(np.int32) + len(regions)
    counts = np.bincount(out.ravel())
    info.vanished = sum(1 for group in set(groups) if group + 1 >= len(counts) or counts[group + 1] == 0)
    lut = np.zeros(len(counts), np.uint16)
    present = np.flatnonzero(counts[1:]) + 1
    lut[present] = np.arange(1, len(present) + 1)
    return lut[out], info


def _merge_groups(regions: list[tuple[tuple[slice, slice], np.ndarray]], rules: PasteRules) -> list[int]:
    """Union-find over the refined masks: index of each mask's group (its smallest member)."""
    parent = list(range(len(regions)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(regions)):
        for j in range(i + 1, len(regions)):
            if _shared(regions[i], regions[j], rules.threshold) > rules.merge_overlap:
                a, b = root(i), root(j)
                parent[max(a, b)] = min(a, b)
    return [root(i) for i in range(len(regions))]


def _shared(a: tuple[tuple[slice, slice], np.ndarray], b: tuple[tuple[slice, slice], np.ndarray],
            threshold: float) -> float:
    """The share of the smaller of two pasted masks that the other one also covers."""
    (ra, ca), va = a
    (rb, cb), vb = b
    r0, r1 = max(ra.start, rb.start), min(ra.stop, rb.stop)
    c0, c1 = max(ca.start, cb.start), min(ca.stop, cb.stop)
    size_a, size_b = int((va > threshold).sum()), int((vb > threshold).sum())
    if r0 >= r1 or c0 >= c1 or not size_a or not size_b:
        return 0.0
    inter = int(((va[r0 - ra.start:r1 - ra.start, c0 - ca.start:c1 - ca.start] > threshold)
                 & (vb[r0 - rb.start:r1 - rb.start, c0 - cb.start:c1 - cb.start] > threshold)).sum())
    return inter / float(min(size_a, size_b))


# ------------------------------------------------------------------------------------------------- the refiner
@dataclass
class RefinementResult:
    """labels [H, W] uint16 (1..K), whether the net ran (``refined``), why it did not or how it went (``note``),
    and the paste counts."""

    labels: np.ndarray
    refined: bool
    note: str
    info: PasteInfo


class RegionRefiner:
    """Refines all instances of a label image in one batched forward pass of a `RefinementNet` (float32).

    model: a checkpoint path (`load_refiner`) or a net (put in eval mode). rules: `PasteRules`. max_batch: crops per
    forward pass (more instances run in several).
    """

    def __init__(self, model: str | Path | RefinementNet, rules: PasteRules = PasteRules(),
                 max_batch: int = 64) -> None:
        self.metadata: dict = {}
        if isinstance(model, (str, Path)):
            model, self.metadata = load_refiner(model)
        if not isinstance(model, RefinementNet):
            raise ValueError(f"model must be a checkpoint path or a RefinementNet, got {type(model).__name__}")
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        self.model = model.eval().to(memory_format=torch.channels_last)
        self.config = model.config
        self.rules = rules
        self.max_batch = int(max_batch)

    @property
    def depth_only(self) -> bool:
        return self.config.depth_only

    def probabilities(self, inputs: np.ndarray) -> np.ndarray:
        """Refined-mask probabilities [N, S, S] of crop inputs [N, C, S, S]."""
        out = []
        with torch.inference_mode():
            for start in range(0, len(inputs), self.max_batch):
                x = torch.from_numpy(inputs[start:start + self.max_batch]).contiguous(
                    memory_format=torch.channels_last)
                out.append(torch.sigmoid(self.model(x))[:, 0].numpy())
        size = self.config.crop_size
        return np.concatenate(out) if out else np.zeros((0, size, size), np.float32)

    def refine(self, labels: np.ndarray, xyz: np.ndarray, rgb: np.ndarray | None = None,
               rules: PasteRules | None = None) -> RefinementResult:
        """``labels`` [H, W] refined with the cloud ``xyz`` [H, W, 3] (NaN invalid) and ``rgb`` [H, W, 3] uint8 or
        None (``rules``: None = the refiner's). The initial labels come back (renumbered 1..K, ``refined`` False,
        the reason in ``note``) when there is nothing to refine, the colour is unusable, or it is missing and the net
        needs it; ValueError for labels that are not an integer image or a cloud of another size."""
        labels = np.asarray(labels)
        if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(f"labels must be an [H, W] integer map, got shape {labels.shape} dtype {labels.dtype}")
        xyz = np.asarray(xyz)
        if xyz.shape != labels.shape + (3,):
            raise ValueError(f"cloud {xyz.shape} does not match labels {labels.shape}")
        xyz = xyz.astype(np.float32, copy=False)
        if rgb is not None:
            problem = check_rgb(rgb, labels.shape)
            if problem is not None:
                return self._initial(labels, f"not refined: {problem}")
        if rgb is None and self.config.rgb and not self.config.rgb_flag:
            return self._initial(labels, "not refined: no colour, and these refiner weights need it")
        if not labels.any():
            return self._initial(labels, "nothing to refine")
        inputs, ids, boxes = extract_crops(self.config, labels.astype(np.int64, copy=False), xyz, rgb)
        if not ids:
            return self._initial(labels, "not refined: no instance has a valid point")
        out, info = paste_masks(labels, ids, boxes, self.probabilities(inputs), rules or self.rules, inputs[:, -1])
        mode = "colour and depth" if rgb is not None and self.config.rgb else "depth only"
        return RefinementResult(out, True, f"refined from {mode}", info)

    @staticmethod
    def _initial(labels: np.ndarray, note: str) -> RefinementResult:
        from graspseg_ros.segmentation.postprocess import relabel_sequential

        out = relabel_sequential(labels.astype(np.int64, copy=False)).astype(np.uint16) if labels.size else \
            labels.astype(np.uint16)
        return RefinementResult(out, False, note, PasteInfo())
