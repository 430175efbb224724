"""The written contract (docs/topics.md) and the code contract (graspseg_ros.contract) agree."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from graspseg_ros import contract

DOC = Path(__file__).resolve().parents[1] / "docs" / "topics.md"


def doc_rows(section: str) -> dict[str, tuple[str, str]]:
    """name -> (type, direction) from the markdown table under the heading that starts with ``section``."""
    text = DOC.read_text()
    part = text.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for match in re.finditer(r"^\| `([^`]+)` \| ([\w/]+) \| (\w+) \|", part, flags=re.M):
        rows[match.group(1)] = (match.group(2), match.group(3))
    return rows


@pytest.mark.parametrize("section, owner", [("Sim bridge", "sim_bridge"), ("Segmentation", "segmentation"),
                                            ("Grasp detection", "grasp_detection"),
                                            ("Object-grasp matching", "object_grasp_matching"),
                                            ("Arm execution", "arm_execution"),
                                            ("Monozone view alignment", "monozone_view_alignment"),
                                            ("Declutter task", "declutter")])
def test_doc_lists_every_endpoint_of_a_node_with_its_type_and_direction(section, owner):
    rows = doc_rows(section)
    expected = {e.name: (e.type, e.direction.value) for e in contract.endpoints_of(owner)}
    assert rows == expected


def test_endpoint_names_are_absolute_and_unique_per_node():
    names = [e.name for e in contract.ALL_ENDPOINTS]
    assert len(set(zip(names, [e.owner for e in contract.ALL_ENDPOINTS]))) == len(names)
    assert all(re.fullmatch(r"(/[a-z][a-z0-9_]*)+", n) for n in names), names


def test_every_topic_has_one_type_across_nodes():
    types: dict[str, set[str]] = {}
    for e in contract.ALL_ENDPOINTS:
        types.setdefault(e.name, set()).add(e.type)
    assert all(len(t) == 1 for t in types.values()), types


def test_ground_truth_is_marked_evaluation_only_and_lives_under_sim():
    for e in contract.ALL_ENDPOINTS:
        assert e.evaluation_only == e.name.startswith("/sim/ground_truth/"), e


def test_depth_encodings():
    assert contract.DEPTH_ENCODING in contract.DEPTH_ENCODINGS_ACCEPTED
    assert {"16UC1", "32FC1"} <= set(contract.DEPTH_ENCODINGS_ACCEPTED)
