"""Typed settings: config dataclasses whose fields carry a one-line help, and their flat parameter form.

A config is a frozen dataclass; each field is declared with `setting` (default, help, optional choices). Nested
config dataclasses flatten with dots (``gripper.max_opening_m``). From one config class come the ROS node's
parameters (`parameter_defaults`, `from_parameters`), the YAML defaults (`yaml_text`), the docs tables
(`markdown_table`) and the benchmarks' ``STAGE.FIELD=VALUE`` overrides (`parse_value`). Units go in the field
names (``_m``, ``_s``, ``_px``, ``_deg``).
"""
from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

HELP = "help"
CHOICES = "choices"
SCALARS = (bool, int, float, str)


def setting(default: Any, help: str, *, choices: Sequence[Any] | None = None) -> Any:
    """A config field: ``default`` (lists become tuples: configs are frozen), a one-line ``help`` and, for a
    closed set of values, their ``choices``."""
    if isinstance(default, list):
        default = tuple(default)
    metadata = {HELP: help, CHOICES: tuple(choices) if choices is not None else None}
    return dataclasses.field(default=default, metadata=metadata)


@dataclass(frozen=True)
class SettingInfo:
    """One flat setting: dotted ``name``, value type (bool, int, float, str, or a tuple of one of them: ``item``),
    default, help line and choices (None: any value of the type)."""

    name: str
    kind: type
    item: type | None
    default: Any
    help: str
    choices: tuple[Any, ...] | None

    @property
    def type_name(self) -> str:
        return f"list[{self.item.__name__}]" if self.item is not None else self.kind.__name__


def _resolve(annotation: Any) -> tuple[type, type | None]:
    """(kind, item) of a field annotation: a scalar, ``tuple[X, ...]``, or a config dataclass (kind, None)."""
    origin = typing.get_origin(annotation)
    if origin is tuple:
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        if len(set(args)) != 1 or args[0] not in SCALARS:
            raise TypeError(f"tuple settings hold one scalar type, got {annotation}")
        return tuple, args[0]
    if annotation in SCALARS or dataclasses.is_dataclass(annotation):
        return annotation, None
    raise TypeError(f"unsupported setting type {annotation!r} (use bool, int, float, str, tuple[X, ...] or a config)")


def is_config(cls: Any) -> bool:
    return isinstance(cls, type) and dataclasses.is_dataclass(cls)


def settings_of(cls: type, prefix: str = "") -> list[SettingInfo]:
    """Every flat setting of the config class ``cls`` in declaration order (nested configs expanded)."""
    if not is_config(cls):
        raise TypeError(f"{cls!r} is not a config dataclass")
    hints = typing.get_type_hints(cls)
    out: list[SettingInfo] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        kind, item = _resolve(hints[f.name])
        if is_config(kind):
            out.extend(settings_of(kind, f"{prefix}{f.name}."))
            continue
        if HELP not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with settings.setting (no help line)")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        out.append(SettingInfo(prefix + f.name, kind, item, default, f.metadata[HELP], f.metadata.get(CHOICES)))
    return out


def _coerce(info: SettingInfo, value: Any) -> Any:
    """``value`` as the setting's type; ValueError naming the setting otherwise."""
    def scalar(kind: type, v: Any) -> Any:
        if kind is bool:
            if isinstance(v, bool):
                return v
        elif kind is int:
            if isinstance(v, int) and not isinstance(v, bool):
                return v
            if isinstance(v, float) and v.is_integer():
                return int(v)
        elif kind is float:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return float(v)
        elif kind is str:
            if isinstance(v, str):
                return v
        raise ValueError(f"{info.name}: expected {kind.__name__}, got {v!r}")

    if info.kind is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ValueError(f"{info.name}: expected a list of {info.item.__name__}, got {value!r}")
        out = tuple(scalar(info.item, v) for v in value)  # type: ignore[arg-type]
    else:
        out = scalar(info.kind, value)
    if info.choices is not None and out not in info.choices:
        raise ValueError(f"{info.name} must be one of {list(info.choices)}, got {out!r}")
    return out


