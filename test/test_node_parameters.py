"""Every node's declared parameter defaults and its config/*.yaml agree, key for key (the yaml files are what the
launcher loads; the declared defaults are what `ros2 run` without a params file gets)."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NODE_CONFIG = {"segmentation": ("segmentation.yaml", "/**"), "grasp_detection": ("grasping.yaml", "grasp_detection"),
               "object_grasp_matching": ("grasping.yaml", "object_grasp_matching"),
               "monozone_view_alignment": ("monozone.yaml", "/**"), "arm_execution": ("arm.yaml", "/**"),
               "declutter": ("declutter.yaml", "/**")}


def flatten(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(a, b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("node", sorted(NODE_CONFIG))
def test_declared_defaults_match_the_config_file(node):
    spec = importlib.util.spec_from_file_location(f"_params_{node}", ROOT / "nodes" / f"{node}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)  # the source tree's node, not an installed copy
    finally:
        del sys.modules[spec.name]
    declared = module.PARAMETERS
    filename, section = NODE_CONFIG[node]
    config = flatten(yaml.safe_load((ROOT / "config" / filename).read_text())[section]["ros__parameters"])
    assert sorted(config) == sorted(declared), f"{filename} and nodes/{node}.py declare different keys"
    differing = {k: (config[k], declared[k]) for k in config if not same(config[k], declared[k])}
    assert not differing, f"{filename} vs nodes/{node}.py defaults: {differing}"


def test_the_configured_parameters_are_the_nodes_section_or_the_wildcard(tmp_path, monkeypatch):
    from graspseg_ros.paths import configured_parameters

    (tmp_path / "a.yaml").write_text("own:\n  ros__parameters:\n    x: 1\n/**:\n  ros__parameters:\n    x: 2\n")
    (tmp_path / "b.yaml").write_text("other:\n  ros__parameters:\n    x: 3\n")
    monkeypatch.setenv("GRASPSEG_CONFIG_DIR", str(tmp_path))
    assert configured_parameters("a.yaml", "own") == {"x": 1}
    assert configured_parameters("a.yaml", "someone") == {"x": 2}
    with pytest.raises(ValueError, match="no 'someone: ros__parameters:'"):
        configured_parameters("b.yaml", "someone")


def test_the_benchmarks_build_the_segmenter_and_detector_of_the_config_files(monkeypatch):
    from graspseg_ros.grasping.methods import detector_settings
    from graspseg_ros.paths import configured_parameters
    from graspseg_ros.segmentation.clustering import TUNED_CLUSTERING
    from graspseg_ros.segmentation.segmenter import segmenter_settings
    from graspseg_ros.segmentation.table_plane import TablePlaneConfig

    monkeypatch.setenv("GRASPSEG_CONFIG_DIR", str(ROOT / "config"))
    seg = segmenter_settings(configured_parameters("segmentation.yaml", "segmentation"))
    assert seg["clustering"] == TUNED_CLUSTERING and seg["table_plane"] == TablePlaneConfig()
    assert seg["inference_size"] is None and seg["label_upsampling"] == "depth" and seg["threads"] == 2
    changed = dict(configured_parameters("segmentation.yaml", "segmentation"), inference_width=224,
                   inference_height=160, sigma=0.03, table_margin_m=0.0)
    seg = segmenter_settings(changed)
    assert seg["inference_size"] == (224, 160) and seg["clustering"].sigma == 0.03
    assert seg["table_plane"].margin_m == 0.0
    with pytest.raises(ValueError, match="both be > 0"):
        segmenter_settings(dict(changed, inference_height=0))
    grasping = configured_parameters("grasping.yaml", "grasp_detection")
    det = detector_settings(grasping)
    assert det["clearance"] is not None and det["crop_size"] == 224
    assert detector_settings(dict(grasping, collision_check=False))["clearance"] is None
    assert det["test_time_flips"] == 1 and detector_settings(dict(grasping, test_time_flips=2))["test_time_flips"] == 2
    assert det["network_graph"] == "auto"
    assert detector_settings(dict(grasping, network_graph="eager"))["network_graph"] == "eager"
