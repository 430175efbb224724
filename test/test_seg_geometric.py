"""The ``geometric`` segmentation method (graspseg_ros.segmentation.geometric) on ray-cast synthetic scenes: a table
plane with boxes and a bowl-like ring, seen by a tilted camera."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from graspseg_ros import registry
from graspseg_ros.segmentation.geometric import GeometricConfig, GeometricSegmenter, cut_far_ends
from graspseg_ros.segmentation.segmenter import Segmenter

FOCAL_PX = 615.0  # a D435 at 640x480, the resolution the default edge_threshold_ratio is chosen for
SIZE = (640, 480)  # width, height
CAMERA = np.array([0.0, -0.45, 0.55])  # world (m): the table is z = 0, the camera looks down at about 50 degrees
TARGET = np.array([0.0, 0.0, 0.0])


def camera_rays(size: tuple[int, int] = SIZE) -> tuple[np.ndarray, np.ndarray]:
    """(rays in the optical frame with z = 1 [H, W, 3], the same rays in the world frame)."""
    width, height = size
    u, v = np.meshgrid((np.arange(width) - (width - 1) / 2) / FOCAL_PX, (np.arange(height) - (height - 1) / 2)
                       / FOCAL_PX)
    rays = np.stack([u, v, np.ones_like(u)], axis=-1)
    forward = (TARGET - CAMERA) / np.linalg.norm(TARGET - CAMERA)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return rays, rays @ np.stack([right, down, forward], axis=1).T


def _box_hit(d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - CAMERA) / d, (hi - CAMERA) / d
    near = np.minimum(t1, t2).max(axis=-1)
    far = np.maximum(t1, t2).min(axis=-1)
    return np.where((near <= far) & (near > 0), near, np.inf)


def _cylinder_hits(d: np.ndarray, centre: np.ndarray, radius: float, z0: float, z1: float) -> np.ndarray:
    """The nearest t at which the rays cross the vertical cylinder wall ``radius`` around ``centre`` between
    heights z0 and z1 (inf: none)."""
    o = CAMERA[:2] - centre
    a = np.square(d[..., :2]).sum(-1)
    b = 2 * (d[..., :2] @ o)
    c = o @ o - radius ** 2
    disc = b * b - 4 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    best = np.full(d.shape[:2], np.inf)
    for t in ((-b - root) / (2 * a), (-b + root) / (2 * a)):
        z = CAMERA[2] + t * d[..., 2]
        best = np.where((disc >= 0) & (t > 0) & (z >= z0) & (z <= z1) & (t < best), t, best)
    return best


def _disc_hits(d: np.ndarray, centre: np.ndarray, height: float, r0: float, r1: float) -> np.ndarray:
    """t where the rays cross the horizontal annulus r0 <= rho <= r1 at ``height`` (inf: none)."""
    t = (height - CAMERA[2]) / d[..., 2]
    rho = np.linalg.norm(CAMERA[:2] + t[..., None] * d[..., :2] - centre, axis=-1)
    return np.where((t > 0) & (rho >= r0) & (rho <= r1), t, np.inf)


def render(boxes=(), rings=(), size: tuple[int, int] = SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the table z = 0, axis-aligned ``boxes`` ((x0, y0, x1, y1, height) m) and bowl-like ``rings``
    ((cx, cy, inner radius, outer radius, height, inner bottom height) m): (cloud [H, W, 3] optical frame,
    ground-truth instances [H, W] (boxes 1.., then rings), height of each hit above the table [H, W])."""
    rays, d = camera_rays(size)
    best = np.where(d[..., 2] < 0, -CAMERA[2] / d[..., 2], np.inf)  # the table
    gt = np.zeros(best.shape, np.int32)
    hits = [_box_hit(d, np.array([x0, y0, 0.0]), np.array([x1, y1, h])) for x0, y0, x1, y1, h in boxes]
    for cx, cy, r_in, r_out, h, bottom in rings:
        c = np.array([cx, cy])
        hits.append(np.minimum.reduce([_disc_hits(d, c, h, r_in, r_out), _cylinder_hits(d, c, r_out, 0.0, h),
                                       _cylinder_hits(d, c, r_in, bottom, h), _disc_hits(d, c, bottom, 0.0, r_in)]))
    for label, t in enumerate(hits, start=1):
        gt = np.where(t < best, label, gt)
        best = np.minimum(best, t)
    with np.errstate(invalid="ignore"):
        xyz = (rays * best[..., None]).astype(np.float32)
    xyz[~np.isfinite(best)] = np.nan
    height = CAMERA[2] + best * d[..., 2]
    return xyz, gt, height


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def best_ious(labels: np.ndarray, gt: np.ndarray) -> list[float]:
    """For every ground-truth object the IoU of the predicted instance that overlaps it most."""
    out = []
    for g in range(1, int(gt.max()) + 1):
        obj = gt == g
        found = np.bincount(labels[obj], minlength=2)
        found[0] = 0
        out.append(iou(labels == int(np.argmax(found)), obj) if found.any() else 0.0)
    return out


