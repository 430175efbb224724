"""Finger landings of grasps that come down along the table's normal, on a table tilted 25 degrees to the view."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.grasping.clearance import ClearanceConfig
from graspseg_ros.grasping.crops import TableModel
from graspseg_ros.grasping.placement import Grasp2D3D, GraspPlacement
from graspseg_ros.grasping.rectangles import GraspRectangle, rectangle_to_grasp
from graspseg_ros.grasping.table_landing import fingers_land_clear, tip_landings
from graspseg_ros.gripper import PANDA_HAND

INTR = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
TILT = math.radians(25.0)
NORMAL = np.array([0.0, math.sin(TILT), math.cos(TILT)])  # the table rises towards the image top
N = NORMAL / 0.6  # n . P = 1: the table 0.6 m from the camera along its normal
TABLE = TableModel(N[0] / INTR.fx, N[1] / INTR.fy, N[2] - N[0] * INTR.cx / INTR.fx - N[1] * INTR.cy / INTR.fy)
PLACE = GraspPlacement(grasp_depth_offset_m=0.015, table_clearance_m=0.002, hand=PANDA_HAND, depth_window_px=5,
                       jaw_size_m=0.02, max_width_m=0.08, label_open_margin_m=0.0)


def scene(*boxes: tuple[int, int, int, int, float]) -> np.ndarray:
    """Depth of the tilted table with boxes (u0, v0, u1, v1: image pixels, height m above the table) on it: each
    box pixel sees its surface that far above the table along its viewing ray."""
    v, u = np.mgrid[0:INTR.height, 0:INTR.width].astype(np.float64)
    n_ray = N[0] * (u - INTR.cx) / INTR.fx + N[1] * (v - INTR.cy) / INTR.fy + N[2]
    height = np.zeros(n_ray.shape)
    for u0, v0, u1, v1, h in boxes:
        height[v0:v1, u0:u1] = h
    return ((1.0 - height * np.linalg.norm(N)) / n_ray).astype(np.float32)


def grasp_on(depth: np.ndarray, u: float, v: float, angle: float, width_px: float) -> Grasp2D3D:
    """The grasp at image pixel (u, v) as the placement makes it: its surface there, then `at_table`."""
    rect = GraspRectangle(u, v, angle, width_px, 10.0, 0.8)
    surface = float(depth[int(round(v)), int(round(u))])
    g = Grasp2D3D(rect, 0.8, rectangle_to_grasp(rect, surface + 0.015, INTR), surface, 1)
    turned = PLACE.at_table(g, TABLE, INTR)
    assert turned is not g  # low objects: the table holds the TCP up
    return turned


# a 5 mm tall, 16 px (about 1.5 cm) wide bar along v; grasps close across it, along u
BAR = (312, 170, 328, 310, 0.005)


def landings(depth: np.ndarray, g: Grasp2D3D) -> tuple[float, float]:
    landing, top = tip_landings(depth, INTR, TABLE, g.grasp.position[None], g.grasp.rotation()[:, 1][None],
                                np.array([g.width_m]), PANDA_HAND)
    return float(landing[0]), float(top[0])


def test_a_lone_thin_bar_leaves_both_fingers_clear_and_the_pads_below_its_top() -> None:
    depth = scene(BAR)
    g = grasp_on(depth, 320.0, 240.0, 0.0, 16.0)
    landing, top = landings(depth, g)
    assert landing == -math.inf  # nothing above the tips' end height under either finger
    assert top == pytest.approx(0.005 - 0.002, abs=0.0005)  # the bar's top above the tips (2 mm over the table)
    assert fingers_land_clear([g], depth, INTR, TABLE, PANDA_HAND, ClearanceConfig()).tolist() == [True]


def test_a_finger_on_a_second_thin_bar_blocks_though_it_is_within_the_noise_tolerance() -> None:
    # a second bar of the same height where the right finger comes down (the hand opens 2 cm wider than the bar)
    depth = scene(BAR, (341, 200, 356, 280, 0.005))
    g = grasp_on(depth, 320.0, 240.0, 0.0, 16.0)
    landing, top = landings(depth, g)
    assert landing == pytest.approx(0.003, abs=0.0005) and top == pytest.approx(0.003, abs=0.0005)
    config = ClearanceConfig()
    assert landing < config.tolerance_m  # the depth-noise tolerance alone would pass it
    assert fingers_land_clear([g], depth, INTR, TABLE, PANDA_HAND, config).tolist() == [False]
    # with the landing allowed the whole tolerance, the same finger passes
    lenient = ClearanceConfig(landing_grip_fraction=10.0)
    assert fingers_land_clear([g], depth, INTR, TABLE, PANDA_HAND, lenient).tolist() == [True]


def test_a_deep_grip_spares_a_finger_landing_early_up_to_the_tips_reach() -> None:
    # a 2 cm tall bar (still low: its nominal TCP would put the tips below the clearance) with neighbours under the
    # right finger: 1.2 cm (the tips stop 1 cm higher, the pads still grip 0.8 cm deep) and 2.5 cm
    low, tall = (341, 200, 356, 280, 0.012), (341, 200, 356, 280, 0.025)
    config = ClearanceConfig()
    for neighbour, clear in ((low, True), (tall, False)):
        depth = scene(BAR[:4] + (0.02,), neighbour)
        g = grasp_on(depth, 320.0, 240.0, 0.0, 16.0)
        landing, top = landings(depth, g)
        assert top == pytest.approx(0.018, abs=0.0005)
        assert landing == pytest.approx(neighbour[4] - 0.002, abs=0.0005)
        assert fingers_land_clear([g], depth, INTR, TABLE, PANDA_HAND, config).tolist() == [clear]


def test_no_grasps_and_no_points_are_safe() -> None:
    depth = scene(BAR)
    assert fingers_land_clear([], depth, INTR, TABLE, PANDA_HAND, ClearanceConfig()).shape == (0,)
    g = grasp_on(depth, 320.0, 240.0, 0.0, 16.0)
    blank = np.full(depth.shape, np.nan, np.float32)  # no valid depth: nothing seen in the way, nothing to grip
    landing, top = landings(blank, g)
    assert landing == -math.inf and top == -math.inf


def test_landing_grip_fraction_is_validated() -> None:
    with pytest.raises(ValueError, match="landing_grip_fraction"):
        ClearanceConfig(landing_grip_fraction=-0.1)
    with pytest.raises(ValueError, match="landing_grip_fraction"):
        ClearanceConfig(landing_grip_fraction=math.nan)


def test_the_detector_drops_the_low_grasps_whose_fingers_land(monkeypatch: pytest.MonkeyPatch) -> None:
    from graspseg_ros import registry
    from graspseg_ros.perception.frame import Frame

    detector = registry.choice("grasp_detection", {"grasp_detection.method": "mask_geometry"}).build()
    bar = (300, 200, 316, 300, 0.005)  # 5 mm tall, 16 px wide, along v
    labels = np.zeros((INTR.height, INTR.width), np.int32)
    labels[bar[1]:bar[3], bar[0]:bar[2]] = 1
    alone = list(detector.detect(Frame(scene(bar), INTR), labels))
    assert any(abs(math.cos(g.rectangle.angle)) > 0.9 for g in alone)  # across the bar, on its own
    # a second bar where the fingers of grasps across the first come down: those grasps are gone
    labels[200:300, 330:345] = 2
    crowded = list(detector.detect(Frame(scene(bar, (330, 200, 345, 300, 0.005)), INTR), labels))
    assert [g for g in crowded if g.instance_id == 1 and abs(math.cos(g.rectangle.angle)) > 0.9] == []
    # the optical-axis clearance check alone passes some of them (the table under a finger rises by more than 5 mm)
    import graspseg_ros.grasping.detector as detector_module

    monkeypatch.setattr(detector_module, "fingers_land_clear", lambda grasps, *args: np.ones(len(grasps), bool))
    unchecked = list(detector.detect(Frame(scene(bar, (330, 200, 345, 300, 0.005)), INTR), labels))
    assert [g for g in unchecked if g.instance_id == 1 and abs(math.cos(g.rectangle.angle)) > 0.9]
