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
