"""Parameter checks shared by the safety layer's constructors."""

from __future__ import annotations

import math

from manway.errors import ConfigError


def positive(owner: str, name: str, value: object) -> float:
    """``value`` as a float if it is a positive finite number (not a bool), else ConfigError
    naming ``owner.name`` and the value."""
    try:
        number = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and number > 0.0):
        raise ConfigError(f"{owner}.{name} must be positive and finite. Got {value!r}")
    return number
