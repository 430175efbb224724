"""The method registry: every stage has methods, their settings are well formed, overrides parse and build."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass

import pytest

from graspseg_ros import registry
from graspseg_ros.settings import setting


@pytest.mark.parametrize("stage", list(registry.STAGES))
def test_every_stage_has_a_default_method_and_consistent_settings(stage):
    methods = registry.methods(stage)
    assert methods and registry.default_method(stage) in methods
    infos = registry.stage_settings(stage)  # TypeError if two methods disagree on a shared field
    assert infos[0].name == f"{stage}.method" and infos[0].choices == tuple(methods)
    for m in methods.values():
        assert m.summary and m.config() is not None  # every config builds with its defaults


def test_choice_takes_the_methods_fields_and_ignores_other_methods_fields():
    c = registry.choice("matching", {"matching.method": "keypoint", "matching.iou_threshold": 0.5,
                                     "matching.contact_tolerance_px": 3})
    assert c.method == "keypoint" and c.config.iou_threshold == 0.5
    assert c.parameters() == {"matching.method": "keypoint", "matching.iou_threshold": 0.5}
    assert registry.choice("matching").method == "mask"


def test_unknown_names_are_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="known: mask, keypoint, detector"):
        registry.choice("matching", {"matching.method": "nearest"})
    with pytest.raises(ValueError, match="unknown stage"):
        registry.methods("tracking")
    with pytest.raises(ValueError, match="has no setting 'threshold'"):
        registry.parse_overrides(["matching.threshold=1"])
    with pytest.raises(ValueError, match="STAGE.FIELD=VALUE"):
        registry.parse_overrides(["keypoint"])


def test_overrides_parse_by_type_and_are_checked_as_a_whole():
    out = registry.parse_overrides(["segmentation.seeding=distance,selection.method=closest_to_camera",
                                    "selection.depth_tie_m=0.01"])
    assert out == {"segmentation": {"seeding": "distance"},
                   "selection": {"method": "closest_to_camera", "depth_tie_m": 0.01}}
    with pytest.raises(ValueError, match="seeding must be one of"):
        registry.parse_overrides(["segmentation.seeding=kmeans"])


def test_a_method_registers_once_and_builds_with_the_context_it_names(monkeypatch):
    monkeypatch.setitem(registry._METHODS, "selection", dict(registry.methods("selection")))

    @dataclass(frozen=True)
    class Config:
        factor: float = setting(2.0, "a factor")

    @registry.register("selection", "test_only", Config, summary="for this test")
    def build(config, *, gripper=None):
        return (config.factor, gripper)

    assert registry.get("selection", "test_only").build(Config(3.0), gripper="hand", unused=1) == (3.0, "hand")
    with pytest.raises(ValueError, match="registered twice"):
        registry.register("selection", "test_only", Config, summary="again")(lambda config: None)
    with pytest.raises(TypeError, match="takes a Config"):
        registry.get("selection", "test_only").build(object())


def test_the_command_lists_every_stage_and_method_as_json():
    out = subprocess.run([sys.executable, "-m", "graspseg_ros.methods_cli", "--json"], capture_output=True,
                         text=True, check=True).stdout
    listing = json.loads(out)
    assert set(listing) == set(registry.STAGES)
    for stage, methods in listing.items():
        assert set(methods) == set(registry.methods(stage))
    assert listing["matching"]["mask"]["contact_tolerance_px"]["default"] == 6
