"""What a node's parameters are made of: the stages it runs and its own configs, with this node's defaults.

A node that runs stage S has the parameters ``S.method`` and ``S.FIELD`` (`registry.stage_settings`); each of its
own config classes adds its fields under a prefix ('' = top level). ``defaults`` changes a default for this node
only (the one place where a node differs from the method's default). The rclpy node declares `NodeSettings.infos`,
config/*.yaml is written from them (scripts/config_files.py) and docs tables come from `markdown_table`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from graspseg_ros import registry, settings
from graspseg_ros.settings import SettingInfo


@dataclass(frozen=True)
class NodeSettings:
    """``stages``: the registry stages the node runs; ``configs``: prefix -> config class of the node's own
    settings; ``defaults``: flat name -> this node's default where it differs from the config's."""

    stages: tuple[str, ...] = ()
    configs: Mapping[str, type] = field(default_factory=dict)
    defaults: Mapping[str, Any] = field(default_factory=dict)

    def infos(self) -> list[SettingInfo]:
        out: list[SettingInfo] = []
        for stage in self.stages:
            out.extend(registry.stage_settings(stage))
        for prefix, cls in self.configs.items():
            out.extend(settings.settings_of(cls, prefix))
        names = [i.name for i in out]
        if len(set(names)) != len(names):
            raise TypeError(f"node settings with one name twice: {sorted({n for n in names if names.count(n) > 1})}")
        unknown = set(self.defaults) - set(names)
        if unknown:
            raise TypeError(f"defaults for settings the node does not have: {sorted(unknown)}")
        return [dataclasses.replace(i, default=self._default(i)) if i.name in self.defaults else i for i in out]

    def _default(self, info: SettingInfo) -> Any:
        value = self.defaults[info.name]
        return tuple(value) if isinstance(value, list) else value

    def parameter_defaults(self) -> dict[str, Any]:
        return settings.parameter_defaults(self.infos())

    def choice(self, stage: str, values: Mapping[str, Any]) -> registry.Choice:
        """The `registry.Choice` of ``stage`` from the node's parameter values."""
        if stage not in self.stages:
            raise ValueError(f"the node does not run stage {stage!r}")
        return registry.choice(stage, {**self._stage_defaults(stage), **values})

    def config(self, prefix: str, values: Mapping[str, Any]) -> Any:
        """The node's own config under ``prefix`` from its parameter values."""
        cls = self.configs[prefix]
        own = {k: v for k, v in self.defaults.items() if k.startswith(prefix)}
        return settings.from_parameters(cls, {**own, **values}, prefix)

    def _stage_defaults(self, stage: str) -> dict[str, Any]:
        return {k: v for k, v in self.defaults.items() if k.startswith(f"{stage}.")}
