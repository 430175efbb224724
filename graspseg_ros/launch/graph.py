"""The graph file model: `Graph` and `NodeSpec`, YAML parsing and validation, graph file lookup, `--set` overrides.

The format is described in docs/launcher.md. Every check happens here, before any process starts.
"""
from __future__ import annotations

import copy
import difflib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from graspseg_ros.paths import config_dir as default_config_dir

GRAPH_KEYS = ("env", "nodes")
NODE_KEYS = (
    "name", "executable", "module", "params", "parameters", "remap", "env",
    "required", "respawn", "respawn_delay", "max_respawns", "args", "ends_graph",
)
_NODE_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ENV_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODULE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


class GraphError(ValueError):
    """A graph file (or a node in it) is invalid or cannot be resolved."""


@dataclass
class NodeSpec:
    """One node process of a graph (see docs/launcher.md for each field's meaning)."""

    name: str
    executable: str | None = None
    module: str | None = None
    params: list[str] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    remap: dict[str, str] = field(default_factory=dict)
    env: dict[str, str | None] = field(default_factory=dict)
    required: bool = False
    respawn: bool = False
    respawn_delay: float = 1.0  # seconds
    max_respawns: int = 5
    args: list[str] = field(default_factory=list)
    ends_graph: bool = False  # its exit ends the graph: exit 0 = a normal end, any other code = a failure


@dataclass
class Graph:
    """A set of nodes plus environment shared by all of them."""

    nodes: list[NodeSpec]
    env: dict[str, str | None] = field(default_factory=dict)
    source: Path | None = None  # the YAML file it came from, if any

    def node(self, name: str) -> NodeSpec:
        """The node called `name`; ValueError naming the known nodes otherwise."""
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise ValueError(f"graph has no node {name!r} (nodes: {', '.join(n.name for n in self.nodes)})")


# --------------------------------------------------------------------------- validation of values


def _where(source: Path | str | None) -> str:
    return f"{source}: " if source else ""


def _unknown_key_message(key: Any, allowed: Iterable[str]) -> str:
    allowed = list(allowed)
    hint = difflib.get_close_matches(str(key), allowed, n=1)
    did_you_mean = f" (did you mean {hint[0]!r}?)" if hint else ""
    return f"unknown key {key!r}{did_you_mean}; allowed keys: {', '.join(allowed)}"


