"""The clearance check's geometry: the depth re-projected along the optical axis, off-centre grasps, the flared finger,
and the gripper model against the sim's Panda hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.axial_depth import axial_depth_map, from_axial_map, to_axial_map
from graspseg_ros.grasping.clearance import ClearanceConfig, GripperClearance, blocking_depth
from graspseg_ros.grasping.rectangles import GraspRectangle

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
TABLE = 0.6
# the prisms' geometry alone: every surface in a prism above what its part must reach blocks (no grip allowance)
STRICT = GripperClearance(config=ClearanceConfig(grip_depth_m=1.0))


def render(boxes: list[tuple[float, float, float, float, float]]) -> np.ndarray:
    """Depth (optical Z, m) of boxes standing on a table facing the camera, by ray casting: each box is
    (x0, x1, y0, y1, height) in the camera frame (m), its top at Z = TABLE - height; side walls are seen where the
    camera looks at them."""
    u, v = np.meshgrid(np.arange(INTR.width, dtype=np.float64), np.arange(INTR.height, dtype=np.float64))
    dx, dy = (u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy  # ray (dx, dy, 1): the point at depth Z is Z * ray
    depth = np.full(u.shape, TABLE)
    with np.errstate(divide="ignore", invalid="ignore"):
        for x0, x1, y0, y1, h in boxes:
            tx = np.sort(np.stack([x0 / dx, x1 / dx]), axis=0)
            ty = np.sort(np.stack([y0 / dy, y1 / dy]), axis=0)
            enter = np.maximum.reduce([tx[0], ty[0], np.full(u.shape, TABLE - h)])
            leave = np.minimum.reduce([tx[1], ty[1], np.full(u.shape, TABLE)])
            hit = np.isfinite(enter) & (enter <= leave)
            depth = np.where(hit, np.minimum(depth, enter), depth)
    return depth.astype(np.float32)


def test_the_axial_map_puts_every_surface_at_its_lateral_position() -> None:
    # a 4 cm tall box with its near corner at X = 0.2, Y = 0.1 m, 10 cm off the camera's axis
    depth = render([(0.2, 0.25, 0.1, 0.14, 0.04)])
    reference = 0.62
    m = axial_depth_map(depth, INTR, reference)
    # its top (Z = 0.56) lands where X, Y show at the reference depth, whatever its own depth
    u0, v0 = INTR.cx + INTR.fx * 0.2 / reference, INTR.cy + INTR.fy * 0.1 / reference
    u1, v1 = INTR.cx + INTR.fx * 0.25 / reference, INTR.cy + INTR.fy * 0.14 / reference
    inner = m[int(v0) + 2:int(v1) - 1, int(u0) + 2:int(u1) - 1]
    assert inner.size > 0 and np.allclose(inner, 0.56, atol=1e-4)
    # just outside it the table; the table itself is squeezed without gaps, except in the box's shadow (the ground
    # the camera cannot see behind it: up to 2 cm = 20 map px further out) and on the map's rim (beyond where the
    # image's border lands at the table's depth)
    assert m[int(v0) - 3, int(u0) - 3] == pytest.approx(TABLE, abs=1e-4)
    rim = int(math.ceil(INTR.cx * (1 - TABLE / reference))) + 1
    table_part = m[rim:-rim, rim:-rim]
    box_part = np.zeros(m.shape, bool)
    box_part[int(v0) - 3:int(v1) + 25, int(u0) - 3:int(u1) + 25] = True
    assert np.isfinite(table_part[~box_part[rim:-rim, rim:-rim]]).all()
    assert np.isinf(m[int(v1) + 5, int(u1) + 5])  # in the shadow
    assert np.isinf(m[:, :rim - 2]).all()
    # nothing deeper than the reference is kept; invalid depth never lands
    shallow = axial_depth_map(depth, INTR, 0.59)
    assert np.isfinite(shallow).any() and (shallow[np.isfinite(shallow)] <= 0.59).all()
    bad = depth.copy()
    bad[:, :320] = np.nan
    assert np.isfinite(axial_depth_map(bad, INTR, reference)).sum() < np.isfinite(m).sum()
    with pytest.raises(ValueError):
        axial_depth_map(depth[:100], INTR, reference)
    with pytest.raises(ValueError):
        axial_depth_map(depth, INTR, 0.0)
    uv = np.array([[500.0, 100.0]])
    assert np.allclose(from_axial_map(to_axial_map(uv, [0.5], INTR, reference), [0.5], INTR, reference), uv)


# target: a 3 cm wide, 3 cm tall bar at lateral X = xc (m), grasped across X at its top + 1.5 cm
def target_box(xc: float) -> tuple[float, float, float, float, float]:
    return (xc - 0.015, xc + 0.015, -0.05, 0.05, 0.03)


TCP = TABLE - 0.03 + 0.015
WIDTH = 0.03


def grasp_at(xc: float) -> GraspRectangle:
    """The grasp's rectangle: the bar's middle back-projected at the TCP's depth (as `rectangle_to_grasp` inverts)."""
    return GraspRectangle(INTR.cx + INTR.fx * xc / TCP, INTR.cy, 0.0, INTR.fx * WIDTH / TCP, 20.0)


