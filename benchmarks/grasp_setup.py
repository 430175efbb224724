"""What the grasp benchmarks run: the nodes' stages as config/<node>.yaml configures them, with ``--methods`` changes.

``--methods STAGE.FIELD=VALUE,...`` (repeatable; the registry's names, `graspseg_ros.registry.parse_overrides`)
changes a stage's method or settings on top of the node's configuration, e.g.
``--methods grasp_detection.method=net,grasp_detection.top_k=3``.
"""
from __future__ import annotations

import argparse
from typing import Any, Mapping

from graspseg_ros import registry, settings
from graspseg_ros.gripper import GripperSpec
from graspseg_ros.paths import node_parameters

Changes = Mapping[str, Mapping[str, Any]]


def add_methods_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", action="append", default=[], metavar="STAGE.FIELD=VALUE,...",
                        help="a stage's method or setting on top of the nodes' configuration (the registry's names; "
                             "repeatable), e.g. grasp_detection.method=net,grasp_detection.top_k=3")


def parse_methods(parser: argparse.ArgumentParser, items: list[str]) -> dict[str, dict[str, Any]]:
    """`registry.parse_overrides` of ``--methods``; a bad item ends the program with the parser's usage error."""
    try:
        return registry.parse_overrides(items)
    except ValueError as exc:
        parser.error(str(exc))
        raise  # not reached: parser.error exits


def stage_values(stage: str, node: str, changes: Changes | None = None, **fields: Any) -> dict[str, Any]:
    """The flat parameters of node ``node`` (config/<node>.yaml) with ``changes`` of ``stage`` (parsed
    ``--methods``) and then ``fields`` (FIELD=VALUE of ``stage``) on top."""
    values = node_parameters(node)
    values.update({f"{stage}.{k}": v for k, v in (changes or {}).get(stage, {}).items()})
    values.update({f"{stage}.{k}": v for k, v in fields.items()})
    return values


def node_choice(stage: str, node: str, changes: Changes | None = None, **fields: Any) -> registry.Choice:
    """`registry.choice` of ``stage`` as `stage_values` gives it."""
    return registry.choice(stage, stage_values(stage, node, changes, **fields))


def node_gripper(node: str = "grasp_detection") -> GripperSpec:
    """The hand node ``node`` is configured with (its ``gripper.*`` parameters)."""
    return settings.from_parameters(GripperSpec, node_parameters(node), "gripper.")


def grasp_detector(changes: Changes | None = None, *, alone: bool = False, **fields: Any) -> Any:
    """The grasp_detection node's detector (config/grasp_detection.yaml and its hand) with ``changes`` and
    ``fields`` of the ``grasp_detection`` stage; ``alone``: without what the node adds to the method
    (`graspseg_ros.grasping.configs.stage_alone`: the rectangle metric's grasp stage alone)."""
    from graspseg_ros.grasping.configs import stage_alone

    choice = node_choice("grasp_detection", "grasp_detection", changes, **fields)
    config = stage_alone(choice.config) if alone else choice.config
    return registry.get("grasp_detection", choice.method).build(config, gripper=node_gripper())
