"""Instance-specific grasp detection (MCIGP's ISGD) on ray-cast synthetic scenes, with the detector the
monozone_view_alignment node configures: the grasp lands on the object at the image centre, across its narrow side,
with the opening refined to the object plus the calibration margin."""
from __future__ import annotations

import math

import numpy as np
import pytest

from graspseg_ros import registry
from graspseg_ros.gripper import PANDA_HAND
from graspseg_ros.grasping.rectangles import angle_difference
from graspseg_ros.mcigp.isgd import InstanceSpecificDetector, ISGDConfig
from graspseg_ros.paths import node_parameters
from grasp_scenes import INTR, pixel_of, render  # the ray-cast scenes

pytestmark = pytest.mark.usefixtures("restore_torch_threads")


def isgd(**config) -> InstanceSpecificDetector:
    detector = registry.choice("grasp_detection", node_parameters("monozone_view_alignment")).build(gripper=PANDA_HAND)
    return InstanceSpecificDetector(detector, ISGDConfig(**config))


# a 4 x 12 cm box at the image centre (yaw 30 degrees), a taller box beside it, a disc further away
SCENE = [("box", 0.0, 0.0, 0.12, 0.04, math.radians(30), 0.03),
         ("box", 0.10, -0.06, 0.06, 0.05, 0.0, 0.06),
         ("disc", -0.12, 0.08, 0.025, 0.04)]


def test_the_grasp_is_on_the_centre_object_across_its_narrow_side() -> None:
    depth, labels = render(SCENE)
    result = isgd().detect(depth, labels, INTR)
    assert result.instance_id == 1 and result.mask[240, 320]
    g = result.grasp
    assert g is not None
    centre = pixel_of(0.0, 0.0, 0.57)
    assert np.hypot(g.rectangle.u - centre[0], g.rectangle.v - centre[1]) < 8
    # closing axis across the box: perpendicular to its long side (30 degrees)
    assert angle_difference(g.rectangle.angle, math.radians(30 + 90)) < math.radians(6)
    # refined opening: the box's 4 cm (its visible walls add a little) plus 2 x 5 mm calibration margin
    assert 0.045 <= g.width_m <= 0.058
    assert all(c.instance_id == g.instance_id for c in result.candidates)


def test_a_target_off_centre_is_found_from_its_pixel_and_the_ablations_run() -> None:
    depth, labels = render(SCENE)
    u, v = pixel_of(-0.12, 0.08, 0.56)
    result = isgd(cps=False, gco=False).detect(depth, labels, INTR, (u, v))
    assert result.instance_id == 3 and result.grasp is not None
    assert np.hypot(result.grasp.rectangle.u - u, result.grasp.rectangle.v - v) < 6
    assert 0.045 <= result.grasp.width_m <= 0.062  # the 5 cm disc + margins


def test_nothing_under_the_prompt_or_a_target_too_wide_gives_no_grasp() -> None:
    depth, labels = render([("box", 0.0, 0.0, 0.12, 0.10, 0.0, 0.03)])  # 10 cm wide both ways
    result = isgd().detect(depth, labels, INTR)
    assert result.grasp is None and result.mask.any()
    empty = isgd().detect(np.full((480, 640), 0.6, np.float32), np.zeros((480, 640), np.int32), INTR,
                          allowed=np.zeros((480, 640), bool))
    assert empty.grasp is None and not empty.mask.any()
    with pytest.raises(ValueError):
        ISGDConfig(gco_step_deg=0.0)
