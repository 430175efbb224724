"""The camera's footprint on the table and the coverage views that show what no view showed yet."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.camera_model import CameraIntrinsics
from graspseg_ros.tasks.declutter.coverage import Footprint, camera_footprint, coverage_view_targets
from graspseg_ros.tasks.declutter.rules import WorldBox
from graspseg_ros.tasks.declutter.views import ViewSequence

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # optical z down, x along world x, y along world -y
TABLE = WorldBox((0.0, -0.5, -0.05), (1.0, 0.5, 0.5))
SQUARE = Footprint((-0.25, -0.25), (0.25, 0.25))  # 0.4 m squares at the coverage's fill of 0.8


def _intrinsics(width: int = 640, height: int = 480, f: float = 600.0) -> CameraIntrinsics:
    return CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=width / 2.0, cy=height / 2.0)


def _shown(cameras, footprint: Footprint, points: np.ndarray, fill: float = 0.8) -> np.ndarray:
    f = footprint.scaled(fill)
    d = points[:, None, :] - np.asarray(cameras, float)[None, :, :]
    return np.all((d >= f.lower) & (d <= f.upper), axis=2).any(axis=1)


def _table_points(n: int = 41) -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(TABLE.lower[0], TABLE.upper[0], n), np.linspace(TABLE.lower[1], TABLE.upper[1], n))
    return np.column_stack([xs.ravel(), ys.ravel()])


def test_a_downward_camera_shows_its_image_size_at_its_height() -> None:
    fp = camera_footprint((np.array([0.5, 0.1, 0.6]), DOWN), _intrinsics(), plane_z=0.0)
    assert fp is not None
    # 640 px across at f = 600 from 0.6 m: 0.64 m along the image's x (world x), 0.48 m along its y (world -y)
    assert fp.lower == pytest.approx((-0.32, -0.24)) and fp.upper == pytest.approx((0.32, 0.24))
    assert camera_footprint((np.array([0.5, 0.1, 0.3]), DOWN), _intrinsics(), 0.0).upper == pytest.approx((0.16, 0.12))


def test_a_tilted_camera_shows_more_on_the_side_it_leans_to_and_none_past_the_horizon() -> None:
    tilt = math.radians(20.0)  # about world x: the optical axis leans towards -y
    lean = np.array([math.sin((math.pi - tilt) / 2), 0.0, 0.0, math.cos((math.pi - tilt) / 2)])
    fp = camera_footprint((np.array([0.5, 0.0, 0.6]), lean), _intrinsics(), 0.0)
    assert fp is not None and -fp.lower[1] > fp.upper[1] > 0  # the far side is longer
    level = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])  # optical axis horizontal
    assert camera_footprint((np.array([0.5, 0.0, 0.6]), level), _intrinsics(), 0.0) is None
    assert camera_footprint((np.array([0.5, 0.0, -0.1]), DOWN), _intrinsics(), 0.0) is None  # below the plane
    assert camera_footprint((np.array([np.nan, 0.0, 0.6]), DOWN), _intrinsics(), 0.0) is None


def test_coverage_views_show_the_whole_table_with_the_fewest_squares() -> None:
    targets = coverage_view_targets([], SQUARE, TABLE, limit=20)
    assert len(targets) == 9  # 1.0 m in 0.4 m squares: 3 x 3
    assert _shown(targets, SQUARE, _table_points()).all()
    assert min(t[0] for t in targets) == pytest.approx(0.2) and max(t[1] for t in targets) == pytest.approx(0.3)


def test_coverage_views_go_where_no_view_looked_the_biggest_gap_first() -> None:
    looked = [(0.5, 0.0), (0.2, 0.0), (0.8, 0.0)]  # a band across the middle
    targets = coverage_view_targets(looked, SQUARE, TABLE, limit=20)
    points = _table_points()
    assert _shown(looked + targets, SQUARE, points).all()
    assert len(targets) == 6 and all(abs(y) == pytest.approx(0.3) for _, y in targets)
    assert coverage_view_targets(looked, SQUARE, TABLE, limit=2) == targets[:2]
    assert coverage_view_targets(looked + targets, SQUARE, TABLE, limit=20) == []  # nothing left to show
    assert coverage_view_targets(looked, SQUARE, TABLE, limit=0) == []


def test_a_sliver_not_worth_a_view_gets_none() -> None:
    # the 3 x 3 views, the corner one moved inwards: the corner left unseen is a view's worth only when it is wide
    tiles = [(x, y) for x in (0.2, 0.5, 0.8) for y in (-0.3, 0.0, 0.3)]
    for shift, views in ((0.02, 0), (0.1, 1)):
        looked = [(0.2 + shift, -0.3)] + tiles[1:]
        assert len(coverage_view_targets(looked, SQUARE, TABLE, limit=5)) == views


def test_the_views_reach_coverage_views_after_object_views_and_not_without_a_footprint() -> None:
    views = ViewSequence(1, 1, 0.08, TABLE, True, coverage_views=3, footprint=SQUARE.scaled(1.25))
    assert [next(views), next(views)] == [0, 1]
    views.showed_no_grasp((0.5, 0.0), [(0.5, 0.2)])  # view 1 shows an object without a grasp: an object view
    assert next(views) == (0.5, 0.2)
    views.showed_no_grasp((0.5, 0.2), [])
    rest = list(views)
    assert len(rest) == 3 and all(isinstance(v, tuple) for v in rest)
    bare = ViewSequence(1, 0, 0.08, TABLE, True, coverage_views=3, footprint=None)
    assert list(bare) == [0, 1]
    bare.showed_no_grasp((0.5, 0.0), [])
    assert list(bare) == []


def test_a_view_out_of_reach_still_lets_the_sequence_go_on() -> None:
    views = ViewSequence(0, 0, 0.08, TABLE, True, coverage_views=2, footprint=SQUARE.scaled(1.25))
    assert next(views) == 0
    views.unreachable()  # the observation pose could not be looked from: coverage views follow all the same
    assert len(list(views)) == 2
