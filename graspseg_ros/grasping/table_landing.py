"""Where the fingers of a grasp that comes down along the table's normal land: heights above the table.

`placement.GraspPlacement.at_table` turns grasps on low objects to approach along the table's normal, the tips
ending ``table_clearance_m`` above it. The clearance check (`clearance.blocking_depths`) tests the approach along
the optical axis; from a tilted view its table under a finger rises across the footprint by more than a thin
object is tall, so it cannot see a finger landing on a 5 mm blade. Here the same fingers are tested where they
really go: each surface point's height above the table, inside each finger's footprint on the table plane.
Camera optical frame, metres; depth [H, W] (NaN / <= 0 invalid).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from graspseg_ros.camera_model import CameraIntrinsics, project
from graspseg_ros.grasping.clearance import ClearanceConfig, landing_allowance
from graspseg_ros.grasping.crops import TableModel
from graspseg_ros.grasping.placement import Grasp2D3D, table_normal
from graspseg_ros.gripper import GripperSpec

__all__ = ["tip_landings", "fingers_land_clear"]


def _window_points(depth: np.ndarray, intrinsics: CameraIntrinsics, centres_px: np.ndarray,
                   reach_px: np.ndarray) -> np.ndarray:
    """(M, 3) camera-frame points of the valid depth pixels in the box around ``centres_px`` (N, 2) widened by
    ``reach_px`` (N,)."""
    h, w = depth.shape
    u0 = int(max(0, math.floor(float(np.min(centres_px[:, 0] - reach_px)))))
    u1 = int(min(w, math.ceil(float(np.max(centres_px[:, 0] + reach_px))) + 1))
    v0 = int(max(0, math.floor(float(np.min(centres_px[:, 1] - reach_px)))))
    v1 = int(min(h, math.ceil(float(np.max(centres_px[:, 1] + reach_px))) + 1))
    if u0 >= u1 or v0 >= v1:
        return np.zeros((0, 3))
    z = depth[v0:v1, u0:u1].astype(np.float64)
    v, u = np.mgrid[v0:v1, u0:u1]
    ok = np.isfinite(z) & (z > 0)
    z = z[ok]
    return np.column_stack([(u[ok] - intrinsics.cx) * z / intrinsics.fx, (v[ok] - intrinsics.cy) * z / intrinsics.fy,
                            z])


def tip_landings(depth: np.ndarray, intrinsics: CameraIntrinsics, table: TableModel, tcps: np.ndarray,
                 closing: np.ndarray, widths_m: np.ndarray, hand: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """For grasps approaching along ``table``'s normal, TCPs ``tcps`` (N, 3) and closing axes ``closing`` (N, 3)
    in the camera frame, pad widths ``widths_m`` (N,): ((N,) how far above the finger tips' end height the highest
    surface inside either open finger's footprint lies, (N,) how far the target's top between the pads lies above
    it); -inf where nothing was seen there. The fingers open ``widths_m`` + ``hand.open_margin_m`` (at most the
    hand's opening) and are ``finger_thickness_m`` by ``finger_width_m`` on the table plane."""
    d = np.asarray(depth)
    tcps = np.asarray(tcps, np.float64).reshape(-1, 3)
    n_grasps = len(tcps)
    none = np.full(n_grasps, -np.inf)
    if n_grasps == 0:
        return none, none.copy()
    n = table_normal(table, intrinsics)
    norm = float(np.linalg.norm(n))
    if not (math.isfinite(norm) and norm > 1e-9):
        return none, none.copy()
    up = -n / norm  # from the table towards the camera
    widths = np.asarray(widths_m, np.float64).reshape(n_grasps)
    opening = np.minimum(widths + hand.open_margin_m, hand.max_opening_m)
    c = np.asarray(closing, np.float64).reshape(n_grasps, 3)
    c = c - (c @ up)[:, None] * up[None, :]  # in the table plane
    c /= np.maximum(np.linalg.norm(c, axis=1), 1e-12)[:, None]
    across = np.cross(up[None, :], c)
    reach_m = opening / 2.0 + hand.finger_thickness_m + hand.finger_width_m / 2.0
    centres_px = project(tcps, intrinsics)  # NaN for a TCP not in front of the camera
    if not np.isfinite(centres_px).all():
        return none, none.copy()
    reach_px = intrinsics.focal_px * reach_m / tcps[:, 2]
    points = _window_points(d, intrinsics, centres_px, reach_px)
    tip_height = (1.0 - tcps @ n) / norm - hand.tip_beyond_tcp_m  # the tips' height above the table at the end
    heights = (1.0 - points @ n) / norm
    high = heights > float(np.min(tip_height))  # lower surfaces can neither block nor be gripped
    points, heights = points[high], heights[high]
    if len(points) == 0:
        return none, none.copy()
    rel = points[None, :, :] - tcps[:, None, :]
    along = np.einsum("nmk,nk->nm", rel, c)
    side = np.abs(np.einsum("nmk,nk->nm", rel, across))
    offset = (opening / 2.0 + hand.finger_thickness_m / 2.0)[:, None]
    in_finger = (side <= hand.finger_width_m / 2.0) & (
        np.abs(np.abs(along) - offset) <= hand.finger_thickness_m / 2.0)
    between = (side <= hand.pad_width_m / 2.0) & (np.abs(along) <= widths[:, None] / 2.0)
    above = heights[None, :] - tip_height[:, None]
    landing = np.where(in_finger, above, -np.inf).max(axis=1)
    top = np.where(between, above, -np.inf).max(axis=1)
    return landing, top


def fingers_land_clear(grasps: Sequence[Grasp2D3D], depth: np.ndarray, intrinsics: CameraIntrinsics,
                       table: TableModel, hand: GripperSpec, config: ClearanceConfig) -> np.ndarray:
    """(N,) bool: the open fingers of each of ``grasps`` (approaching along ``table``'s normal) come down to their
    end height without landing on a surface higher than the allowance of `clearance.blocking_depths`: the depth
    noise tolerance, at most ``landing_grip_fraction`` of how deep the tips reach below the target's top, plus what
    a grip deeper than ``grip_depth_m`` can spare."""
    if not grasps:
        return np.zeros(0, bool)
    tcps = np.array([g.grasp.position for g in grasps])
    closing = np.array([g.grasp.rotation()[:, 1] for g in grasps])
    widths = np.array([g.width_m for g in grasps])
    landing, top = tip_landings(depth, intrinsics, table, tcps, closing, widths, hand)
    grip = np.where(np.isfinite(top), top, 0.0)
    return landing <= landing_allowance(grip, config, hand.tip_beyond_tcp_m)
