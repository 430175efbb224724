"""The nearest surface under rotated boxes of a depth image, many boxes per call (the gripper clearance check's core).

`FootprintDepth(depth)` prepares one depth image ``[H, W]`` (metres; NaN / inf / <= 0 invalid) once; then
`FootprintDepth.nearest` answers, for a batch of rotated boxes, the smallest valid depth among the pixels whose
centres lie inside each box. A query costs a fixed number of array operations plus the boxes' areas in compiled code,
so a gripper palm of 30 000 pixels costs little more than a finger.
"""
from __future__ import annotations

import numpy as np

__all__ = ["FootprintDepth"]

# pixel centres this close to a box edge (px) count as inside: the closed-form runs then agree with the direct test
# up to rounding
_EDGE_EPS = 1e-9


class FootprintDepth:
    """A depth image prepared for `nearest` queries. ``depth``: [H, W] metres, read once (a float32
    copy with invalid pixels at +inf is kept)."""

    def __init__(self, depth: np.ndarray) -> None:
        d = np.asarray(depth)
        if d.ndim != 2:
            raise ValueError(f"depth must be a 2-D [H, W] image, got shape {d.shape}")
        self.shape: tuple[int, int] = (int(d.shape[0]), int(d.shape[1]))
        # the flattened image and one +inf after it, so that a run ending at the last pixel has a valid end index
        self._flat = np.full(d.size + 1, np.inf, np.float32)
        image = self._flat[:-1].reshape(self.shape)
        image[...] = d
        with np.errstate(invalid="ignore"):
            image[~(image > 0)] = np.inf  # NaN, <= 0 and -inf; +inf is no surface already

    @property
    def depth(self) -> np.ndarray:
        """The prepared depth (float32, invalid = +inf); do not modify."""
        return self._flat[:-1].reshape(self.shape)

    def nearest(self, centres: np.ndarray, axes: np.ndarray, half_along: np.ndarray,
                half_across: np.ndarray) -> np.ndarray:
        """(N,) smallest valid depth (m) inside each of N boxes: centres (N, 2) px (u, v), axes (N, 2) unit vectors,
        half_along / half_across (N,) px (>= 0). ``inf`` for a box with no valid pixel inside the image; ValueError
        for a non-finite value (a box that is nowhere must not read as a clear one).

        A pixel (column c, row r) is inside the box of centre (u, v), unit axis (a_u, a_v) and half sizes A (along
        the axis) and B (across it) when

            |(c - u) a_u + (r - v) a_v| <= A   and   |-(c - u) a_v + (r - v) a_u| <= B,

        pixel centres at integer coordinates (`graspseg_ros.camera_model`); pixels outside the image are not part of
        any box. Per box row the inside pixels form one run of columns, found in closed form; the minima of all runs
        come from one `numpy.minimum.reduceat` over the flattened image (runs ordered by descending start, so the
        spans between them that reduceat also reduces are single pixels)."""
        c = np.asarray(centres, np.float64).reshape(-1, 2)
        n = len(c)
        ax = np.asarray(axes, np.float64).reshape(n, 2)
        ha = np.broadcast_to(np.asarray(half_along, np.float64), (n,))
        hc = np.broadcast_to(np.asarray(half_across, np.float64), (n,))
        out = np.full(n, np.inf)
        if n == 0:
            return out
        if not (np.isfinite(c).all() and np.isfinite(ax).all() and np.isfinite(ha).all() and np.isfinite(hc).all()):
            raise ValueError("footprint boxes need finite centres, axes and sizes")  # never "nothing in the way"
        h, w = self.shape
        au, av = ax[:, 0], ax[:, 1]
        # rows a box can touch: |r - v| <= A |a_v| + B |a_u|
        reach_v = ha * np.abs(av) + hc * np.abs(au) + _EDGE_EPS
        r0 = np.maximum(np.ceil(c[:, 1] - reach_v), 0).astype(np.int64)
        r1 = np.minimum(np.floor(c[:, 1] + reach_v), h - 1).astype(np.int64)
        counts = np.maximum(r1 - r0 + 1, 0)
        total = int(counts.sum())
        if total == 0:
            return out
        # per row dy = r - v the inside columns are dx in [-dy q1 - p1, -dy q1 + p1] (along the axis:
        # |dx a_u + dy a_v| <= A) and in [dy q2 - p2, dy q2 + p2] (across: |dy a_u - dx a_v| <= B); a slab parallel to
        # the rows (a_u = 0, or a_v = 0 for the other) bounds the rows only, which the row range above already does
        with np.errstate(divide="ignore", invalid="ignore"):
            flat1, flat2 = np.abs(au) < 1e-12, np.abs(av) < 1e-12
            q1 = np.where(flat1, 0.0, av / au)
            p1 = np.where(flat1, np.inf, ha / np.abs(au))
            q2 = np.where(flat2, 0.0, au / av)
            p2 = np.where(flat2, np.inf, hc / np.abs(av))
        box = np.repeat(np.arange(n), counts)
        rows = np.arange(total) - np.repeat(np.cumsum(counts) - counts - r0, counts)
        dy = rows - c[box, 1]
        s1, s2 = -dy * q1[box], dy * q2[box]
        lo = np.maximum(s1 - p1[box], s2 - p2[box]) + c[box, 0]
        hi = np.minimum(s1 + p1[box], s2 + p2[box]) + c[box, 0]
        c_lo = np.maximum(np.ceil(lo - _EDGE_EPS), 0)
        c_hi = np.minimum(np.floor(hi + _EDGE_EPS), w - 1)
        ok = c_lo <= c_hi
        if not ok.all():
            box, rows, c_lo, c_hi = box[ok], rows[ok], c_lo[ok], c_hi[ok]
            if not len(box):
                return out
        start = rows * w + c_lo.astype(np.int64)
        order = np.argsort(-start, kind="stable")  # descending starts: the spans between runs are single pixels
        bounds = np.empty(2 * len(order), np.int64)
        bounds[0::2] = start[order]
        bounds[1::2] = (rows * w + c_hi.astype(np.int64) + 1)[order]
        run_min = np.minimum.reduceat(self._flat, bounds)[0::2]
        np.minimum.at(out, box[order], run_min.astype(np.float64))
        return out