@pytest.mark.parametrize("xc", [0.0, 0.2, -0.2])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_finger_prism_is_exact_off_the_image_centre(xc: float, side: float) -> None:
    gripper = STRICT
    opening = WIDTH + gripper.open_margin_m
    # an obstacle whose top is 2.5 cm above the TCP (under the palm's underside, 3.6 cm up): the finger slices whose
    # lower end is below 2.5 cm meet it; the thickest of those sets the prism's outer face
    top_height = 0.025
    thickness = max(t for t, low in gripper.finger_slices() if low < top_height)
    outer = opening / 2.0 + thickness
    for gap, blocked in ((-0.003, True), (0.003, False)):  # 3 mm inside / outside the prism's outer face
        near = xc + side * (outer + gap)
        far = xc + side * (outer + gap + 0.03)
        x0, x1 = min(near, far), max(near, far)
        obstacle = (x0, x1, -0.05, 0.05, 0.03 - 0.015 + top_height)
        depth = render([target_box(xc), obstacle])
        stick, part = blocking_depth(depth, INTR, grasp_at(xc), TCP, WIDTH, gripper)
        assert (stick > 0) == blocked, (xc, side, gap, stick, part)
        if blocked:
            assert part == "finger"
    # the bar alone is clear at each of these places
    assert blocking_depth(render([target_box(xc)]), INTR, grasp_at(xc), TCP, WIDTH, gripper)[0] <= 0


def test_the_flared_finger_meets_tall_neighbours_further_out_than_low_ones() -> None:
    gripper = STRICT
    xc = 0.1
    opening = WIDTH + gripper.open_margin_m
    # a neighbour 2.35 cm beside the open finger's pad: beyond the tip's 2.0 cm, within the base's 2.7 cm
    start = xc + opening / 2.0 + 0.0235
    for top_above_tcp, blocked in ((0.007, False), (0.033, True)):
        neighbour = (start, start + 0.03, -0.05, 0.05, 0.03 - 0.015 + top_above_tcp)
        stick, part = blocking_depth(render([target_box(xc), neighbour]), INTR, grasp_at(xc), TCP, WIDTH, gripper)
        assert (stick > 0) == blocked, (top_above_tcp, stick, part)
    slices = gripper.finger_slices()
    assert slices[0][1] == -gripper.hand.tip_beyond_tcp_m
    assert slices[-1][0] == pytest.approx(gripper.hand.finger_base_thickness_m)
    assert [t for t, _ in slices] == sorted(t for t, _ in slices)
    one = GripperClearance(config=ClearanceConfig(finger_segments=1))
    assert one.finger_slices() == [(gripper.hand.finger_base_thickness_m, -gripper.hand.tip_beyond_tcp_m)]
    with pytest.raises(ValueError):
        ClearanceConfig(finger_segments=0)


