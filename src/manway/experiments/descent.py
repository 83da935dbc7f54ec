"""The main job (``experiment = "descent"``): down through the manway and back up, in one run.

1. **Approach** (experiment 2, :mod:`manway.experiments.approach`): walk round the manway
   under the CBF filter and stop on its +x edge, facing it.
2. **Gather**: the crawl moves each foot, one at a time, to where it stands in the descent
   plan's first pose, the *gathered stance* (rear feet 0.22 m behind the front ones; see
   docs/transition.md). The crawl's foothold hook returns those targets, the command is zero
   velocity at the plan's trunk height, and ``h_gait`` is held negative so the crawl runs.
3. **Descent** (experiment 1, :mod:`manway.experiments.transition`): the shipped down plan,
   moved to this manway turned by pi (the approach ends on the manway's +x side, the plan
   starts on the -x side of its own frame: :func:`~manway.transition.placement.place_plan`),
   tracked after a ``settle_s`` blend onto its first pose.
4. **Ascent** (with ``climb_back``): the shipped up plan, placed the same way. It starts where
   the down plan ends (both are the same lower-tray pose), and it ends where the down plan
   started, on the upper tray.

The run fails at the first stage that fails, and says which in ``failed_stage``; each stage's
verdict is taken on the pose it ends in, and ``failure_reason`` is the failed stage's code and
sentence.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from manway.controller import ConstantCommand, Controller, WalkingPolicy
from manway.errors import ConfigError, GeometryError
from manway.experiments.approach import ApproachConfig, approach_column
from manway.experiments.approach_run import approach_ticks, save_replay, simulate_approach
from manway.experiments.estimation_score import EstimationScorer
from manway.experiments.result import RunResult
from manway.experiments.transition import TransitionRunConfig, track, track_ticks
from manway.geometry import TRAY_SPACING_M
from manway.locomotion import Command, Crawl
from manway.robot import FEET, RobotModel
from manway.sim.ground_truth import SceneTruth
from manway.sim.loop import FallMonitor, Stop, simulate
from manway.sim.plant import MuJoCoPlant, PlantConfig
from manway.sim.render import Recorder
from manway.sim.run_log import RunLog
from manway.sim.sensing import Sensing
from manway.transition.library import plan_for_spacing
from manway.transition.placement import place_plan
from manway.transition.plan_file import TransitionPlan, load_plan
from manway.types import Observation
from manway.validation import in_range, positive

__all__ = [
    "DescentConfig",
    "GatherConfig",
    "ascent_plan",
    "descent_plan",
    "gather_metrics",
    "run_descent",
    "run_safety",
]

#: The ascent starts from the descent plan's last configuration: they must agree (q units).
_CHAIN_TOLERANCE = 1e-6


#: The control period, s.
_TICK_S = PlantConfig().control_dt_s
#: The mission's stages, in order.
_STAGES = ("approach", "gather", "descent", "ascent")


@dataclass(frozen=True)
class GatherConfig:
    """The stance change between the approach and the descent.

    timeout_s: the gather fails if the four feet are not re-placed within this, s.
    max_foot_error_m: ...or if a re-placed foot ends further than this from its target, m.
    max_start_offset_m: the approach's goal, and the base where the gather ends, may be at most
        this far (horizontally) from the plan's first base position, m: a gather only re-places
        the feet.
    settle_s: the descent holds the plan's first pose this long before its clock starts, s.
    """

    timeout_s: float = 12.0
    max_foot_error_m: float = 0.03
    max_start_offset_m: float = 0.05
    settle_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("max_foot_error_m", "max_start_offset_m", "settle_s"):
            positive(f"gather.{name}", getattr(self, name))
        # At least one control tick: a gather that cannot run a tick cannot place a foot.
        in_range("gather.timeout_s", self.timeout_s, _TICK_S, math.inf, "s")


@dataclass(frozen=True)
class DescentConfig:
    """experiments/descent.toml: the approach's and the descent's parameters, and the gather's.

    ``[approach]`` is an approach experiment (its manway is the one descended through);
    ``[descent]`` and ``[ascent]`` transition experiments whose directions must be ``down``
    and ``up`` and whose manways are not set (the plans go to the approach's manway, turned by
    pi). climb_back: run the ascent after the descent.
    """

    experiment: str = "descent"
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    gather: GatherConfig = field(default_factory=GatherConfig)
    descent: TransitionRunConfig = field(default_factory=TransitionRunConfig)
    climb_back: bool = True
    ascent: TransitionRunConfig = field(default_factory=lambda: TransitionRunConfig(direction="up"))

    def __post_init__(self) -> None:
        if self.experiment != "descent":
            raise ConfigError(f"experiment must be 'descent'. Got {self.experiment!r}")
        for name, direction in (("descent", "down"), ("ascent", "up")):
            stage = getattr(self, name)
            if stage.direction != direction:
                raise ConfigError(
                    f"{name}.direction must be {direction!r}. Got {stage.direction!r}"
                )
            if stage.manway != TransitionRunConfig().manway:
                raise ConfigError(
                    f"{name}.manway is the approach's manway turned by pi; set approach.manway"
                )
            if stage.output != TransitionRunConfig().output:
                raise ConfigError(f"{name}.output is the approach's: set approach.output")
            if stage.sensing != TransitionRunConfig().sensing:
                raise ConfigError(
                    f"{name}.sensing is the approach's (one estimate spans the mission): "
                    f"set approach.sensing"
                )
        if self.descent.tracking.settle_s != TransitionRunConfig().tracking.settle_s:
            raise ConfigError("descent.tracking.settle_s is the gather's: set gather.settle_s")


def _placed(config: DescentConfig, name: str, spacing_m: float) -> TransitionPlan:
    """The ``descent`` or ``ascent`` stage's plan at the approach's manway, turned by pi: its
    file, or the plan library's for trays ``spacing_m`` apart (the shipped plan at the shipped
    spacing)."""
    stage = getattr(config, name)
    plan = load_plan(stage.plan) if stage.plan else plan_for_spacing(stage.direction, spacing_m)
    if plan.direction != stage.direction:
        raise ConfigError(f"{name}.plan {stage.plan} goes {plan.direction}, not {stage.direction}")
    try:
        return place_plan(plan, config.approach.manway.turned())
    except GeometryError as exc:
        raise ConfigError(f"approach.manway: {exc}") from None


def descent_plan(config: DescentConfig, spacing_m: float = TRAY_SPACING_M) -> TransitionPlan:
    """The down plan at the approach's manway, turned by pi, for trays ``spacing_m`` apart;
    checked against the approach's goal."""
    plan = _placed(config, "descent", spacing_m)
    approach = config.approach.manway.manway()
    goal = approach.to_world(np.asarray(config.approach.mission.goal_m, dtype=float))
    offset = float(np.linalg.norm(plan.q[0, :2] - goal))
    if offset > config.gather.max_start_offset_m:
        raise ConfigError(
            f"approach.mission.goal_m is {offset:.3f} m from the descent plan's start (at most "
            f"gather.max_start_offset_m = {config.gather.max_start_offset_m}): the gather only "
            f"re-places the feet"
        )
    return plan


