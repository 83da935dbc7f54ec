"""One campaign scenario run: its kind's experiment on a plant with the scenario's physics and
pushes, through :func:`manway.experiments.run` (so its metrics.json is an ordinary run's)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from manway.errors import ConfigError
from manway.experiments import run
from manway.experiments.approach import ApproachConfig
from manway.experiments.approach_run import ApproachRun, run_approach
from manway.experiments.column import ColumnMissionConfig, run_column
from manway.experiments.descent import DescentConfig, run_descent
from manway.experiments.result import RunResult
from manway.geometry import Manway
from manway.sim.physics import DisturbedPlant, PhysicsConfig, Push, apply_physics
from manway.world import build_scene, manway_column

__all__ = [
    "KINDS",
    "KIND_KEYS",
    "KindKeys",
    "PlantPerturbation",
    "approach_of",
    "foothold_clearance_m",
    "run_perturbed",
]


@dataclass(frozen=True)
class KindKeys:
    """Where a kind's file keeps what a scenario draws: ``manway`` and ``start``, the tables of
    the manway the robot walks to first and of its start; ``walk``, the prefix of its walks'
    ``sensing`` and ``output`` tables; ``spacing``, the key of its trays' spacing (None: the
    file has none, the plant's column alone is drawn and the plans follow it)."""

    manway: str
    start: str
    walk: str
    spacing: str | None = None


#: The experiment kinds a campaign can run (each on a plant the campaign perturbs), and where
#: each one's file keeps what is drawn. The column mission's draws move its top tray's manway
#: and its start; its lower trays stay where the file puts them.
KIND_KEYS = {
    "approach": KindKeys("manway", "start", ""),
    "descent": KindKeys("approach.manway", "approach.start", "approach."),
    "column": KindKeys("trays[0].manway", "start", "walk.", "spacing_m"),
}
KINDS = tuple(KIND_KEYS)


@dataclass(frozen=True)
class PlantPerturbation:
    """What a scenario changes in the plant and not in the experiment file: its physics, its
    pushes and the tray spacing (the column's, m)."""

    physics: PhysicsConfig
    pushes: tuple[Push, ...]
    spacing_m: float


def foothold_clearance_m(manway: Manway, feet_xy_world: np.ndarray) -> float:
    """The least signed distance from a foot centre to the manway's rectangle, m (> 0: on the
    tray; < 0: over the hole). For local offsets d = |p_local| - half size:
    ||max(d, 0)|| outside, max(d) inside."""
    if len(feet_xy_world) == 0:
        return math.nan
    local = np.abs(manway.to_local(np.asarray(feet_xy_world, dtype=float)))
    d = local - 0.5 * np.array([manway.size_x, manway.size_y])
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    signed = np.where(np.all(d <= 0.0, axis=1), np.max(d, axis=1), outside)
    return float(np.min(signed))


def approach_of(config: Any) -> ApproachConfig:
    """The approach a config of a kind in :data:`KINDS` walks (the main job's first stage; the
    column mission's template of every walk)."""
    if config.experiment == "column":
        return config.walk
    return config if config.experiment == "approach" else config.approach


def _perturbed_plant(approach: ApproachConfig, perturbation: PlantPerturbation) -> DisturbedPlant:
    """The approach's column at the scenario's spacing (only the lower tray moves), the
    physics applied to the compiled scene, the pushes in the plant."""
    column = manway_column(
        approach.manway.manway(),
        approach.start.position_m,
        approach.start.yaw_rad,
        spacing_m=perturbation.spacing_m,
    )
    model = build_scene(column)
    apply_physics(model, perturbation.physics)
    return DisturbedPlant(model, column, pushes=perturbation.pushes)


def _scored(result: RunResult, walks: Sequence[ApproachRun], plant: DisturbedPlant) -> RunResult:
    """The run with the campaign's own figures: the least clearance of every touchdown of its
    walks (each approach, back-off and, in a column, walk across a tray) to the manway that walk
    went by, the pushes applied."""
    metrics = dict(result.metrics)
    clearances = [
        foothold_clearance_m(
            walk.mission.manway,
            np.array([td[2][:2] for td in walk.scorer.touchdowns]).reshape(-1, 2),
        )
        for walk in walks
        if walk.scorer.touchdowns
    ]
    metrics["min_foothold_clearance_m"] = min(clearances, default=math.nan)
    metrics["pushes_applied"] = len(plant.applied)
    success = bool(metrics["success"])
    reason = "" if success else _approach_reason(metrics)
    return dataclasses.replace(result, metrics=metrics, failure_reason=reason)


def _approach(
    config: ApproachConfig, out_dir: Path | None, progress: bool, perturbation: PlantPerturbation
) -> RunResult:
    """Experiment 2 on the perturbed plant."""
    plant = _perturbed_plant(config, perturbation)
    result = run_approach(config, out_dir, progress, plant=plant)
    return _scored(result, (result.details,), plant)


def _descent(
    config: DescentConfig, out_dir: Path | None, progress: bool, perturbation: PlantPerturbation
) -> RunResult:
    """The main job on the perturbed plant, with the transition plans of its spacing."""
    plant = _perturbed_plant(config.approach, perturbation)
    result = run_descent(config, out_dir, progress, plant=plant)
    return _scored(result, result.details.get("walks", ()), plant)


def _column(
    config: ColumnMissionConfig,
    out_dir: Path | None,
    progress: bool,
    perturbation: PlantPerturbation,
) -> RunResult:
    """The column mission on the perturbed plant: the file's column (its spacing is the
    scenario's, set as ``spacing_m``, so the plans are that spacing's), the physics, the pushes."""
    column = config.column()
    if abs(column.spacing_m - perturbation.spacing_m) > 1e-9:
        raise ConfigError(
            f"the scenario's trays are {perturbation.spacing_m} m apart, its column file's "
            f"{column.spacing_m} m: set spacing_m to the scenario's"
        )
    model = build_scene(column)
    apply_physics(model, perturbation.physics)
    plant = DisturbedPlant(model, column, pushes=perturbation.pushes)
    result = run_column(config, out_dir, progress, plant=plant)
    return _scored(result, result.details.get("walks", ()), plant)


def _approach_reason(metrics: dict[str, Any]) -> str:
    """The approach's own failure code and detail, as ``manway run`` reports them; from its
    stop metrics where it gives none."""
    failure = metrics.get("failure_reason")
    if isinstance(failure, dict):
        return f"{failure.get('code')}: {failure.get('detail')}"
    if failure:
        return str(failure)
    if metrics.get("stopped_by_filter"):
        return str(metrics["stopped_by_filter"])
    if metrics.get("fell"):
        return f"fell: {metrics.get('fall_reason')}"
    return "did not reach the goal within mission.timeout_s"


_RUNNERS: dict[str, Callable[..., RunResult]] = {
    "approach": _approach,
    "descent": _descent,
    "column": _column,
}


def run_perturbed(
    config: Any, perturbation: PlantPerturbation, out_dir: Path, progress: bool = False
) -> RunResult:
    """Run ``config`` (an experiment config of a kind in :data:`KINDS`) on the perturbed plant,
    writing ``out_dir``/metrics.json as :func:`manway.experiments.run` does."""
    kind = config.experiment
    if kind not in _RUNNERS:
        raise ConfigError(f"campaign.kind must be one of {', '.join(KINDS)}. Got {kind!r}")
    runner = _RUNNERS[kind]

    def perturbed(config: Any, out_dir: Path | None, progress: bool) -> RunResult:
        return runner(config, out_dir, progress, perturbation)

    return run(config, out_dir, progress, runner=perturbed)
