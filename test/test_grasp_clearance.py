"""The open-gripper footprint check on synthetic depth images (table at 0.6 m, fx = fy = 600: 1 cm = 10 px)."""
from __future__ import annotations

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import ClearanceConfig, GripperClearance, blocking_depth, gripper_fits
from graspseg_ros.grasping.rectangles import GraspRectangle

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
TABLE = 0.6


def scene(*boxes: tuple[int, int, int, int, float]) -> np.ndarray:
    """Depth with boxes (u0, v0, u1, v1, height m) on the table."""
    d = np.full((480, 640), TABLE, np.float32)
    for u0, v0, u1, v1, h in boxes:
        d[v0:v1, u0:u1] = TABLE - h
    return d


# a 3 cm wide, 3 cm tall bar across the image centre, grasped across its width (closing axis along u)
BAR = (305, 180, 335, 300, 0.03)
RECT = GraspRectangle(320.0, 240.0, 0.0, 30.0, 20.0)
TCP = TABLE - 0.03 + 0.015
WIDTH = 0.03


def test_a_lone_bar_fits_and_a_tall_neighbour_beside_a_jaw_blocks_the_finger() -> None:
    assert gripper_fits(scene(BAR), INTR, RECT, TCP, WIDTH)
    # a 4 cm tall box 1 cm beside the bar, where the open finger (opening 5 cm) comes down
    neighbour = (345, 220, 375, 260, 0.04)
    stick, part = blocking_depth(scene(BAR, neighbour), INTR, RECT, TCP, WIDTH)
    assert part == "finger" and stick > 0.015
    assert not gripper_fits(scene(BAR, neighbour), INTR, RECT, TCP, WIDTH)
    # the same neighbour along the bar (beyond the jaws' ends, a low box) does not block
    assert gripper_fits(scene(BAR, (300, 320, 340, 350, 0.01)), INTR, RECT, TCP, WIDTH)


def test_a_low_neighbour_between_the_tcp_and_the_finger_tips_blocks() -> None:
    # a 4 mm thin bar grasped low: TCP 9 mm above the table, the tips 0.2 mm above it; a 9 mm tall neighbour under
    # a finger lies deeper than the TCP but not than the tips, and must block
    thin = (305, 180, 335, 300, 0.004)
    tcp = TABLE - 0.009
    assert gripper_fits(scene(thin), INTR, RECT, tcp, WIDTH)
    stick, part = blocking_depth(scene(thin, (345, 220, 375, 260, 0.009)), INTR, RECT, tcp, WIDTH)
    tips = tcp + GripperClearance().hand.tip_beyond_tcp_m
    # how far the neighbour's top sticks up above the tips, less the check's tolerance: here half the 3.8 mm the
    # tips reach below the bar's top (landing_grip_fraction), less than the 4 mm of depth noise
    grip = tips - (TABLE - 0.004)
    assert part == "finger" and stick == pytest.approx(tips - (TABLE - 0.009) - 0.5 * grip, abs=0.0005)
    # knowing the table changes nothing here: the tips stay above it
    from graspseg_ros.grasping.clearance import blocking_depths
    from graspseg_ros.grasping.crops import TableModel

    with_table, _ = blocking_depths(scene(thin, (345, 220, 375, 260, 0.009)), INTR, [RECT], [tcp], [WIDTH],
                                    tables=[TableModel.constant(TABLE)])
    assert with_table[0] == pytest.approx(stick, abs=1e-6)


def test_on_a_thin_bar_a_finger_may_land_early_by_a_part_of_the_grip_only() -> None:
    # a 5 mm bar grasped with the tips 0.2 mm above the table (4.8 mm below its top); a 3 mm neighbour under a finger
    # is within the 4 mm depth-noise tolerance but would leave 2 mm of grip: it blocks, a 2 mm one does not
    thin = (305, 180, 335, 300, 0.005)
    tcp = TABLE - 0.009
    assert not gripper_fits(scene(thin, (345, 220, 375, 260, 0.003)), INTR, RECT, tcp, WIDTH)
    assert gripper_fits(scene(thin, (345, 220, 375, 260, 0.002)), INTR, RECT, tcp, WIDTH)
    lenient = GripperClearance(config=ClearanceConfig(landing_grip_fraction=1.0))
    assert gripper_fits(scene(thin, (345, 220, 375, 260, 0.003)), INTR, RECT, tcp, WIDTH, lenient)


def test_a_finger_may_land_early_while_the_pads_still_grip_deep_enough() -> None:
    # the hand stops where a finger lands: on a 1.8 cm neighbour beside the 3 cm bar the tips stay 1.2 cm below the
    # bar's top, deeper than grip_depth_m (1 cm), so the grasp passes
    low = (345, 220, 375, 260, 0.018)
    assert gripper_fits(scene(BAR, low), INTR, RECT, TCP, WIDTH)
    strict = GripperClearance(config=ClearanceConfig(grip_depth_m=0.02))  # the pads must grip 2 cm deep
    assert not gripper_fits(scene(BAR, low), INTR, RECT, TCP, WIDTH, strict)
    # a 5 mm bar grasped at the table: the same neighbour, 1 cm lower, stops the tips above the bar's top
    thin = (305, 180, 335, 300, 0.005)
    tcp = TABLE - 0.011
    assert gripper_fits(scene(thin), INTR, RECT, tcp, WIDTH)
    assert not gripper_fits(scene(thin, (345, 220, 375, 260, 0.01)), INTR, RECT, tcp, WIDTH)
    with pytest.raises(ValueError, match="grip_depth_m"):
        ClearanceConfig(grip_depth_m=-0.01)