def ascent_plan(
    config: DescentConfig, down: TransitionPlan, spacing_m: float = TRAY_SPACING_M
) -> TransitionPlan:
    """The up plan placed like ``down``, for trays ``spacing_m`` apart; it must start where
    ``down`` ends."""
    plan = _placed(config, "ascent", spacing_m)
    gap = float(np.max(np.abs(plan.q[0] - down.q[-1])))
    if gap > _CHAIN_TOLERANCE:
        raise ConfigError(
            f"ascent.plan does not start where the descent's plan ends (largest difference "
            f"{gap:.2e} in q): plan both for the same geometry and poses"
        )
    return plan


class _GatherFootholds:
    """The crawl's foothold hook during the gather: each foot to its place in the plan's first
    pose, whatever the crawl planned."""

    def __init__(self, targets_xy: np.ndarray) -> None:
        self.targets_xy = targets_xy
        self.placed: dict[str, np.ndarray] = {}

    def __call__(self, foot: str, planned_xy: np.ndarray) -> np.ndarray:
        target = self.targets_xy[FEET.index(foot)].copy()
        self.placed[foot] = target
        return target


class _GatherEnd:
    """Ends the gather once every foot was re-placed and the crawl stands at rest on them (its
    base shifted onto the nominal one)."""

    def __init__(self, crawl: Crawl) -> None:
        self.crawl = crawl
        self.first = len(crawl.touchdowns)
        self._at_rest = False

    @property
    def placed(self) -> set[str]:
        """The feet re-placed so far."""
        return {r.foot for r in self.crawl.touchdowns[self.first :]}

    def complete(self) -> bool:
        return self.placed == set(FEET) and self.crawl.standing and self._at_rest

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        ref = info.reference
        self._at_rest = bool(ref.all_in_contact and not np.any(ref.base_velocity_world[:2]))

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        if self.complete():
            return Stop("done", "every foot re-placed, standing")
        return None


