"""Depth-sensor noise models: the UOIS training noise, and an active-stereo (RealSense D435-like) sensor for evaluation.

Written from the description in Xie et al. (UOIS-Net), which Fast UOIS also trains with (numpy + OpenCV): a
multiplicative gamma noise on the whole depth image (`add_gamma_noise`: one factor of shape k and scale 1/k, mean 1,
a global depth scale error) and a Gaussian-process-like noise (`gp_noise_field`: i.i.d. normal noise on a coarse grid
upsampled bicubically, a smooth, spatially correlated field added to the valid points only). `add_stereo_noise`: depth
error growing with the square of the distance, stereo shadows beside near edges, dropouts on depth steps and holes.
Invalid pixels (NaN, inf or <= 0 depth) stay invalid (NaN).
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


@dataclass(frozen=True)
class StereoNoiseParams:
    """An active-stereo sensor like the RealSense D435, for evaluation on clean rendered depth.

    baseline_m: stereo baseline (D435: 50 mm). subpixel_px: RMS disparity error in the depth imager's own pixels
    (D435 datasheet: <= 0.08 px), focal_px: that imager's focal length (D435 at 848x480: 424 px); the depth error is
    ``z^2 * subpixel_px / (focal_px * baseline_m)``: 1.4 mm at 0.6 m, 3.8 mm at 1 m, whatever size the image has.
    correlation_px: the noise is white noise smoothed over this many image pixels (block matching correlates it).
    shadow: invalidate the pixels of a farther surface that the right imager cannot see past a nearer edge (the
    band of missing depth left of every object). edge_dropout: chance a pixel on a depth step loses its depth.
    hole_fraction: isolated pixels without depth. max_shift_px: the widest shadow band looked for.
    """

    baseline_m: float = 0.05
    subpixel_px: float = 0.08
    focal_px: float = 424.0
    correlation_px: float = 2.0
    shadow: bool = True
    edge_step_m: float = 0.01
    edge_dropout: float = 0.3
    hole_fraction: float = 0.002
    max_shift_px: int = 32

    def __post_init__(self) -> None:
        for name in ("baseline_m", "subpixel_px", "focal_px", "correlation_px", "edge_step_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.baseline_m == 0 or self.focal_px == 0:
            raise ValueError("baseline_m and focal_px must be > 0")
        for name in ("edge_dropout", "hole_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if int(self.max_shift_px) != self.max_shift_px or self.max_shift_px < 1:
            raise ValueError(f"max_shift_px must be an int >= 1, got {self.max_shift_px!r}")


def stereo_shadow(depth: np.ndarray, fx: float, baseline_m: float, max_shift_px: int) -> np.ndarray:
    """Pixels (H, W bool) that the right imager of a stereo pair with this baseline cannot see: a pixel is shadowed
    when a pixel up to ``max_shift_px`` to its right is nearer by more than the shift in disparity."""
    d = _check_2d(depth).astype(np.float32)
    disparity = np.where(_valid(d), np.float32(fx * baseline_m) / np.where(_valid(d), d, 1.0), 0.0)
    shadow = np.zeros(d.shape, dtype=bool)
    for shift in range(1, int(max_shift_px) + 1):
        shadow[:, :-shift] |= disparity[:, shift:] - disparity[:, :-shift] > shift
    return shadow


def add_stereo_noise(depth: np.ndarray, fx: float, rng: np.random.Generator,
                     params: StereoNoiseParams = StereoNoiseParams()) -> np.ndarray:
    """Clean depth (H, W, metres) as an active-stereo camera would report it (`StereoNoiseParams`; ``fx``: the
    image's focal length, px, for the shadow bands); float32 metres, NaN where invalid. Quantisation to millimetres
    is the caller's (a 16UC1 image does it)."""
    d = _check_2d(depth).astype(np.float64)
    if not (np.isfinite(fx) and fx > 0):
        raise ValueError(f"fx must be > 0 px, got {fx!r}")
    valid = _valid(d)
    white = rng.standard_normal(d.shape).astype(np.float32)
    if params.correlation_px > 0:
        white = cv2.GaussianBlur(white, (0, 0), params.correlation_px)
        white /= max(float(white.std()), 1e-6)
    safe = np.where(valid, d, 0.0)
    noisy = safe + white * (safe ** 2 * params.subpixel_px / (params.focal_px * params.baseline_m))
    invalid = ~valid
    if params.shadow:
        invalid |= stereo_shadow(np.where(valid, d, np.nan), fx, params.baseline_m, params.max_shift_px)
    if params.edge_dropout > 0:
        filled = np.where(valid, d, 0.0).astype(np.float32)
        step = np.maximum(cv2.dilate(filled, np.ones((3, 3), np.uint8)) - filled,
                          filled - cv2.erode(np.where(valid, filled, np.float32(1e3)), np.ones((3, 3), np.uint8)))
        invalid |= (step > params.edge_step_m) & (rng.uniform(size=d.shape) < params.edge_dropout)
    if params.hole_fraction > 0:
        invalid |= rng.uniform(size=d.shape) < params.hole_fraction
    noisy[invalid | ~(noisy > 0)] = np.nan
    return noisy.astype(np.float32)
