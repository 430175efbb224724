"""Layers point one way (library <- sim, nodes <- benchmarks) and no module imports itself in a cycle.

Read from the source files' import statements (top level and inside functions alike), so a lazy import counts too.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"graspseg_ros": ROOT / "graspseg_ros", "graspseg_nodes": ROOT / "nodes", "sim_bridge": ROOT / "sim_bridge",
            "graspseg_benchmarks": ROOT / "benchmarks"}
# what each layer may import of ours
ALLOWED = {"graspseg_ros": {"graspseg_ros"},
           "graspseg_nodes": {"graspseg_ros", "graspseg_nodes"},
           "sim_bridge": {"graspseg_ros", "sim_bridge"},
           "graspseg_benchmarks": {"graspseg_ros", "sim_bridge", "graspseg_nodes", "graspseg_benchmarks"}}
# the sim's ROS adapter uses the nodes' ROS plumbing
ROS_ADAPTERS = {"sim_bridge.node"}


def modules() -> dict[str, Path]:
    out = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package] + parts)] = path
    return out


def imports_of(name: str, path: Path) -> set[str]:
    """Our modules that ``name`` imports (``from a import b`` counts as a.b when that is a module, else a)."""
    known = modules()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base
                                                                                                  else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


GRAPH = {name: imports_of(name, path) for name, path in modules().items()}


def is_ros_adapter(name: str) -> bool:
    return name in ROS_ADAPTERS or name.startswith("sim_bridge.ros_")


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_imports_point_down_the_layers(name):
    layer = name.split(".")[0]
    allowed = ALLOWED[layer] | ({"graspseg_nodes"} if is_ros_adapter(name) else set())
    upward = sorted(t for t in GRAPH[name] if t.split(".")[0] not in allowed)
    assert not upward, f"{name} imports {upward} ({layer} may import only {sorted(allowed)})"


def test_no_import_cycles():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(GRAPH.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    # a package's __init__ importing its own submodules is not a cycle of design
    real = [c for c in cycles if not all(m == c[0] or m.startswith(c[0] + ".") for m in c)]
    assert not real, f"import cycles: {real}"


def test_the_checks_see_an_upward_import(tmp_path, monkeypatch):
    fake = tmp_path / "bad.py"
    fake.write_text("from graspseg_nodes.runner import run_node\nimport sim_bridge.scene\n")
    assert imports_of("graspseg_ros.bad", fake) == {"graspseg_nodes.runner", "sim_bridge.scene"}
