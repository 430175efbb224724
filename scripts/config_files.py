"""Write config/<node>.yaml and the docs' settings tables from the settings in the code (one home per setting).

    python scripts/config_files.py            # rewrite what differs
    python scripts/config_files.py --check    # exit 1 and name what differs (the test suite runs this)

Each node module exposes ``SETTINGS`` (a `graspseg_ros.node_settings.NodeSettings`). A docs page gets a table
between ``<!-- settings NODE -->`` and ``<!-- /settings -->`` (every parameter of that node) or
``<!-- settings stage STAGE -->`` (the methods of a stage, one table each).
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODE_MODULES = {
    "sim_bridge": "sim_bridge.node",
    "segmentation": "graspseg_nodes.segmentation",
    "grasp_detection": "graspseg_nodes.grasp_detection",
    "object_grasp_matching": "graspseg_nodes.object_grasp_matching",
    "monozone_view_alignment": "graspseg_nodes.monozone_view_alignment",
    "arm_execution": "graspseg_nodes.arm_execution",
    "declutter": "graspseg_nodes.declutter",
}
HEADER = ("Parameters of the {node} node and their defaults, written by scripts/config_files.py from the settings "
          "in the code ({sources}; docs/architecture.md). To run with other values, pass a copy of this file or "
          "override one value (graspseg-launch GRAPH --set {node}.NAME=VALUE).")
MARKER = re.compile(r"(<!-- settings (stage )?([\w.]+) -->\n)(.*?)(<!-- /settings -->)", re.S)


def node_settings(node: str):
    module = importlib.import_module(NODE_MODULES[node])
    settings = getattr(module, "SETTINGS", None)
    if settings is None:
        raise LookupError(f"{NODE_MODULES[node]} has no SETTINGS")
    return module, settings


def yaml_text(node: str) -> str:
    from graspseg_ros.settings import yaml_lines

    module, node_spec = node_settings(node)
    infos = node_spec.infos()
    sources = ", ".join([f"the {s} stage" for s in node_spec.stages] + [c.__name__ for c in node_spec.configs.values()])
    lines = ["/**:", "  ros__parameters:"]
    lines += yaml_lines(node_spec.parameter_defaults(), {i.name: i for i in infos}, indent=4)
    header = textwrap.fill(HEADER.format(node=node, sources=sources or module.__name__), 118, initial_indent="# ",
                           subsequent_indent="# ")
    return header + "\n" + "\n".join(lines) + "\n"


def table(kind: str | None, name: str) -> str:
    from graspseg_ros import registry
    from graspseg_ros.settings import markdown_table

    if kind:
        parts = []
        for method in registry.methods(name).values():
            parts.append(f"`{name}.method: {method.name}`: {method.summary}.\n")
            infos = method.settings()
            parts.append(markdown_table(infos) if infos else "No settings of its own.")
            parts.append("")
        return "\n".join(parts)
    _, node_spec = node_settings(name)
    return markdown_table(node_spec.infos()) + "\n"


def expected_files(missing: list[str]) -> dict[Path, str]:
    out = {}
    for node in NODE_MODULES:
        try:
            out[ROOT / "config" / f"{node}.yaml"] = yaml_text(node)
        except (LookupError, ImportError) as exc:
            missing.append(f"{node}: {exc}")
    for page in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        text = page.read_text()
        new = MARKER.sub(lambda m: m.group(1) + table(m.group(2), m.group(3)) + m.group(5), text)
        if new != text:
            out[page] = new
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 when a file is out of date")
    args = parser.parse_args(argv)
    stale: list = []
    missing: list[str] = []
    for path, text in expected_files(missing).items():
        if not path.exists() or path.read_text() != text:
            stale.append(path.relative_to(ROOT))
            if not args.check:
                path.write_text(text)
    for path in stale:
        print(f"{'out of date' if args.check else 'written'}: {path}")
    for line in missing:
        print(f"not written: {line}")
    return 1 if (args.check and (stale or missing)) else 0


if __name__ == "__main__":
    sys.exit(main())
