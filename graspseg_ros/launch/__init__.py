"""graspseg-launch: start and supervise a graph of node processes described by a YAML file (no rclpy here).

Modules: `graph` (graph file model, validation, overrides), `commands` (domain id, executables,
environment, argv of each node), `output` (prefixed node output), `processes` (`GraphProcess`:
start, supervise, stop), `cli` (`graspseg-launch`, also `python -m graspseg_ros.launch`).
See docs/launcher.md.
"""
from __future__ import annotations

from graspseg_ros.launch.cli import EXIT_USAGE, build_arg_parser, main
from graspseg_ros.launch.commands import (
    DEFAULT_DOMAIN_ID,
    MAX_DOMAIN_ID,
    MIN_DOMAIN_ID,
    NodeLaunch,
    check_domain_id,
    default_domain_id,
    entry_point_argv,
    fastdds_profile,
    find_console_script,
    format_plan,
    inline_params_yaml,
    node_environment,
    plan_graph,
    resolve_command,
)
from graspseg_ros.launch.graph import (
    Graph,
    GraphError,
    NodeSpec,
    OverridesLike,
    apply_overrides,
    graph_from_dict,
    load_graph,
    parse_override,
    resolve_graph_path,
)
from graspseg_ros.launch.processes import EXIT_NODE_FAILED, EXIT_OK, GraphProcess, NodeFailure, describe_returncode

__all__ = [
    "DEFAULT_DOMAIN_ID", "EXIT_NODE_FAILED", "EXIT_OK", "EXIT_USAGE", "MAX_DOMAIN_ID", "MIN_DOMAIN_ID",
    "Graph", "GraphError", "GraphProcess", "NodeFailure", "NodeLaunch", "NodeSpec", "OverridesLike",
    "apply_overrides", "build_arg_parser", "check_domain_id", "default_domain_id", "describe_returncode",
    "entry_point_argv", "fastdds_profile", "find_console_script", "format_plan", "graph_from_dict",
    "inline_params_yaml", "load_graph", "main", "node_environment", "parse_override", "plan_graph",
    "resolve_command", "resolve_graph_path",
]
