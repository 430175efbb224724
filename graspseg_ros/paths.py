"""Where graspseg_ros finds its installed data (config files), without importing ROS.

The lookup order is the same for every tool (launcher, nodes, scripts), see `config_dir()`.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

PACKAGE_NAME = "graspseg_ros"
CONFIG_DIR_ENV = "GRASPSEG_CONFIG_DIR"


def _share_config(prefix: str | os.PathLike[str]) -> Path:
    """`<prefix>/share/graspseg_ros/config` (where pip's data_files and colcon put config/)."""
    return Path(prefix) / "share" / PACKAGE_NAME / "config"


def source_config_dir() -> Path:
    """The repository's `config/` next to the package source (a source checkout)."""
    return Path(__file__).resolve().parents[1] / "config"


def config_dir_candidates() -> list[Path]:
    """Every directory `config_dir()` considers, in order (the env override first, when set)."""
    candidates: list[Path] = []
    override = os.environ.get(CONFIG_DIR_ENV, "").strip()
    if override:
        candidates.append(Path(override).expanduser())
    candidates.append(_share_config(sys.prefix))
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix.strip():
            candidates.append(_share_config(prefix.strip()))
    candidates.append(source_config_dir())
    return candidates


def config_dir() -> Path:
    """Directory holding graspseg_ros's YAML/XML configuration files.

    Order: env `GRASPSEG_CONFIG_DIR` if set (returned even if it does not exist, so a
    typo fails loudly where the file is opened); else `<sys.prefix>/share/graspseg_ros/config`
    if it exists (pip install); else the first existing `<prefix>/share/graspseg_ros/config`
    of the prefixes in AMENT_PREFIX_PATH (colcon install); else the source tree's
    `config/` (returned even if missing).
    """
    override = os.environ.get(CONFIG_DIR_ENV, "").strip()
    if override:
        return Path(override).expanduser()
    for candidate in config_dir_candidates()[:-1]:
        if candidate.is_dir():
            return candidate
    return source_config_dir()


def configured_parameters(file_name: str, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` that ``<config_dir>/<file_name>`` gives node ``node``: its own section, else the
    wildcard ``/**`` section; what the node runs with when launched with that file. ValueError when the file has
    neither."""
    import yaml

    path = config_dir() / file_name
    data = yaml.safe_load(path.read_text()) or {}
    for key in (node, "/**"):
        section = data.get(key) if isinstance(data, dict) else None
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if isinstance(params, dict):
            return dict(params)
    raise ValueError(f"{path} has no '{node}: ros__parameters:' or '/**: ros__parameters:' section")


def flatten_parameters(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter dicts as flat dotted names (what a params file's nesting means to ROS)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten_parameters(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def node_parameters(node: str) -> dict[str, Any]:
    """The flat parameters ``<config_dir>/<node>.yaml`` gives node ``node`` (what the launcher starts it with), so a
    benchmark builds the node's stages as the node does: ``registry.choice(stage, node_parameters(node))``."""
    return flatten_parameters(configured_parameters(f"{node}.yaml", node))


def weights_file(name: str) -> Path:
    """An installed model file: `<prefix>/share/graspseg_ros/weights/<name>` (pip or colcon), else the source tree's
    `weights/<name>`. FileNotFoundError lists every place looked at."""
    prefixes = [sys.prefix] + [p.strip() for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                               if p.strip()]
    candidates = [Path(prefix) / "share" / PACKAGE_NAME / "weights" / name for prefix in prefixes]
    candidates.append(Path(__file__).resolve().parents[1] / "weights" / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"weights {name!r} not found in {[str(c) for c in candidates]}")


def resolve_weights(value: str | os.PathLike[str], default: str) -> Path:
    """The model file a ``weights`` parameter names: '' -> the shipped ``default`` (`weights_file`); an existing path
    -> itself; a bare file name that is not a file here (``fast_uois.pt``) -> that shipped file. FileNotFoundError
    otherwise, naming what was asked for."""
    text = str(value).strip()
    if not text:
        return weights_file(default)
    path = Path(text).expanduser()
    if path.is_file():
        return path
    if path.name == text:
        return weights_file(text)
    raise FileNotFoundError(f"weights file {text!r} does not exist")
