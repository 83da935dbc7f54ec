"""What every experiment returns, and how its metrics are written."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RunResult", "deadline_metrics", "failure", "write_json"]

#: The controller's period: a tick that takes longer misses its deadline, s.
DEADLINE_S = 1e-3


@dataclass(frozen=True)
class RunResult:
    """kind: the experiment kind; success: the run's own verdict; metrics: its figures of merit
    (plain JSON types); figures, video: the files written (empty without an output directory);
    failure_reason: one sentence, empty on success."""

    kind: str
    success: bool
    metrics: dict[str, Any]
    figures: tuple[Path, ...] = ()
    video: Path | None = None
    failure_reason: str = ""
    details: Any = field(default=None, compare=False, repr=False)


def failure(code: str, detail: str) -> dict[str, str]:
    """A stage's ``failure_reason`` in metrics.json: one short code and one sentence."""
    return {"code": code, "detail": detail}


def deadline_metrics(tick_s: np.ndarray) -> dict[str, float | int]:
    """The robot's tick (its observation and its policy step, :attr:`LoopResult.tick_s`):
    p50, p99, max (ms) and the ticks over 1 ms."""
    tick_ms = 1e3 * np.asarray(tick_s, dtype=float)
    if tick_ms.size == 0:
        return {
            "controller_tick_p50_ms": math.nan,
            "controller_tick_p99_ms": math.nan,
            "controller_tick_max_ms": math.nan,
            "deadline_misses": 0,
        }
    return {
        "controller_tick_p50_ms": float(np.percentile(tick_ms, 50)),
        "controller_tick_p99_ms": float(np.percentile(tick_ms, 99)),
        "controller_tick_max_ms": float(tick_ms.max()),
        "deadline_misses": int(np.sum(tick_ms > 1e3 * DEADLINE_S)),
    }


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as strict JSON (NaN and inf become null), atomically: a temporary file in
    the same directory, then a rename, so a reader never sees half a file."""
    text = json.dumps(_strict(data), indent=2, allow_nan=False)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _strict(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    if isinstance(value, np.ndarray):
        return _strict(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