BOXES = ((-0.20, -0.05, -0.12, 0.03, 0.05), (-0.05, -0.10, 0.05, 0.00, 0.03), (0.16, 0.00, 0.24, 0.08, 0.08),
         (-0.08, 0.10, 0.02, 0.18, 0.06))


def test_it_is_a_segmenter_and_finds_every_box():
    xyz, gt, _ = render(BOXES)
    seg = GeometricSegmenter()
    assert isinstance(seg, Segmenter)
    result = seg.segment(xyz)
    assert result.num_instances == len(BOXES) and result.labels.dtype == np.uint16
    assert set(np.unique(result.labels)) == set(range(len(BOXES) + 1))
    assert min(best_ious(result.labels.astype(np.int64), gt)) > 0.9
    assert set(result.timings) == {"preprocess", "network", "clustering", "postprocess", "total"}
    assert result.timings["network"] == 0.0
    # semantics: objects where labelled, table on the plane
    assert np.array_equal(result.semantic == 2, result.labels > 0)
    table = (gt == 0) & np.isfinite(xyz[..., 2])
    assert (result.semantic[table] == 1).mean() > 0.99
    plane = seg.last_plane  # normal toward the camera: the offset is the camera's height above the table
    assert plane is not None and abs(plane.offset - CAMERA[2]) < 0.002


def test_touching_boxes_at_different_depths_split():
    """A tall box in front of a shorter, narrower one that touches its back: the tall box's top edge hides part of
    the short one, a depth jump, so they are two instances even though they touch in the image."""
    boxes = ((-0.06, -0.04, 0.06, 0.02, 0.08), (-0.04, 0.02, 0.04, 0.12, 0.04))
    xyz, gt, _ = render(boxes)
    front, back = gt == 1, gt == 2
    touching = front[1:] & back[:-1]  # the short box's pixels lie right above the tall box's in the image
    assert touching.any()
    result = GeometricSegmenter().segment(xyz)
    assert result.num_instances == 2
    assert min(best_ious(result.labels.astype(np.int64), gt)) > 0.9
    merged = GeometricSegmenter(GeometricConfig(edge_threshold_ratio=0.0)).segment(xyz)  # no cuts: one blob
    assert merged.num_instances == 1


def test_a_short_box_against_a_taller_ones_face_is_one_instance():
    """The documented limit: a short box in front of a taller one, touching it: the short box's top meets the tall
    box's face in 3D (a crease, no depth jump), so the heights alone cannot tell them apart."""
    xyz, gt, _ = render(((-0.06, -0.06, 0.06, 0.0, 0.03), (-0.06, 0.0, 0.06, 0.06, 0.10)))
    result = GeometricSegmenter().segment(xyz)
    assert result.num_instances == 1
    assert iou(result.labels > 0, gt > 0) > 0.9


def test_a_bowl_is_one_instance_without_its_low_inner_bottom():
    """A ring wall 5 cm high with an inner bottom 4 mm above the table: the rim (wall and top) is one instance; the
    inner bottom lies below height_threshold_m and stays out of it (docs/segmentation.md)."""
    ring = (0.0, 0.02, 0.05, 0.06, 0.05, 0.004)
    xyz, gt, height = render(rings=(ring,))
    result = GeometricSegmenter().segment(xyz)
    assert result.num_instances == 1
    bowl = gt == 1
    rim = bowl & (height > GeometricConfig.height_threshold_m)
    bottom = bowl & (height < 0.005)
    assert bottom.sum() > 500  # the camera sees into the bowl
    assert iou(result.labels == 1, rim) > 0.9
    assert not (result.labels[bottom] > 0).any()


