"""Training examples of the region refinement net: ground-truth masks made wrong on purpose, and their crops.

An example is one ground-truth instance of a UOIS view that has colour (``graspseg-gen-uois --rgb``): its mask is
perturbed (`perturb_mask`) into an initial mask such as the segmenter gives, the crop around the *initial* mask is
taken as at inference (`refinement.crop_inputs`), and the target is the ground-truth mask in that crop. The
perturbations are those UOIS-Net-3D trains its refinement with (translation, rotation, added and cut blobs,
morphological opening / closing / erosion / dilation) and two more for the failures Fast UOIS shows on household
objects: a part of a touching neighbour merged in, and the mask split into an arc or a part (bowls' rims, multi-part
and thin objects). Optionally a share of the examples starts from a segmenter's own masks on the same views instead
(`RefinementExamples.attach_segmenter`: the errors it really makes). The training cloud gets the data set's depth
noise (`data.noisy_xyz`), the colour a photometric jitter, and a share of the examples loses its colour (the flag
channel says so) so that one net also refines depth-only frames.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from graspseg_ros.camera_model import backproject
from graspseg_ros.segmentation.data import UOISDataset, noisy_xyz
from graspseg_ros.segmentation.refinement import RefinementConfig, crop_box, crop_inputs, crop_mask

MIN_INSTANCE_PX = 30  # smaller ground-truth instances give no example (the segmenter drops such clusters too)


# ------------------------------------------------------------------------------------------------- perturbations
def _size(mask: np.ndarray) -> float:
    """The mask's characteristic size in pixels: the square root of its area."""
    return math.sqrt(max(int(mask.sum()), 1))


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    return float(cols.mean()), float(rows.mean())


def _warp(mask: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    height, width = mask.shape
    out = cv2.warpAffine(mask.astype(np.uint8), matrix, (width, height), flags=cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out > 0


def translate(mask: np.ndarray, rng: np.random.Generator, max_fraction: float = 0.15) -> np.ndarray:
    """The mask shifted by up to ``max_fraction`` of its size in x and y."""
    shift = rng.uniform(-max_fraction, max_fraction, size=2) * _size(mask)
    return _warp(mask, np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]], np.float32))


def rotate(mask: np.ndarray, rng: np.random.Generator, max_deg: float = 20.0) -> np.ndarray:
    """The mask turned about its centroid by up to ``max_deg``."""
    cx, cy = _centroid(mask)
    matrix = cv2.getRotationMatrix2D((cx, cy), float(rng.uniform(-max_deg, max_deg)), 1.0)
    return _warp(mask, matrix)


def _boundary_points(mask: np.ndarray) -> np.ndarray:
    """(x, y) of the mask's border pixels."""
    border = mask & ~cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    rows, cols = np.nonzero(border)
    return np.stack([cols, rows], axis=1)


def _ellipses(mask: np.ndarray, rng: np.random.Generator, count: int, max_fraction: float) -> np.ndarray:
    """``count`` random ellipses centred on the mask's border, axes up to ``max_fraction`` of its size."""
    out = np.zeros(mask.shape, np.uint8)
    points = _boundary_points(mask)
    if len(points) == 0:
        return out.astype(bool)
    size = _size(mask)
    for _ in range(count):
        x, y = points[int(rng.integers(len(points)))]
        axes = np.maximum(rng.uniform(0.05, max_fraction, size=2) * size, 1.0)
        cv2.ellipse(out, (int(x), int(y)), (int(round(axes[0])), int(round(axes[1]))),
                    float(rng.uniform(0, 180)), 0, 360, 1, thickness=-1)
    return out.astype(bool)


def add_blobs(mask: np.ndarray, rng: np.random.Generator, max_fraction: float = 0.3) -> np.ndarray:
    """The mask with 1-3 ellipses on its border added."""
    return mask | _ellipses(mask, rng, int(rng.integers(1, 4)), max_fraction)


