"""How each node of a graph is started: domain id, executable lookup, environment, argv (`plan_graph`).

Nothing here starts a process; `format_plan` is the `--dry-run` listing of a plan.
"""
from __future__ import annotations

import importlib.metadata
import os
import re
import shlex
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from graspseg_ros.launch.graph import Graph, GraphError, NodeSpec
from graspseg_ros.paths import PACKAGE_NAME, config_dir as default_config_dir, source_config_dir

DEFAULT_DOMAIN_ID = 42
MIN_DOMAIN_ID = 1
MAX_DOMAIN_ID = 232  # 233+ makes rclpy abort at node creation (no Python exception)
FASTDDS_PROFILE_FILENAME = "fastdds_shm.xml"
FASTDDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
_BOOTSTRAP_GUARD = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"
LAUNCHER_ENV_KEYS = (
    "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", "PYTHONUNBUFFERED",
    "OPENBLAS_NUM_THREADS", FASTDDS_PROFILE_ENV,
)


# --------------------------------------------------------------------------- domain


def check_domain_id(value: Any) -> int:
    """`value` as a ROS domain id in 1..232; ValueError otherwise (0 is shared, 233+ crash rclpy)."""
    try:
        domain = int(str(value).strip())
    except ValueError:
        raise ValueError(
            f"ROS domain id must be an integer in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}, got {value!r}"
        ) from None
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


# --------------------------------------------------------------------------- executables


def _normalise_dist(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def find_console_script(name: str) -> importlib.metadata.EntryPoint | None:
    """The `console_scripts` entry point called `name`, preferring the graspseg_ros distribution."""
    matches = [ep for ep in importlib.metadata.entry_points(group="console_scripts") if ep.name == name]
    if not matches:
        return None
    own_dist = _normalise_dist(PACKAGE_NAME)
    ours = [ep for ep in matches if ep.dist is not None and _normalise_dist(ep.dist.name) == own_dist]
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


def resolve_command(
    node: NodeSpec, base_dir: Path | None = None, environ: Mapping[str, str] | None = None
) -> list[str]:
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


# --------------------------------------------------------------------------- environment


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
    # Busy-waiting OpenMP threads slow torch down many times over when the other cores are busy;
    # passive waiting costs nothing when they are idle.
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
        raise GraphError(
            f"node {node.name!r}: params file {entry!r} not found (looked for {path}; config dir {config_dir})"
        )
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


def format_plan(
    launches: list[NodeLaunch], domain_id: int, graph: Graph, base_env: Mapping[str, str] | None = None
) -> str:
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
