"""The example selection method of docs/architecture.md: registered, configured, and choosing the largest object."""
from __future__ import annotations

from types import SimpleNamespace

from graspseg_ros import registry


def obj(instance_id: int, pixels: int, *qualities: float) -> SimpleNamespace:
    return SimpleNamespace(instance_id=instance_id, pixel_count=pixels,
                           grasps=[SimpleNamespace(quality=q) for q in qualities])


def test_largest_object_with_a_grasp_and_its_best_grasp():
    selector = registry.choice("selection", {"selection.method": "largest_first"}).build()
    choice = selector.select([obj(1, 900), obj(2, 500, 0.4, 0.9), obj(3, 300, 1.0)])
    assert choice.instance_id == 2 and choice.grasp.quality == 0.9


def test_min_pixels_leaves_small_objects_out():
    selector = registry.choice("selection", {"selection.method": "largest_first",
                                             "selection.min_pixels": 600}).build()
    assert selector.select([obj(2, 500, 0.9)]) is None
