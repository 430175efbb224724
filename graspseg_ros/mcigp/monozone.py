"""MCIGP helpers without ROS: monozone view alignment and instance-specific grasp detection (numpy / OpenCV only).

The Monozone-centric Instance Grasping Policy (MCIGP, paper in /work/shared/seeds/mcigp-monozone-instance-grasping.txt)
has two parts; this module holds the geometry of both, the ROS node that moves the camera and runs the models sits
on top of it.

Monozone View Alignment (MVA, paper section IV-A)
    The grasp model sees a 224 x 224 window (the *monozone*) at the image centre (:func:`monozone_window`). D-MVA
    looks for the pixel of minimum depth (:func:`min_depth_pixel`, median-filtered so one noisy pixel cannot win),
    computes the translation parallel to the image plane that brings that point onto the optical axis
    (:func:`alignment_translation`, eq. 4: the point's lateral offset in the camera frame is the camera motion; only
    the rotation of the hand-eye transform applies to a displacement) and moves the camera there
    (:func:`aligned_camera_pose`). The first alignment searches the whole image, the next two only the monozone.
    Q-MVA aligns on the best grasp-quality pixel of the monozone instead (:func:`q_mva_target`, eq. 5).

Cross-prompted Segmentation (CPS, section IV-B1)
    The paper prompts the Segment Anything Model (SAM) with the monozone centre (mask Mf), then with the two
    farthest edge pairs of Mf (eq. 6 and 7, mask Ms), and adds a depth-thresholded dilation of Mf (mask Md):
    Mr = Ms | Md. **SAM is not available here** (no weights, no network, CPU only). Its role, a segmenter that
    returns the object under a prompt point, is played by the instance label image our own segmentation produces
    (labels [H, W], 0 = background, 1..K instances): a prompt point selects the instance whose label lies under it
    (:func:`instance_at`, with a small search radius because edge prompts sit on the mask boundary). A label image
    cannot "see" beyond its own segments the way SAM does, so the four edge prompts can only join instances that
    already touch those edge points, e.g. when Mf came from depth region growing (centre pixel unlabelled) or was
    split by the segmenter; the depth region growing (Md, :func:`depth_region_grow`) is what recovers an object whose
    label is split while the centre lies in one part. The result is restricted to the connected component(s) that
    hold the prompt so a prompt that strays onto a separate object does not add it.

Grasp Candidate Optimisation and sampling (section IV-B2)
    :func:`optimise_angle` turns a candidate about its centre to the angle whose jaws lie parallel to the mask edges
    they touch (eq. 8, :func:`jaw_edge_angles`, :func:`gco_cost`). :func:`rotate_about` / :func:`unrotate_rectangle`
    rotate the input images and map rectangles found there back (eq. 9). :func:`jaw_side_depth_ok` drops candidates
    whose jaw lands on a taller neighbour (eq. 10), :func:`shallowest` picks the candidate with the nearest centre
    (eq. 11) and :func:`refine_width` shrinks the opening to the object plus a margin (optimal grasp refinement).

Conventions: pixel (u = column, v = row) has its centre at integer coordinates; depth images are [H, W] float
optical-frame Z in metres, NaN or <= 0 invalid; camera poses are (position (3,) m, quaternion (x, y, z, w)) of the
optical frame (REP-103: x right, y down, z forward) in ``world`` (z up, table top at z = 0). Grasp rectangles are
:class:`graspseg_ros.grasping.rectangles.GraspRectangle` (angle of the closing axis from +u towards +v). Image
rotations by an angle theta are in that same sense: a pixel p moves to R(theta) (p - c) + c, i.e. clockwise on the
screen for theta > 0, as the paper rotates its images.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import cv2
import numpy as np
from scipy import ndimage

from graspseg_ros.camera_model import CameraIntrinsics, backproject, quaternion_to_matrix, transform_points
from graspseg_ros.grasping.rectangles import GraspRectangle, wrap_angle

MONOZONE_SIZE_PX = 224
DEFAULT_SEARCH_RADIUS_PX = 15
DEFAULT_DEPTH_THRESHOLD_M = 0.009  # Td of eq. 10
CENTRE_PATCH_PX = 5
FIRST_PROMPT_DISC_PX = 3  # radius of the seed disc when the centre pixel is unlabelled
GCO_TIE_TOLERANCE_RAD = math.radians(1.0)  # eq. 8 costs this close count as equal; the smaller turn wins
_MIN_DEPTH_TIE_M = 1e-6

Window = tuple[int, int, int, int]


# ================================================================================================ input checks
def _as_depth(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth image must be a non-empty 2-D array [H, W] of metres, got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.number):
        raise ValueError(f"depth image must be numeric (metres), got dtype {d.dtype}")
    return d.astype(np.float64)


def _valid_depth(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def _as_mask(mask: np.ndarray, shape: tuple[int, ...] | None = None, name: str = "mask") -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D array [H, W], got shape {m.shape}")
    if shape is not None and m.shape != tuple(shape):
        raise ValueError(f"{name} shape {m.shape} does not match the image shape {tuple(shape)}")
    return m.astype(bool)


def _as_labels(labels: np.ndarray) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.ndim != 2 or lab.size == 0:
        raise ValueError(f"labels must be a non-empty 2-D array [H, W], got shape {lab.shape}")
    if not (np.issubdtype(lab.dtype, np.integer) or lab.dtype == bool):
        raise ValueError(f"labels must be an integer image (0 = background, 1..K instances), got dtype {lab.dtype}")
    return lab.astype(np.int64)


def _check_window(window: Sequence[int], width: int, height: int) -> Window:
    w = tuple(int(x) for x in window)
    if len(w) != 4:
        raise ValueError(f"window must be (x0, y0, x1, y1), got {window}")
    x0, y0, x1, y1 = w
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise ValueError(f"window {w} is empty or not inside the {width}x{height} image "
                         "(need 0 <= x0 < x1 <= W, 0 <= y0 < y1 <= H)")
    return w


def _window_mask(window: Window, shape: tuple[int, int]) -> np.ndarray:
    x0, y0, x1, y1 = window
    m = np.zeros(shape, dtype=bool)
    m[y0:y1, x0:x1] = True
    return m


def _finite_point(u: float, v: float, what: str = "pixel") -> tuple[float, float]:
    u, v = float(u), float(v)
    if not (math.isfinite(u) and math.isfinite(v)):
        raise ValueError(f"{what} coordinates must be finite, got ({u}, {v})")
    return u, v


def _vec(values: Sequence[float], n: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {values}")
    return arr


# ================================================================================================ MVA
def fill_depth_holes(depth: np.ndarray) -> np.ndarray:
    """A copy of ``depth`` (m) with every invalid pixel (NaN, inf, <= 0) set to the depth of the nearest valid pixel
    (Euclidean distance in pixels; an exact nearest-valid fill via the distance transform). Returns float32 [H, W].

    ValueError for a non-2-D input or one without a single valid pixel.
    """
    d = _as_depth(depth)
    valid = _valid_depth(d)
    if not valid.any():
        raise ValueError("depth image has no valid pixel (all NaN / <= 0); there is nothing to fill holes from")
    if valid.all():
        return d.astype(np.float32)
    _, (rows, cols) = ndimage.distance_transform_edt(~valid, return_distances=True, return_indices=True)
    return d[rows, cols].astype(np.float32)


def workspace_mask(depth: np.ndarray, intr: CameraIntrinsics, camera_position_world: Sequence[float],
                   camera_quaternion_world_xyzw: Sequence[float], table_lower_xy: Sequence[float],
                   table_upper_xy: Sequence[float], table_z: float = 0.0, min_height: float = 0.005,
                   max_height: float = 0.4) -> np.ndarray:
    """Bool [H, W]: pixels whose back-projected point (world frame) lies over the table rectangle
    ``table_lower_xy``..``table_upper_xy`` (m, world x/y, inclusive) at a height above ``table_z`` in
    [min_height, max_height] (m): object surfaces, neither the table top itself nor the floor beyond it.

    The camera pose is that of the optical frame in ``world``. Invalid depth pixels are False.
    """
    d = _as_depth(depth)
    if d.shape != (intr.height, intr.width):
        raise ValueError(f"depth shape {d.shape} does not match the intrinsics ({intr.height}, {intr.width})")
    lower, upper = _vec(table_lower_xy, 2, "table_lower_xy"), _vec(table_upper_xy, 2, "table_upper_xy")
    if np.any(lower >= upper):
        raise ValueError(f"table bounds must satisfy lower < upper, got {lower.tolist()} and {upper.tolist()}")
    if not (math.isfinite(table_z) and math.isfinite(min_height) and math.isfinite(max_height)
            and min_height < max_height):
        raise ValueError(f"need finite table_z and min_height < max_height, got {table_z}, {min_height}, {max_height}")
    pts = transform_points(backproject(d, intr), _vec(camera_position_world, 3, "camera_position_world"),
                           _vec(camera_quaternion_world_xyzw, 4, "camera_quaternion_world_xyzw"))
    x, y, h = pts[..., 0], pts[..., 1], pts[..., 2] - table_z
    with np.errstate(invalid="ignore"):
        inside = (x >= lower[0]) & (x <= upper[0]) & (y >= lower[1]) & (y <= upper[1])
        return inside & (h >= min_height) & (h <= max_height) & _valid_depth(d)


def monozone_window(width: int, height: int, size: int = MONOZONE_SIZE_PX) -> Window:
    """The monozone: a ``size`` x ``size`` px window centred on the image centre, as the half-open pixel range
    (x0, y0, x1, y1) = columns x0..x1-1, rows y0..y1-1, clipped to the image. For 640 x 480 and 224 it is
    (208, 128, 432, 352), centred on (319.5, 239.5)."""
    if int(width) != width or int(height) != height or width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive integers, got {width}x{height}")
    if int(size) != size or size <= 0:
        raise ValueError(f"monozone size must be a positive integer of pixels, got {size}")
    width, height, size = int(width), int(height), int(size)
    x0, y0 = max((width - size) // 2, 0), max((height - size) // 2, 0)
    return x0, y0, min(x0 + size, width), min(y0 + size, height)


def _median_smooth(depth: np.ndarray, valid: np.ndarray, smooth_px: int) -> np.ndarray:
    """Median filter where invalid pixels count as very far (they can only raise a neighbourhood's median)."""
    far = np.float32(1e6)
    d = np.where(valid, depth, far).astype(np.float32)
    if smooth_px <= 1:
        return d
    if smooth_px <= 5:
        return cv2.medianBlur(d, smooth_px)
    return ndimage.median_filter(d, size=smooth_px, mode="nearest")


def min_depth_pixel(depth: np.ndarray, mask: np.ndarray | None = None, window: Sequence[int] | None = None,
                    smooth_px: int = 5) -> tuple[int, int, float] | None:
    """The nearest point: (u, v, z) of the minimum of the median-filtered depth (``smooth_px`` x ``smooth_px``, odd;
    0 or 1 = no filter) over the valid pixels inside ``mask`` (bool [H, W], optional) and ``window`` (x0, y0, x1, y1)
    half-open, optional). z (m) is the filtered depth. Invalid pixels (NaN / <= 0, also those whose filtered value
    is pulled up by invalid neighbours) never win. Equal minima (within 1e-6 m, e.g. a flat top seen straight on)
    go to the pixel nearest the window centre (image centre without a window), which keeps the choice stable from
    one alignment to the next. None when no pixel is valid.
    """
    d = _as_depth(depth)
    h, w = d.shape
    if int(smooth_px) != smooth_px or smooth_px < 0 or (smooth_px > 1 and smooth_px % 2 == 0):
        raise ValueError(f"smooth_px must be 0, 1 or an odd number of pixels, got {smooth_px}")
    valid = _valid_depth(d)
    filtered = _median_smooth(d, valid, int(smooth_px))
    valid &= filtered < 1e5
    if mask is not None:
        valid &= _as_mask(mask, d.shape)
    win = _check_window(window, w, h) if window is not None else (0, 0, w, h)
    valid &= _window_mask(win, d.shape)
    if not valid.any():
        return None
    values = np.where(valid, filtered, np.inf)
    zmin = float(values.min())
    vs, us = np.nonzero(values <= zmin + _MIN_DEPTH_TIE_M)
    cu, cv = (win[0] + win[2] - 1) / 2.0, (win[1] + win[3] - 1) / 2.0
    k = int(np.argmin((us - cu) ** 2 + (vs - cv) ** 2))
    return int(us[k]), int(vs[k]), float(filtered[vs[k], us[k]])


def alignment_translation(u: float, v: float, z: float, intr: CameraIntrinsics) -> np.ndarray:
    """Camera-frame translation (x, y, 0) m, parallel to the image plane, that brings the point seen at pixel (u, v)
    with optical depth z (m) onto the optical axis: the point's lateral offset ((u - cx) z / fx, (v - cy) z / fy).
    Moving the camera (optical frame) by it, orientation unchanged, puts the point at the principal point at the
    same depth (eq. 4; express it in world with the camera rotation only, see :func:`aligned_camera_pose`)."""
    u, v = _finite_point(u, v)
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"depth z must be a finite positive number of metres, got {z}")
    return np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, 0.0])