def from_parameters(cls: type, values: Mapping[str, Any], prefix: str = "") -> Any:
    """An instance of config ``cls`` from flat ``values`` (keys ``prefix`` + dotted name; missing keys keep their
    defaults). ValueError names a value of the wrong type or outside its choices, and the config's own check."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        kind, _ = _resolve(hints[f.name])
        if is_config(kind):
            kwargs[f.name] = from_parameters(kind, values, f"{prefix}{f.name}.")
            continue
        key = prefix + f.name
        if key in values:
            info = next(i for i in settings_of(cls, prefix) if i.name == key)
            kwargs[f.name] = _coerce(info, values[key])
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{cls.__name__}: {exc}") from None


def to_parameters(config: Any, prefix: str = "") -> dict[str, Any]:
    """The flat values of a config instance (tuples as lists, as ROS parameters hold them)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        if not f.init:
            continue
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out.update(to_parameters(value, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = list(value) if isinstance(value, tuple) else value
    return out


def parameter_defaults(infos: Sequence[SettingInfo]) -> dict[str, Any]:
    """name -> default (tuples as lists) of ``infos``."""
    return {i.name: list(i.default) if isinstance(i.default, tuple) else i.default for i in infos}


_TRUE = {"true", "on", "yes", "1"}
_FALSE = {"false", "off", "no", "0"}


def parse_value(info: SettingInfo, text: str) -> Any:
    """A command-line value for ``info``: booleans as true/false/on/off, lists as ``a;b;c`` or ``[a, b]``."""
    text = text.strip()

    def scalar(kind: type, t: str) -> Any:
        t = t.strip()
        try:
            if kind is bool:
                if t.lower() in _TRUE:
                    return True
                if t.lower() in _FALSE:
                    return False
                raise ValueError
            if kind is int:
                return int(t)
            if kind is float:
                return float(t)
            return t
        except ValueError:
            raise ValueError(f"{info.name}: {t!r} is not a {kind.__name__}") from None

    if info.kind is tuple:
        body = text[1:-1] if text.startswith("[") and text.endswith("]") else text
        parts = [p for p in body.replace(";", ",").split(",") if p.strip()] if body.strip() else []
        return _coerce(info, [scalar(info.item, p) for p in parts])  # type: ignore[arg-type]
    return _coerce(info, scalar(info.kind, text))


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return value if _plain_yaml(value) else json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(v) for v in value) + "]"
    raise TypeError(f"no YAML form for {value!r}")


def _plain_yaml(text: str) -> bool:
    """Whether ``text`` reads back as the same string unquoted."""
    import yaml

    if not text or text.strip() != text or any(c in text for c in ":#{}[],&*!|>'\"%@`"):
        return False
    try:
        return yaml.safe_load(text) == text
    except yaml.YAMLError:
        return False


def yaml_lines(values: Mapping[str, Any], infos: Mapping[str, SettingInfo], indent: int) -> list[str]:
    """Nested YAML lines of flat ``values`` (dotted keys), each leaf with its help line as a comment."""
    lines: list[str] = []
    opened: list[str] = []
    for name, value in values.items():
        *parents, leaf = name.split(".")
        common = 0
        while common < min(len(parents), len(opened)) and parents[common] == opened[common]:
            common += 1
        opened = opened[:common]
        for part in parents[common:]:
            lines.append(" " * (indent + 2 * len(opened)) + f"{part}:")
            opened.append(part)
        pad = " " * (indent + 2 * len(opened))
        line = f"{pad}{leaf}: {_yaml_scalar(value)}"
        info = infos.get(name)
        if info is not None:
            choices = f" ({' | '.join(str(c) for c in info.choices)})" if info.choices else ""
            line += f"  # {info.help}{choices}"
        lines.append(line)
    return lines


def markdown_table(infos: Sequence[SettingInfo]) -> str:
    """| parameter | type | default | meaning | rows of ``infos``."""
    rows = ["| parameter | type | default | meaning |", "|---|---|---|---|"]
    for i in infos:
        choices = f" One of {', '.join(f'`{c}`' for c in i.choices)}." if i.choices else ""
        rows.append(f"| `{i.name}` | {i.type_name} | `{_yaml_scalar(parameter_defaults([i])[i.name])}` | "
                    f"{i.help}{choices} |")
    return "\n".join(rows)


def changed(config: Any) -> dict[str, Any]:
    """The flat values of ``config`` that differ from its class's defaults (for log lines)."""
    defaults = to_parameters(type(config)())
    return {k: v for k, v in to_parameters(config).items() if defaults.get(k) != v}


def describe(name: str, config: Any) -> str:
    """``name`` and the settings it runs with that are not the defaults, e.g. ``fast_uois (seeding=distance)``."""
    diff = changed(config)
    return name + (f" ({', '.join(f'{k}={v}' for k, v in diff.items())})" if diff else "")
