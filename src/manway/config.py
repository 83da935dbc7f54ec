"""Experiment files: TOML into frozen dataclasses, validated on load, with ``--set`` overrides.

A schema is a tree of frozen dataclasses whose fields are bool, int, float, str, fixed-length
tuples of floats, or nested dataclasses. :func:`load` walks a TOML table along the schema and
raises :class:`~manway.errors.ConfigError` naming the dotted key and the value at the first
unknown key, wrong type or value the dataclass's own ``__post_init__`` rejects. A schema that
renamed a key lists it in a class attribute ``RENAMED = {"old": "new"}`` (a ``ClassVar``): the
old key then gives :class:`~manway.errors.RenamedKeyError` naming the new one (``"../t.new"``
for a key that moved to the sibling table ``t``).
An override ``key=value`` parses ``value`` as a TOML value (``--set manway.center=[0.6,0.1]``,
``--set safety.filter=false``) and replaces that key before validation.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from manway.errors import ConfigError, ManwayError, RenamedKeyError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["apply_overrides", "from_dict", "parse_override", "read_toml", "to_dict"]

T = TypeVar("T", bound="DataclassInstance")


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> (["a", "b"], value parsed as TOML)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override must look like key=value. Got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"override {key}: {raw!r} is not a TOML value ({exc})") from None
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """A copy of ``data`` with each ``key=value`` override set (keys must exist in the schema,
    which :func:`from_dict` checks). A part ``name[i]`` of a key is entry i of the array of
    tables ``name`` (``--set trays[1].manway.center_m=[0.5,-0.6]``), which must exist."""
    out = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        key = ".".join(path)
        node = out
        for part in path[:-1]:
            name, index = _indexed(part, key)
            child = node.setdefault(name, {})
            if index is not None:
                if not isinstance(child, list) or not -len(child) <= index < len(child):
                    raise ConfigError(f"override {key}: {name} has no entry [{index}]")
                child = child[index]
            if not isinstance(child, dict):
                raise ConfigError(f"override {key}: {part} is not a table")
            node = child
        name, index = _indexed(path[-1], key)
        if index is not None:
            raise ConfigError(f"override {key}: set a key of {path[-1]}, or the whole {name}")
        node[name] = value
    return out


def _indexed(part: str, key: str) -> tuple[str, int | None]:
    """``"name[3]"`` -> ("name", 3); ``"name"`` -> ("name", None)."""
    name, bracket, rest = part.partition("[")
    if not bracket:
        return part, None
    if not rest.endswith("]") or not rest[:-1].lstrip("-").isdigit():
        raise ConfigError(f"override {key}: {part!r} must look like name[index]")
    return name, int(rest[:-1])


def _deep_copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def read_toml(path: Path | str) -> dict:
    """An experiment file's TOML table; ConfigError for a missing, unreadable, non-UTF-8,
    malformed or empty file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"experiment file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {path} as a UTF-8 text file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    if not data:
        raise ConfigError(f"{path} is empty: it needs at least experiment = <kind>")
    return data


def from_dict(schema: type[T], data: dict, prefix: str = "") -> T:
    """Build ``schema`` from a nested dict; missing keys take the dataclass defaults."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a table. Got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(schema)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        name = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        renamed = getattr(schema, "RENAMED", {}).get(unknown[0])
        if renamed is not None:
            # "../x.y" names a key of the parent table (a parameter that moved to a sibling).
            base = prefix.rpartition(".")[0] if renamed.startswith("../") else prefix
            renamed = renamed.removeprefix("../")
            new = f"{base}.{renamed}" if base else renamed
            raise RenamedKeyError(f"key {name} was renamed to {new}")
        raise ConfigError(f"unknown key {name} (known: {', '.join(sorted(fields))})")
    hints = typing.get_type_hints(schema)
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], value, key)
    try:
        return schema(**kwargs)
    except ConfigError:
        raise
    except (ManwayError, ValueError, TypeError) as exc:
        raise ConfigError(f"{prefix or 'config'}: {exc}") from None


def _convert(hint: Any, value: Any, key: str) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return from_dict(hint, value, key)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(options[0], value, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false. Got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer. Got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number. Got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite. Got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string. Got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{key} must be an array. Got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} entries. Got {value!r}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{key}[{i}]") for i, (a, v) in pairs)
    raise TypeError(f"unsupported schema type {hint!r} for {key}")


def to_dict(config: Any) -> dict:
    """A dataclass tree as a plain dict (tuples as lists, a tuple of dataclasses as a list of
    dicts), e.g. to record it with results."""
    return {f.name: _plain(getattr(config, f.name)) for f in dataclasses.fields(config)}


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_dict(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value
