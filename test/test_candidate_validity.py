"""Candidates matching refuses (`grasp_problem`) and instances too small to be objects (`drop_small_instances`)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros.matching.validity import (InstanceFilterConfig, describe_problems, drop_small_instances,
                                            grasp_problem)

NAN, INF = math.nan, math.inf
GOOD = dict(position=(0.0, 0.01, 0.55), quaternion_xyzw=(1.0, 0.0, 0.0, 0.0), width_m=0.03, quality=0.8,
            rectangle=(30.0, 55.0, 0.0, 26.0, 8.0))


def problem(**change) -> str | None:
    return grasp_problem(**{**GOOD, **change})


def test_a_finite_grasp_with_a_unit_quaternion_is_valid():
    assert problem() is None
    assert problem(quaternion_xyzw=(0.0, 0.0, math.sin(0.3), math.cos(0.3)), width_m=0.0) is None
    assert problem(quaternion_xyzw=np.array([1.0, 0, 0, 0], np.float32).astype(float) * (1 + 1e-7)) is None


@pytest.mark.parametrize("change, reason", [
    (dict(position=(NAN, 0.0, 0.5)), "position not finite"),
    (dict(position=(0.0, 0.0, INF)), "position not finite"),
    (dict(quaternion_xyzw=(0.0, 0.0, 0.0, 0.0)), "orientation not a unit quaternion"),
    (dict(quaternion_xyzw=(0.0, 0.0, 0.0, 2.0)), "orientation not a unit quaternion"),
    (dict(quaternion_xyzw=(NAN, 0.0, 0.0, 1.0)), "orientation not finite"),
    (dict(width_m=NAN), "width not finite and >= 0"),
    (dict(width_m=-0.01), "width not finite and >= 0"),
    (dict(quality=NAN), "quality not finite"),
    (dict(rectangle=(NAN, 55.0, 0.0, 26.0, 8.0)), "image rectangle not finite"),
    (dict(rectangle=(30.0, 55.0, 0.0, INF, INF)), "image rectangle not finite"),
    (dict(rectangle=(30.0, 55.0, 0.0, -26.0, 8.0)), "image rectangle of negative size"),
])
def test_each_unusable_number_is_named(change, reason):
    assert problem(**change) == reason


def test_the_dropped_candidates_are_counted_by_reason():
    line = describe_problems(["position not finite", "width not finite and >= 0", "position not finite"], 5)
    assert line == "3 of 5 grasp candidates dropped as invalid (position not finite: 2, width not finite and >= 0: 1)"


def test_instances_under_the_minimum_are_removed_and_the_other_ids_kept():
    labels = np.zeros((40, 60), np.int32)
    labels[5:15, 5:15] = 4  # 100 px
    labels[20:25, 30:34] = 7  # 20 px: kept at a minimum of 20
    labels[30, 50] = 9
    labels[31, 52] = 10
    out, removed = drop_small_instances(labels, 20)
    assert removed == 2
    assert sorted(np.unique(out)) == [0, 4, 7] and out.dtype == labels.dtype
    assert (out[labels == 4] == 4).all() and (out[labels == 7] == 7).all()
    assert labels[30, 50] == 9  # the input is left as it was


def test_nothing_is_removed_at_a_minimum_of_one_or_when_all_are_large_enough():
    labels = np.zeros((10, 10), np.int32)
    labels[0, 0], labels[5:9, 5:9] = 1, 2
    assert drop_small_instances(labels, 1) == (labels, 0)
    out, removed = drop_small_instances(labels, 0)
    assert removed == 0 and out is labels
    big = np.where(labels == 2, 2, 0)
    assert drop_small_instances(big, 16)[0] is big


def test_three_thousand_one_pixel_ids_leave_only_the_real_objects():
    labels = np.zeros((120, 160), np.int32)
    labels[40:70, 20:40] = 1
    free = np.flatnonzero(labels.ravel() == 0)[::3][:3000]
    labels.ravel()[free] = np.arange(2, 3002)
    out, removed = drop_small_instances(labels, InstanceFilterConfig().min_pixels)
    assert removed == 3000 and sorted(np.unique(out)) == [0, 1]


def test_the_default_minimum_stays_below_the_segmenters_smallest_cluster():
    from graspseg_ros.segmentation.methods import FastUOISConfig

    # the shipped checkpoints work at 192x144 or 320x240; their smallest cluster, seen in a 160x120 image
    fraction = FastUOISConfig().min_cluster_fraction
    smallest = min(round(fraction * w * h) * (160 * 120) / (w * h) for w, h in ((192, 144), (320, 240)))
    assert 0 < InstanceFilterConfig().min_pixels < smallest
    with pytest.raises(ValueError):
        InstanceFilterConfig(min_pixels=-1)