def test_a_nodes_gripper_and_clearance_parameters_reach_the_check() -> None:
    from graspseg_ros import registry, settings
    from graspseg_ros.gripper import PANDA_HAND, GripperSpec

    values = {"gripper.finger_thickness_m": 0.01, "gripper.palm_width_m": 0.05,
              "grasp_detection.clearance.tolerance_m": 0.002, "gripper.open_margin_m": 0.015}
    hand = settings.from_parameters(GripperSpec, values, "gripper.")
    check = registry.choice("grasp_detection", values).build(gripper=hand).clearance
    assert check.hand.finger_thickness_m == 0.01 and check.hand.palm_width_m == 0.05
    assert check.hand.finger_length_m == PANDA_HAND.finger_length_m
    assert check.config.tolerance_m == 0.002 and check.open_margin_m == 0.015
    thin = GripperClearance(hand)
    assert thin.finger_slices()[0][0] == pytest.approx(0.01 + (0.027 - 0.01) / 4)  # from the given finger's tip
    with pytest.raises(ValueError):
        settings.from_parameters(GripperSpec, {"gripper.finger_width_m": -0.01}, "gripper.")


def test_the_gripper_model_covers_the_sim_hand() -> None:
    """Probe the collision meshes of the sim's Panda hand (pybullet_data, the arm's and the floating hand's) with a
    tiny sphere: every part of a finger lies inside the modelled slices, and the palm is no lower than the
    modelled palm's underside."""
    import pybullet as p

    from sim_bridge.floating_gripper import FloatingGripper

    gripper = GripperClearance()
    client = p.connect(p.DIRECT)
    try:
        hand = FloatingGripper(client)
        position = np.array([0.0, 0.0, 0.5])
        quaternion = p.getQuaternionFromEuler([math.pi, 0.0, 0.0])  # approach (grasp +z) straight down
        rotation = np.array(p.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
        opening = 0.04
        hand.teleport(position, quaternion, opening)
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.0005, physicsClientId=client),
                                  basePosition=[5, 5, 5], physicsClientId=client)

        def solid(x: float, y: float, height: float) -> bool:  # x across, y along the closing axis, height above TCP
            point = position + rotation @ np.array([x, y, -height])
            p.resetBasePositionAndOrientation(probe, point.tolist(), [0, 0, 0, 1], physicsClientId=client)
            return bool(p.getClosestPoints(hand.body_id, probe, 0.0, physicsClientId=client))

        ys = np.arange(0.0, 0.07, 0.001)
        for low_end in (0.0, 0.01, 0.02, 0.03):  # a finger's slices, below the palm
            height = low_end + 0.002
            thickness = max(t for t, lo in gripper.finger_slices() if lo <= height)
            occupied = [y for y in ys for x in (-0.009, 0.0, 0.009) if solid(x, y, height)]
            assert occupied, height  # the probe finds the finger at all
            assert max(occupied) <= opening / 2.0 + thickness + 0.001, (height, max(occupied))
            assert min(occupied) >= opening / 2.0 - 0.002, (height, min(occupied))
            assert not solid(gripper.hand.finger_width_m / 2.0 + 0.001, opening / 2.0 + 0.005, height)
        # the tips end tip_beyond_tcp_m below the TCP, where the lowest slice starts
        tip = gripper.hand.tip_beyond_tcp_m
        assert gripper.finger_slices()[0][1] == pytest.approx(-tip)
        at_tip = [y for y in ys for x in (-0.009, 0.0, 0.009) if solid(x, y, -tip + 0.0015)]
        assert at_tip and min(at_tip) >= opening / 2.0 - 0.002
        assert not any(solid(x, y, -tip - 0.002) for y in ys for x in (-0.009, 0.0, 0.009))
        # nothing of the hand between the fingers below the palm's underside; the palm is there just above it
        assert not any(solid(0.0, y, gripper.hand.finger_length_m - 0.002) for y in np.arange(0.0, 0.015, 0.002))
        assert solid(0.0, 0.0, gripper.hand.finger_length_m + 0.003)
        # the palm stays within its modelled footprint
        for height in (gripper.hand.finger_length_m + 0.003, gripper.hand.finger_length_m + 0.02):
            assert not solid(0.0, gripper.hand.palm_length_m / 2.0 + 0.002, height)
            assert not solid(gripper.hand.palm_width_m / 2.0 + 0.002, 0.0, height)
    finally:
        p.disconnect(client)