def cut_blobs(mask: np.ndarray, rng: np.random.Generator, max_fraction: float = 0.3) -> np.ndarray:
    """The mask with 1-3 ellipses on its border cut away."""
    return mask & ~_ellipses(mask, rng, int(rng.integers(1, 4)), max_fraction)


def morphology(mask: np.ndarray, rng: np.random.Generator, max_fraction: float = 0.1) -> np.ndarray:
    """An opening, closing, erosion or dilation with a disc of radius 1 to ``max_fraction`` of the mask's size."""
    radius = int(rng.integers(1, max(2, int(max_fraction * _size(mask)) + 1)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    operation = (cv2.MORPH_OPEN, cv2.MORPH_CLOSE, cv2.MORPH_ERODE, cv2.MORPH_DILATE)[int(rng.integers(4))]
    return cv2.morphologyEx(mask.astype(np.uint8), operation, kernel).astype(bool)


def merge_neighbour(mask: np.ndarray, rng: np.random.Generator, instances: np.ndarray, label: int,
                    max_gap_px: int = 3) -> np.ndarray:
    """The mask joined by the part of a neighbouring instance (one within ``max_gap_px``) nearest to it: 20-80 %
    of that neighbour. Unchanged when no instance is that close."""
    reach = cv2.dilate(mask.astype(np.uint8), np.ones((2 * max_gap_px + 1,) * 2, np.uint8)).astype(bool)
    near = np.unique(instances[reach & (instances > 0) & (instances != label)])
    if near.size == 0:
        return mask
    neighbour = instances == int(near[int(rng.integers(near.size))])
    distance = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 3)[neighbour]
    cut = np.quantile(distance, rng.uniform(0.2, 0.8))
    part = neighbour.copy()
    part[neighbour] = distance <= cut
    return mask | part


def split_part(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One piece of the mask as the segmenter's splits leave it: an angular sector of 90-240 degrees about the
    centroid (an arc of a rim), or the pixels on one side of a line near the centroid (a part of a multi-part or
    thin object)."""
    cx, cy = _centroid(mask)
    rows, cols = np.nonzero(mask)
    if rng.uniform() < 0.5:
        angles = np.arctan2(rows - cy, cols - cx)
        start, span = rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(90.0, 240.0))
        keep = np.mod(angles - start, 2 * math.pi) <= span
    else:
        theta = rng.uniform(0, math.pi)
        offset = rng.uniform(-0.3, 0.3) * _size(mask)
        keep = (cols - cx) * math.cos(theta) + (rows - cy) * math.sin(theta) > offset
    out = np.zeros_like(mask)
    out[rows[keep], cols[keep]] = True
    return out


@dataclass(frozen=True)
class PerturbationMix:
    """How often each perturbation is drawn (relative weights; 1-3 are applied in turn, ``identity`` of the time
    none: the net must also keep good masks)."""

    translate: float = 1.0
    rotate: float = 1.0
    add_blobs: float = 1.0
    cut_blobs: float = 1.0
    morphology: float = 1.0
    merge_neighbour: float = 1.0
    split_part: float = 1.5
    identity: float = 0.1

    def __post_init__(self) -> None:
        weights = [getattr(self, name) for name in PERTURBATIONS]
        if any(not (math.isfinite(w) and w >= 0) for w in weights) or sum(weights) <= 0:
            raise ValueError(f"perturbation weights must be >= 0 and not all 0, got {weights}")
        if not 0 <= self.identity < 1:
            raise ValueError(f"identity must be in [0, 1), got {self.identity}")


Perturbation = Callable[[np.ndarray, np.random.Generator, np.ndarray, int], np.ndarray]
PERTURBATIONS: dict[str, Perturbation] = {
    "translate": lambda m, rng, inst, k: translate(m, rng),
    "rotate": lambda m, rng, inst, k: rotate(m, rng),
    "add_blobs": lambda m, rng, inst, k: add_blobs(m, rng),
    "cut_blobs": lambda m, rng, inst, k: cut_blobs(m, rng),
    "morphology": lambda m, rng, inst, k: morphology(m, rng),
    "merge_neighbour": merge_neighbour,
    "split_part": lambda m, rng, inst, k: split_part(m, rng),
}


def perturb_mask(instances: np.ndarray, label: int, rng: np.random.Generator,
                 mix: PerturbationMix = PerturbationMix(), min_pixels: int = 10) -> tuple[np.ndarray, list[str]]:
    """(initial mask, names of the perturbations applied) for instance ``label`` of the ground truth
    ``instances`` [H, W]. A step that would leave fewer than ``min_pixels`` (or none of the instance) is skipped."""
    truth = instances == label
    if rng.uniform() < mix.identity:
        return truth, []
    names = list(PERTURBATIONS)
    weights = np.array([getattr(mix, n) for n in names], float)
    chosen = rng.choice(len(names), size=int(rng.integers(1, 4)), replace=False, p=weights / weights.sum())
    mask, applied = truth, []
    for index in chosen:
        candidate = PERTURBATIONS[names[index]](mask, rng, instances, label)
        if candidate.sum() >= min_pixels and (candidate & truth).any():
            mask = candidate
            applied.append(names[index])
    return mask, applied


# ------------------------------------------------------------------------------------------------- examples
def jitter_colour(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast and per-channel gain changes and a little pixel noise (uint8)."""
    gain = rng.uniform(0.75, 1.25) * rng.uniform(0.9, 1.1, size=3)
    bias = rng.uniform(-20, 20)
    noisy = rgb.astype(np.float32) * gain + bias + rng.normal(0.0, 3.0, size=rgb.shape)
    return np.clip(noisy, 0, 255).astype(np.uint8)


@dataclass
class ExampleBatch:
    """inputs [N, C, S, S], targets / initial [N, S, S] float32 (the ground-truth and initial masks in the crops,
    bilinear)."""

    inputs: np.ndarray
    targets: np.ndarray
    initial: np.ndarray

    def __len__(self) -> int:
        return len(self.inputs)


def concatenate(parts: Sequence[ExampleBatch]) -> ExampleBatch:
    return ExampleBatch(*(np.concatenate([getattr(p, name) for p in parts]) for name in ("inputs", "targets",
                                                                                       "initial")))


def view_instances(instances: np.ndarray, min_pixels: int = MIN_INSTANCE_PX) -> list[int]:
    """The instance labels of a view with at least ``min_pixels``."""
    counts = np.bincount(instances.ravel())
    return [int(k) for k in np.flatnonzero(counts[1:] >= min_pixels) + 1]


class RefinementExamples:
    """Draws refinement examples from the UOIS data sets ``roots`` (views without colour are skipped).

    train: depth noise on the cloud, colour jitter, colour dropout (``rgb_dropout``: share of examples without
    colour) and left-right mirroring of the crops; else the clean cloud and colour. Views are kept decoded in memory
    (``cache_views`` of them, least recently used first out); an attached segmenter's label images are kept for
    every view (one byte a pixel).
    """

    def __init__(self, roots: Sequence[str | Path], config: RefinementConfig, train: bool = True,
                 rgb_dropout: float = 0.0, mix: PerturbationMix = PerturbationMix(), cache_views: int = 500) -> None:
        if not 0 <= rgb_dropout <= 1:
            raise ValueError(f"rgb_dropout must be in [0, 1], got {rgb_dropout}")
        if rgb_dropout > 0 and config.rgb and not config.rgb_flag:
            raise ValueError("colour dropout needs the flag channel (rgb_flag) to tell the net")
        self.config, self.train, self.rgb_dropout, self.mix = config, train, float(rgb_dropout), mix
        self.sets = [UOISDataset(root, train=False, cache_size=4) for root in roots]
        self.index: list[tuple[int, int, list[int]]] = []  # (set, view, instance labels)
        for number, data in enumerate(self.sets):
            for view in range(len(data)):
                item = data.view(view)
                labels = view_instances(item.instances)
                if item.rgb is not None and labels:
                    self.index.append((number, view, labels))
        if not self.index:
            raise ValueError(f"no view with colour and an instance of >= {MIN_INSTANCE_PX} px in {list(roots)} "
                             "(make the data with graspseg-gen-uois --rgb)")
        self.cache_views = int(cache_views)
        self._cache: dict[tuple[int, int], tuple] = {}
        self.segmenter_share = 0.0
        self._predicted: dict[int, tuple[np.ndarray, list[tuple[int, int]]]] = {}

    @property
    def num_instances(self) -> int:
        return sum(len(labels) for _, _, labels in self.index)

    def _view(self, entry: int) -> tuple:
        """(depth, rgb, instances (as stored), intrinsics) of view ``entry``."""
        number, view, _ = self.index[entry]
        key = (number, view)
        if key in self._cache:
            value = self._cache.pop(key)
        else:
            item = self.sets[number].view(view)
            value = (item.depth, item.rgb, item.instances, item.intrinsics)
            while len(self._cache) >= self.cache_views:
                self._cache.pop(next(iter(self._cache)))
        self._cache[key] = value  # most recent last
        return value

    def attach_segmenter(self, segment: Callable[[np.ndarray], np.ndarray], share: float, seed: int = 0) -> None:
        """Use the masks of a segmenter for a ``share`` of the examples: ``segment(xyz)`` (the label image of a
        cloud) runs once on every view (with the depth noise when training, drawn with ``seed``); each of its masks
        whose largest overlap is a ground-truth instance covering at least half of it gives an example with that
        instance as the target (masks mostly on the table or background give none)."""
        if not 0 <= share <= 1:
            raise ValueError(f"share must be in [0, 1], got {share}")
        self.segmenter_share = float(share)
        self._predicted = {}
        rng = np.random.default_rng(seed)
        for entry in range(len(self.index)):
            depth, _, stored, intrinsics = self._view(entry)
            xyz = noisy_xyz(depth, intrinsics, rng) if self.train else backproject(depth, intrinsics)
            labels = np.asarray(segment(xyz))
            pairs = matched_instances(labels, stored.astype(np.int64))
            if pairs:
                self._predicted[entry] = (labels.astype(np.uint8 if labels.max() < 256 else np.uint16), pairs)

    @property
    def num_segmenter_masks(self) -> int:
        return sum(len(pairs) for _, pairs in self._predicted.values())

    def _inputs(self, entry: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cloud, colour, ground-truth instances) of view ``entry`` as an example sees them."""
        depth, rgb, stored, intrinsics = self._view(entry)
        xyz = noisy_xyz(depth, intrinsics, rng) if self.train else backproject(depth, intrinsics)
        return xyz, jitter_colour(rgb, rng) if self.train else rgb, stored.astype(np.int32)

    def _examples(self, pairs: Sequence[tuple[np.ndarray, int]], xyz: np.ndarray, colour: np.ndarray,
                  instances: np.ndarray, rng: np.random.Generator) -> ExampleBatch:
        """The examples of (initial mask, ground-truth label) pairs of one view."""
        size = self.config.crop_size
        inputs, targets, initial = [], [], []
        for mask, label in pairs:
            box = crop_box(mask, self.config.padding, self.config.min_crop_px)
            if box is None:
                continue
            use_rgb = not (self.train and rng.uniform() < self.rgb_dropout)
            x = crop_inputs(self.config, box, xyz, mask.astype(np.uint8), 1, colour if use_rgb else None)
            target = crop_mask(instances == label, box, size)
            start = x[-1]
            if self.train and rng.uniform() < 0.5:  # mirror left-right: columns reversed, centred x negated
                x, target, start = x[..., ::-1].copy(), target[:, ::-1].copy(), start[:, ::-1].copy()
                x[self.config.in_channels - 5] *= -1.0
            inputs.append(x)
            targets.append(target)
            initial.append(start)
        return ExampleBatch(np.stack(inputs), np.stack(targets), np.stack(initial))

    def view_examples(self, entry: int, count: int, rng: np.random.Generator) -> ExampleBatch:
        """``count`` examples of view ``entry`` (one cloud and colour for all of them): a segmenter mask for the
        attached share, else a random instance's perturbed mask."""
        xyz, colour, instances = self._inputs(entry, rng)
        labels = self.index[entry][2]
        predicted = self._predicted.get(entry)
        pairs = []
        for _ in range(count):
            if predicted is not None and rng.uniform() < self.segmenter_share:
                found, matched = predicted
                mine, label = matched[int(rng.integers(len(matched)))]
                pairs.append((found == mine, label))
            else:
                label = int(labels[int(rng.integers(len(labels)))])
                pairs.append((perturb_mask(instances, label, rng, self.mix)[0], label))
        return self._examples(pairs, xyz, colour, instances, rng)

    def batch(self, size: int, rng: np.random.Generator, per_view: int = 4) -> ExampleBatch:
        """``size`` examples from ``ceil(size / per_view)`` random views."""
        parts: list[ExampleBatch] = []
        while sum(len(p) for p in parts) < size:
            entry = int(rng.integers(len(self.index)))
            parts.append(self.view_examples(entry, min(per_view, size - sum(len(p) for p in parts)), rng))
        return concatenate(parts)

    def segmenter_examples(self, limit: int = 0) -> ExampleBatch:
        """Every matched mask of the attached segmenter once, views in order (the first ``limit``; 0: all)."""
        parts: list[ExampleBatch] = []
        for entry, (found, matched) in sorted(self._predicted.items()):
            rng = np.random.default_rng([entry, 7])
            xyz, colour, instances = self._inputs(entry, rng)
            parts.append(self._examples([(found == mine, label) for mine, label in matched], xyz, colour, instances,
                                        rng))
            if limit and sum(len(p) for p in parts) >= limit:
                break
        if not parts:
            raise ValueError("no segmenter masks (attach_segmenter first)")
        out = concatenate(parts)
        return ExampleBatch(out.inputs[:limit or None], out.targets[:limit or None], out.initial[:limit or None])

    def fixed_set(self, count: int, seed: int, per_view: int = 4) -> ExampleBatch:
        """``count`` examples drawn with ``seed`` (the same every call: a validation set)."""
        return self.batch(count, np.random.default_rng(seed), per_view)


def matched_instances(found: np.ndarray, truth: np.ndarray, min_share: float = 0.5) -> list[tuple[int, int]]:
    """(found label, ground-truth label) for every mask of ``found`` whose largest overlap is a ground-truth
    instance covering at least ``min_share`` of the mask."""
    found = found.astype(np.int64, copy=False)
    pairs = []
    size = int(truth.max()) + 1
    table = np.bincount(found.ravel() * size + truth.ravel(), minlength=(int(found.max()) + 1) * size)
    table = table.reshape(-1, size)
    for label in np.flatnonzero(table[1:].sum(axis=1)) + 1:
        row = table[label]
        best = int(np.argmax(row[1:])) + 1 if size > 1 else 0
        if best and row[best] >= min_share * row.sum():
            pairs.append((int(label), best))
    return pairs


def mask_iou(a: np.ndarray, b: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Per-example IoU of two stacks of soft masks [N, S, S], each thresholded at ``threshold`` (empty vs empty:
    1)."""
    a, b = a > threshold, b > threshold
    inter = (a & b).sum(axis=(1, 2))
    union = (a | b).sum(axis=(1, 2))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)
