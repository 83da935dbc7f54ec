"""The experiments: one module per kind, behind one registry, all returning a RunResult.

Typical use::

    from manway.experiments import load_experiment, run
    config = load_experiment("experiments/approach.toml", ["manway.center_m=[0.6,0.1]"])
    result = run(config, out_dir=Path("out/approach"))   # RunResult: success, metrics, files

An experiment file names its kind in its ``experiment`` key; :data:`EXPERIMENTS` maps each
kind to its schema (a frozen dataclass tree, validated on load) and its run function.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from manway.config import apply_overrides, from_dict, read_toml, to_dict
from manway.errors import ConfigError
from manway.experiments.approach import ApproachConfig
from manway.experiments.approach_run import run_approach
from manway.experiments.column import ColumnMissionConfig, run_column
from manway.experiments.descent import DescentConfig, run_descent
from manway.experiments.result import RunResult, write_json
from manway.experiments.transition import TransitionRunConfig, run_transition
from manway.experiments.walk import WalkConfig, run_walk
from manway.sim.run_log import REPLAY_FILE

__all__ = [
    "EXPERIMENTS",
    "OUTPUTS",
    "ExperimentKind",
    "RunResult",
    "load_experiment",
    "prepare_out_dir",
    "run",
]


@dataclass(frozen=True)
class ExperimentKind:
    """schema: the experiment file's dataclass; run(config, out_dir, progress) -> RunResult."""

    schema: type
    run: Callable[[Any, Path | None, bool], RunResult]


EXPERIMENTS: dict[str, ExperimentKind] = {
    "approach": ExperimentKind(ApproachConfig, run_approach),
    "column": ExperimentKind(ColumnMissionConfig, run_column),
    "descent": ExperimentKind(DescentConfig, run_descent),
    "transition": ExperimentKind(TransitionRunConfig, run_transition),
    "walk": ExperimentKind(WalkConfig, run_walk),
}


def load_experiment(path: Path | str, overrides: list[str] | tuple[str, ...] = ()) -> Any:
    """The experiment file with ``key=value`` overrides applied, as its kind's validated
    config (ConfigError names the key)."""
    data = apply_overrides(read_toml(path), list(overrides))
    kind = data.get("experiment")
    if kind not in EXPERIMENTS:
        known = ", ".join(sorted(EXPERIMENTS))
        raise ConfigError(f"{path}: experiment must be one of {known}. Got {kind!r}")
    return from_dict(EXPERIMENTS[kind].schema, data)


#: The files a run writes into its output directory (and so clears before it starts).
OUTPUTS = (
    "metrics.json",
    "fig8.png",
    "fig6.png",
    "fig6_up.png",
    "column.png",
    "walk.png",
    "estimation.png",
    REPLAY_FILE,
    "run.mp4",
)


def prepare_out_dir(out_dir: Path) -> None:
    """Make ``out_dir`` ready for a run: create it, or clear the outputs of an earlier run in
    it. A non-empty directory that holds no earlier run's metrics.json is refused
    (ConfigError): a run never deletes files it did not write."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} exists and is not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not _is_run_dir(out_dir):
            raise ConfigError(
                f"--out {out_dir} is a non-empty directory that holds no earlier run: "
                f"choose an empty or new directory"
            )
        for name in OUTPUTS:
            (out_dir / name).unlink(missing_ok=True)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_dir} cannot be created: {exc}") from None
    if not os.access(out_dir, os.W_OK):
        raise ConfigError(f"--out {out_dir} is not writable")


def _is_run_dir(out_dir: Path) -> bool:
    try:
        record = json.loads((out_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and "status" in record and "experiment" in record


def run(
    config: Any,
    out_dir: Path | None = None,
    progress: bool = False,
    runner: Callable[[Any, Path | None, bool], RunResult] | None = None,
) -> RunResult:
    """Run a loaded config with ``runner`` (default: its kind's run function; a campaign
    passes one that perturbs the plant). With ``out_dir`` (see :func:`prepare_out_dir`),
    metrics.json is written first with ``status = "running"``, and last (atomically) with
    ``"done"``, the metrics, the verdict and the configuration; or, if the run raised, with
    ``"crashed"`` and the error. A metrics.json that says ``"done"`` is always this run's."""
    kind = config.experiment
    runner = EXPERIMENTS[kind].run if runner is None else runner
    if out_dir is None:
        return runner(config, None, progress)
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir)
    base = {"experiment": kind, "config": to_dict(config)}
    write_json(out_dir / "metrics.json", {"status": "running", **base})
    try:
        result = runner(config, out_dir, progress)
    except BaseException as exc:
        error = f"{type(exc).__name__}: {exc}"
        write_json(out_dir / "metrics.json", {"status": "crashed", "error": error, **base})
        raise
    # The run's own structured reason (code and sentence) where it gives one.
    reason = None if result.success else {"code": "failed", "detail": result.failure_reason}
    record = {
        "status": "done",
        "failure_reason": reason,
        **result.metrics,
        "success": result.success,
        **base,
    }
    write_json(out_dir / "metrics.json", record)
    return result
