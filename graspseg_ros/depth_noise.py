"""Depth-sensor noise model used for sim-to-real training of unseen-object instance segmentation (UOIS).

Written from the description in Xie et al. (UOIS-Net), which Fast UOIS also trains with (numpy + OpenCV): a
multiplicative gamma noise on the whole depth image (`add_gamma_noise`: one factor of shape k and scale 1/k, mean 1,
a global depth scale error) and a Gaussian-process-like noise (`gp_noise_field`: i.i.d. normal noise on a coarse grid
upsampled bicubically, a smooth, spatially correlated field added to the valid points only). Invalid pixels (NaN, inf
or <= 0 depth) stay invalid (NaN).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DepthNoiseParams:
    """Parameters of the noise model.

    gamma_shape: shape k of the multiplicative gamma noise (scale 1/k, mean 1); larger = less noise.
    gp_rescale_range: (low, high) of the factor by which the coarse noise grid is smaller than the image.
    gp_std_range: (low, high) of the noise standard deviation in metres.
    apply_gamma / apply_gp: switch either part off.
    """

    gamma_shape: float = 1000.0
    gp_rescale_range: tuple[float, float] = (12.0, 20.0)
    gp_std_range: tuple[float, float] = (0.0, 0.003)
    apply_gamma: bool = True
    apply_gp: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gamma_shape) and self.gamma_shape > 0):
            raise ValueError(f"gamma_shape must be > 0, got {self.gamma_shape}")
        lo, hi = self.gp_rescale_range
        if not (1.0 <= lo <= hi):
            raise ValueError(f"gp_rescale_range must satisfy 1 <= low <= high, got {self.gp_rescale_range}")
        lo, hi = self.gp_std_range
        if not (0.0 <= lo <= hi):
            raise ValueError(f"gp_std_range must satisfy 0 <= low <= high (m), got {self.gp_std_range}")


def _valid(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def _check_2d(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth image must be 2-D (H, W), got shape {d.shape}")
    return d


def gp_noise_field(height: int, width: int, channels: int, rng: np.random.Generator,
                   params: DepthNoiseParams) -> np.ndarray:
    """A smooth (height, width, channels) float64 noise field in metres: zero-mean normal noise on a grid of the
    image size divided by a factor drawn uniformly from ``gp_rescale_range``, with a standard deviation drawn
    uniformly from ``gp_std_range``, upsampled to full resolution with bicubic interpolation."""
    if height <= 0 or width <= 0 or channels <= 0:
        raise ValueError(f"noise field size must be positive, got {height}x{width}x{channels}")
    rescale = rng.uniform(*params.gp_rescale_range)
    std = rng.uniform(*params.gp_std_range)
    coarse_h = max(1, int(round(height / rescale)))
    coarse_w = max(1, int(round(width / rescale)))
    coarse = rng.normal(0.0, 1.0, size=(coarse_h, coarse_w, channels)).astype(np.float32) * np.float32(std)
    fine = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.asarray(fine, dtype=np.float64).reshape(height, width, channels)


def add_gamma_noise(depth: np.ndarray, rng: np.random.Generator, params: DepthNoiseParams) -> np.ndarray:
    """Multiply a depth image (H, W, metres) by one gamma(k, 1/k) factor; float32, NaN where invalid."""
    d = _check_2d(depth).astype(np.float64)
    valid = _valid(d)
    factor = rng.gamma(params.gamma_shape, 1.0 / params.gamma_shape) if params.apply_gamma else 1.0
    return np.where(valid, d * factor, np.nan).astype(np.float32)


def add_gp_noise_to_xyz(xyz: np.ndarray, rng: np.random.Generator, params: DepthNoiseParams) -> np.ndarray:
    """Add the smooth noise field to an organised point cloud (H, W, 3, metres); float32, NaN points stay NaN."""
    pts = np.asarray(xyz, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise ValueError(f"xyz must have shape (H, W, 3), got {pts.shape}")
    valid = np.isfinite(pts).all(axis=2)
    out = pts.copy()
    if params.apply_gp:
        out += gp_noise_field(pts.shape[0], pts.shape[1], 3, rng, params)
    out[~valid] = np.nan
    return out.astype(np.float32)


def noisy_depth(depth: np.ndarray, rng: np.random.Generator, params: DepthNoiseParams) -> np.ndarray:
    """Gamma noise, then the smooth noise on the depth channel; (H, W) float32 metres, NaN where invalid.

    Input pixels that are NaN, inf or <= 0 are invalid; a pixel the noise would push to <= 0 also becomes NaN.
    """
    d = add_gamma_noise(depth, rng, params).astype(np.float64)
    valid = _valid(d)
    if params.apply_gp:
        d = d + gp_noise_field(d.shape[0], d.shape[1], 1, rng, params)[..., 0]
    d[~valid | ~(d > 0)] = np.nan
    return d.astype(np.float32)
