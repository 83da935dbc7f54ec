"""Fuzzing the experiment schemas: any table either loads or is refused with a ConfigError.

Tables are built from each kind's schema: right and wrong types, NaN, huge and negative
numbers, unknown and renamed keys, nested tables where a value belongs and the reverse. A few
valid random walks with tiny durations also run end to end.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from manway.config import from_dict
from manway.controller import ControllerConfig
from manway.errors import ConfigError
from manway.experiments import EXPERIMENTS, descent, run
from manway.experiments.result import RunResult
from manway.geometry import TRAY_SPACING_M
from manway.locomotion.crawl import turn_rate_limit_radps
from manway.locomotion.leg_ik import LegGeometry
from manway.transition import library

#: Any TOML-like value (and None, which TOML has not but a caller's dict may).
GARBAGE = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e300, -1e300, math.nan, math.inf, "", "nan", "1.0"]),
    st.text(max_size=4),
    st.none(),
    st.lists(st.one_of(st.integers(), st.floats(), st.text(max_size=2)), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _plausible(hint: Any, default: Any) -> st.SearchStrategy[Any]:
    """Values of the right type for ``hint``, near and far from ``default``."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return _plausible(options[0], default)
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.one_of(st.integers(-3, 50), st.integers())
    if hint is float:
        near = [default * k for k in (0.5, 1.0, 2.0, -1.0)] if isinstance(default, float) else []
        return st.one_of(st.floats(), st.sampled_from([0.0, 1e-9, 1e9, *near]))
    if hint is str:
        return st.one_of(st.text(max_size=8), st.sampled_from([default] if default else [""]))
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(_plausible(args[0], None), max_size=4)
        return st.tuples(*(_plausible(a, None) for a in args)).map(list)
    return GARBAGE


@st.composite
def tables(draw: st.DrawFn, schema: type, depth: int = 0) -> dict[str, Any]:
    """A table for ``schema``: some of its keys with plausible or garbage values, sometimes an
    unknown or a renamed key."""
    hints = typing.get_type_hints(schema)
    fields = [f for f in dataclasses.fields(schema) if f.init]
    chosen = draw(st.lists(st.sampled_from(fields), unique=True, max_size=4)) if fields else []
    table: dict[str, Any] = {}
    for f in chosen:
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint) and depth < 3:
            table[f.name] = draw(st.one_of(tables(hint, depth + 1), GARBAGE))
        else:
            default = f.default if f.default is not dataclasses.MISSING else None
            table[f.name] = draw(st.one_of(_plausible(hint, default), GARBAGE))
    renamed = list(getattr(schema, "RENAMED", {}))
    if renamed and draw(st.integers(0, 4)) == 0:
        table[draw(st.sampled_from(renamed))] = draw(GARBAGE)
    if draw(st.integers(0, 6)) == 0:
        table[draw(st.text(min_size=1, max_size=6))] = draw(GARBAGE)
    return table


@pytest.mark.parametrize("kind", sorted(EXPERIMENTS))
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_table_loads_or_is_a_config_error(kind: str, data) -> None:
    schema = EXPERIMENTS[kind].schema
    table = data.draw(tables(schema))
    if data.draw(st.booleans()):
        table["experiment"] = kind
    try:
        # A valid spacing without a shipped plan is solved when a column file loads (1-2 min
        # a plan, tests/transition and the campaign's plan library test that): here the
        # solve stands refused, so that a draw of one costs nothing.
        with mock.patch.object(descent, "plan_for_spacing", side_effect=_no_solve):
            config = from_dict(schema, table)
    except ConfigError:
        return
    assert isinstance(config, schema)


def _no_solve(direction: str, spacing_m: float, tray_above: bool = False):
    """The library's plan at the shipped spacing (shipped, at the top and below it); a
    ConfigError at any other, where it would be solved."""
    if abs(spacing_m - TRAY_SPACING_M) > 1e-9:
        raise ConfigError(f"spacing_m = {spacing_m}: its plans would be solved")
    return library.plan_for_spacing(direction, spacing_m, tray_above=tray_above)


@settings(
    max_examples=4,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    gait=st.sampled_from(["trot", "crawl"]),
    vx=st.floats(-1.0, 1.0),
    vy=st.floats(-1.0, 1.0),
    wz=st.floats(-1.0, 1.0),
    duration=st.floats(0.005, 0.03),
)
def test_valid_random_walks_run_to_a_result(tmp_path: Path, gait, vx, vy, wz, duration) -> None:
    # Fractions of the gait's own limits: every drawn command is one the gait accepts (its
    # planar limit is a disc, or for the crawl an ellipse: a square's corner lies outside).
    limits = getattr(ControllerConfig(), gait)
    lateral = limits.max_lateral_speed_mps if gait == "crawl" else limits.max_speed_mps
    inside = max(1.0, math.hypot(vx, vy))
    vx, vy = vx / inside * limits.max_speed_mps, vy / inside * lateral
    turn = limits.max_yaw_rate_radps
    if gait == "crawl":
        turn = turn_rate_limit_radps(limits, LegGeometry())
    wz *= turn
    table = {
        "experiment": "walk",
        "gait": gait,
        "vx_mps": vx,
        "vy_mps": vy,
        "wz_radps": wz,
        "duration_s": duration,
        "output": {"video": False},
    }
    config = from_dict(EXPERIMENTS["walk"].schema, table)
    out = tmp_path / f"run_{gait}_{vx:.3f}_{duration:.4f}"
    result = run(config, out)
    assert isinstance(result, RunResult)
    assert (out / "metrics.json").is_file()