def test_no_plane_gives_no_instances():
    rng = np.random.default_rng(0)
    scatter = rng.uniform(-0.4, 0.4, (240, 320, 3)).astype(np.float32) + np.float32([0.0, 0.0, 1.0])  # no plane
    seg = GeometricSegmenter()
    for cloud in (scatter, np.full((240, 320, 3), np.nan, np.float32), np.zeros((0, 0, 3), np.float32)):
        result = seg.segment(cloud)
        assert result.num_instances == 0 and not result.labels.any() and not result.semantic.any()
        assert result.labels.shape == cloud.shape[:2] and seg.last_plane is None
        assert set(result.timings) == {"preprocess", "network", "clustering", "postprocess", "total"}


def test_nan_heavy_input():
    """40 % of the pixels dropped at random and a band of invalid columns beside the objects: the boxes are still
    found, and no label lands on an invalid pixel."""
    xyz, gt, _ = render(BOXES)
    rng = np.random.default_rng(1)
    xyz[rng.random(gt.shape) < 0.4] = np.nan
    assert not gt[:, :80].any()
    xyz[:, :80] = np.nan
    valid = np.isfinite(xyz[..., 2])
    result = GeometricSegmenter().segment(xyz)
    assert result.num_instances == len(BOXES)
    assert not (result.labels[~valid] > 0).any()
    masked = np.where(valid, gt, 0)
    assert min(best_ious(result.labels.astype(np.int64), masked)) > 0.8


def test_cuts_set_the_farther_end_aside():
    xyz = np.zeros((3, 4, 3), np.float32)
    xyz[..., 2] = [[1.0, 1.0, 1.2, 1.2]] * 3  # a 20 cm depth step between columns 1 and 2
    mask = np.ones((3, 4), bool)
    assert cut_far_ends(xyz, mask, 0.01).tolist() == [[False, False, True, False]] * 3
    assert not cut_far_ends(xyz, mask, 0.0).any()
    mask[:, 1] = False  # no link across the step is inside the mask
    assert not cut_far_ends(xyz, mask, 0.01).any()


def test_smaller_components_than_the_minimum_are_dropped():
    xyz, _, _ = render(BOXES)
    sizes = np.sort(np.bincount(GeometricSegmenter().segment(xyz).labels.ravel())[1:])
    fraction = (sizes[0] + sizes[1]) / 2 / xyz[..., 0].size  # between the two smallest: the smallest goes
    result = GeometricSegmenter(GeometricConfig(min_cluster_fraction=float(fraction))).segment(xyz)
    assert result.num_instances == len(BOXES) - 1
    assert np.array_equal(np.sort(np.bincount(result.labels.ravel())[1:]), sizes[1:])


@pytest.mark.parametrize("bad", [dict(height_threshold_m=0.0), dict(max_height_m=0.005), dict(edge_threshold_ratio=-1),
                                 dict(min_cluster_fraction=1.0), dict(plane_inlier_m=float("nan")),
                                 dict(plane_ransac_iterations=0), dict(plane_min_inlier_fraction=2.0)])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ValueError):
        GeometricConfig(**bad)


def test_registered_with_its_settings_and_built_through_the_registry():
    method = registry.get("segmentation", "geometric")
    assert method.config is GeometricConfig
    assert registry.default_method("segmentation") == "fast_uois"
    names = {i.name for i in registry.stage_settings("segmentation", prefix="")}
    assert {"height_threshold_m", "max_height_m", "edge_threshold_ratio", "plane_inlier_m",
            "plane_ransac_iterations", "plane_min_inlier_fraction", "min_cluster_fraction"} <= names
    assert registry.users_of("segmentation", "min_cluster_fraction")[:2] == ["fast_uois", "geometric"]
    choice = registry.choice("segmentation", {"segmentation.method": "geometric",
                                              "segmentation.height_threshold_m": 0.01})
    seg = choice.build()
    assert isinstance(seg, GeometricSegmenter) and seg.config.height_threshold_m == 0.01

    from graspseg_ros.camera_model import CameraIntrinsics
    from graspseg_ros.perception.frame import Frame

    xyz, _, _ = render(BOXES)
    width, height = SIZE
    frame = Frame(xyz[..., 2].copy(), CameraIntrinsics(width, height, FOCAL_PX, FOCAL_PX, (width - 1) / 2,
                                                       (height - 1) / 2))
    assert seg.segment_frame(frame).num_instances == len(BOXES)


def test_graspseg_methods_lists_it():
    out = subprocess.run([sys.executable, "-m", "graspseg_ros.methods_cli", "--stage", "segmentation"],
                         capture_output=True, text=True, check=True).stdout
    assert "segmentation.method=geometric" in out and "segmentation.method=fast_uois (default)" in out
    assert "edge_threshold_ratio = 0.01" in out
