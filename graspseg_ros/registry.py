"""The method registry: every stage's methods by name, each with a typed config (`graspseg_ros.settings`).

A method is a factory (a class or function taking its config, plus the stage's keyword context) registered with
`register`. A stage's settings are ``method`` and the fields of all its methods (methods of one stage may share
fields, which must then agree); under a node or a benchmark they are named ``STAGE.method`` and ``STAGE.FIELD``.
The modules that register methods are listed once, in `METHOD_MODULES`, and imported when a stage is first asked
for: adding a method is one module with its ``@register`` and one line there (docs/architecture.md).
"""
from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping

from graspseg_ros import settings
from graspseg_ros.settings import SettingInfo

STAGES: dict[str, str] = {
    "segmentation": "depth (and colour) image -> instance labels of unseen objects",
    "grasp_detection": "depth image and instance labels -> grasp candidates in the camera frame",
    "matching": "grasp candidates -> the object each one grasps",
    "selection": "objects with their grasps -> the one grasp to execute",
    "view_alignment": "where the camera looks from before the grasp is chosen (MCIGP's monozone alignment)",
}

METHOD_MODULES: dict[str, tuple[str, ...]] = {
    "segmentation": ("graspseg_ros.segmentation.methods", "graspseg_ros.segmentation.refined"),
    "grasp_detection": ("graspseg_ros.grasping.methods",),
    "matching": ("graspseg_ros.matching.methods",),
    "selection": ("graspseg_ros.matching.methods", "graspseg_ros.matching.largest_first"),
    "view_alignment": ("graspseg_ros.mcigp.methods",),
}

METHOD_KEY = "method"


@dataclass(frozen=True)
class Method:
    """A registered method: its stage and name, config class, factory and one-line summary."""

    stage: str
    name: str
    config: type
    factory: Callable[..., Any]
    summary: str

    def settings(self) -> list[SettingInfo]:
        return settings.settings_of(self.config)

    def build(self, config: Any = None, **context: Any) -> Any:
        """The method's object for ``config`` (None: the defaults); of the ``context`` keywords (what a caller has
        for the stage, e.g. ``gripper``) the factory gets those it names."""
        if config is None:
            config = self.config()
        if not isinstance(config, self.config):
            raise TypeError(f"{self.stage}.{self.name} takes a {self.config.__name__}, got {type(config).__name__}")
        params = inspect.signature(self.factory).parameters.values()
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            names = {p.name for p in params}
            context = {k: v for k, v in context.items() if k in names}
        return self.factory(config, **context)


_METHODS: dict[str, dict[str, Method]] = {stage: {} for stage in STAGES}
_DEFAULTS: dict[str, str] = {}
_LOADED: set[str] = set()


def _check_stage(stage: str) -> None:
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; stages: {', '.join(STAGES)}")