def aligned_camera_pose(camera_position_world: Sequence[float], camera_quaternion_world_xyzw: Sequence[float],
                        translation_camera: Sequence[float], xy_lower: Sequence[float] | None = None,
                        xy_upper: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The camera (optical frame) pose in world after moving by ``translation_camera`` (m, camera frame) with the
    orientation kept: position + R t. The new position's world x and y are clamped to ``xy_lower`` / ``xy_upper``
    (m, each optional). Returns (position (3,), unit quaternion (4,) x, y, z, w)."""
    pos = _vec(camera_position_world, 3, "camera_position_world")
    quat = _vec(camera_quaternion_world_xyzw, 4, "camera_quaternion_world_xyzw")
    t = _vec(translation_camera, 3, "translation_camera")
    R = quaternion_to_matrix(quat)
    new = pos + R @ t
    lower = _vec(xy_lower, 2, "xy_lower") if xy_lower is not None else np.full(2, -np.inf)
    upper = _vec(xy_upper, 2, "xy_upper") if xy_upper is not None else np.full(2, np.inf)
    if np.any(lower > upper):
        raise ValueError(f"xy bounds must satisfy lower <= upper, got {lower.tolist()} and {upper.tolist()}")
    new[:2] = np.clip(new[:2], lower, upper)
    return new, quat / np.linalg.norm(quat)


def q_mva_target(quality: np.ndarray, window: Sequence[int]) -> tuple[int, int]:
    """(u, v) full-image pixel of the highest grasp quality inside ``window`` (x0, y0, x1, y1, half-open; eq. 5).
    NaN quality is ignored; ValueError when the window holds no finite value."""
    q = np.asarray(quality, dtype=np.float64)
    if q.ndim != 2 or q.size == 0:
        raise ValueError(f"quality map must be a non-empty 2-D array [H, W], got shape {q.shape}")
    x0, y0, x1, y1 = _check_window(window, q.shape[1], q.shape[0])
    sub = q[y0:y1, x0:x1]
    if not np.isfinite(sub).any():
        raise ValueError(f"quality map has no finite value inside the window {(x0, y0, x1, y1)}")
    r, c = np.unravel_index(int(np.argmax(np.where(np.isfinite(sub), sub, -np.inf))), sub.shape)
    return int(x0 + c), int(y0 + r)


# ================================================================================================ CPS
_SQUARE3 = np.ones((3, 3), np.uint8)


def mask_edges(mask: np.ndarray) -> np.ndarray:
    """(N, 2) int (u, v) of the mask's inner boundary: mask pixels with a background pixel among their 8 neighbours
    (outside the image counts as background); the morphological gradient mask - erode(mask), which marks the same
    boundary a Sobel filter of the mask finds, but only on the mask's own side (so edge prompts lie on the object).
    """
    m = _as_mask(mask).astype(np.uint8)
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
    p = _vec(p, 2, "p")
    q = _vec(q, 2, "q")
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
    lab = _as_labels(labels)
    u, v = _finite_point(u, v, "prompt")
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
    lab = _as_labels(labels)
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
    d = _as_depth(depth)
    region = _as_mask(seed, d.shape, "seed")
    if not (math.isfinite(threshold_m) and threshold_m >= 0):
        raise ValueError(f"threshold_m must be a finite depth difference >= 0 m, got {threshold_m}")
    if int(max_iterations) != max_iterations or max_iterations < 0:
        raise ValueError(f"max_iterations must be an integer >= 0, got {max_iterations}")
    valid = _valid_depth(d)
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
    image as the promptable segmenter (see the module docstring for why it replaces SAM).

    Mf is the instance under (u, v) exactly (no radius search for the first prompt: the nearest other label would be
    a neighbour); when that pixel is unlabelled, Mf is the depth region (``threshold_m``) grown from a disc of radius
    3 px at (u, v). The four edge prompts of Mf (eq. 6, 7) select Ms via :func:`prompted_mask`, Md is Mf grown over
    depth within ``threshold_m`` of Mf's median, and Mr = Ms | Md keeps only the connected components that touch Mf
    or (u, v). ``labels`` and ``depth`` are [H, W] of the same shape; (u, v) must lie inside the image.
    """
    lab = _as_labels(labels)
    d = _as_depth(depth)
    if lab.shape != d.shape:
        raise ValueError(f"labels shape {lab.shape} and depth shape {d.shape} differ")
    u, v = _finite_point(u, v, "prompt")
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


# ================================================================================================ GCO
def _bilinear(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D float image at (N, 2) continuous (u, v); outside the image counts as 0."""
    h, w = image.shape
    padded = np.zeros((h + 2, w + 2), dtype=np.float64)
    padded[1:-1, 1:-1] = image
    x = np.clip(pts[:, 0] + 1.0, 0.0, w + 1.0)
    y = np.clip(pts[:, 1] + 1.0, 0.0, h + 1.0)
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h)
    fx, fy = x - x0, y - y0
    return ((1 - fx) * (1 - fy) * padded[y0, x0] + fx * (1 - fy) * padded[y0, x0 + 1]
            + (1 - fx) * fy * padded[y0 + 1, x0] + fx * fy * padded[y0 + 1, x0 + 1])


def _march_length(mask: np.ndarray, centre: np.ndarray, height: float) -> float:
    """How far (px) a ray from near ``centre`` must go to be sure it has left every mask pixel."""
    vs, us = np.nonzero(mask)
    if len(us) == 0:
        return 1.0
    corners = np.array([[us.min(), vs.min()], [us.max(), vs.max()], [us.min(), vs.max()], [us.max(), vs.min()]])
    return float(np.linalg.norm(corners - centre, axis=1).max()) + height / 2.0 + 3.0


def _exit_points(mask_f: np.ndarray, starts: np.ndarray, directions: np.ndarray, length: float,
                 step: float = 0.5) -> np.ndarray:
    """(N, 2) points where the rays starts[i] + s * directions[i] (s >= 0, unit directions) first leave the mask
    (the bilinearly sampled mask value crossing 0.5, refined linearly between samples of ``step`` px); rows of NaN
    where a ray does not start inside the mask or does not leave it within ``length`` px."""
    s = np.arange(0.0, length + step, step)
    pts = starts[:, None, :] + s[None, :, None] * directions[:, None, :]
    values = _bilinear(mask_f, pts.reshape(-1, 2)).reshape(len(starts), len(s))
    below = values < 0.5
    k = np.argmax(below, axis=1)
    ok = ~below[:, 0] & below[np.arange(len(starts)), k]
    k = np.maximum(k, 1)
    rows = np.arange(len(starts))
    a, b = values[rows, k - 1], values[rows, k]
    t = np.where(a != b, (a - 0.5) / np.where(a != b, a - b, 1.0), 0.0)
    out = starts + ((s[k - 1] + t * step)[:, None]) * directions
    out[~ok] = np.nan
    return out


def _angles_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise angles (rad, [0, pi]) between (N, 2) vectors; NaN where one is (nearly) zero or NaN."""
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (a * b).sum(axis=1) / (na * nb)
        angles = np.arccos(np.clip(cos, -1.0, 1.0))
    angles[~((na > 1e-9) & (nb > 1e-9))] = np.nan
    return angles


def _jaw_edge_angles_for(rect: GraspRectangle, mask: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(K, 2) (theta', theta'') of ``rect`` turned to each of ``angles`` (rad); NaN rows where undefined."""
    m = mask.astype(np.float64)
    axis = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    across = np.stack([-np.sin(angles), np.cos(angles)], axis=1)
    centre = rect.center
    offset = across * rect.height / 2.0
    # rays per angle: (top, left), (bottom, left), (top, right), (bottom, right)
    starts = np.concatenate([centre + offset, centre - offset, centre + offset, centre - offset])
    directions = np.concatenate([-axis, -axis, axis, axis])
    exits = _exit_points(m, starts, directions, _march_length(mask, centre, rect.height))
    p_tl, p_bl, p_tr, p_br = np.split(exits, 4)
    return np.stack([_angles_between(p_tl - p_bl, axis), _angles_between(p_tr - p_br, axis)], axis=1)


def jaw_edge_angles(rect: GraspRectangle, mask: np.ndarray) -> tuple[float, float] | None:
    """(theta_left, theta_right) rad in [0, pi] of eq. 8: the angles between the closing axis and the mask edge
    where each jaw meets it.

    The two long sides of the rectangle (lines parallel to the closing axis at +-height/2 across it) are marched from
    the rectangle's centre line outwards, towards -width/2 ("left", the jaw of corners 0 and 3) and +width/2
    ("right", corners 1 and 2), to where they leave the mask (sub-pixel, on the bilinearly sampled mask; the march is
    not limited to the rectangle's width). This gives p_tl, p_bl and p_tr, p_br (t = +height/2 side, b = -height/2);
    theta' is the angle between p_tl - p_bl and the closing axis, theta'' that of p_tr - p_br. None when a long side
    does not start inside the mask, never leaves it, or the height is zero.
    """
    m = _as_mask(mask)
    left, right = _jaw_edge_angles_for(rect, m, np.array([rect.angle]))[0]
    if not (math.isfinite(left) and math.isfinite(right)):
        return None
    return float(left), float(right)


def _costs(angle_pairs: np.ndarray) -> np.ndarray:
    cost = np.abs(angle_pairs[:, 0] - math.pi / 2.0) + np.abs(angle_pairs[:, 1] - math.pi / 2.0)
    return np.where(np.isfinite(cost), cost, np.inf)


def gco_cost(rect: GraspRectangle, mask: np.ndarray) -> float:
    """|theta' - pi/2| + |theta'' - pi/2| (rad, eq. 8): 0 when both jaws lie parallel to the mask edges they touch;
    inf when :func:`jaw_edge_angles` is undefined."""
    m = _as_mask(mask)
    return float(_costs(_jaw_edge_angles_for(rect, m, np.array([rect.angle])))[0])


def optimise_angle(rect: GraspRectangle, mask: np.ndarray, step_deg: float = 2.0) -> GraspRectangle:
    """The first part of GCO (eq. 8): ``rect`` turned about its centre by k * ``step_deg`` (0 <= turn < 180 degrees)
    to the angle of smallest :func:`gco_cost`; centre, width, height and quality are kept, the angle is normalised
    to [-pi/2, pi/2). A parallel-jaw grasp turned by 180 degrees is the same grasp (the two jaws swap), so half a
    turn covers what the paper's 0..360 search does. Costs within 1 degree of the best count as equal and the one
    needing the smallest turn from the input angle wins: a rectangle has zero cost both across and along it, and the
    candidate the grasp model proposed decides which. Returns ``rect`` unchanged (normalised) when no turn has a
    finite cost."""
    m = _as_mask(mask)
    if not (math.isfinite(step_deg) and 0 < step_deg <= 180):
        raise ValueError(f"step_deg must be in (0, 180] degrees, got {step_deg}")
    count = max(int(math.ceil(180.0 / step_deg - 1e-9)), 1)
    turns = np.radians(np.arange(count) * step_deg)
    costs = _costs(_jaw_edge_angles_for(rect, m, rect.angle + turns))
    if not np.isfinite(costs).any():
        return rect.normalized()
    best = float(costs.min())
    near = np.nonzero(costs <= best + GCO_TIE_TOLERANCE_RAD)[0]
    signed = np.array([wrap_angle(t) for t in turns[near]])
    k = near[int(np.argmin(np.abs(signed)))]
    return replace(rect, angle=wrap_angle(rect.angle + float(turns[k])))


def _rotation_affine(angle_rad: float, centre_uv: Sequence[float]) -> np.ndarray:
    """2x3 affine map p -> R(angle) (p - c) + c in (u, v) (angle from +u towards +v)."""
    c = _vec(centre_uv, 2, "centre_uv")
    if not math.isfinite(angle_rad):
        raise ValueError(f"rotation angle must be finite, got {angle_rad}")
    co, si = math.cos(angle_rad), math.sin(angle_rad)
    R = np.array([[co, -si], [si, co]])
    return np.hstack([R, (c - R @ c)[:, None]])


def rotate_about(image: np.ndarray, angle_rad: float, centre_uv: Sequence[float]) -> np.ndarray:
    """The image rotated by ``angle_rad`` about ``centre_uv`` (px): the content at pixel p appears at
    R(angle) (p - c) + c (clockwise on the screen for a positive angle, the sense of the rectangles' angles); same
    size and dtype. Boolean and integer images (masks, labels) are resampled nearest-neighbour with 0 outside; float
    images are taken as depth: linear interpolation of the valid pixels only (NaN / <= 0 invalid), NaN where less than
    half of the interpolation weight is valid or outside the source. ``image`` is [H, W] or [H, W, C]."""
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.size == 0:
        raise ValueError(f"image must be [H, W] or [H, W, C], got shape {img.shape}")
    M = _rotation_affine(angle_rad, centre_uv)
    size = (img.shape[1], img.shape[0])
    if img.dtype == bool or np.issubdtype(img.dtype, np.integer):
        src = img.astype(np.float64)
        out = cv2.warpAffine(src, M, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return np.rint(out).astype(img.dtype) if img.dtype != bool else out > 0.5
    if not np.issubdtype(img.dtype, np.floating):
        raise ValueError(f"unsupported image dtype {img.dtype}")
    valid = np.isfinite(img) & (img > 0)
    values = np.where(valid, img, 0.0).astype(np.float64)
    weight = valid.astype(np.float64)
    warp = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    wv = cv2.warpAffine(values, M, size, **warp)
    ww = cv2.warpAffine(weight, M, size, **warp)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(ww >= 0.5, wv / np.maximum(ww, 1e-12), np.nan)
    return out.astype(img.dtype)


def rotate_rectangle(rect: GraspRectangle, angle_rad: float, centre_uv: Sequence[float]) -> GraspRectangle:
    """Where ``rect`` lies in the image rotated by :func:`rotate_about` with the same angle and centre (centre moved
    by R(angle), angle + angle normalised; width, height, quality kept). The inverse of :func:`unrotate_rectangle`."""
    M = _rotation_affine(angle_rad, centre_uv)
    c = M[:, :2] @ rect.center + M[:, 2]
    return replace(rect, u=float(c[0]), v=float(c[1]), angle=wrap_angle(rect.angle + angle_rad))


def unrotate_rectangle(rect: GraspRectangle, angle_rad: float, centre_uv: Sequence[float]) -> GraspRectangle:
    """Eq. 9: a rectangle detected in the image rotated by ``angle_rad`` about ``centre_uv`` (px; see
    :func:`rotate_about`) mapped back to the original image: its centre rotated back about the same centre, its
    angle minus ``angle_rad`` normalised to [-pi/2, pi/2); width, height and quality kept."""
    return rotate_rectangle(rect, -angle_rad, centre_uv)


# ================================================================================================ sampling
def centre_depth(depth: np.ndarray, u: float, v: float, patch_px: int = CENTRE_PATCH_PX) -> float:
    """Median (m) of the valid depth in the ``patch_px`` x ``patch_px`` patch around pixel (u, v) (clipped to the
    image); NaN when it holds no valid pixel."""
    d = _as_depth(depth)
    u, v = _finite_point(u, v)
    if int(patch_px) != patch_px or patch_px < 1:
        raise ValueError(f"patch_px must be a positive integer, got {patch_px}")
    r = int(patch_px) // 2
    iu, iv = int(round(u)), int(round(v))
    patch = d[max(iv - r, 0):max(iv + r + 1, 0), max(iu - r, 0):max(iu + r + 1, 0)]
    values = patch[_valid_depth(patch)]
    return float(np.median(values)) if values.size else math.nan


def _segment_pixels(a: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the pixels sampled every ~0.5 px along segment a-b that lie inside the image."""
    n = max(int(math.ceil(2.0 * float(np.linalg.norm(b - a)))) + 1, 2)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.rint(a[None, :] + t * (b - a)[None, :]).astype(np.int64)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < shape[1]) & (pts[:, 1] >= 0) & (pts[:, 1] < shape[0])
    return pts[inside, 1], pts[inside, 0]


def jaw_side_depth_ok(depth: np.ndarray, rect: GraspRectangle, threshold_m: float = DEFAULT_DEPTH_THRESHOLD_M,
                      two_sided: bool = False) -> bool:
    """Eq. 10: whether the jaws can go down. The pixels along the rectangle's two short sides (the jaw lines,
    corners 0-3 and 1-2) are compared with the centre depth (:func:`centre_depth`): the candidate is rejected when a
    valid jaw pixel is nearer the camera than the centre by more than ``threshold_m`` (m; a taller neighbour or a
    higher part under a jaw) and, with ``two_sided``, also when one is farther by more than that (the paper's
    |d(p) - d(c)| <= Td).

    One-sided is the default because the candidates reach this filter with their full predicted width: their jaw
    lines lie at or just beyond the object's edge, where the table (far below) shows through, and the two-sided test
    would reject nearly every good grasp; the paper applies the test to grasps whose width its refinement has fitted
    to the object. Invalid jaw pixels and those outside the image are ignored; an invalid centre depth rejects.
    """
    d = _as_depth(depth)
    if not (math.isfinite(threshold_m) and threshold_m >= 0):
        raise ValueError(f"threshold_m must be a finite depth difference >= 0 m, got {threshold_m}")
    dc = centre_depth(d, rect.u, rect.v)
    if not math.isfinite(dc):
        return False
    corners = rect.corners()
    for a, b in ((corners[0], corners[3]), (corners[1], corners[2])):
        rows, cols = _segment_pixels(a, b, d.shape)
        values = d[rows, cols]
        values = values[_valid_depth(values)]
        if np.any(values < dc - threshold_m):
            return False
        if two_sided and np.any(values > dc + threshold_m):
            return False
    return True


def shallowest(rects: Sequence[GraspRectangle], depth: np.ndarray) -> int:
    """Eq. 11: index of the rectangle whose centre depth (:func:`centre_depth`, 5 x 5 median) is smallest (nearest
    the camera, the top of the pile); -1 for an empty list or when no centre has valid depth. Ties: the first."""
    d = _as_depth(depth)
    if len(rects) == 0:
        return -1
    values = np.array([centre_depth(d, r.u, r.v) for r in rects])
    if not np.isfinite(values).any():
        return -1
    return int(np.argmin(np.where(np.isfinite(values), values, np.inf)))


def refine_width(rect: GraspRectangle, mask: np.ndarray, margin_px: float) -> GraspRectangle:
    """Optimal grasp refinement: the mask pixels whose centres lie inside the rectangle (the minimum rectangle where
    the grasp meets the mask) span [s_min, s_max] along the closing axis; the grasp is re-centred on that span (moved
    along the axis only) and its width set to the span's pixel extent (s_max - s_min + 1 px) plus 2 * ``margin_px``
    (the paper's allowance for hand-eye calibration error). Angle, height and quality are kept. Returned unchanged
    when no mask pixel lies inside the rectangle. The extent is measured inside the rectangle, so an object wider
    than the grasp gives its width plus the margins."""
    m = _as_mask(mask)
    if not (math.isfinite(margin_px) and margin_px >= 0):
        raise ValueError(f"margin_px must be >= 0 px, got {margin_px}")
    corners = rect.corners()
    x0, y0 = np.floor(corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int)
    h, w = m.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x0 > x1 or y0 > y1:
        return rect
    vs, us = np.nonzero(m[y0:y1 + 1, x0:x1 + 1])
    pts = np.stack([us + x0, vs + y0], axis=1).astype(np.float64)
    half_h = max(rect.height / 2.0, 0.5)
    rel = pts - rect.center
    along = rel @ rect.axis()
    across = rel @ np.array([-math.sin(rect.angle), math.cos(rect.angle)])
    inside = (np.abs(along) <= rect.width / 2.0 + 1e-9) & (np.abs(across) <= half_h + 1e-9)
    if not inside.any():
        return rect
    s_min, s_max = float(along[inside].min()), float(along[inside].max())
    centre = rect.center + rect.axis() * (s_min + s_max) / 2.0
    return replace(rect, u=float(centre[0]), v=float(centre[1]), width=s_max - s_min + 1.0 + 2.0 * margin_px)


@dataclass
class TargetMemory:
    """Where the alignment has sent the arm before, in the world frame, so a target whose grasp keeps failing is
    given up. A target handed out more than ``max_retries`` times before (within ``radius`` m, horizontally) is
    avoided; one reported unreachable (the arm found no way to its grasp) is avoided at once. Until :meth:`reset`,
    i.e. the next scene."""

    radius: float = 0.03
    max_retries: int = 1
    entries: list[list[Any]] = field(default_factory=list)  # [(x, y, z, r), times handed out]
    last: np.ndarray | None = None

    def _entry(self, centroid: np.ndarray) -> list[Any] | None:
        return next((e for e in self.entries if np.hypot(*(e[0][:2] - centroid[:2])) <= self.radius), None)

    def hand_out(self, centroid: Sequence[float]) -> int:
        """Count a target handed out; returns how often it was handed out before at this place."""
        point = np.asarray(centroid, float)
        self.last = point
        entry = self._entry(point)
        if entry is None:
            self.entries.append([point, 1])
            return 0
        entry[1] += 1
        return entry[1] - 1

    def given_up(self, times_before: int) -> bool:
        """Whether a target handed out ``times_before`` times already is to be avoided."""
        return times_before > self.max_retries

    def avoid_last(self) -> bool:
        """The last target handed out is to be avoided from now on; False when there is none."""
        if self.last is None:
            return False
        entry = self._entry(self.last)
        if entry is None:
            self.entries.append([self.last, self.max_retries + 1])
        else:
            entry[1] = max(entry[1], self.max_retries + 1)
        return True

    def avoided(self) -> list[np.ndarray]:
        """The (x, y, z, r) of every place to keep away from."""
        return [e[0] for e in self.entries if e[1] > self.max_retries]

    def reset(self) -> int:
        """Forget everything; returns how many places were remembered."""
        count = len(self.entries)
        self.entries, self.last = [], None
        return count
