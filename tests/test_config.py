"""Experiment files: schema validation and --set overrides name the bad field."""

from dataclasses import dataclass, field
from typing import ClassVar

import pytest

from manway.config import apply_overrides, from_dict, parse_override, read_toml, to_dict
from manway.errors import ConfigError, RenamedKeyError
from manway.geometry import Manway


@dataclass(frozen=True)
class _Inner:
    RENAMED: ClassVar[dict[str, str]] = {"heading": "yaw", "label": "../name"}

    center: tuple[float, float] = (0.5, 0.0)
    yaw: float = 0.0

    def __post_init__(self):
        if abs(self.yaw) > 10:
            raise ValueError(f"inner.yaw must be within +-10. Got {self.yaw}")


@dataclass(frozen=True)
class _Schema:
    inner: _Inner = field(default_factory=_Inner)
    enabled: bool = True
    count: int = 3
    name: str = "x"


@dataclass(frozen=True)
class _WithManway:
    manway: Manway = field(default_factory=Manway)


def _load(path, overrides=()):
    return from_dict(_Schema, apply_overrides(read_toml(path), list(overrides)))


def test_defaults_and_round_trip(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text("enabled = false\n[inner]\ncenter = [0.6, 0.1]\n")
    cfg = _load(path)
    assert cfg == _Schema(inner=_Inner(center=(0.6, 0.1)), enabled=False)
    assert from_dict(_Schema, to_dict(cfg)) == cfg


def test_overrides_are_toml_values(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text('name = "y"\n')
    cfg = _load(path, ["inner.center=[0.7,-0.2]", "enabled=false", "inner.yaw=1"])
    assert cfg.inner.center == (0.7, -0.2) and cfg.enabled is False and cfg.inner.yaw == 1.0
    assert parse_override("name='abc'") == (["name"], "abc")
    assert apply_overrides({"a": {"b": 1}}, ["a.b=2"]) == {"a": {"b": 2}}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"inner": {"center": [0.5]}}, r"inner\.center must have 2 entries"),
        ({"inner": {"center": ["a", 0]}}, r"inner\.center\[0\] must be a number"),
        ({"inner": {"colour": 1}}, r"unknown key inner\.colour"),
        ({"enabled": "yes"}, r"enabled must be true or false. Got 'yes'"),
        ({"enabled": 1}, r"enabled must be true or false. Got 1"),
        ({"count": 2.5}, r"count must be an integer"),
        ({"count": True}, r"count must be an integer"),
        ({"inner": {"yaw": True}}, r"inner\.yaw must be a number"),
        ({"inner": {"yaw": 20.0}}, r"inner.yaw must be within"),
        ({"inner": 3}, r"inner must be a table"),
        ({"inner": {"yaw": float("nan")}}, r"inner\.yaw must be finite"),
    ],
)
def test_bad_values_name_the_field(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(_Schema, data)


def test_renamed_keys_name_the_new_key():
    with pytest.raises(RenamedKeyError, match=r"key inner\.heading was renamed to inner\.yaw"):
        from_dict(_Schema, {"inner": {"heading": 1.0}})
    with pytest.raises(RenamedKeyError, match=r"key inner\.label was renamed to name"):
        from_dict(_Schema, {"inner": {"label": "a"}})


def test_a_geometry_error_becomes_a_config_error_naming_the_field():
    with pytest.raises(ConfigError, match=r"manway\.size_x must be > 0"):
        from_dict(_WithManway, {"manway": {"size_x": -1.0}})


@pytest.mark.parametrize("text", ["novalue", "=3", "a=[1,", "a=yes"])
def test_bad_overrides(text):
    with pytest.raises(ConfigError):
        parse_override(text)


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        read_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[inner\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_toml(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text("# nothing\n")
    with pytest.raises(ConfigError, match="is empty"):
        read_toml(empty)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="UTF-8"):
        read_toml(binary)


@dataclass(frozen=True)
class _Many:
    inners: tuple[_Inner, ...] = (_Inner(), _Inner(yaw=1.0))


def test_arrays_of_tables_load_round_trip_and_take_indexed_overrides():
    data = {"inners": [{"center": [0.1, 0.2]}, {"yaw": 2.0}]}
    cfg = from_dict(_Many, data)
    assert cfg.inners == (_Inner(center=(0.1, 0.2)), _Inner(yaw=2.0))
    assert to_dict(cfg) == {
        "inners": [{"center": [0.1, 0.2], "yaw": 0.0}, to_dict(_Inner(yaw=2.0))]
    }
    assert from_dict(_Many, to_dict(cfg)) == cfg
    moved = apply_overrides(data, ["inners[1].center=[0.3,0.4]", "inners[-2].yaw=3"])
    assert from_dict(_Many, moved).inners == (
        _Inner(center=(0.1, 0.2), yaw=3.0),
        _Inner(center=(0.3, 0.4), yaw=2.0),
    )
    # The override copied the tables it changed: the original is as it was.
    assert data["inners"][1] == {"yaw": 2.0}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("inners[2].yaw=1", r"inners has no entry \[2\]"),
        ("count[0].yaw=1", r"count has no entry \[0\]"),
        ("inners[x].yaw=1", r"must look like name\[index\]"),
        ("inners[0]=1", r"set a key of inners\[0\]"),
    ],
)
def test_bad_indexed_overrides_name_the_key(text, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides({"inners": [{}, {}], "count": 3}, [text])
