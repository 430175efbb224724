"""graspseg-launch: start a graph of ROS 2 node processes from a YAML file (no rclpy here).

The ROS 2 wheels have no `launch`/`ros2 launch`, so this module is the project's launcher.
It only spawns and supervises processes; it never imports rclpy. See docs/launcher.md for
the graph file format and the command line.

Python API (used by tests and tools)::

    from graspseg_ros.launch.launcher import GraphProcess
    with GraphProcess(output=None).start("sim", domain_id=77) as graph:
        graph.wait_for_output(r"ready", node="sim_bridge", timeout=20.0)
        ...                                   # talk to the graph in domain 77
    # leaving the block stops the graph and reaps every child

Every node runs in its own process group with stdin from /dev/null and stdout+stderr
captured; each output line is printed as `[node] line`. Stopping sends SIGINT to every
node's group, then SIGTERM after `sigint_timeout` seconds, then SIGKILL after
`sigterm_timeout` seconds.
"""
from __future__ import annotations

import argparse
import atexit
import collections
import copy
import difflib
import importlib.metadata
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, TextIO

import yaml

from graspseg_ros.paths import PACKAGE_NAME, config_dir as default_config_dir, source_config_dir

DEFAULT_DOMAIN_ID = 42
MIN_DOMAIN_ID = 1
MAX_DOMAIN_ID = 232  # 233+ makes rclpy abort at node creation (no Python exception)
FASTDDS_PROFILE_FILENAME = "fastdds_shm.xml"
FASTDDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
DEFAULT_SIGINT_TIMEOUT_S = 5.0
DEFAULT_SIGTERM_TIMEOUT_S = 3.0
SIGKILL_WAIT_S = 5.0
POLL_INTERVAL_S = 0.05
SPAWN_FAILED_CODE = 127
EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_USAGE = 2

GRAPH_KEYS = ("env", "nodes")
NODE_KEYS = (
    "name", "executable", "module", "params", "parameters", "remap", "env",
    "required", "respawn", "respawn_delay", "max_respawns", "args", "ends_graph",
)
_NODE_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ENV_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODULE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_BOOTSTRAP_GUARD = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"
LAUNCHER_ENV_KEYS = (
    "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", "PYTHONUNBUFFERED",
    "OPENBLAS_NUM_THREADS", FASTDDS_PROFILE_ENV,
)
_COLOURS = ("32", "36", "33", "35", "34", "92", "96", "93", "95", "94")


class GraphError(ValueError):
    """A graph file (or a node in it) is invalid or cannot be resolved."""


# --------------------------------------------------------------------------- graph model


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


def _where(source: Path | str | None) -> str:
    return f"{source}: " if source else ""


def _unknown_key_message(key: Any, allowed: Iterable[str]) -> str:
    allowed = list(allowed)
    hint = difflib.get_close_matches(str(key), allowed, n=1)
    did_you_mean = f" (did you mean {hint[0]!r}?)" if hint else ""
    return f"unknown key {key!r}{did_you_mean}; allowed keys: {', '.join(allowed)}"


def _as_env(value: Any, what: str) -> dict[str, str | None]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise GraphError(f"{what} must be a mapping of NAME: value, got {type(value).__name__}")
    env: dict[str, str | None] = {}
    for key, item in value.items():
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
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise GraphError(f"{what} must be a mapping of from: to names, got {type(value).__name__}")
    remap: dict[str, str] = {}
    for src, dst in value.items():
        if not isinstance(src, str) or not isinstance(dst, str) or not src or not dst:
            raise GraphError(f"{what}: {src!r}: {dst!r} must map a non-empty name to a non-empty name")
        if ":=" in src or ":=" in dst or any(c.isspace() for c in src + dst):
            raise GraphError(f"{what}: {src!r}: {dst!r} contains ':=' or whitespace")
        remap[src] = dst
    return remap