def _as_mapping(value: Any, what: str, entries: str) -> Mapping[Any, Any]:
    """`value` if it is a mapping, {} for None; GraphError saying it must be a mapping of `entries` otherwise."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise GraphError(f"{what} must be a mapping of {entries}, got {type(value).__name__}")
    return value


def _as_env(value: Any, what: str) -> dict[str, str | None]:
    env: dict[str, str | None] = {}
    for key, item in _as_mapping(value, what, "NAME: value").items():
        if not isinstance(key, str) or not _ENV_NAME_RE.match(key):
            raise GraphError(f"{what}: {key!r} is not a valid environment variable name")
        if key == "ROS_DOMAIN_ID":
            raise GraphError(f"{what}: ROS_DOMAIN_ID cannot be set in a graph; use --domain-id (or domain_id=)")
        if key == "ROS_LOCALHOST_ONLY":
            raise GraphError(
                f"{what}: ROS_LOCALHOST_ONLY is deprecated and overrides the discovery range; "
                "the launcher sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST instead"
            )
        if item is None:
            env[key] = None
        elif isinstance(item, bool) or not isinstance(item, (str, int, float)):
            raise GraphError(f"{what}: value of {key} must be a string or number (quote booleans), got {item!r}")
        else:
            env[key] = str(item)
    return env


def _as_str_list(value: Any, what: str, allow_numbers: bool = False) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise GraphError(f"{what} must be a list, got {type(value).__name__}")
    items: list[str] = []
    for i, item in enumerate(value):
        ok_number = allow_numbers and isinstance(item, (int, float)) and not isinstance(item, bool)
        if not isinstance(item, str) and not ok_number:
            raise GraphError(f"{what}[{i}] must be a string, got {item!r}")
        items.append(str(item))
    return items


def _as_bool(value: Any, what: str) -> bool:
    if not isinstance(value, bool):
        raise GraphError(f"{what} must be true or false, got {value!r}")
    return value


def _as_remap(value: Any, what: str) -> dict[str, str]:
    remap: dict[str, str] = {}
    for src, dst in _as_mapping(value, what, "from: to names").items():
        if not isinstance(src, str) or not isinstance(dst, str) or not src or not dst:
            raise GraphError(f"{what}: {src!r}: {dst!r} must map a non-empty name to a non-empty name")
        if ":=" in src or ":=" in dst or any(c.isspace() for c in src + dst):
            raise GraphError(f"{what}: {src!r}: {dst!r} contains ':=' or whitespace")
        remap[src] = dst
    return remap


def _as_parameters(value: Any, what: str) -> dict[str, Any]:
    parameters = _as_mapping(value, what, "parameter: value")
    for key in parameters:
        if not isinstance(key, str) or not key:
            raise GraphError(f"{what}: parameter name {key!r} must be a non-empty string")
    return dict(parameters)


# --------------------------------------------------------------------------- graph documents


def _node_from_dict(data: Any, index: int, source: Path | None) -> NodeSpec:
    where = f"{_where(source)}nodes[{index}]"
    if not isinstance(data, Mapping):
        raise GraphError(f"{where} must be a mapping with at least 'name' and 'executable', got {data!r}")
    name = data.get("name")
    if not isinstance(name, str) or not _NODE_NAME_RE.match(name):
        raise GraphError(
            f"{where}: 'name' must be a ROS node name (letters, digits, _; not starting with a digit), got {name!r}"
        )
    where = f"{where} ({name})"
    for key in data:
        if key not in NODE_KEYS:
            raise GraphError(f"{where}: {_unknown_key_message(key, NODE_KEYS)}")
    executable, module = data.get("executable"), data.get("module")
    if (executable is None) == (module is None):
        raise GraphError(f"{where}: give exactly one of 'executable' (console script or path) or 'module' (python -m)")
    if executable is not None and (not isinstance(executable, str) or not executable.strip()):
        raise GraphError(f"{where}: 'executable' must be a non-empty string, got {executable!r}")
    if module is not None and (not isinstance(module, str) or not _MODULE_RE.match(module)):
        raise GraphError(f"{where}: 'module' must be a dotted Python module name, got {module!r}")
    delay = data.get("respawn_delay", 1.0)
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or delay < 0:
        raise GraphError(f"{where}: 'respawn_delay' must be a number of seconds >= 0, got {delay!r}")
    max_respawns = data.get("max_respawns", 5)
    if isinstance(max_respawns, bool) or not isinstance(max_respawns, int) or max_respawns < 0:
        raise GraphError(f"{where}: 'max_respawns' must be an integer >= 0, got {max_respawns!r}")
    return NodeSpec(
        name=name,
        executable=executable.strip() if executable is not None else None,
        module=module,
        params=_as_str_list(data.get("params"), f"{where}: 'params'"),
        parameters=_as_parameters(data.get("parameters"), f"{where}: 'parameters'"),
        remap=_as_remap(data.get("remap"), f"{where}: 'remap'"),
        env=_as_env(data.get("env"), f"{where}: 'env'"),
        required=_as_bool(data.get("required", False), f"{where}: 'required'"),
        respawn=_as_bool(data.get("respawn", False), f"{where}: 'respawn'"),
        respawn_delay=float(delay),
        max_respawns=max_respawns,
        args=_as_str_list(data.get("args"), f"{where}: 'args'", allow_numbers=True),
        ends_graph=_as_bool(data.get("ends_graph", False), f"{where}: 'ends_graph'"),
    )


def graph_from_dict(data: Any, source: Path | str | None = None) -> Graph:
    """Validate a parsed graph document and build a `Graph`; GraphError names the bad key."""
    src = Path(source) if source is not None else None
    if not isinstance(data, Mapping):
        raise GraphError(f"{_where(src)}a graph must be a mapping with a 'nodes' list, got {type(data).__name__}")
    for key in data:
        if key not in GRAPH_KEYS:
            raise GraphError(f"{_where(src)}{_unknown_key_message(key, GRAPH_KEYS)}")
    raw_nodes = data.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise GraphError(f"{_where(src)}'nodes' must be a non-empty list of node mappings")
    nodes = [_node_from_dict(item, i, src) for i, item in enumerate(raw_nodes)]
    seen: set[str] = set()
    for node in nodes:
        if node.name in seen:
            raise GraphError(f"{_where(src)}node name {node.name!r} is used twice")
        seen.add(node.name)
    return Graph(nodes=nodes, env=_as_env(data.get("env"), f"{_where(src)}'env'"), source=src)


def load_graph(path: str | os.PathLike[str]) -> Graph:
    """Read and validate a YAML graph file (format in docs/launcher.md)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise GraphError(f"cannot read graph file {path}: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise GraphError(f"{path}: invalid YAML: {exc}") from exc
    return graph_from_dict(data, source=path.resolve())


def resolve_graph_path(spec: str | os.PathLike[str], config_dir: Path | None = None) -> Path:
    """Path of the graph file named by `spec`.

    An existing path is used as is; a bare name such as `sim` resolves to
    `<config_dir>/graph_sim.yaml` or `<config_dir>/sim.yaml` (a name with a .yaml/.yml
    suffix is also looked up in the config dir).
    """
    path = Path(spec).expanduser()
    if path.is_file():
        return path
    cfg = Path(config_dir) if config_dir is not None else default_config_dir()
    text = str(spec)
    candidates: list[Path] = []
    if "/" not in text and os.sep not in text:
        if path.suffix in (".yaml", ".yml"):
            candidates.append(cfg / text)
        else:
            candidates += [cfg / f"graph_{text}.yaml", cfg / f"{text}.yaml"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    tried = ", ".join(str(p) for p in [path, *candidates])
    raise GraphError(f"graph {text!r} not found (tried {tried})")


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split `NODE.PARAM=VALUE` into (node, param, value) at the first dot; VALUE is parsed as YAML.

    PARAM may itself contain dots (`grasp_detection.grasp_detection.method=net` sets parameter
    `grasp_detection.method` of node `grasp_detection`). An empty VALUE is ''.
    """
    lhs, sep, raw_value = text.partition("=")
    node, dot, param = lhs.strip().partition(".")
    if not sep or not dot or not node or not param:
        raise ValueError(f"override {text!r} must look like NODE.PARAM=VALUE")
    try:
        value = yaml.safe_load(raw_value) if raw_value.strip() else ""
    except yaml.YAMLError as exc:
        raise ValueError(f"override {text!r}: VALUE is not valid YAML: {exc}") from None
    return node, param.strip(), value


OverridesLike = Mapping[str, Mapping[str, Any]] | Iterable[str] | None


def apply_overrides(graph: Graph, overrides: OverridesLike) -> Graph:
    """A copy of `graph` with inline parameters overridden.

    `overrides` is either a mapping {node: {param: value}} or an iterable of
    `NODE.PARAM=VALUE` strings (see `parse_override`). A dotted PARAM is kept as one flat key; a new
    key goes after the node's own parameters, so in the inline params file it wins over the same
    parameter written nested (ROS takes the last definition).
    """
    result = copy.deepcopy(graph)
    if not overrides:
        return result
    if isinstance(overrides, Mapping):
        triples = [(n, p, v) for n, params in overrides.items() for p, v in dict(params).items()]
    else:
        triples = [parse_override(item) for item in overrides]
    for node_name, param, value in triples:
        result.node(node_name).parameters[param] = value
    return result