def gather_metrics(
    feet_xy: np.ndarray,
    targets_xy: np.ndarray,
    base_xy: np.ndarray,
    plan_start_xy: np.ndarray,
    placed: set[str],
    standing: bool,
    fall_reason: str,
    spec: GatherConfig,
) -> dict[str, Any]:
    """The gather's verdict on the pose it ends in: every foot re-placed and the crawl standing,
    no fall, each foot within ``max_foot_error_m`` of its target and the base within
    ``max_start_offset_m`` (horizontally) of the plan's first base position. Failure codes, in
    the order checked: ``fell``, ``incomplete``, ``foot_error``, ``start_offset``."""
    errors = np.linalg.norm(np.asarray(feet_xy) - np.asarray(targets_xy), axis=1)
    offset = float(np.linalg.norm(np.asarray(base_xy) - np.asarray(plan_start_xy)))
    worst = int(np.argmax(errors))
    failure = None
    if fall_reason:
        failure = {"code": "fell", "detail": f"fell ({fall_reason})"}
    elif placed != set(FEET) or not standing:
        failure = {
            "code": "incomplete",
            "detail": f"re-placed {sorted(placed)} and standing={standing} at "
            f"gather.timeout_s = {spec.timeout_s} s",
        }
    elif errors[worst] > spec.max_foot_error_m:
        failure = {
            "code": "foot_error",
            "detail": f"{FEET[worst]} ended {errors[worst]:.3f} m from its target "
            f"(gather.max_foot_error_m = {spec.max_foot_error_m} m)",
        }
    elif offset > spec.max_start_offset_m:
        failure = {
            "code": "start_offset",
            "detail": f"the base ended {offset:.3f} m from the plan's start "
            f"(gather.max_start_offset_m = {spec.max_start_offset_m} m)",
        }
    return {
        "success": failure is None,
        "failure_reason": failure,
        "completed": placed == set(FEET) and standing,
        "fell": bool(fall_reason),
        "fall_reason": fall_reason,
        "foot_error_m": {foot: float(e) for foot, e in zip(FEET, errors, strict=True)},
        "base_offset_from_plan_start_m": offset,
    }


