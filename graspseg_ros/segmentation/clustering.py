"""Adaptive clustering of Fast UOIS (paper Sec. 3.2) and the seeding baselines of UOIS-Net-3D.

Every foreground pixel of the organised cloud P ``[H, W, 3]`` (camera optical frame, metres) casts the centre vote
``U = P + V`` (V: the predicted offsets, metres); the instances are the modes of a Gaussian mean shift over the votes,
started from a few seed votes (`cluster`). The node's tuned configuration is `TUNED_CLUSTERING` (docs/segmentation.md).
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator

import cv2
import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from torch import Tensor

SEEDING_MODES = ("adaptive", "distance", "random")
EXP_CLAMP = 25.0
_NEG = np.float32(-3.0e38)  # "minus infinity" for the pooling (finite, so cv2 never sees inf arithmetic)


@dataclass(frozen=True)
class ClusteringConfig:
    """Parameters of `cluster`.

    seeding: 'adaptive' (Fast UOIS), 'distance' (farthest point, UOIS-Net-3D) or 'random'.
    kernel_size: k of the k x k max pooling of the adaptive seeding (odd, pixels of the clustered image).
    max_seeds: cap on the adaptive seed count (evenly spaced subset when exceeded).
    num_seeds: seed count of the 'distance' and 'random' baselines.
    sigma: Gaussian kernel bandwidth, metres.
    iterations: GMS steps.
    merge_radius: modes closer than this (metres) are one instance.
    min_cluster_pixels: clusters with fewer pixels are dropped (pixels of the clustered image).
    vote_stride: the density of the GMS is estimated from every vote_stride-th foreground vote (1 = all votes);
        every vote is still assigned to a cluster.
    tolerance: > 0 stops GMS early once no seed moves farther than this (metres) in a step; 0 = always
        ``iterations`` steps, as in the paper.
    seed_spacing: > 0 keeps, before GMS, only seeds whose votes lie at least this far (metres) from every seed kept
        before them (greedy, in seed order); 0 = every seed (the paper). Seeds closer than the kernel's sigma start
        inside one another's kernel and climb to the same mode; the adaptive seeds of an object are mostly rim
        maxima whose votes all point at its centre, so spacing them by sigma removes most of the GMS work.
    density_spread: > 0 (metres): a vote whose largest distance to the votes of its 4-connected foreground neighbours
        (`vote_spread`) exceeds this is "unsteady" and counts with weight ``unsteady_weight`` in the density the GMS
        climbs (it is still assigned to a cluster); 0 = every vote counts fully (the paper). Our addition: votes on
        object boundaries and on thin parts jump between neighbouring pixels and form bridges between objects.
    unsteady_weight: the weight of an unsteady vote in the density (0 = left out; in [0, 1]). When no vote is steady
        all of them count fully.
    random_state: seed of the generator used by the 'distance' and 'random' modes when `cluster` gets no rng.
    torch_threads: torch intra-op threads while clustering (restored afterwards); None = leave the global setting.
        Default 1: the GMS matrices are small and memory-bound, and with other processes on the cores 2 threads run
        slower than 1 (far slower with the default spin-waiting OpenMP).

    Defaults follow UOIS-Net-3D's DSN settings: sigma = 0.02 m, merge radius (their "epsilon") 0.05 m, 10 GMS
    iterations; ``num_seeds = 300`` for the baselines as in the Fast UOIS paper. ``min_cluster_pixels = 125`` is the
    paper's 500 px at 640x480 scaled to 320x240. ``kernel_size`` k = 13 at 320x240 spans the scene area of 26 x 26 px
    at 640x480 (the paper's Table 3 shows F nearly independent of k in 9..17, while fewer seeds mean less GMS work).
    """

    seeding: str = "adaptive"
    kernel_size: int = 13
    max_seeds: int = 300
    num_seeds: int = 300
    sigma: float = 0.02
    iterations: int = 10
    merge_radius: float = 0.05
    min_cluster_pixels: int = 125
    vote_stride: int = 1
    tolerance: float = 0.0
    seed_spacing: float = 0.0
    density_spread: float = 0.0
    unsteady_weight: float = 0.0
    random_state: int | None = 0
    torch_threads: int | None = 1

    def __post_init__(self) -> None:
        if self.seeding not in SEEDING_MODES:
            raise ValueError(f"seeding must be one of {SEEDING_MODES}, got {self.seeding!r}")
        _check_kernel_size(self.kernel_size)
        for name in ("max_seeds", "num_seeds", "vote_stride"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive int, got {getattr(self, name)!r}")
        if int(self.iterations) != self.iterations or self.iterations < 0:
            raise ValueError(f"iterations must be an int >= 0, got {self.iterations!r}")
        if int(self.min_cluster_pixels) != self.min_cluster_pixels or self.min_cluster_pixels < 0:
            raise ValueError(f"min_cluster_pixels must be an int >= 0, got {self.min_cluster_pixels!r}")
        if not (np.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma must be > 0 metres, got {self.sigma}")
        if self.torch_threads is not None and (int(self.torch_threads) != self.torch_threads or
                                               self.torch_threads < 1):
            raise ValueError(f"torch_threads must be None or a positive int, got {self.torch_threads!r}")
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise ValueError(f"tolerance must be >= 0 metres, got {self.tolerance}")
        if not (np.isfinite(self.merge_radius) and self.merge_radius >= 0):
            raise ValueError(f"merge_radius must be >= 0 metres, got {self.merge_radius}")
        if not (np.isfinite(self.seed_spacing) and self.seed_spacing >= 0):
            raise ValueError(f"seed_spacing must be >= 0 metres, got {self.seed_spacing}")
        if not (np.isfinite(self.density_spread) and self.density_spread >= 0):
            raise ValueError(f"density_spread must be >= 0 metres, got {self.density_spread}")
        if not (np.isfinite(self.unsteady_weight) and 0.0 <= self.unsteady_weight <= 1.0):
            raise ValueError(f"unsteady_weight must be in [0, 1], got {self.unsteady_weight}")


@dataclass
class ClusterInfo:
    """What `cluster_with_info` did: seed / mode counts and the time of each stage (ms)."""

    num_votes: int = 0
    num_seeds: int = 0
    num_modes: int = 0
    num_clusters: int = 0
    timings: dict[str, float] = field(default_factory=dict)


@contextmanager
def torch_threads(count: int | None) -> Iterator[None]:
    """Run a block with ``count`` torch intra-op threads (None: unchanged), restoring the previous count."""
    previous = torch.get_num_threads()
    if count is None or count == previous:
        yield
        return
    torch.set_num_threads(int(count))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _check_kernel_size(kernel_size: int) -> None:
    if int(kernel_size) != kernel_size or kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be an odd positive int (a centred k x k window), got {kernel_size!r}")


def _to_numpy(x: Any, dtype: Any = np.float32) -> np.ndarray:
    if isinstance(x, Tensor):
        x = x.detach().to("cpu").numpy()
    return np.asarray(x, dtype=dtype)


def planar_offset_norm(offsets: np.ndarray | Tensor) -> np.ndarray:
    """``[H, W]`` float32 norm of the (x, y) components of offsets ``[H, W, 3]`` (the paper's 2D offsets V_O)."""
    off = _to_numpy(offsets)
    if off.ndim != 3 or off.shape[2] < 2:
        raise ValueError(f"offsets must be [H, W, 3], got shape {off.shape}")
    return np.sqrt(off[..., 0] ** 2 + off[..., 1] ** 2)


def local_extrema_mask(values: np.ndarray | Tensor, foreground: np.ndarray | Tensor,
                       kernel_size: int) -> np.ndarray:
    """``[H, W]`` bool: foreground pixels whose value equals the k x k max (or min) over the foreground around them.

    Non-finite values are treated as not foreground.
    """
    _check_kernel_size(kernel_size)
    vals = _to_numpy(values)
    fg = _to_numpy(foreground, dtype=bool)
    if vals.ndim != 2 or fg.shape != vals.shape:
        raise ValueError(f"values {vals.shape} and foreground {fg.shape} must be the same [H, W] shape")
    fg = fg & np.isfinite(vals)
    if not fg.any():
        return np.zeros(vals.shape, dtype=bool)
    kernel = np.ones((kernel_size, kernel_size), dtype=np.uint8)
    result = np.zeros(vals.shape, dtype=bool)
    for signed in (vals, -vals):
        masked = np.where(fg, signed, _NEG).astype(np.float32)
        pooled = cv2.dilate(masked, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=float(_NEG))
        result |= fg & (masked >= pooled)
    return result


def adaptive_seeds(offset_norm: np.ndarray | Tensor, foreground: np.ndarray | Tensor,
                   kernel_size: int = 13) -> np.ndarray:
    """Flat (row-major) pixel indices of the adaptive seeds: local maxima and minima of ``offset_norm`` on the
    foreground in k x k windows (Eqs. 10-11). ``offset_norm`` is ``[H, W]`` (e.g. `planar_offset_norm`), ``foreground``
    the ``[H, W]`` bool object mask. Sorted ascending, int64."""
    return np.flatnonzero(local_extrema_mask(offset_norm, foreground, kernel_size)).astype(np.int64)


def distance_seeds(votes: np.ndarray | Tensor, num_seeds: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Farthest-point seeding of UOIS-Net-3D: indices (int64) into ``votes [N, 3]``; the first is random, each next one
    maximises the distance to the seeds chosen so far. Returns min(num_seeds, N) distinct indices."""
    pts = _to_numpy(votes)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"votes must be [N, 3], got shape {pts.shape}")
    if num_seeds < 1:
        raise ValueError(f"num_seeds must be >= 1, got {num_seeds}")
    n = pts.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    rng = np.random.default_rng() if rng is None else rng
    count = min(int(num_seeds), n)
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = rng.integers(n)
    cols = [np.ascontiguousarray(pts[:, k]) for k in range(3)]
    nearest = np.full(n, np.inf, dtype=np.float32)
    dist = np.empty(n, dtype=np.float32)
    tmp = np.empty(n, dtype=np.float32)
    for s in range(1, count):
        last = pts[chosen[s - 1]]
        np.subtract(cols[0], last[0], out=dist)
        np.multiply(dist, dist, out=dist)
        for k in (1, 2):
            np.subtract(cols[k], last[k], out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            np.add(dist, tmp, out=dist)
        np.minimum(nearest, dist, out=nearest)
        chosen[s] = int(nearest.argmax())
    return chosen


def random_seeds(n: int, num_seeds: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """min(num_seeds, n) distinct indices in [0, n), drawn uniformly (int64)."""
    if n < 0 or num_seeds < 1:
        raise ValueError(f"need n >= 0 and num_seeds >= 1, got n={n}, num_seeds={num_seeds}")
    rng = np.random.default_rng() if rng is None else rng
    return rng.choice(n, size=min(int(num_seeds), n), replace=False).astype(np.int64)


def subsample_evenly(indices: np.ndarray, count: int) -> np.ndarray:
    """``count`` entries of ``indices`` at evenly spaced positions (all of them when there are not more)."""
    if len(indices) <= count:
        return indices
    return indices[np.linspace(0, len(indices) - 1, count).round().astype(np.int64)]


def space_seeds(seed_votes: np.ndarray, spacing: float) -> np.ndarray:
    """Indices (into ``seed_votes [S, 3]``, increasing) of the seeds kept when each must lie at least ``spacing``
    (metres) from every seed kept before it (greedy in order); all of them for spacing 0."""
    count = len(seed_votes)
    if spacing <= 0 or count <= 1:
        return np.arange(count, dtype=np.int64)
    v = np.asarray(seed_votes, dtype=np.float64)
    d2 = ((v[:, None, :] - v[None, :, :]) ** 2).sum(axis=2)
    close = d2 < spacing * spacing
    alive = np.ones(count, dtype=bool)
    kept = []
    for i in range(count):
        if alive[i]:
            kept.append(i)
            alive &= ~close[i]
    return np.asarray(kept, dtype=np.int64)


def vote_spread(votes: np.ndarray, foreground: np.ndarray) -> np.ndarray:
    """``[H, W]`` float32: for every foreground pixel the largest distance (metres) from its vote ``votes [H, W, 3]``
    to the votes of its 4-connected foreground neighbours; 0 off the foreground and for isolated pixels."""
    u = _to_numpy(votes)
    fg = _to_numpy(foreground, dtype=bool)
    if u.ndim != 3 or u.shape[2] != 3 or fg.shape != u.shape[:2]:
        raise ValueError(f"votes must be [H, W, 3] and foreground [H, W], got {u.shape} and {fg.shape}")
    spread = np.zeros(fg.shape, dtype=np.float32)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        a_, b_ = tuple(a), tuple(b)
        pair = fg[a_] & fg[b_]
        dist = np.where(pair, np.linalg.norm(u[a_] - u[b_], axis=2), 0.0).astype(np.float32)
        np.maximum(spread[a_], dist, out=spread[a_])
        np.maximum(spread[b_], dist, out=spread[b_])
    return spread


def _augmented_data(data: Tensor) -> tuple[Tensor, Tensor]:
    """``[N, 5] = [d, |d|^2, 1]`` (for the exponent matmul) and ``[N, 4] = [d, 1]`` (for the weighted sums)."""
    ones = torch.ones(data.shape[0], 1, dtype=data.dtype)
    return (torch.cat((data, (data * data).sum(dim=1, keepdim=True), ones), dim=1),
            torch.cat((data, ones), dim=1))


def _exponent(points: Tensor, data_aug: Tensor, sigma: float) -> Tensor:
    """``[S, N]`` -||p_s - d_n||^2 / (2 sigma^2) as one matmul: [-2p, 1, |p|^2] . [d, |d|^2, 1]^T scaled."""
    ones = torch.ones(points.shape[0], 1, dtype=points.dtype)
    lhs = torch.cat((-2.0 * points, ones, (points * points).sum(dim=1, keepdim=True)), dim=1)
    return (lhs * (-0.5 / (sigma * sigma))) @ data_aug.t()


def gaussian_weights(points: Tensor, data: Tensor, sigma: float) -> Tensor:
    """``[S, N]`` kernel values exp(-||p_s - d_n||^2 / (2 sigma^2)), exponent clamped to [-EXP_CLAMP, 0]."""
    return torch.exp(_exponent(points, _augmented_data(data)[0], sigma).clamp(min=-EXP_CLAMP, max=0.0))


def _shift(points: Tensor, data_aug: Tensor, data_one: Tensor, sigma: float) -> Tensor:
    """One GMS step: the kernel-weighted mean of the data around every point."""
    expo = _exponent(points, data_aug, sigma)
    if torch.is_grad_enabled() and (expo.requires_grad or data_one.requires_grad):
        weights = torch.exp(expo.clamp(min=-EXP_CLAMP, max=0.0))
    else:
        weights = expo.clamp_(min=-EXP_CLAMP, max=0.0).exp_()
    sums = weights @ data_one  # [S, 4]: weighted coordinate sums and the weight sum
    return sums[:, :3] / sums[:, 3:]


def mean_shift(votes: Tensor | np.ndarray, seeds: Tensor | np.ndarray, sigma: float, iterations: int,
               return_history: bool = False, tolerance: float = 0.0,
               weights: Tensor | np.ndarray | None = None) -> Any:
    """Gaussian mean shift of ``seeds [S, 3]`` over the data ``votes [N, 3]`` for ``iterations`` steps.

    ``weights [N]`` (>= 0, optional) weight the votes: each step moves a seed to ``sum w K u / sum w K``.

    Differentiable with respect to both inputs when they are tensors that require grad (the clustering loss unrolls
    it). ``tolerance > 0`` (metres) stops early once no seed moved farther than that in a step. Returns the modes
    ``[S, 3]`` (numpy in -> numpy out); with ``return_history`` the list of the ``[S, 3]`` tensors after every step
    (the start not included).
    """
    as_numpy = not isinstance(votes, Tensor)
    z = torch.as_tensor(_to_numpy(votes)) if as_numpy else votes
    x = torch.as_tensor(_to_numpy(seeds)) if not isinstance(seeds, Tensor) else seeds
    if z.dim() != 2 or z.shape[1] != 3 or x.dim() != 2 or x.shape[1] != 3:
        raise ValueError(f"votes and seeds must be [N, 3] and [S, 3], got {tuple(z.shape)} and {tuple(x.shape)}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma}")
    history: list[Tensor] = []
    x = x.to(z.dtype)
    if z.shape[0] > 0 and x.shape[0] > 0:
        data_aug, data_one = _augmented_data(z)
        if weights is not None:
            w = torch.as_tensor(_to_numpy(weights)) if not isinstance(weights, Tensor) else weights
            if w.shape != (z.shape[0],):
                raise ValueError(f"weights must be [N] = [{z.shape[0]}], got {tuple(w.shape)}")
            data_one = data_one * w.to(z.dtype).unsqueeze(1)
        for _ in range(int(iterations)):
            moved = _shift(x, data_aug, data_one, sigma)
            if return_history:
                history.append(moved)
            done = tolerance > 0 and float((moved - x).detach().abs().max()) <= tolerance
            x = moved
            if done:
                break
    if return_history:
        return history
    return x.detach().numpy() if as_numpy else x


def merge_modes(modes: Tensor | np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge modes ``[S, 3]`` that are closer than ``radius`` (transitively).

    Returns ``(centres [K, 3] float32, mapping [S] int64)``: ``mapping[s]`` is the centre of mode s; centres are the
    means of their modes, numbered in order of first appearance.
    """
    m = _to_numpy(modes)
    if m.ndim != 2 or m.shape[1] != 3:
        raise ValueError(f"modes must be [S, 3], got shape {m.shape}")
    if m.shape[0] == 0:
        return np.zeros((0, 3), dtype=np.float32), np.zeros(0, dtype=np.int64)
    diff = m[:, None, :] - m[None, :, :]
    close = np.einsum("ijk,ijk->ij", diff, diff) < radius * radius
    _, comp = connected_components(csr_matrix(close), directed=False)
    # renumber in order of first appearance
    _, first = np.unique(comp, return_index=True)
    order = np.argsort(first)
    remap = np.empty_like(order)
    remap[order] = np.arange(len(order))
    mapping = remap[comp].astype(np.int64)
    k = len(order)
    centres = np.zeros((k, 3), dtype=np.float64)
    np.add.at(centres, mapping, m)
    centres /= np.bincount(mapping, minlength=k)[:, None]
    return centres.astype(np.float32), mapping


def assign_to_centres(votes: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index (int64) of the nearest centre for every vote ``[N, 3]``; centres ``[K, 3]`` with K >= 1."""
    v = torch.as_tensor(votes)
    c = torch.as_tensor(centres)
    d2 = torch.addmm((c * c).sum(dim=1).unsqueeze(0), v, c.t(), beta=1.0, alpha=-2.0)
    return d2.argmin(dim=1).numpy().astype(np.int64)


def _check_inputs(xyz: np.ndarray, foreground: np.ndarray, offsets: np.ndarray) -> None:
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"xyz must be [H, W, 3], got shape {xyz.shape}")
    if offsets.shape != xyz.shape:
        raise ValueError(f"offsets {offsets.shape} must have the shape of xyz {xyz.shape}")
    if foreground.shape != xyz.shape[:2]:
        raise ValueError(f"foreground {foreground.shape} must be [H, W] = {xyz.shape[:2]}")


def select_seeds(votes: np.ndarray, pixel_index: np.ndarray, offsets: np.ndarray, foreground: np.ndarray,
                 config: ClusteringConfig, rng: np.random.Generator) -> np.ndarray:
    """Seed indices into ``votes`` (whose pixels are ``pixel_index``, flat) for the configured seeding mode."""
    if config.seeding == "adaptive":
        seed_pixels = adaptive_seeds(planar_offset_norm(offsets), foreground, config.kernel_size)
        # both arrays are sorted flat pixel indices; every seed pixel is a foreground vote
        seeds = np.searchsorted(pixel_index, seed_pixels)
        return subsample_evenly(seeds, config.max_seeds)
    if config.seeding == "distance":
        return distance_seeds(votes, config.num_seeds, rng)
    return random_seeds(len(votes), config.num_seeds, rng)


def _density(votes: np.ndarray, pixel_index: np.ndarray, offsets: np.ndarray, xyz: np.ndarray, fg: np.ndarray,
             config: ClusteringConfig) -> tuple[np.ndarray, Tensor | None]:
    """The votes the GMS climbs and their weights (None = all 1): every ``vote_stride``-th vote, unsteady ones
    weighted by ``unsteady_weight`` (left out at 0) when ``density_spread`` > 0."""
    if config.density_spread <= 0:
        return votes[:: config.vote_stride], None
    image = np.zeros(fg.shape + (3,), dtype=np.float32)
    image.reshape(-1, 3)[pixel_index] = xyz.reshape(-1, 3)[pixel_index] + offsets.reshape(-1, 3)[pixel_index]
    steady = vote_spread(image, fg).reshape(-1)[pixel_index] <= config.density_spread
    if not steady.any():
        return votes[:: config.vote_stride], None
    if config.unsteady_weight <= 0:
        return votes[steady][:: config.vote_stride], None
    weights = np.where(steady, 1.0, config.unsteady_weight).astype(np.float32)
    return votes[:: config.vote_stride], torch.from_numpy(weights[:: config.vote_stride])


def cluster_with_info(xyz: np.ndarray, foreground: np.ndarray, offsets: np.ndarray,
                      config: ClusteringConfig = ClusteringConfig(),
                      rng: np.random.Generator | None = None) -> tuple[np.ndarray, ClusterInfo]:
    """`cluster`, also returning a `ClusterInfo` (counts and per-stage times in ms: 'seeds', 'mean_shift',
    'assign')."""
    with torch_threads(config.torch_threads):
        return _cluster_with_info(xyz, foreground, offsets, config, rng)


def _cluster_with_info(xyz: np.ndarray, foreground: np.ndarray, offsets: np.ndarray, config: ClusteringConfig,
                       rng: np.random.Generator | None) -> tuple[np.ndarray, ClusterInfo]:
    xyz = _to_numpy(xyz)
    offsets = _to_numpy(offsets)
    fg = _to_numpy(foreground, dtype=bool)
    _check_inputs(xyz, fg, offsets)
    info = ClusterInfo()
    height, width = fg.shape
    labels = np.zeros((height, width), dtype=np.int32)
    t0 = time.perf_counter()
    pixel_index = np.flatnonzero(fg)
    votes = (xyz.reshape(-1, 3)[pixel_index] + offsets.reshape(-1, 3)[pixel_index]).astype(np.float32)
    finite = np.isfinite(votes).all(axis=1)  # NaN / inf in xyz or offsets propagate into the vote
    if not finite.all():
        pixel_index, votes = pixel_index[finite], votes[finite]
        fg = np.zeros_like(fg)
        fg.reshape(-1)[pixel_index] = True
    info.num_votes = len(pixel_index)
    if len(pixel_index) == 0:
        return labels, info
    origin = votes.mean(axis=0)
    votes -= origin  # centred coordinates keep the |a|^2 + |b|^2 - 2ab distances accurate in float32
    rng = np.random.default_rng(config.random_state) if rng is None else rng
    seed_idx = select_seeds(votes, pixel_index, offsets, fg, config, rng)
    seed_idx = seed_idx[space_seeds(votes[seed_idx], config.seed_spacing)]
    info.num_seeds = len(seed_idx)
    t1 = time.perf_counter()
    density, density_weights = _density(votes, pixel_index, offsets, xyz, fg, config)
    with torch.no_grad():
        modes = mean_shift(torch.from_numpy(density), torch.from_numpy(votes[seed_idx]), config.sigma,
                           config.iterations, tolerance=config.tolerance, weights=density_weights)
    t2 = time.perf_counter()
    centres, _ = merge_modes(modes, config.merge_radius)
    info.num_modes = len(centres)
    nearest = assign_to_centres(votes, centres)
    sizes = np.bincount(nearest, minlength=len(centres))
    keep = sizes >= max(config.min_cluster_pixels, 1)
    new_id = np.zeros(len(centres), dtype=np.int32)
    new_id[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    labels.reshape(-1)[pixel_index] = new_id[nearest]
    info.num_clusters = int(keep.sum())
    t3 = time.perf_counter()
    info.timings = {"seeds": (t1 - t0) * 1e3, "mean_shift": (t2 - t1) * 1e3, "assign": (t3 - t2) * 1e3}
    return labels, info


def cluster(xyz: np.ndarray, foreground: np.ndarray, offsets: np.ndarray,
            config: ClusteringConfig = ClusteringConfig(), rng: np.random.Generator | None = None) -> np.ndarray:
    """Instance labels ``[H, W]`` int32 (0 = no instance, 1..K) from the cloud ``xyz [H, W, 3]`` (metres, NaN =
    invalid), the object mask ``foreground [H, W]`` bool and the predicted offsets ``[H, W, 3]`` (metres).

    Every foreground pixel casts the centre vote ``U = xyz + offsets``; Gaussian mean shift (GMS) runs from seed
    votes chosen by ``config.seeding``:

    * ``adaptive`` (Fast UOIS, Eqs. 10-11): the pixels where the norm of the (x, y) offsets on the foreground equals
      its k x k max-pooled value (local maxima) or its min-pooled value (local minima); background pixels count as
      -inf. The pooling is ``cv2.dilate`` with a k x k box (the same operation as max pooling, much cheaper on a
      CPU). Ties (flat regions) all count, as the equality test of Eq. 11 does. Above ``max_seeds`` an evenly spaced
      subset is kept, so the result stays deterministic. Most adaptive seeds are rim maxima (about perimeter / k per
      object) plus about one minimum at each centre.
    * ``distance`` (UOIS-Net-3D): farthest-point sampling of ``num_seeds`` votes, the first drawn at random.
    * ``random``: ``num_seeds`` votes drawn uniformly without replacement.

    GMS moves every seed x to ``sum_n K(x, u_n) u_n / sum_n K(x, u_n)`` with ``K(x, u) = exp(-||x - u||^2 / (2
    sigma^2))`` for ``iterations`` steps; the exponent is clamped at ``-EXP_CLAMP`` (exp of very negative numbers
    underflows to denormals, which is very slow on a CPU; e^-25 is negligible next to a seed's own neighbourhood).
    Modes closer than ``merge_radius`` are merged (connected components, each centre the mean of its modes), every
    foreground vote goes to the nearest centre, and clusters below ``min_cluster_pixels`` are dropped (label 0). GMS
    costs S x N per step (S seeds, N votes): ``tolerance`` stops converged runs early, ``seed_spacing`` thins the
    seeds, ``density_spread`` keeps unsteady votes out of the density (`ClusteringConfig`).

    Foreground pixels with non-finite xyz or offsets are ignored. Labels are numbered in the order in which the
    instances' modes first appear. ``rng`` drives the 'distance' / 'random' seeding (default: a generator seeded with
    ``config.random_state``).
    """
    return cluster_with_info(xyz, foreground, offsets, config, rng)[0]


TUNED_CLUSTERING = ClusteringConfig(sigma=0.015, merge_radius=0.04, seed_spacing=0.015, density_spread=0.005)
"""The segmentation node's configuration: the paper's adaptive seeding with a narrower kernel and merge radius, seed
spacing and unsteady votes left out of the density, chosen on the validation views (docs/segmentation.md). The
defaults of `ClusteringConfig` stay the paper's."""
