"""Typed settings: flattening, parameter values in and out, command-line values, YAML and docs tables."""
from __future__ import annotations

from dataclasses import dataclass

import pytest
import yaml

from graspseg_ros import settings
from graspseg_ros.node_settings import NodeSettings
from graspseg_ros.settings import setting


@dataclass(frozen=True)
class Inner:
    width_m: float = setting(0.08, "opening")
    names: tuple[str, ...] = setting(["a", "b"], "some names")


@dataclass(frozen=True)
class Outer:
    mode: str = setting("fast", "how", choices=("fast", "slow"))
    count: int = setting(3, "how many")
    enabled: bool = setting(True, "on or off")
    offsets_m: tuple[float, ...] = setting([], "offsets")
    inner: Inner = Inner()

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError(f"count must be >= 0, got {self.count}")


def test_nested_configs_flatten_with_dots_in_declaration_order():
    infos = settings.settings_of(Outer)
    assert [i.name for i in infos] == ["mode", "count", "enabled", "offsets_m", "inner.width_m", "inner.names"]
    assert infos[0].choices == ("fast", "slow") and infos[4].default == 0.08
    assert infos[5].type_name == "list[str]" and infos[5].default == ("a", "b")


def test_parameters_round_trip_and_missing_keys_keep_defaults():
    config = settings.from_parameters(Outer, {"x.count": 5, "x.inner.width_m": 1, "x.offsets_m": [0.1, 2]}, "x.")
    assert config == Outer(count=5, offsets_m=(0.1, 2.0), inner=Inner(width_m=1.0))
    assert isinstance(config.inner.width_m, float)
    assert settings.from_parameters(Outer, settings.to_parameters(config)) == config
    assert settings.to_parameters(Outer())["inner.names"] == ["a", "b"]


@pytest.mark.parametrize("values, message", [
    ({"mode": "medium"}, "mode must be one of"),
    ({"count": "3"}, "count: expected int"),
    ({"count": 2.5}, "count: expected int"),
    ({"enabled": 1}, "enabled: expected bool"),
    ({"offsets_m": "0.1"}, "offsets_m: expected a list"),
    ({"count": -1}, "count must be >= 0"),
])
def test_bad_values_name_the_setting(values, message):
    with pytest.raises(ValueError, match=message):
        settings.from_parameters(Outer, values)


def test_command_line_values_take_the_setting_type():
    infos = {i.name: i for i in settings.settings_of(Outer)}
    assert settings.parse_value(infos["enabled"], "off") is False
    assert settings.parse_value(infos["count"], " 7 ") == 7
    assert settings.parse_value(infos["offsets_m"], "[0.1, -0.2]") == (0.1, -0.2)
    assert settings.parse_value(infos["offsets_m"], "0.1;0.3") == (0.1, 0.3)
    assert settings.parse_value(infos["offsets_m"], "[]") == ()
    with pytest.raises(ValueError, match="mode must be one of"):
        settings.parse_value(infos["mode"], "medium")
    with pytest.raises(ValueError, match="not a int"):
        settings.parse_value(infos["count"], "many")


def test_yaml_lines_nest_dotted_names_and_parse_back_to_the_values():
    infos = settings.settings_of(Outer)
    values = settings.parameter_defaults(infos)
    text = "\n".join(["root:"] + settings.yaml_lines(values, {i.name: i for i in infos}, indent=2))
    parsed = yaml.safe_load(text)["root"]
    assert parsed["inner"] == {"width_m": 0.08, "names": ["a", "b"]}
    assert parsed["mode"] == "fast" and parsed["offsets_m"] == [] and parsed["enabled"] is True
    assert "# how (fast | slow)" in text


def test_yaml_quotes_strings_yaml_would_read_as_other_types():
    for value in ["", "on", "no", "true", "null", "1e3", "12", "a: b", "#x", "path/to.pt"]:
        info = settings.SettingInfo("s", str, None, value, "text", None)
        text = "\n".join(["root:"] + settings.yaml_lines({"s": value}, {"s": info}, indent=2))
        assert yaml.safe_load(text)["root"]["s"] == value


def test_markdown_table_lists_every_setting_with_its_default():
    table = settings.markdown_table(settings.settings_of(Outer))
    assert table.count("\n") == 2 + 5
    assert "| `inner.width_m` | float | `0.08` | opening |" in table
    assert "One of `fast`, `slow`." in table


def test_describe_names_what_differs_from_the_defaults():
    assert settings.describe("m", Outer()) == "m"
    assert settings.describe("m", Outer(count=4)) == "m (count=4)"


def test_node_settings_apply_the_nodes_own_defaults():
    node = NodeSettings(configs={"": Outer}, defaults={"count": 9})
    assert node.parameter_defaults()["count"] == 9
    assert node.config("", {}).count == 9 and node.config("", {"count": 1}).count == 1
    with pytest.raises(TypeError, match="does not have"):
        NodeSettings(configs={"": Outer}, defaults={"nope": 1}).infos()
    with pytest.raises(TypeError, match="one name twice"):
        NodeSettings(configs={"": Outer, "inner.": Inner}).infos()


def test_a_field_without_a_help_line_is_refused():
    @dataclass(frozen=True)
    class Bare:
        x: int = 1

    with pytest.raises(TypeError, match="no help line"):
        settings.settings_of(Bare)