def register(stage: str, name: str, config: type, *, summary: str, default: bool = False
             ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register the decorated factory as method ``name`` of ``stage`` with the config class ``config``
    (``default``: the stage's default method). ValueError for a name taken twice or a second default."""
    _check_stage(stage)
    if not settings.is_config(config):
        raise TypeError(f"{stage}.{name}: config must be a dataclass, got {config!r}")
    settings.settings_of(config)  # every field declared with a help line

    def decorate(factory: Callable[..., Any]) -> Callable[..., Any]:
        taken = _METHODS[stage].get(name)
        if taken is not None and taken.factory is not factory:
            raise ValueError(f"{stage}.{name} is registered twice")
        if default:
            if _DEFAULTS.get(stage, name) != name:
                raise ValueError(f"{stage} has two default methods: {_DEFAULTS[stage]} and {name}")
            _DEFAULTS[stage] = name
        _METHODS[stage][name] = Method(stage, name, config, factory, summary)
        return factory

    return decorate


def _load(stage: str) -> None:
    if stage in _LOADED:
        return
    for module in METHOD_MODULES.get(stage, ()):
        importlib.import_module(module)
    _LOADED.add(stage)


def methods(stage: str) -> dict[str, Method]:
    """The methods of ``stage`` by name, in registration order."""
    _check_stage(stage)
    _load(stage)
    return dict(_METHODS[stage])


def get(stage: str, name: str) -> Method:
    """The method ``name`` of ``stage``; ValueError naming the known ones."""
    known = methods(stage)
    if name not in known:
        raise ValueError(f"unknown {stage} method {name!r}; known: {', '.join(known) or 'none'}")
    return known[name]


def default_method(stage: str) -> str:
    known = methods(stage)
    if stage in _DEFAULTS:
        return _DEFAULTS[stage]
    if not known:
        raise ValueError(f"stage {stage} has no methods")
    return next(iter(known))


def stage_settings(stage: str, prefix: str | None = None) -> list[SettingInfo]:
    """The settings of ``stage``: ``method`` (choices: its methods) and the union of its methods' fields, named
    ``prefix`` + name (default prefix ``STAGE.``). TypeError when two methods give one field different types or
    defaults."""
    prefix = f"{stage}." if prefix is None else prefix
    known = methods(stage)
    out = [SettingInfo(prefix + METHOD_KEY, str, None, default_method(stage),
                       f"{stage} method: {STAGES[stage]}", tuple(known))]
    seen: dict[str, tuple[SettingInfo, str]] = {}
    for m in known.values():
        for info in m.settings():
            first = seen.get(info.name)
            if first is None:
                seen[info.name] = (info, m.name)
                out.append(SettingInfo(prefix + info.name, info.kind, info.item, info.default, info.help,
                                       info.choices))
            elif (first[0].kind, first[0].item, first[0].default) != (info.kind, info.item, info.default):
                raise TypeError(f"{stage}: field {info.name!r} differs between methods {first[1]} and {m.name}")
    return out


def users_of(stage: str, field: str) -> list[str]:
    """The methods of ``stage`` that have the setting ``field``."""
    return [m.name for m in methods(stage).values() if any(i.name == field for i in m.settings())]


@dataclass(frozen=True)
class Choice:
    """A stage's chosen method and its config."""

    stage: str
    method: str
    config: Any

    def build(self, **context: Any) -> Any:
        return get(self.stage, self.method).build(self.config, **context)

    def parameters(self, prefix: str | None = None) -> dict[str, Any]:
        prefix = f"{self.stage}." if prefix is None else prefix
        return {prefix + METHOD_KEY: self.method, **settings.to_parameters(self.config, prefix)}


def choice(stage: str, values: Mapping[str, Any] | None = None, prefix: str | None = None) -> Choice:
    """The stage's `Choice` from flat ``values`` (``prefix`` + ``method`` and fields; missing ones: defaults).
    Values of other methods' fields are ignored. ValueError for an unknown method or a bad value."""
    prefix = f"{stage}." if prefix is None else prefix
    values = values or {}
    name = values.get(prefix + METHOD_KEY, default_method(stage))
    m = get(stage, str(name))
    return Choice(stage, m.name, settings.from_parameters(m.config, values, prefix))


def parse_overrides(items: Iterable[str]) -> dict[str, dict[str, Any]]:
    """``['view_alignment.method=depth,grasp_detection.top_k=3', ...]`` -> {stage: {field: value}}, each value
    parsed as its setting's type. ValueError names an unknown stage, field or method, or a bad value."""
    out: dict[str, dict[str, Any]] = {}
    for spec in items:
        for item in (s.strip() for s in spec.split(",")):
            if not item or item == "default":
                continue
            key, sep, text = item.partition("=")
            stage, dot, field = key.strip().partition(".")
            if not sep or not dot:
                raise ValueError(f"bad method item {item!r}: expected STAGE.FIELD=VALUE (stages: {', '.join(STAGES)})")
            _check_stage(stage)
            infos = {i.name: i for i in stage_settings(stage, prefix="")}
            if field not in infos:
                raise ValueError(f"{stage} has no setting {field!r}; settings: {', '.join(infos)}")
            out.setdefault(stage, {})[field] = settings.parse_value(infos[field], text)
    for stage, values in out.items():
        choice(stage, values, prefix="")  # the whole set must make a valid config
    return out


def describe(stages: Iterable[str] | None = None) -> dict[str, Any]:
    """{stage: {method: {field: {'type', 'default', 'help', 'choices'}}}} (``graspseg-methods --json``)."""
    return {stage: {name: {i.name: {"type": i.type_name, "default": settings.parameter_defaults([i])[i.name],
                                    "help": i.help, "choices": list(i.choices) if i.choices else None}
                           for i in m.settings()}
                    for name, m in methods(stage).items()}
            for stage in (stages or STAGES)}
