"""The chord search (`chord_search`) and the detectors' fallback on it when no grasp of an instance clears the gripper
(``search_when_blocked``), on masks and ray-cast scenes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.grasping.chord_search import chord_candidate_arrays, chord_candidates, edge_closing_axes
from graspseg_ros.grasping.clearance import GripperClearance, gripper_fits
from graspseg_ros.grasping.configs import MaskGeometryConfig
from graspseg_ros.grasping.methods import mask_geometry
from graspseg_ros.grasping.rectangles import angle_difference

from grasp_scenes import INTR, render  # the ray-cast scenes


def rectangle_mask(rows: slice, cols: slice, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[rows, cols] = True
    return m


def test_the_chords_of_a_rectangle_run_across_it_and_the_middle_one_comes_first() -> None:
    mask = rectangle_mask(slice(40, 60), slice(20, 140))  # 20 px tall, 120 px long
    found = chord_candidates(mask, [0.0, math.pi / 2], spacing_px=2.0, max_chord_px=40.0)
    assert found, "the short chords across the rectangle fit"
    # only the chords across the 20 px side fit into 40 px: all along v (angle pi/2), each about 20 px long
    assert all(abs(abs(c.angle) - math.pi / 2) < 1e-9 for c in found)
    assert all(abs(c.chord_px - 20.0) <= 1.0 for c in found)
    assert all(40 <= c.v <= 59 and 20 <= c.u <= 139 for c in found)
    best = found[0]
    assert abs(best.u - 79.5) <= 2.0 and abs(best.v - 49.5) <= 1.0  # the centroid
    scores = [c.score for c in found]
    assert scores == sorted(scores, reverse=True) and 0.05 <= min(scores) and max(scores) <= 1.0
    # the chords along the long side are 120 px: without a bound they are listed too
    long_ones = [c for c in chord_candidates(mask, [0.0]) if abs(c.chord_px - 120.0) <= 1.0]
    assert long_ones


def test_candidates_are_in_image_pixels_thinned_per_axis_and_bad_input_is_refused() -> None:
    mask = rectangle_mask(slice(40, 60), slice(20, 140))
    shifted = chord_candidates(mask, [math.pi / 2], max_chord_px=40.0, mask_origin=(100, 7))
    plain = chord_candidates(mask, [math.pi / 2], max_chord_px=40.0)
    assert np.allclose([(c.u - 100, c.v - 7) for c in shifted], [(c.u, c.v) for c in plain])
    angles = [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4]
    thinned = chord_candidates(mask, angles, per_angle=3, separation_px=15.0)
    for angle in angles:
        same = [c for c in thinned if c.angle == angle]
        assert len(same) <= 3
        for i, a in enumerate(same):
            for b in same[i + 1:]:
                assert math.hypot(a.u - b.u, a.v - b.v) >= 15.0
    assert len(chord_candidate_arrays(mask, angles, per_angle=3)[0]) <= 12
    assert chord_candidates(np.zeros((30, 30), bool), angles) == []
    with pytest.raises(ValueError):
        chord_candidates(np.zeros((3, 3, 3), bool), angles)
    with pytest.raises(ValueError):
        chord_candidates(mask, angles, spacing_px=0.0)


# An 18 cm bar, 3 cm wide and 3 cm tall, along x under the camera, with 5 cm tall walls 1 cm from its long sides
# over its middle 8 cm: every grasp at or turned about the bar's middle puts a finger on a wall, grasps across the
# bar's free ends do not.
BAR = ("box", 0.0, 0.0, 0.18, 0.03, 0.0, 0.03)
WALLS = (("box", 0.0, 0.04, 0.08, 0.03, 0.0, 0.05), ("box", 0.0, -0.04, 0.08, 0.03, 0.0, 0.05))


def detector(search: bool, width_margin_m: float = 0.02, collision_check: bool = True):
    """mask_geometry with the clearance check (the Panda hand), the chord search on or off."""
    return mask_geometry(MaskGeometryConfig(width_margin_m=width_margin_m, collision_check=collision_check,
                                            search_when_blocked=search))


def test_a_bar_blocked_in_its_middle_is_grasped_across_a_free_end() -> None:
    depth, labels = render([BAR, *WALLS])
    assert detector(False).detect_instance(depth, labels, 1, INTR) == []  # the centre grasp and its turns are blocked
    grasps = detector(True).detect_instance(depth, labels, 1, INTR)
    assert grasps
    clearance = GripperClearance()
    for g in grasps:
        r = g.rectangle
        assert labels[int(round(r.v)), int(round(r.u))] == 1 and g.instance_id == 1
        # beyond the walls (4 cm from the middle, 4.2 cm at the bar's top), across the bar, about its width
        x_m = g.grasp.position[0]
        assert abs(x_m) > 0.045 and abs(x_m) < 0.09
        assert angle_difference(r.angle, math.pi / 2) < math.radians(16)
        assert 0.025 < g.width_m < 0.04
        assert gripper_fits(depth, INTR, r, float(g.grasp.position[2]), g.width_m, clearance)
        assert 0.0 < g.quality <= 0.5  # half the centroid score: below the method's own grasps
        assert g.grasp.position[2] > 0.57  # below the bar's top (0.57 m), above the table
        assert g.grasp.position[2] < 0.6
    qualities = [g.quality for g in grasps]
    assert qualities == sorted(qualities, reverse=True)


def test_the_search_leaves_instances_that_have_a_grasp_alone_and_finds_nothing_for_a_wide_block() -> None:
    depth, labels = render([BAR])
    plain = detector(False).detect_instance(depth, labels, 1, INTR)
    searched = detector(True).detect_instance(depth, labels, 1, INTR)
    assert plain and [g.rectangle for g in searched] == [g.rectangle for g in plain]
    wide, wide_labels = render([("box", 0.0, 0.0, 0.12, 0.10, 0.3, 0.03)])  # wider than the hand both ways
    assert detector(True).detect_instance(wide, wide_labels, 1, INTR) == []
    # without the clearance check nothing is blocked and nothing is searched: the flag changes nothing
    walled, walled_labels = render([BAR, *WALLS])
    unchecked = [detector(flag, collision_check=False).detect_instance(walled, walled_labels, 1, INTR)
                 for flag in (False, True)]
    assert unchecked[0] and [g.rectangle for g in unchecked[0]] == [g.rectangle for g in unchecked[1]]


def test_edge_axes_close_square_to_the_longest_edges_first() -> None:
    import cv2

    mask = np.zeros((200, 200), np.uint8)
    box = cv2.boxPoints(((100.0, 100.0), (120.0, 30.0), 30.0)).astype(np.int32)  # long sides at 30 degrees
    cv2.fillPoly(mask, [box], 1)
    axes = [math.degrees(a) for a in edge_closing_axes(mask.astype(bool), 2)]
    assert len(axes) == 2
    assert abs(axes[0] - 120.0) < 1e-6  # square to the long sides: across the box
    assert abs(axes[1] - 30.0) < 1e-6  # square to the short sides
    assert edge_closing_axes(np.zeros((10, 10), bool), 3) == []


def test_chords_across_a_corner_are_not_antipodal_and_are_left_out() -> None:
    mask = rectangle_mask(slice(40, 80), slice(60, 100))  # a 40 px square
    diagonal = math.pi / 4
    loose = chord_candidates(mask, [0.0, diagonal], max_chord_px=30.0)
    assert loose and all(c.angle == diagonal for c in loose)  # only corner cuts are short enough
    assert chord_candidates(mask, [0.0, diagonal], max_chord_px=30.0, max_normal_deg=20.0) == []
    square_on = chord_candidates(mask, [0.0, diagonal], max_chord_px=45.0, max_normal_deg=20.0)
    assert square_on and all(c.angle == 0.0 and abs(c.chord_px - 40.0) <= 1.0 for c in square_on)


def test_the_width_margin_bounds_the_grasps_and_the_chords_that_the_check_lets_through() -> None:
    """A 6.3 cm wide box: the arm's opening is capped at the hand's 8 cm, so with a 1.5 cm margin (the node's) it is
    grasped with 8.5 mm beside each side, which the clearance check tests; with 2 cm neither the grasps nor their
    chords may close on it."""
    depth, labels = render([("box", 0.0, 0.0, 0.13, 0.063, 0.0, 0.03)])
    for search in (False, True):
        tight = detector(search)
        assert tight.max_fitting_width_m() == pytest.approx(0.06)
        assert tight.detect_instance(depth, labels, 1, INTR) == []
        loose = detector(search, width_margin_m=0.015)
        assert loose.max_fitting_width_m() == pytest.approx(0.065)  # the turns' and chords' bound too
        grasps = loose.detect_instance(depth, labels, 1, INTR)
        assert grasps and all(0.058 < g.width_m <= 0.065 for g in grasps)
        assert all(abs(angle_difference(g.rectangle.angle, math.pi / 2)) < math.radians(10) for g in grasps)
