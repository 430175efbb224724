"""Cross-prompted segmentation (CPS, MCIGP section IV-B1): the target's mask from prompts on a label image.

The paper prompts the Segment Anything Model (SAM) with the monozone centre (mask Mf), then with the two farthest edge
pairs of Mf (eq. 6 and 7, mask Ms), and adds a depth-thresholded dilation of Mf (mask Md): Mr = Ms | Md. **SAM is not
available here** (no weights, no network, CPU only): its role, a segmenter that returns the object under a prompt
point, is played by the instance label image our own segmentation produces (`cross_prompted_mask`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from graspseg_ros.mcigp.checks import as_depth, as_labels, as_mask, finite_point, valid_depth, vector

DEFAULT_SEARCH_RADIUS_PX = 15
FIRST_PROMPT_DISC_PX = 3  # radius of the seed disc when the centre pixel is unlabelled
_SQUARE3 = np.ones((3, 3), np.uint8)


def mask_edges(mask: np.ndarray) -> np.ndarray:
    """(N, 2) int (u, v) of the mask's inner boundary: mask pixels with a background pixel among their 8 neighbours
    (outside the image counts as background); the morphological gradient mask - erode(mask), which marks the same
    boundary a Sobel filter of the mask finds, but only on the mask's own side (so edge prompts lie on the object).
    """
    m = as_mask(mask).astype(np.uint8)
    eroded = cv2.erode(m, _SQUARE3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    vs, us = np.nonzero(m & (1 - eroded))
    return np.stack([us, vs], axis=1).astype(np.int64)


def _non_empty_edges(mask: np.ndarray) -> np.ndarray:
    edges = mask_edges(mask)
    if len(edges) == 0:
        raise ValueError("mask is empty; it has no edge pixels")
    return edges


def farthest_edge_pair(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p, q), each (2,) int (u, v): the two edge pixels of ``mask`` farthest apart (eq. 6). The farthest pair of a
    point set lies on its convex hull, so only the hull vertices are compared. ValueError for an empty mask."""
    edges = _non_empty_edges(mask)
    hull = cv2.convexHull(edges.astype(np.int32)).reshape(-1, 2).astype(np.int64)
    if len(hull) == 1:
        return hull[0].copy(), hull[0].copy()
    diff = hull[:, None, :] - hull[None, :, :]
    dist2 = (diff ** 2).sum(axis=2)
    i, j = np.unravel_index(int(np.argmax(dist2)), dist2.shape)
    return hull[i].copy(), hull[j].copy()