def test_a_tilted_table_under_a_low_grasp_never_blocks_when_the_check_knows_it() -> None:
    from graspseg_ros.grasping.crops import TableModel

    # a table seen 25 degrees off square: its depth changes about 2.3 cm per 5 cm across the image, so beside a
    # grasp whose tips are 2 mm above it at the centre it comes nearer than the tips under one finger
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    slope = np.tan(np.radians(25.0))
    table = TableModel(-slope / (TABLE * 600.0), 0.0, (1.0 + slope * 319.5 / 600.0) / TABLE)
    depth = table.depth(u, v).astype(np.float32)
    assert float(depth[240, 320]) == pytest.approx(TABLE, abs=1e-3)
    tcp = TABLE - 0.002 - GripperClearance().hand.tip_beyond_tcp_m
    rect = GraspRectangle(319.5, 239.5, 0.0, 20.0, 20.0)
    stick, part = blocking_depth(depth, INTR, rect, tcp, 0.02)
    assert part == "finger" and stick > 0
    assert gripper_fits(depth, INTR, rect, tcp, 0.02) is False
    from graspseg_ros.grasping.clearance import grippers_fit
    assert grippers_fit(depth, INTR, [rect], [tcp], [0.02], tables=[table]).tolist() == [True]
    # a 3 cm neighbour on that table under the finger where it rises still blocks (the check takes the table's
    # nearest point under a finger: there a neighbour must stand higher than the table's rise across the finger)
    bump = depth.copy()
    bump[220:260, 265:295] = depth[220:260, 265:295] - 0.03
    assert grippers_fit(bump, INTR, [rect], [tcp], [0.02], tables=[table]).tolist() == [False]


def test_a_tall_object_under_the_palm_blocks_and_a_too_wide_target_blocks_its_own_grasp() -> None:
    tower = (395, 225, 415, 255, 0.12)  # 12 cm tall, 8 cm along the closing axis: under the palm, not the fingers
    stick, part = blocking_depth(scene(BAR, tower), INTR, RECT, TCP, WIDTH)
    assert part == "palm" and stick > 0
    wide = (275, 180, 365, 300, 0.03)  # 9 cm wide: the 8 cm maximum opening puts the fingers on it
    assert not gripper_fits(scene(wide), INTR, GraspRectangle(320.0, 240.0, 0.0, 80.0, 20.0), TCP, 0.08)


def test_invalid_depth_never_blocks_and_bad_sizes_are_refused() -> None:
    d = scene(BAR)
    d[:, 340:400] = np.nan
    assert gripper_fits(d, INTR, RECT, TCP, WIDTH)
    assert blocking_depth(np.full((480, 640), np.nan), INTR, RECT, TCP, WIDTH) == (-np.inf, "")
    with pytest.raises(ValueError):
        ClearanceConfig(tolerance_m=-0.01)


def test_a_finger_past_the_image_border_blocks_unless_told_otherwise() -> None:
    edge = scene((0, 180, 30, 300, 0.03))  # a bar cut by the left border, grasped across
    rect = GraspRectangle(15.0, 240.0, 0.0, 30.0, 20.0)
    assert blocking_depth(edge, INTR, rect, TCP, WIDTH) == (np.inf, "outside")
    assert gripper_fits(edge, INTR, rect, TCP, WIDTH, GripperClearance(config=ClearanceConfig(unseen_blocks=False)))


def test_a_blocked_grasp_is_turned_until_the_fingers_fit() -> None:
    from graspseg_ros.grasping.clearance import fit_by_rotation, mask_chord_px

    # a 3 x 3 cm square block with 4 cm tall walls 1 cm away left and right: grasping across u is blocked, across v
    # (turned by 90 degrees) is clear
    block = (305, 225, 335, 255, 0.03)
    walls = ((280, 200, 295, 280, 0.04), (345, 200, 360, 280, 0.04))
    d = scene(block, *walls)
    mask = np.zeros((480, 640), bool)
    mask[225:255, 305:335] = True
    assert mask_chord_px(mask, 320.0, 240.0, np.array([1.0, 0.0])) == pytest.approx(30.0, abs=1.0)
    rect = GraspRectangle(320.0, 240.0, 0.0, 30.0, 20.0, quality=0.8)
    assert not gripper_fits(d, INTR, rect, TCP, WIDTH)
    turned = fit_by_rotation(d, INTR, rect, TCP, mask, max_width_m=0.06)
    assert turned is not None
    new_rect, width = turned
    assert abs(abs(new_rect.angle) - np.pi / 2) < 0.3  # close to across v
    assert 0.02 < width < 0.06 and new_rect.quality < 0.8
    assert fit_by_rotation(d, INTR, rect, TCP, mask, max_width_m=0.02) is None  # every chord is wider than 2 cm
