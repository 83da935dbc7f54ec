"""One campaign scenario run: its kind's experiment on a plant with the scenario's physics and
pushes, through :func:`manway.experiments.run` (so its metrics.json is an ordinary run's)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from manway.errors import ConfigError
from manway.experiments import run
from manway.experiments.approach import ApproachConfig
from manway.experiments.approach_run import run_approach
from manway.experiments.result import RunResult
from manway.geometry import Manway
from manway.sim.physics import DisturbedPlant, PhysicsConfig, Push, apply_physics
from manway.world import build_scene, manway_column

__all__ = ["KINDS", "PlantPerturbation", "foothold_clearance_m", "run_perturbed"]

#: The experiment kinds a campaign can run: each runs on a plant the campaign perturbs.
KINDS = ("approach",)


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


def _approach(
    config: ApproachConfig, out_dir: Path | None, progress: bool, perturbation: PlantPerturbation
) -> RunResult:
    """Experiment 2 on a perturbed plant: the column at the scenario's spacing (only the lower
    tray moves), the physics applied to the compiled scene, the pushes in the plant."""
    manway = config.manway.manway()
    column = manway_column(
        manway, config.start.position_m, config.start.yaw_rad, spacing_m=perturbation.spacing_m
    )
    model = build_scene(column)
    apply_physics(model, perturbation.physics)
    plant = DisturbedPlant(model, column, pushes=perturbation.pushes)
    result = run_approach(config, out_dir, progress, plant=plant)
    approach = result.details
    metrics = dict(result.metrics)
    feet = np.array([td[2][:2] for td in approach.scorer.touchdowns]).reshape(-1, 2)
    metrics["min_foothold_clearance_m"] = foothold_clearance_m(manway, feet)
    metrics["pushes_applied"] = len(plant.applied)
    success = bool(metrics["success"])
    reason = "" if success else _approach_reason(metrics)
    return RunResult("approach", success, metrics, result.figures, result.video, reason, approach)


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


_RUNNERS = {"approach": _approach}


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