def _gather(
    plant: MuJoCoPlant,
    controller: Controller,
    plan: TransitionPlan,
    robot: RobotModel,
    spec: GatherConfig,
    recorder: Recorder | None,
    sensing: Sensing,
    estimation: EstimationScorer,
    run_log: RunLog,
) -> dict[str, Any]:
    """Re-place the four feet with the crawl; returns the gather's metrics."""
    targets = robot.foot_positions(plan.q[0])
    controller.locomotion.set_replan(_GatherFootholds(targets[:, :2]))
    crawl = controller.locomotion.gaits["crawl"]
    assert isinstance(crawl, Crawl)
    ground = float(np.mean(targets[:, 2])) - crawl.geometry.foot_radius_m
    command = Command(height=float(plan.q[0, 2]) - ground)
    # h_gait held negative: the crawl runs.
    policy = WalkingPolicy(controller, ConstantCommand(command), h_gait=-1.0)
    start_t = plant.state().t
    end = _GatherEnd(crawl)
    clipped = (plant.clipped_ticks, controller.impedance.clipped_ticks)
    wall = time.perf_counter()
    loop = simulate(
        plant,
        policy,
        sensing,
        int(round(spec.timeout_s / plant.config.control_dt_s)),
        hooks=(FallMonitor(), end, estimation, run_log),
        recorder=recorder,
    )
    state = plant.state()
    feet = robot.foot_positions(state.q)
    metrics = gather_metrics(
        feet[:, :2],
        targets[:, :2],
        state.q[:2],
        plan.q[0, :2],
        end.placed,
        crawl.standing,
        loop.fall_reason,
        spec,
    )
    return {
        **metrics,
        "duration_s": float(state.t - start_t),
        "wall_time_s": time.perf_counter() - wall,
        "torque_clipped_ticks": {
            "plant": plant.clipped_ticks - clipped[0],
            "integrator": controller.impedance.clipped_ticks - clipped[1],
        },
    }


def run_descent(
    config: DescentConfig,
    out_dir: Path | None = None,
    progress: bool = False,
    plant: MuJoCoPlant | None = None,
) -> RunResult:
    """Approach, gather, descend (and climb back) in one plant; with ``out_dir``, write
    fig8.png (the approach), fig6.png (the descent), fig6_up.png (the ascent), estimation.png,
    replay.npz and run.mp4. ``plant`` (default: the nominal one on the approach's column) is
    where it runs: a campaign passes a perturbed one, whose column's spacing picks the plans."""
    from tqdm import tqdm

    column = approach_column(config.approach) if plant is None else plant.column
    plan = descent_plan(config, column.spacing_m)
    up = ascent_plan(config, plan, column.spacing_m) if config.climb_back else None
    if abs(column.spacing_m - plan.metadata["geometry"]["d_L_m"]) > 1e-9:
        raise ConfigError(
            f"the plan is for trays {plan.metadata['geometry']['d_L_m']} m apart, the column's "
            f"are {column.spacing_m} m"
        )
    if plant is None:
        plant = MuJoCoPlant(column=column)
    plant.reset()
    scene = SceneTruth(plant, column)
    robot = RobotModel()
    output = config.approach.output
    video = out_dir / "run.mp4" if out_dir is not None and output.video else None
    recorder = None
    if video is not None:
        scene.see_through_upper_tray()
        recorder = Recorder(plant.model, video, fps=output.fps)
    metrics: dict[str, Any] = {"success": False, "failed_stage": "", "failure_reason": None}
    dt = plant.config.control_dt_s
    # One replay for the whole mission, sized for every stage's budget.
    log = RunLog(
        plant,
        approach_ticks(config.approach, plant)
        + int(round(config.gather.timeout_s / dt))
        + track_ticks(plan, config.descent, dt)
        + (track_ticks(up, config.ascent, dt) if up is not None else 0),
    )
    stages: dict[str, Any] = {"replay": log}
    try:
        bar = tqdm(total=int(config.approach.mission.timeout_s), unit="sim s", disable=not progress)
        log.begin_stage("approach")
        try:
            approach = simulate_approach(config.approach, plant, recorder, bar, run_log=log)
        finally:
            bar.close()
        stages["approach"] = approach
        # One estimate spans the mission: every stage observes through the approach's sensing.
        sensing, estimation = approach.sensing, approach.estimation
        stages["estimation"] = estimation
        metrics["approach"] = approach.metrics
        if not metrics["approach"]["success"]:
            return _finish(metrics, "approach", out_dir, stages, video)
        log.begin_stage("gather")
        metrics["gather"] = _gather(
            plant,
            approach.controller,
            plan,
            robot,
            config.gather,
            recorder,
            sensing,
            estimation,
            log,
        )
        if not metrics["gather"]["success"]:
            return _finish(metrics, "gather", out_dir, stages, video)
        tracking = replace(config.descent.tracking, settle_s=config.gather.settle_s)
        stage = replace(config.descent, tracking=tracking)
        log.begin_stage("descent")
        stages["descent"] = track(
            plant, scene, plan, stage, recorder, progress, sensing, estimation, log
        )
        metrics["descent"] = stages["descent"].metrics
        if not metrics["descent"]["success"]:
            return _finish(metrics, "descent", out_dir, stages, video)
        if up is not None:
            log.begin_stage("ascent")
            stages["ascent"] = track(
                plant, scene, up, config.ascent, recorder, progress, sensing, estimation, log
            )
            metrics["ascent"] = stages["ascent"].metrics
            if not metrics["ascent"]["success"]:
                return _finish(metrics, "ascent", out_dir, stages, video)
        metrics["success"] = True
        return _finish(metrics, "", out_dir, stages, video)
    finally:
        if recorder is not None:
            recorder.close()


