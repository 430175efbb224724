"""Ray-cast depth and instance labels of boxes and discs on a table under a camera looking straight down: the
synthetic scenes of the grasp detection tests (a helper module, not a test)."""
from __future__ import annotations

import math

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics, project

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
TABLE_Z = 0.6  # camera looking straight down at the table


def _rays() -> tuple[np.ndarray, np.ndarray]:
    vv, uu = np.mgrid[0:INTR.height, 0:INTR.width].astype(np.float64)
    return (uu - INTR.cx) / INTR.fx, (vv - INTR.cy) / INTR.fy


def render(objects) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast depth (m) and labels (1, 2, ...) of objects standing on the table: ('box', x, y, length, width, yaw,
    height) with x, y the centre in the camera frame (m) and yaw the long side's angle from +x towards +y, or
    ('disc', x, y, radius, height). Side walls are visible where the perspective shows them."""
    rx, ry = _rays()
    depth = np.full(rx.shape, TABLE_Z)
    labels = np.zeros(rx.shape, np.int32)
    for k, (kind, x, y, *dims) in enumerate(objects, start=1):
        if kind == "box":
            length, width, yaw, height = dims
            c, s = math.cos(yaw), math.sin(yaw)
            # ray point t (rx, ry, 1) in box coordinates: o + t d per axis; slab intersection
            slabs = [(-(c * x + s * y), c * rx + s * ry, length / 2.0), (s * x - c * y, -s * rx + c * ry, width / 2.0)]
            near = np.full(rx.shape, TABLE_Z - height)
            far = np.full(rx.shape, TABLE_Z)
            for o, d, half in slabs:
                with np.errstate(divide="ignore", invalid="ignore"):
                    t1, t2 = (-half - o) / d, (half - o) / d
                near, far = np.maximum(near, np.minimum(t1, t2)), np.minimum(far, np.maximum(t1, t2))
            hit = near <= far
            z = near
        else:
            radius, height = dims
            top = TABLE_Z - height
            on_top = (rx * top - x) ** 2 + (ry * top - y) ** 2 <= radius ** 2
            on_base = (rx * TABLE_Z - x) ** 2 + (ry * TABLE_Z - y) ** 2 <= radius ** 2
            hit = on_top | on_base
            z = np.where(on_top, top, TABLE_Z - 0.5 * height)  # a wall pixel: about half way down
        hit &= z < depth
        depth[hit] = z[hit]
        labels[hit] = k
    return depth.astype(np.float32), labels


def pixel_of(x: float, y: float, z: float) -> np.ndarray:
    return project(np.array([[x, y, z]]), INTR)[0]