def perpendicular_pair(mask: np.ndarray, p: Sequence[float], q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(ps, qs), each (2,) int (u, v): the farthest pair of edge pixels on one line perpendicular to p-q (eq. 7), i.e.
    the mask's largest extent across its main axis. The edge pixels are binned by their coordinate along p-q (1 px
    bins; the 8-neighbour boundary of :func:`mask_edges` has no gaps wider than that) and the bin with the largest
    spread across the axis gives the pair. For p == q the axis is taken along +u. ValueError for an empty mask."""
    edges = _non_empty_edges(mask).astype(np.float64)
    p = vector(p, 2, "p")
    q = vector(q, 2, "q")
    axis = q - p
    n = np.linalg.norm(axis)
    axis = axis / n if n > 1e-9 else np.array([1.0, 0.0])
    normal = np.array([-axis[1], axis[0]])
    rel = edges - p
    along, across = rel @ axis, rel @ normal
    bins = np.floor(along).astype(np.int64)
    bins -= bins.min()
    lo = np.full(bins.max() + 1, np.inf)
    hi = np.full(bins.max() + 1, -np.inf)
    np.minimum.at(lo, bins, across)
    np.maximum.at(hi, bins, across)
    b = int(np.argmax(hi - lo))
    in_bin = np.nonzero(bins == b)[0]
    i_lo = in_bin[int(np.argmin(across[in_bin]))]
    i_hi = in_bin[int(np.argmax(across[in_bin]))]
    return edges[i_lo].astype(np.int64), edges[i_hi].astype(np.int64)


def instance_at(labels: np.ndarray, u: float, v: float, search_radius_px: float = DEFAULT_SEARCH_RADIUS_PX) -> int:
    """The instance a prompt point (u, v) px selects: the label under the pixel nearest (u, v) when it is > 0, else
    the label of the nearest labelled pixel within ``search_radius_px`` (Euclidean, px), else 0. Points outside the
    image are allowed (only the radius search can then find something)."""
    lab = as_labels(labels)
    u, v = finite_point(u, v, "prompt")
    if not (math.isfinite(search_radius_px) and search_radius_px >= 0):
        raise ValueError(f"search_radius_px must be >= 0, got {search_radius_px}")
    h, w = lab.shape
    iu, iv = int(round(u)), int(round(v))
    if 0 <= iu < w and 0 <= iv < h and lab[iv, iu] > 0:
        return int(lab[iv, iu])
    r = int(math.floor(search_radius_px))
    x0, x1, y0, y1 = max(iu - r, 0), min(iu + r + 1, w), max(iv - r, 0), min(iv + r + 1, h)
    if x0 >= x1 or y0 >= y1:
        return 0
    patch = lab[y0:y1, x0:x1]
    vs, us = np.nonzero(patch > 0)
    if len(vs) == 0:
        return 0
    d2 = (us + x0 - u) ** 2 + (vs + y0 - v) ** 2
    k = int(np.argmin(d2))
    return int(patch[vs[k], us[k]]) if d2[k] <= search_radius_px ** 2 else 0


def prompted_mask(labels: np.ndarray, points: np.ndarray,
                  search_radius_px: float = DEFAULT_SEARCH_RADIUS_PX) -> np.ndarray:
    """Bool [H, W]: the union of the instances (label > 0) that the prompt points ((N, 2) u, v px) select through
    :func:`instance_at`. Empty for no points or when no point selects an instance."""
    lab = as_labels(labels)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2) if np.size(points) else np.zeros((0, 2))
    ids = {instance_at(lab, u, v, search_radius_px) for u, v in pts}
    ids.discard(0)
    return np.isin(lab, sorted(ids)) if ids else np.zeros(lab.shape, dtype=bool)


def depth_region_grow(depth: np.ndarray, seed: np.ndarray, threshold_m: float = 0.01,
                      max_iterations: int = 200) -> np.ndarray:
    """Bool [H, W]: the seed grown by repeated 3 x 3 dilations, each keeping only the new pixels whose valid depth is
    within ``threshold_m`` (m) of the median depth of the seed's valid pixels (the paper's depth-thresholded
    dilation). Stops when nothing changes or after ``max_iterations``. The seed pixels are always included; a seed
    without valid depth (or an empty seed) is returned unchanged."""
    d = as_depth(depth)
    region = as_mask(seed, d.shape, "seed")
    if not (math.isfinite(threshold_m) and threshold_m >= 0):
        raise ValueError(f"threshold_m must be a finite depth difference >= 0 m, got {threshold_m}")
    if int(max_iterations) != max_iterations or max_iterations < 0:
        raise ValueError(f"max_iterations must be an integer >= 0, got {max_iterations}")
    valid = valid_depth(d)
    seed_depths = d[region & valid]
    if seed_depths.size == 0:
        return region.copy()
    reference = float(np.median(seed_depths))
    with np.errstate(invalid="ignore"):
        allowed = (valid & (np.abs(d - reference) <= threshold_m)).astype(np.uint8)
    grown = region.astype(np.uint8)
    for _ in range(int(max_iterations)):
        nxt = (cv2.dilate(grown, _SQUARE3) & allowed) | grown
        if np.array_equal(nxt, grown):
            break
        grown = nxt
    return grown.astype(bool)


@dataclass(frozen=True)
class CPSResult:
    """Cross-prompted segmentation of the object at one prompt pixel; all masks bool [H, W].

    first: Mf, the instance under the prompt (or the depth region grown from a small disc there when unlabelled);
    points: (4, 2) int (u, v) prompts p*, p~* (eq. 6) and p*s, p~*s (eq. 7) on Mf's edge (0 rows for an empty Mf);
    second: Ms, the instances those four prompts select; grown: Md, Mf grown over similar depth;
    refined: Mr = (Ms | Md) restricted to the connected components that touch Mf or the prompt pixel;
    instance_id: the label under the prompt pixel (0 when Mf came from region growing);
    prompt_ids: the labels the four edge prompts selected (0 for none), in the order of ``points``.
    """

    first: np.ndarray
    points: np.ndarray
    second: np.ndarray
    grown: np.ndarray
    refined: np.ndarray
    instance_id: int
    prompt_ids: tuple[int, ...] = ()


def _disc(shape: tuple[int, int], u: float, v: float, radius: float) -> np.ndarray:
    vv, uu = np.ogrid[:shape[0], :shape[1]]
    return (uu - u) ** 2 + (vv - v) ** 2 <= radius ** 2


def _components_touching(mask: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """The 8-connected components of ``mask`` that share a pixel with ``anchor``."""
    count, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros_like(mask, dtype=bool)
    keep = np.unique(comp[anchor & mask])
    keep = keep[keep > 0]
    return np.isin(comp, keep)


def cross_prompted_mask(labels: np.ndarray, depth: np.ndarray, u: float, v: float,
                        threshold_m: float = 0.01) -> CPSResult:
    """Cross-prompted segmentation (CPS) of the object at pixel (u, v) (the aligned monozone centre) with the label
    image as the promptable segmenter (labels [H, W], 0 = background, 1..K instances).

    A prompt point selects the instance whose label lies under it (`instance_at`, with a small search radius because
    edge prompts sit on the mask boundary). A label image cannot "see" beyond its own segments the way SAM does, so
    the four edge prompts can only join instances that already touch those edge points, e.g. when Mf came from depth
    region growing (centre pixel unlabelled) or was split by the segmenter; the depth region growing (Md,
    `depth_region_grow`) is what recovers an object whose label is split while the centre lies in one part. The
    result is restricted to the connected component(s) that hold the prompt, so a prompt that strays onto a separate
    object does not add it.

    Mf is the instance under (u, v) exactly (no radius search for the first prompt: the nearest other label would be
    a neighbour); when that pixel is unlabelled, Mf is the depth region (``threshold_m``) grown from a disc of radius
    3 px at (u, v). The four edge prompts of Mf (eq. 6, 7) select Ms via :func:`prompted_mask`, Md is Mf grown over
    depth within ``threshold_m`` of Mf's median, and Mr = Ms | Md keeps only the connected components that touch Mf
    or (u, v). ``labels`` and ``depth`` are [H, W] of the same shape; (u, v) must lie inside the image.
    """
    lab = as_labels(labels)
    d = as_depth(depth)
    if lab.shape != d.shape:
        raise ValueError(f"labels shape {lab.shape} and depth shape {d.shape} differ")
    u, v = finite_point(u, v, "prompt")
    h, w = lab.shape
    iu, iv = int(round(u)), int(round(v))
    if not (0 <= iu < w and 0 <= iv < h):
        raise ValueError(f"prompt pixel ({u}, {v}) lies outside the {w}x{h} image")
    instance_id = instance_at(lab, iu, iv, search_radius_px=0)
    if instance_id > 0:
        first = lab == instance_id
    else:
        first = depth_region_grow(d, _disc(lab.shape, iu, iv, FIRST_PROMPT_DISC_PX), threshold_m)
    empty = np.zeros(lab.shape, dtype=bool)
    if not first.any():
        return CPSResult(first, np.zeros((0, 2), np.int64), empty, empty.copy(), empty.copy(), instance_id)
    p, q = farthest_edge_pair(first)
    ps, qs = perpendicular_pair(first, p, q)
    points = np.stack([p, q, ps, qs]).astype(np.int64)
    prompt_ids = tuple(instance_at(lab, pu, pv) for pu, pv in points)
    ids = sorted(set(prompt_ids) - {0})
    second = np.isin(lab, ids) if ids else empty.copy()
    grown = depth_region_grow(d, first, threshold_m)
    anchor = first.copy()
    anchor[iv, iu] = True
    refined = _components_touching(second | grown, anchor)
    return CPSResult(first, points, second, grown, refined, instance_id, prompt_ids)