def run_safety(metrics: dict[str, Any]) -> dict[str, Any]:
    """The mission's safety figures at the top of its metrics, over the stages that ran: the
    approach's feet on and over the manway and its least h_path on both ellipses (the stages
    after it stand at or pass through the hole by plan, checked by their own clearances), a
    fall in any stage, and the transitions' least clearance to the manway's edges (None if
    none ran). A campaign and a reader judge the run on these."""
    approach = metrics.get("approach", {})
    ran = [metrics[name] for name in _STAGES if name in metrics]
    codes = [(stage.get("failure_reason") or {}).get("code") for stage in ran]
    clearances = [
        metrics[name]["min_clearance_to_manway_edges_m"]
        for name in ("descent", "ascent")
        if name in metrics
    ]
    return {
        "touchdowns_in_manway": int(approach.get("touchdowns_in_manway", 0)),
        "feet_into_manway": int(approach.get("feet_into_manway", 0)),
        "min_h_path_paper": approach.get("min_h_path_paper"),
        "min_h_path_enforced": approach.get("min_h_path_enforced"),
        "fell": any(bool(stage.get("fell")) for stage in ran) or "fell" in codes,
        "min_clearance_to_manway_edges_m": min(clearances) if clearances else None,
    }


def _finish(
    metrics: dict[str, Any],
    failed_stage: str,
    out_dir: Path | None,
    stages: dict[str, Any],
    video: Path | None,
) -> RunResult:
    """The verdict (the failed stage's code, its sentence prefixed by the stage), the figures
    of the stages that ran (with ``out_dir``), and the result."""
    reason = ""
    metrics.update(stages["estimation"].metrics(_TICK_S) if "estimation" in stages else {})
    metrics.update(run_safety(metrics))
    if failed_stage:
        failure = metrics[failed_stage]["failure_reason"]
        metrics["failed_stage"] = failed_stage
        metrics["failure_reason"] = {
            "code": failure["code"],
            "detail": f"{failed_stage}: {failure['detail']}",
        }
        reason = f"{failure['code']}: {failed_stage}: {failure['detail']}"
    figures: list[Path] = []
    if out_dir is not None:
        from manway.experiments.figures import plot_fig6, plot_fig8

        plot_fig8(stages["approach"], out_dir / "fig8.png")
        figures.append(out_dir / "fig8.png")
        stages["estimation"].plot(out_dir / "estimation.png")
        figures.append(out_dir / "estimation.png")
        save_replay(stages["replay"], stages["approach"], out_dir, "descent")
        for name, figure in (("descent", "fig6.png"), ("ascent", "fig6_up.png")):
            if name in stages:
                plot_fig6(stages[name], RobotModel(), out_dir / figure)
                figures.append(out_dir / figure)
    success = bool(metrics["success"])
    return RunResult("descent", success, metrics, tuple(figures), video, reason, stages)