def _as_parameters(value: Any, what: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise GraphError(f"{what} must be a mapping of parameter: value, got {type(value).__name__}")
    for key in value:
        if not isinstance(key, str) or not key:
            raise GraphError(f"{what}: parameter name {key!r} must be a non-empty string")
    return dict(value)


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


# --------------------------------------------------------------------------- domain and overrides


def check_domain_id(value: Any) -> int:
    """`value` as a ROS domain id in 1..232; ValueError otherwise (0 is shared, 233+ crash rclpy)."""
    try:
        domain = int(str(value).strip())
    except ValueError:
        raise ValueError(f"ROS domain id must be an integer in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}, got {value!r}") from None
    if domain == 0:
        raise ValueError(
            "ROS domain id 0 is refused: it is the default that other software on this machine uses; "
            f"pick a private id in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID} with --domain-id"
        )
    if not MIN_DOMAIN_ID <= domain <= MAX_DOMAIN_ID:
        raise ValueError(
            f"ROS domain id {domain} is outside {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID} "
            "(Fast DDS ports overflow above 232 and rclpy aborts)"
        )
    return domain


def default_domain_id(environ: Mapping[str, str] | None = None) -> int:
    """ROS_DOMAIN_ID from the environment if set (validated), else 42."""
    env = os.environ if environ is None else environ
    raw = env.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return DEFAULT_DOMAIN_ID
    try:
        return check_domain_id(raw)
    except ValueError as exc:
        raise ValueError(f"environment ROS_DOMAIN_ID={raw!r}: {exc}") from None


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split `NODE.PARAM=VALUE` into (node, param, value); VALUE is parsed as YAML.

    PARAM may itself contain dots (nested parameter names). An empty VALUE is ''.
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
    `NODE.PARAM=VALUE` strings (see `parse_override`).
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


# --------------------------------------------------------------------------- resolution


def _normalise_dist(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def find_console_script(name: str) -> importlib.metadata.EntryPoint | None:
    """The `console_scripts` entry point called `name`, preferring the graspseg_ros distribution."""
    matches = [ep for ep in importlib.metadata.entry_points(group="console_scripts") if ep.name == name]
    if not matches:
        return None
    ours = [ep for ep in matches if ep.dist is not None and _normalise_dist(ep.dist.name) == _normalise_dist(PACKAGE_NAME)]
    return (ours or matches)[0]


def entry_point_argv(ep: importlib.metadata.EntryPoint, argv0: str) -> list[str]:
    """argv that runs entry point `ep` with this interpreter, with sys.argv[0] set to `argv0`."""
    if not ep.attr:
        raise GraphError(f"console script {ep.name!r} ({ep.value}) names no function")
    first = ep.attr.split(".")[0]
    code = (
        f"import sys; sys.argv[0] = {argv0!r}; "
        f"from {ep.module} import {first}; sys.exit({ep.attr}())"
    )
    return [sys.executable, "-c", code]


def _ament_executable(name: str, environ: Mapping[str, str]) -> Path | None:
    for prefix in environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if not prefix.strip():
            continue
        candidate = Path(prefix.strip()) / "lib" / PACKAGE_NAME / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def resolve_command(node: NodeSpec, base_dir: Path | None = None, environ: Mapping[str, str] | None = None) -> list[str]:
    """argv prefix (before the node's args) that starts `node`.

    `module:` runs `sys.executable -m MODULE`. An `executable` is looked up as
    (1) an absolute path, or a path containing '/' relative to `base_dir` (a `.py` file
    runs with this interpreter); (2) `<prefix>/lib/graspseg_ros/<exe>` for each prefix in
    AMENT_PREFIX_PATH; (3) a console_scripts entry point of that name, run with this
    interpreter; (4) shutil.which on PATH. GraphError if none matches.
    """
    env = os.environ if environ is None else environ
    if node.module:
        return [sys.executable, "-m", node.module]
    exe = node.executable or ""
    if "/" in exe or exe.startswith("~"):
        path = Path(exe).expanduser()
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        if not path.is_file():
            raise GraphError(f"node {node.name!r}: executable {exe!r}: no such file {path}")
        if path.suffix == ".py":
            return [sys.executable, str(path)]
        if not os.access(path, os.X_OK):
            raise GraphError(f"node {node.name!r}: executable {path} is not executable (chmod +x, or name a .py file)")
        return [str(path)]
    ament = _ament_executable(exe, env)
    if ament is not None:
        return [str(ament)]
    ep = find_console_script(exe)
    if ep is not None:
        return entry_point_argv(ep, exe)
    found = shutil.which(exe, path=env.get("PATH"))
    if found:
        return [found]
    prefixes = env.get("AMENT_PREFIX_PATH", "") or "(AMENT_PREFIX_PATH unset)"
    raise GraphError(
        f"node {node.name!r}: executable {exe!r} not found: not an absolute path, not in "
        f"<prefix>/lib/{PACKAGE_NAME}/ for {prefixes}, no console_scripts entry point of that name, "
        "and not on PATH (is graspseg_ros installed? or use 'module:')"
    )


def _interpreter_of(path: str, environ: Mapping[str, str]) -> str | None:
    """The interpreter a script's `#!` line names (resolving `/usr/bin/env X`), or None."""
    try:
        with open(path, "rb") as handle:
            first = handle.readline(512)
    except OSError:
        return None
    if not first.startswith(b"#!"):
        return None
    words = first[2:].decode("utf-8", "replace").split()
    if not words:
        return None
    if os.path.basename(words[0]) == "env":
        rest = [w for w in words[1:] if not w.startswith("-") and "=" not in w]
        return shutil.which(rest[0], path=environ.get("PATH")) if rest else None
    return words[0]


def _is_foreign_python(argv: list[str], environ: Mapping[str, str]) -> bool:
    """True when argv[0] is a script for a Python of another prefix than this interpreter's."""
    if argv[0] == sys.executable:
        return False
    interpreter = _interpreter_of(argv[0], environ)
    if interpreter is None or not os.path.basename(interpreter).startswith("python"):
        return False
    ours = os.path.realpath(os.path.dirname(sys.executable))
    return os.path.realpath(os.path.dirname(interpreter)) != ours


def fastdds_profile(config_dir: Path | None = None) -> Path | None:
    """The shipped Fast DDS profile (config/fastdds_shm.xml): first of `config_dir`, the
    default config dir and the source tree's config/ that has it; None if none does."""
    dirs = [d for d in (config_dir, default_config_dir(), source_config_dir()) if d is not None]
    for directory in dirs:
        candidate = Path(directory) / FASTDDS_PROFILE_FILENAME
        if candidate.is_file():
            return candidate.resolve()
    return None


def node_environment(
    graph: Graph,
    node: NodeSpec,
    domain_id: int,
    profile: Path | None,
    base_env: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """Environment for one node: `base_env` (default os.environ) plus the launcher's settings,
    then the graph's env, then the node's env (a null value there unsets a variable)."""
    env = dict(os.environ if base_env is None else base_env)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    # Busy-waiting OpenMP threads make torch 20x slower when the other core is taken (measured: a 2-thread
    # U-Net forward of 44 ms became 960 ms next to a training job); passive waiting costs nothing when idle.
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    graph_sets_profile = FASTDDS_PROFILE_ENV in graph.env or FASTDDS_PROFILE_ENV in node.env
    if profile is not None and not graph_sets_profile:
        env.setdefault(FASTDDS_PROFILE_ENV, str(profile))
    for layer in (graph.env, node.env):
        for key, value in layer.items():
            if value is None:
                env.pop(key, None)
            else:
                env[key] = value
    return env


# --------------------------------------------------------------------------- launch plan


@dataclass
class NodeLaunch:
    """Everything needed to start one node: argv, environment, inline params file."""

    spec: NodeSpec
    argv: list[str]
    env: dict[str, str]
    inline_params_path: Path | None = None
    inline_params_text: str | None = None

    def env_changes(self, base_env: Mapping[str, str] | None = None) -> tuple[dict[str, str], list[str]]:
        """(variables the launcher manages, the graph sets or that differ from `base_env`,
        variables removed relative to `base_env`)."""
        base = os.environ if base_env is None else base_env
        shown = set(LAUNCHER_ENV_KEYS) | {k for k, v in self.env.items() if base.get(k) != v}
        changed = {k: self.env[k] for k in shown if k in self.env}
        removed = sorted(k for k in base if k not in self.env)
        return changed, removed


def inline_params_yaml(parameters: Mapping[str, Any]) -> str:
    """ROS 2 params-file text `/**: {ros__parameters: {...}}` for inline parameters."""
    return yaml.safe_dump({"/**": {"ros__parameters": dict(parameters)}}, sort_keys=False, default_flow_style=False)


def _params_file(node: NodeSpec, entry: str, config_dir: Path) -> Path:
    path = Path(entry).expanduser()
    if not path.is_absolute():
        path = config_dir / path
    if not path.is_file():
        raise GraphError(f"node {node.name!r}: params file {entry!r} not found (looked for {path}; config dir {config_dir})")
    return path


def plan_graph(
    graph: Graph,
    domain_id: int,
    config_dir: Path | None = None,
    params_dir: Path | None = None,
    base_env: Mapping[str, str] | None = None,
) -> list[NodeLaunch]:
    """Resolve every node to argv + env (nothing is started or written).

    Inline `parameters` go to `<params_dir>/<node>.params.yaml` (the caller writes
    `inline_params_text` there), passed after the node's `params` files so they win.
    """
    domain = check_domain_id(domain_id)
    cfg = Path(config_dir) if config_dir is not None else default_config_dir()
    pdir = Path(params_dir) if params_dir is not None else Path(tempfile.gettempdir()) / "graspseg-launch-params"
    base_dir = graph.source.parent if graph.source is not None else Path.cwd()
    profile = fastdds_profile(cfg)
    environ = os.environ if base_env is None else base_env
    launches = []
    for node in graph.nodes:
        env = node_environment(graph, node, domain, profile, environ)
        prefix = resolve_command(node, base_dir, env)
        ros_args = ["--ros-args", "-r", f"__node:={node.name}"]
        for entry in node.params:
            ros_args += ["--params-file", str(_params_file(node, entry, cfg))]
        inline_path = inline_text = None
        if node.parameters:
            inline_path = pdir / f"{node.name}.params.yaml"
            inline_text = inline_params_yaml(node.parameters)
            ros_args += ["--params-file", str(inline_path)]
        for src, dst in node.remap.items():
            ros_args += ["-r", f"{src}:={dst}"]
        if _is_foreign_python(prefix, env):
            env.pop(_BOOTSTRAP_GUARD, None)
            env.pop("LD_LIBRARY_PATH", None)
        launches.append(NodeLaunch(node, [*prefix, *node.args, *ros_args], env, inline_path, inline_text))
    return launches


def format_plan(launches: list[NodeLaunch], domain_id: int, graph: Graph, base_env: Mapping[str, str] | None = None) -> str:
    """Human-readable dry-run listing: per node the command, env changes and inline params."""
    lines = [f"# graph {graph.source or '(in memory)'}: {len(launches)} node(s), ROS_DOMAIN_ID={domain_id}"]
    for launch in launches:
        spec = launch.spec
        flags = [f for f, on in (("required", spec.required), ("respawn", spec.respawn),
                                 ("ends_graph", spec.ends_graph)) if on]
        lines.append(f"[{spec.name}]{' (' + ', '.join(flags) + ')' if flags else ''}")
        lines.append(f"  command: {shlex.join(launch.argv)}")
        changed, removed = launch.env_changes(base_env)
        for key in sorted(changed):
            lines.append(f"  env: {key}={changed[key]}")
        for key in removed:
            lines.append(f"  env: unset {key}")
        if launch.inline_params_text is not None:
            lines.append(f"  inline parameters ({launch.inline_params_path}):")
            lines += [f"    {row}" for row in launch.inline_params_text.rstrip().splitlines()]
    return "\n".join(lines)


# --------------------------------------------------------------------------- output


class _OutputSink:
    """Writes whole prefixed lines from many threads (never interleaved mid-line)."""

    def __init__(self, stream: TextIO | None, messages: TextIO | None, colour: bool | None, history: int) -> None:
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stream = stream
        self._messages = messages
        self._colour = _use_colour(stream) if colour is None else colour
        self._colours: dict[str, str] = {}
        self._logs: dict[str, TextIO] = {}
        self.history: collections.deque[tuple[str, str]] = collections.deque(maxlen=history)
        self.total_lines = 0

    def set_names(self, names: list[str]) -> None:
        self._colours = {name: _COLOURS[i % len(_COLOURS)] for i, name in enumerate(names)}

    def open_logs(self, log_dir: Path, names: list[str]) -> None:
        log_dir.mkdir(parents=True, exist_ok=True)
        for name in names:
            self._logs[name] = open(log_dir / f"{name}.log", "w", encoding="utf-8")

    def close_logs(self) -> None:
        with self._lock:
            for handle in self._logs.values():
                handle.close()
            self._logs.clear()

    def _prefix(self, name: str) -> str:
        if self._colour:
            return f"\x1b[{self._colours.get(name, '37')}m[{name}]\x1b[0m "
        return f"[{name}] "

    def line(self, name: str, text: str) -> None:
        """Record and print one output line of node `name` (text without its newline)."""
        with self._changed:
            self.history.append((name, text))
            self.total_lines += 1
            self._stream = _safe_write(self._stream, f"{self._prefix(name)}{text}\n")
            log = self._logs.get(name)
            if log is not None and not log.closed:
                log.write(text + "\n")
                log.flush()
            self._changed.notify_all()

    def message(self, text: str) -> None:
        """Print a launcher message `[launcher] text` on the message stream."""
        with self._lock:
            prefix = "\x1b[1m[launcher]\x1b[0m " if self._colour and _use_colour(self._messages) else "[launcher] "
            self._messages = _safe_write(self._messages, f"{prefix}{text}\n")

    def wait_for(self, pattern: re.Pattern[str], node: str | None, timeout: float, ended: threading.Event) -> str:
        """First kept line (of `node`, or any) matching `pattern`, waiting up to `timeout` s;
        gives up early once `ended` is set (all output has then been read)."""
        deadline = time.monotonic() + timeout
        seen = 0  # value of total_lines up to which lines have been checked
        with self._changed:
            while True:
                fresh = min(self.total_lines - seen, len(self.history))
                for name, text in list(self.history)[len(self.history) - fresh:]:
                    if (node is None or name == node) and pattern.search(text):
                        return text
                seen = self.total_lines
                remaining = deadline - time.monotonic()
                source = f" from {node}" if node else ""
                if ended.is_set():
                    raise TimeoutError(f"graph ended without an output line{source} matching {pattern.pattern!r}")
                if remaining <= 0:
                    raise TimeoutError(f"no output line{source} matching {pattern.pattern!r} within {timeout:g} s")
                self._changed.wait(min(remaining, 0.1))


def _use_colour(stream: TextIO | None) -> bool:
    if stream is None or os.environ.get("NO_COLOR"):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _safe_write(stream: TextIO | None, text: str) -> TextIO | None:
    """Write+flush; on a closed/broken stream stop writing to it (returns None)."""
    if stream is None:
        return None
    try:
        stream.write(text)
        stream.flush()
        return stream
    except (OSError, ValueError):
        return None


# --------------------------------------------------------------------------- supervision


@dataclass
class NodeFailure:
    """A required node that ended the graph: its name and exit code (negative = signal)."""

    name: str
    returncode: int
    reason: str


@dataclass
class _NodeRun:
    launch: NodeLaunch
    proc: subprocess.Popen[bytes] | None = None
    reader: threading.Thread | None = None
    restarts: int = 0
    next_start: float | None = None  # time.monotonic() at which to respawn
    last_returncode: int | None = None
    finished: bool = False

    @property
    def name(self) -> str:
        return self.launch.spec.name

    def alive(self) -> bool:
        return self.proc is not None and not _reap_if_exited(self.proc)


def describe_returncode(code: int) -> str:
    """'exit code 3' or 'killed by SIGSEGV' for a Popen returncode."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _reap_if_exited(proc: subprocess.Popen[bytes]) -> bool:
    """True once `proc` has exited (and is reaped).

    Before reaping, SIGKILL whatever is left in its process group (grandchildren it left
    behind): the not-yet-reaped leader still pins the group id, so the signal cannot reach
    an unrelated group that reused the number. Use this instead of `proc.poll()`.
    """
    if proc.returncode is not None:
        return True
    try:
        exited = os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:  # reaped behind our back: the group id is no longer pinned
        return proc.poll() is not None
    if not exited:
        return False
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return proc.poll() is not None


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Send `sig` to the child's process group (it leads its own); ignore vanished groups."""
    if _reap_if_exited(proc):
        return
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


_LIVE_GRAPHS: "weakref.WeakSet[GraphProcess]" = weakref.WeakSet()


@atexit.register
def _stop_live_graphs() -> None:
    """Safety net: stop graphs a program forgot to stop before the interpreter exits."""
    for graph in list(_LIVE_GRAPHS):
        graph.stop()


class GraphProcess:
    """A running graph: spawns the nodes, prints their output, respawns, stops and reaps.

    Options: `output` receives the prefixed node output (default sys.stdout; None = only
    kept in memory for `output_lines`/`wait_for_output`), `messages` the launcher's own
    `[launcher]` lines (default sys.stderr), `colour` forces ANSI colours on/off (default:
    when `output` is a tty), timeouts are seconds of the SIGINT -> SIGTERM -> SIGKILL
    escalation on stop, `history` the number of output lines kept in memory.
    """

    _DEFAULT = object()

    def __init__(
        self,
        *,
        output: TextIO | None | object = _DEFAULT,
        messages: TextIO | None | object = _DEFAULT,
        colour: bool | None = None,
        sigint_timeout: float = DEFAULT_SIGINT_TIMEOUT_S,
        sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT_S,
        history: int = 10000,
    ) -> None:
        if sigint_timeout < 0 or sigterm_timeout < 0:
            raise ValueError(f"stop timeouts must be >= 0 s, got {sigint_timeout}, {sigterm_timeout}")
        out = sys.stdout if output is GraphProcess._DEFAULT else output
        msg = sys.stderr if messages is GraphProcess._DEFAULT else messages
        self._sink = _OutputSink(out, msg, colour, history)  # type: ignore[arg-type]
        self.sigint_timeout = float(sigint_timeout)
        self.sigterm_timeout = float(sigterm_timeout)
        self.graph: Graph | None = None
        self.domain_id: int | None = None
        self.launches: list[NodeLaunch] = []
        self.failures: list[NodeFailure] = []
        self._ended_by = ""  # name of the ends_graph node whose exit (code 0) ended the graph
        self.returncode: int | None = None
        self._runs: list[_NodeRun] = []
        self._all_procs: list[subprocess.Popen[bytes]] = []
        self._readers: list[threading.Thread] = []
        self._lock = threading.RLock()
        self._stop_requested = threading.Event()
        self._hurry = threading.Event()
        self._done = threading.Event()
        self._monitor: threading.Thread | None = None
        self._params_dir: Path | None = None
        self._stop_reason = ""
        self._spawn_failed: list[_NodeRun] = []

    # ----------------------------------------------------------------- public API

    def start(
        self,
        graph_or_path: Graph | str | os.PathLike[str],
        *,
        domain_id: int | None = None,
        overrides: OverridesLike = None,
        log_dir: str | os.PathLike[str] | None = None,
        config_dir: str | os.PathLike[str] | None = None,
        env: Mapping[str, str] | None = None,
    ) -> "GraphProcess":
        """Resolve and start every node; returns self (for `with GraphProcess().start(...)`).

        `graph_or_path`: a Graph, a graph file path or a bare name (see resolve_graph_path).
        `domain_id`: 1..232, default env ROS_DOMAIN_ID or 42. `overrides`: see
        apply_overrides. `log_dir`: also write `<log_dir>/<node>.log`. `config_dir`: where
        params files and the Fast DDS profile are looked up (default paths.config_dir()).
        `env`: base environment instead of os.environ. All validation happens before any
        process starts (GraphError/ValueError).
        """
        if self._monitor is not None:
            raise RuntimeError("GraphProcess.start() called twice; create a new GraphProcess")
        cfg = Path(config_dir) if config_dir is not None else default_config_dir()
        if isinstance(graph_or_path, Graph):
            graph = graph_or_path
        else:
            graph = load_graph(resolve_graph_path(graph_or_path, cfg))
        graph = apply_overrides(graph, overrides)
        domain = check_domain_id(domain_id) if domain_id is not None else default_domain_id(env)
        params_dir = Path(tempfile.mkdtemp(prefix="graspseg-launch-"))
        try:
            launches = plan_graph(graph, domain, cfg, params_dir, env)
            for launch in launches:
                if launch.inline_params_path is not None and launch.inline_params_text is not None:
                    launch.inline_params_path.write_text(launch.inline_params_text, encoding="utf-8")
            names = [launch.spec.name for launch in launches]
            self._sink.set_names(names)
            if log_dir is not None:
                self._sink.open_logs(Path(log_dir), names)
        except BaseException:
            shutil.rmtree(params_dir, ignore_errors=True)
            raise
        self.graph, self.domain_id, self.launches, self._params_dir = graph, domain, launches, params_dir
        self._runs = [_NodeRun(launch) for launch in launches]
        try:
            with self._lock:
                for run in self._runs:
                    self._spawn(run)
        except BaseException:  # e.g. KeyboardInterrupt half-way: leave no child behind
            self._shutdown_children()
            self._finish()
            raise
        unprofiled = [launch.spec.name for launch in launches if FASTDDS_PROFILE_ENV not in launch.env]
        if unprofiled:
            self._sink.message(
                f"warning: {FASTDDS_PROFILE_FILENAME} not found (config dir {cfg}); {', '.join(unprofiled)} "
                "run with Fast DDS defaults (512 KB shared-memory segments, too small for images)"
            )
        started = ", ".join(f"{r.name} (pid {r.proc.pid})" for r in self._runs if r.proc is not None)
        self._sink.message(f"ROS_DOMAIN_ID={domain}: started {started}")
        self._monitor = threading.Thread(target=self._supervise, name="graspseg-launch-monitor", daemon=True)
        self._monitor.start()
        _LIVE_GRAPHS.add(self)
        return self

    def is_running(self) -> bool:
        """True between start() and the moment every child has been reaped."""
        return self._monitor is not None and not self._done.is_set()

    def node_pids(self) -> dict[str, int]:
        """{node name: pid} of the node processes alive right now."""
        with self._lock:
            return {run.name: run.proc.pid for run in self._runs if run.alive() and run.proc is not None}

    def restart_counts(self) -> dict[str, int]:
        """{node name: number of respawns so far}."""
        with self._lock:
            return {run.name: run.restarts for run in self._runs}

    def wait(self, timeout: float | None = None) -> int:
        """Wait until the graph has ended (all children reaped); returns the exit code
        (0 = ok, 1 = a required node failed). TimeoutError if still running after `timeout` s."""
        if self._monitor is None:
            raise RuntimeError("GraphProcess.wait() before start()")
        if not self._done.wait(timeout):
            raise TimeoutError(f"graph still running after {timeout} s")
        assert self.returncode is not None
        return self.returncode

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the graph to stop (returns at once; safe in a signal handler)."""
        if not self._stop_requested.is_set():
            self._stop_reason = reason
            self._stop_requested.set()

    def hurry_stop(self) -> None:
        """Cut the current grace period of a stop short (go to the next signal now)."""
        self._hurry.set()

    def stop(self) -> int:
        """Stop the graph (SIGINT, then SIGTERM, then SIGKILL), reap every child, return the
        exit code. Safe to call repeatedly, after the graph ended, or when nodes already died."""
        if self._monitor is None:
            return EXIT_OK
        self.request_stop()
        self._monitor.join()
        if not self._done.is_set():  # the monitor thread died abnormally: clean up here
            self._shutdown_children()
            self._finish()
        assert self.returncode is not None
        return self.returncode

    def output_lines(self, node: str | None = None) -> list[str]:
        """Recent output lines (without prefix), of one node or of all nodes."""
        with self._sink._lock:
            return [text for name, text in self._sink.history if node is None or name == node]

    def wait_for_output(self, pattern: str | re.Pattern[str], node: str | None = None, timeout: float = 10.0) -> str:
        """First kept output line (of `node`, or any) matching regex `pattern`; waits up to
        `timeout` s for it (TimeoutError, raised at once if the graph has ended). Lines
        printed before the call count too."""
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        return self._sink.wait_for(regex, node, timeout, self._done)

    def __enter__(self) -> "GraphProcess":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- internals

    def _spawn(self, run: _NodeRun) -> None:
        launch = run.launch
        run.next_start = None
        try:
            proc = subprocess.Popen(
                launch.argv,
                env=launch.env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                process_group=0,
                close_fds=True,
            )
        except (OSError, ValueError, subprocess.SubprocessError) as exc:
            self._sink.message(f"cannot start {run.name}: {exc}")
            run.proc = None
            run.last_returncode = SPAWN_FAILED_CODE
            self._spawn_failed.append(run)
            return
        run.proc = proc
        self._all_procs.append(proc)
        reader = threading.Thread(target=self._pump, args=(run.name, proc), name=f"graspseg-launch-{run.name}", daemon=True)
        run.reader = reader
        self._readers.append(reader)
        reader.start()

    def _pump(self, name: str, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        try:
            for raw in iter(proc.stdout.readline, b""):
                self._sink.line(name, raw.decode("utf-8", "replace").rstrip("\r\n"))
        except (OSError, ValueError):
            pass
        finally:
            try:
                proc.stdout.close()
            except OSError:
                pass

    def _supervise(self) -> None:
        try:
            while not self._stop_requested.is_set():
                with self._lock:
                    self._poll_children()
                    if self.failures or self._ended_by or self._graph_finished():
                        break
                self._stop_requested.wait(POLL_INTERVAL_S)
            if self._stop_requested.is_set():
                self._sink.message(f"{self._stop_reason}; stopping the graph")
        except BaseException as exc:  # never leave children behind
            self._sink.message(f"internal error while supervising: {exc!r}; stopping the graph")
            self.failures.append(NodeFailure("launcher", -1, repr(exc)))
        finally:
            self._stop_requested.set()
            self._shutdown_children()
            self._finish()

    def _graph_finished(self) -> bool:
        return all(run.finished for run in self._runs)

    def _poll_children(self) -> None:
        exited: list[_NodeRun] = []
        for run in self._runs:
            if run.proc is not None and _reap_if_exited(run.proc):
                run.last_returncode = run.proc.returncode
                run.proc = None
                exited.append(run)
        exited += self._spawn_failed
        self._spawn_failed = []
        for run in exited:
            self._handle_exit(run)
        now = time.monotonic()
        for run in self._runs:
            if run.proc is None and run.next_start is not None and now >= run.next_start:
                run.restarts += 1
                self._spawn(run)
                if run.proc is not None:
                    count = f"{run.restarts}/{run.launch.spec.max_respawns}"
                    self._sink.message(f"respawned {run.name} (pid {run.proc.pid}, respawn {count})")

    def _handle_exit(self, run: _NodeRun) -> None:
        spec = run.launch.spec
        code = run.last_returncode if run.last_returncode is not None else SPAWN_FAILED_CODE
        what = describe_returncode(code)
        if spec.respawn and run.restarts < spec.max_respawns:
            run.next_start = time.monotonic() + spec.respawn_delay
            self._sink.message(
                f"{run.name} exited ({what}); respawning in {spec.respawn_delay:g} s "
                f"({run.restarts + 1}/{spec.max_respawns})"
            )
            return
        run.finished = True
        suffix = f" after {run.restarts} respawn(s)" if run.restarts else ""
        if spec.ends_graph:
            if code != 0:
                self._fail(run.name, code, f"{run.name} failed ({what}){suffix}")
            else:
                self._ended_by = run.name
                self._sink.message(f"{run.name} finished ({what}); ending the graph")
            return
        if spec.required:
            others = [r.name for r in self._runs if r is not run and (r.alive() or r.next_start is not None)]
            if code != 0:
                self._fail(run.name, code, f"required node {run.name} failed ({what}){suffix}")
            elif others:
                still = ", ".join(others)
                self._fail(run.name, code, f"required node {run.name} exited ({what}){suffix} while {still} still ran")
            else:
                self._sink.message(f"required node {run.name} finished ({what})")
            return
        self._sink.message(f"{run.name} exited ({what}){suffix}")

    def _fail(self, name: str, code: int, reason: str) -> None:
        self.failures.append(NodeFailure(name, code, reason))
        self._sink.message(f"{reason}; stopping the graph")

    def _wait_until_dead(self, procs: list[subprocess.Popen[bytes]], timeout: float) -> list[subprocess.Popen[bytes]]:
        deadline = time.monotonic() + timeout
        while True:
            alive = [p for p in procs if not _reap_if_exited(p)]
            if not alive or time.monotonic() >= deadline or self._hurry.is_set():
                self._hurry.clear()
                return alive
            time.sleep(0.02)

    def _shutdown_children(self) -> None:
        """SIGINT -> SIGTERM -> SIGKILL every live child's group, then reap all of them."""
        with self._lock:
            for run in self._runs:
                run.next_start = None
            alive = [p for p in self._all_procs if not _reap_if_exited(p)]
        stages = (
            (signal.SIGINT, self.sigint_timeout),
            (signal.SIGTERM, self.sigterm_timeout),
            (signal.SIGKILL, SIGKILL_WAIT_S),
        )
        for sig, timeout in stages:
            if not alive:
                break
            if sig != signal.SIGINT:
                names = ", ".join(self._name_of(p) for p in alive)
                self._sink.message(f"sending {sig.name} to {names}")
            for proc in alive:
                _signal_group(proc, sig)
            alive = self._wait_until_dead(alive, timeout)
        for proc in alive:
            self._sink.message(f"pid {proc.pid} did not die {SIGKILL_WAIT_S:g} s after SIGKILL; leaving it")
        for reader in self._readers:
            reader.join(timeout=2.0)

    def _name_of(self, proc: subprocess.Popen[bytes]) -> str:
        for run in self._runs:
            if run.proc is proc:
                return f"{run.name} (pid {proc.pid})"
        return f"pid {proc.pid}"

    def _finish(self) -> None:
        self._sink.close_logs()
        if self._params_dir is not None:
            shutil.rmtree(self._params_dir, ignore_errors=True)
        self.returncode = EXIT_NODE_FAILED if self.failures else EXIT_OK
        with self._lock:
            for run in self._runs:
                run.proc = None
        if self.failures:
            for failure in self.failures:
                self._sink.message(f"FAILED: {failure.reason}")
        _LIVE_GRAPHS.discard(self)
        self._done.set()


# --------------------------------------------------------------------------- command line


def build_arg_parser() -> argparse.ArgumentParser:
    """The `graspseg-launch` argument parser."""
    parser = argparse.ArgumentParser(
        prog="graspseg-launch",
        description="Start a graspseg_ros node graph from a YAML graph file (see docs/launcher.md).",
    )
    parser.add_argument(
        "graph", metavar="GRAPH", help="graph file, or a bare name NAME for <config-dir>/graph_NAME.yaml or NAME.yaml"
    )
    parser.add_argument(
        "--domain-id", default=None,
        help=f"ROS_DOMAIN_ID ({MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}; default env ROS_DOMAIN_ID, else {DEFAULT_DOMAIN_ID})",
    )
    parser.add_argument(
        "--config-dir", default=None, help="directory of params files and the Fast DDS profile (default: see docs)"
    )
    parser.add_argument("--log-dir", default=None, help="also write each node's output to LOG_DIR/<node>.log")
    parser.add_argument("--timeout", type=float, default=None, help="stop the graph after this many seconds")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
        help="override a parameter (value parsed as YAML); repeatable",
    )
    parser.add_argument("--dry-run", action="store_true", help="print commands and environment, start nothing")
    parser.add_argument(
        "--sigint-timeout", type=float, default=DEFAULT_SIGINT_TIMEOUT_S, help="seconds to wait after SIGINT before SIGTERM"
    )
    parser.add_argument(
        "--sigterm-timeout", type=float, default=DEFAULT_SIGTERM_TIMEOUT_S,
        help="seconds to wait after SIGTERM before SIGKILL",
    )
    parser.add_argument("--no-color", action="store_true", help="never colour the node prefixes")
    return parser


def _install_signal_handlers(graph: GraphProcess) -> dict[int, Any]:
    """Route SIGINT/SIGTERM to `graph` (first: stop, later: hurry); returns the old handlers."""
    def handler(signum: int, _frame: object) -> None:
        if graph._stop_requested.is_set():
            graph.hurry_stop()
        else:
            graph.request_stop(f"received {signal.Signals(signum).name}")

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of `graspseg-launch` / `python -m graspseg_ros.launch.launcher`; returns the exit code."""
    args = build_arg_parser().parse_args(argv)
    try:
        domain = check_domain_id(args.domain_id) if args.domain_id is not None else default_domain_id()
        if args.timeout is not None and args.timeout <= 0:
            raise ValueError(f"--timeout must be > 0 seconds, got {args.timeout}")
        cfg = Path(args.config_dir) if args.config_dir else default_config_dir()
        if args.config_dir and not cfg.is_dir():
            raise ValueError(f"--config-dir {args.config_dir}: no such directory")
        graph = apply_overrides(load_graph(resolve_graph_path(args.graph, cfg)), args.overrides)
        if args.dry_run:
            print(format_plan(plan_graph(graph, domain, cfg), domain, graph))
            return EXIT_OK
        runner = GraphProcess(
            colour=False if args.no_color else None,
            sigint_timeout=args.sigint_timeout,
            sigterm_timeout=args.sigterm_timeout,
        )
    except (ValueError, OSError) as exc:
        print(f"graspseg-launch: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    old_handlers = _install_signal_handlers(runner)
    try:
        try:
            runner.start(graph, domain_id=domain, config_dir=cfg, log_dir=args.log_dir)
        except (ValueError, OSError) as exc:
            print(f"graspseg-launch: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        return _wait_for_graph(runner, args.timeout)
    finally:
        for sig, old in old_handlers.items():
            signal.signal(sig, old)


def _wait_for_graph(runner: GraphProcess, timeout: float | None) -> int:
    """Wait for the graph to end, stopping it after `timeout` s if given; its exit code."""
    deadline = time.monotonic() + timeout if timeout is not None else None
    while True:
        try:
            return runner.wait(0.2)
        except TimeoutError:
            if deadline is not None and time.monotonic() >= deadline:
                runner.request_stop(f"timeout of {timeout:g} s reached")
                deadline = None


if __name__ == "__main__":
    sys.exit(main())
