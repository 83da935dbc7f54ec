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

The mission state machine (:data:`~manway.mission.MAIN_JOB`, docs/mission.md) runs the
stages: a failed gather backs off and gathers again, a foothold the re-planner cannot make
safe stops the approach and re-approaches, and any other failure or fault stops the robot
standing (the safe stop). The run fails at the stage no recovery mends, and says which in
``failed_stage``; each stage's verdict is taken on the pose it ends in, and
``failure_reason`` is the code and sentence of what stopped the mission.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from manway.control.trunk_load import TrunkLoad
from manway.controller import ConstantCommand, Controller, WalkingPolicy
from manway.errors import ConfigError, GeometryError
from manway.experiments.approach import (
    ApproachConfig,
    ApproachMission,
    ApproachResume,
    approach_column,
    enforced_barrier,
)
from manway.experiments.approach_run import (
    ApproachRun,
    approach_ticks,
    save_replay,
    simulate_approach,
)
from manway.experiments.estimation_score import EstimationScorer
from manway.experiments.result import RunResult, failure
from manway.experiments.transition import TransitionRunConfig, track, track_ticks
from manway.experiments.walk import start_q
from manway.geometry import TRAY_SPACING_M
from manway.locomotion import Command, Crawl
from manway.mission import (
    ARRIVED,
    BACKED_OFF,
    CLIMBED,
    FAILED,
    FAULT,
    GATHER_FAILED,
    GATHERED,
    LANDED,
    MAIN_JOB,
    REPLAN_FAILED,
    TIMEOUT,
    MissionMachine,
    MissionRecord,
    MissionTable,
    Outcome,
    StageWatch,
)
from manway.robot import FEET, RobotModel, wrap_angle, yaw_of
from manway.safety import ReachableReplanner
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
from manway.validation import boolean, in_range, integer, positive

__all__ = [
    "DescentConfig",
    "GatherConfig",
    "MainJob",
    "MissionConfig",
    "StateTimeoutsConfig",
    "WALL_CLEARANCE_M",
    "ascent_plan",
    "descent_plan",
    "gather_command",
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
    joint_friction: the walking QP makes up the swinging legs' joint friction and damping
        while the gather re-places the feet (as the transitions' does; walking's own setting
        comes back after it). Without, a swinging rear leg lagged its 10 cm step and the foot
        landed up to 3.1 cm short of its target (docs/descent.md).
    """

    timeout_s: float = 12.0
    max_foot_error_m: float = 0.03
    max_start_offset_m: float = 0.05
    settle_s: float = 1.0
    joint_friction: bool = True

    def __post_init__(self) -> None:
        for name in ("max_foot_error_m", "max_start_offset_m", "settle_s"):
            positive(f"gather.{name}", getattr(self, name))
        object.__setattr__(
            self, "joint_friction", boolean("gather.joint_friction", self.joint_friction)
        )
        # At least one control tick: a gather that cannot run a tick cannot place a foot.
        in_range("gather.timeout_s", self.timeout_s, _TICK_S, math.inf, "s")


@dataclass(frozen=True)
class StateTimeoutsConfig:
    """``[mission.timeout_s]``: how long each state of the main job may last, simulated s. A
    stage runs for at most its state's timeout (the approach and the gather for their own
    budget, ``approach.mission.timeout_s`` and ``gather.timeout_s``, when that is shorter); a
    state that outlasts it ends the mission in the safe stop (docs/mission.md)."""

    approach: float = 100.0
    gather: float = 15.0
    back_off: float = 20.0
    descend: float = 40.0
    ascend: float = 40.0

    def __post_init__(self) -> None:
        for name, value in self.by_state().items():
            in_range(f"mission.timeout_s.{name}", value, _TICK_S, math.inf, "s")

    def by_state(self) -> dict[str, float]:
        """The timeout of each non-terminal state, s."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class MissionConfig:
    """``[mission]``: the main job's state machine (docs/mission.md).

    approach_attempts: approaches per mission, the first included: a foothold the re-planner
        cannot make safe stops the approach, and the robot approaches again from where it
        stands while attempts are left.
    gather_attempts: gathers per mission, the first included: a gather that fails
        (``incomplete``, ``foot_error``, ``start_offset``) backs off, approaches the goal again
        and gathers again while attempts are left.
    back_off_m: how far the back-off walks the base straight away from the manway's centre, m.
    max_qp_failures: this many ticks in a row without a solved whole-body QP are a fault.
    safe_stop_s: the safe stop brings the crawl to rest on four feet within this, s; the run
        ends once it stands (``safe_stop.standing`` false if it did not).
    timeout_s: each state's timeout.
    """

    approach_attempts: int = 3
    gather_attempts: int = 3
    back_off_m: float = 0.15
    max_qp_failures: int = 50
    safe_stop_s: float = 8.0
    timeout_s: StateTimeoutsConfig = field(default_factory=StateTimeoutsConfig)

    def __post_init__(self) -> None:
        for name in ("approach_attempts", "gather_attempts", "max_qp_failures"):
            integer(f"mission.{name}", getattr(self, name), minimum=1)
        positive("mission.back_off_m", self.back_off_m)
        in_range("mission.safe_stop_s", self.safe_stop_s, _TICK_S, math.inf, "s")


@dataclass(frozen=True)
class DescentConfig:
    """experiments/descent.toml: the approach's and the descent's parameters, and the gather's.

    ``[approach]`` is an approach experiment (its manway is the one descended through);
    ``[descent]`` and ``[ascent]`` transition experiments whose directions must be ``down``
    and ``up`` and whose manways are not set (the plans go to the approach's manway, turned by
    pi). climb_back: run the ascent after the descent. ``[mission]``: the state machine's
    attempts and timeouts.
    """

    experiment: str = "descent"
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    gather: GatherConfig = field(default_factory=GatherConfig)
    descent: TransitionRunConfig = field(default_factory=TransitionRunConfig)
    climb_back: bool = True
    ascent: TransitionRunConfig = field(default_factory=lambda: TransitionRunConfig(direction="up"))
    mission: MissionConfig = field(default_factory=MissionConfig)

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
    """The ``descent`` or ``ascent`` stage's plan at the approach's manway, turned by pi, in the
    approach's tray: its file, or the plan library's for trays ``spacing_m`` apart (at the
    column's top, the shipped plan at the shipped spacing; below it, the plan made under a tray
    above)."""
    stage = getattr(config, name)
    tray = config.approach.tray
    plan = (
        load_plan(stage.plan)
        if stage.plan
        else plan_for_spacing(stage.direction, spacing_m, tray_above=tray > 0)
    )
    if plan.direction != stage.direction:
        raise ConfigError(f"{name}.plan {stage.plan} goes {plan.direction}, not {stage.direction}")
    try:
        return place_plan(plan, config.approach.manway.turned(), upper_z_m=-tray * spacing_m)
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
        # At rest on the stand's point: the first tick of the shift there (``shift_stand``)
        # is also at rest, at the end of the last swing, with the base still swayed 2-5 cm
        # into that step's triangle.
        self._at_rest = ref.at_rest and ref.phase == "stand"

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        if self.complete():
            return Stop("done", "every foot re-placed, standing")
        return None


class _StandEnd:
    """Ends the safe stop once the crawl stands at rest on four feet."""

    def __init__(self, crawl: Crawl) -> None:
        self.crawl = crawl
        self._at_rest = False

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        ref = info.reference
        self._at_rest = ref.gait == "crawl" and ref.phase == "stand" and ref.at_rest

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        if self._at_rest and self.crawl.standing:
            return Stop("done", "standing at rest on four feet")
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
    reason = None
    if fall_reason:
        reason = failure("fell", f"fell ({fall_reason})")
    elif placed != set(FEET) or not standing:
        reason = failure(
            "incomplete",
            f"re-placed {sorted(placed)} and standing={standing} at "
            f"gather.timeout_s = {spec.timeout_s} s",
        )
    elif errors[worst] > spec.max_foot_error_m:
        reason = failure(
            "foot_error",
            f"{FEET[worst]} ended {errors[worst]:.3f} m from its target "
            f"(gather.max_foot_error_m = {spec.max_foot_error_m} m)",
        )
    elif offset > spec.max_start_offset_m:
        reason = failure(
            "start_offset",
            f"the base ended {offset:.3f} m from the plan's start "
            f"(gather.max_start_offset_m = {spec.max_start_offset_m} m)",
        )
    return {
        "success": reason is None,
        "failure_reason": reason,
        "completed": placed == set(FEET) and standing,
        "fell": bool(fall_reason),
        "fall_reason": fall_reason,
        "foot_error_m": {foot: float(e) for foot, e in zip(FEET, errors, strict=True)},
        "base_offset_from_plan_start_m": offset,
    }


def gather_command(plan: TransitionPlan, robot: RobotModel, crawl: Crawl) -> Command:
    """The gather's command: stand still at the plan's first trunk height above its feet."""
    targets = robot.foot_positions(plan.q[0])
    ground = float(np.mean(targets[:, 2])) - crawl.geometry.foot_radius_m
    return Command(height=float(plan.q[0, 2]) - ground)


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
    watch: StageWatch,
    ground_z_m: float,
) -> dict[str, Any]:
    """Re-place the four feet with the crawl on the tray at ``ground_z_m``; returns the
    gather's metrics. ``watch`` stops it on a fault."""
    targets = robot.foot_positions(plan.q[0])
    controller.locomotion.set_replan(_GatherFootholds(targets[:, :2]))
    crawl = controller.locomotion.gaits["crawl"]
    assert isinstance(crawl, Crawl)
    if controller.locomotion.gait == "crawl":
        # Every walk ends standing on the crawl: it now steps about, and stands on, the plan's
        # first base, not where the walk stopped (its goal, 2 cm off, and the lead the steps
        # drag the nominal base by: the gather ended 3-5 cm off the plan's start).
        crawl.stand_over(plan.q[0, :2], yaw_of(plan.q[0]))
    command = gather_command(plan, robot, crawl)
    # h_gait held negative: the crawl runs.
    policy = WalkingPolicy(controller, ConstantCommand(command), h_gait=-1.0)
    start_t = plant.state().t
    end = _GatherEnd(crawl)
    clipped = (plant.clipped_ticks, controller.impedance.clipped_ticks)
    wall = time.perf_counter()
    walking_friction = controller.wbc.joint_friction
    controller.wbc.joint_friction = spec.joint_friction
    try:
        loop = simulate(
            plant,
            policy,
            sensing,
            int(round(spec.timeout_s / plant.config.control_dt_s)),
            hooks=(FallMonitor(ground_z_m=ground_z_m), end, estimation, run_log, watch),
            recorder=recorder,
        )
    finally:
        controller.wbc.joint_friction = walking_friction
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


#: The gather's failure codes a back-off and a new gather may mend (a fall is a fault).
_GATHER_RETRY_CODES = ("incomplete", "foot_error", "start_offset")
#: The approach's failure codes that are about safety: a re-approach never follows them.
_APPROACH_SAFETY_CODES = (
    "stopped_by_filter",
    "estimate_unfit",
    "fell",
    "foot_in_manway",
    "entered_h_path",
    "unplanned_collision",
)
#: A re-approach from inside the filter's ellipse walks straight to the goal: that line must
#: keep the base this far outside the manway, m (half the A1's body width and a margin).
_STRAIGHT_LINE_CLEARANCE_M = 0.15
#: A walk out of the filter's ellipse ends this far beyond it, m: the crawl stops within its
#: goal tolerance, and the filter's walk must begin outside the ellipse.
_EXIT_BEYOND_M = 0.1
#: The least distance from the column's wall to a base the robot walks to (a goal, an
#: inspection point, the way out of the filter's ellipse), m: the A1's half length with the
#: arm's housing, and a margin for the walk's sway.
WALL_CLEARANCE_M = 0.35
#: The stages of the states that walk (the safe stop stands on the crawl after them).
_WALKING = ("approach", "gather", "back_off")


class MainJob:
    """The main job's stages on one plant, as the mission machine's handlers: each runs its
    stage in closed loop from where the robot stands, keeps its metrics, and answers how it
    ended (:class:`~manway.mission.Outcome`). One sensing estimate, one walking controller and
    one replay span the stages. :attr:`stages` (the result's ``details``) holds the last run
    of each stage by name and, under ``"walks"``, every approach and back-off in order."""

    def __init__(
        self,
        config: DescentConfig,
        plant: MuJoCoPlant,
        scene: SceneTruth,
        plan: TransitionPlan,
        up: TransitionPlan | None,
        recorder: Recorder | None,
        log: RunLog,
        progress: bool,
    ) -> None:
        self.config, self.plant, self.scene = config, plant, scene
        self.plan, self.up = plan, up
        self.recorder, self.log, self.progress = recorder, log, progress
        self.robot = RobotModel()
        self.manway = config.approach.manway.manway()
        self.metrics: dict[str, Any] = {}
        #: Per stage, the metrics of its attempts before the last (the last is in metrics).
        self.earlier: dict[str, list[dict[str, Any]]] = {}
        self.stages: dict[str, Any] = {"replay": log}
        #: The stage that ran last, and the failure the mission reports if it stops there.
        self.stage = ""
        self.failure: dict[str, str] | None = None
        #: The latest walking stage (an approach or a back-off): its controller and re-planner
        #: go on driving the robot.
        self.walking: ApproachRun | None = None
        self.height_m = config.approach.gait.height_m
        self.watch: StageWatch | None = None
        #: The surface of the tray the walking stages walk on (world z, m).
        self.tray_z_m = plant.column.tray_top_z(config.approach.tray)
        self.sensing: Sensing | None = None
        self.estimation: EstimationScorer | None = None
        #: The trunk load the latest transition identified: every later one starts with it.
        self.load: TrunkLoad | None = None

    def clock(self) -> float:
        """The simulated time now, s."""
        return float(self.plant.data.time)

    def _keep(self, stage: str, metrics: dict[str, Any]) -> None:
        """A stage's metrics (an earlier attempt's move to :attr:`earlier`); its failure is
        judged anew."""
        self.failure = None
        if stage in self.metrics:
            self.earlier.setdefault(stage, []).append(self.metrics[stage])
        self.metrics[stage] = metrics
        self.stage = stage

    def _watch(
        self, mission: ApproachMission | None = None, replanner: ReachableReplanner | None = None
    ) -> tuple[StageWatch]:
        self.watch = StageWatch(self.config.mission.max_qp_failures, replanner)
        return (self.watch,)

    def _stop(self, event: str, code: str, detail: str) -> Outcome:
        """An outcome that leads to the safe stop unless a recovery takes it: its failure."""
        self.failure = failure(code, detail)
        return Outcome(event, detail)

    def _fault_or_verdict(self, metrics: dict[str, Any]) -> Outcome | None:
        """A fault (the QP's, a fall) ahead of the stage's own verdict, or None."""
        assert self.watch is not None
        if self.watch.qp_fault:
            return self._stop(FAULT, "qp_failed", self.watch.qp_fault)
        if metrics.get("fell"):
            return self._stop(FAULT, "fell", f"fell ({metrics.get('fall_reason', '')})")
        return None

    def _verdict(self, metrics: dict[str, Any], stopped: bool) -> Outcome:
        """A failed stage's outcome: its timeout when its loop ran out of ticks, else
        :data:`FAILED`; its own failure code either way."""
        reason = metrics["failure_reason"]
        self.failure = reason
        return Outcome(FAILED if stopped else TIMEOUT, reason["detail"])

    def _walk(
        self,
        stage: str,
        config: ApproachConfig,
        budget_s: float,
        resume: ApproachResume | None,
    ) -> ApproachRun:
        """One approach (from the start, or resumed where the robot stands) with the mission's
        watch, its tick budget at most ``budget_s``."""
        from tqdm import tqdm

        mission = replace(config.mission, timeout_s=min(config.mission.timeout_s, budget_s))
        if mission != config.mission:
            config = replace(config, mission=mission)
        self.log.begin_stage(stage)
        bar = tqdm(total=int(mission.timeout_s), unit="sim s", disable=not self.progress)
        try:
            run = simulate_approach(
                config,
                self.plant,
                self.recorder,
                bar,
                self.sensing,
                self.estimation,
                self.log,
                controller=None if self.walking is None else self.walking.controller,
                resume=resume,
                hooks=self._watch,
            )
        finally:
            bar.close()
        # One estimate spans the mission: every stage observes through the first sensing.
        self.sensing, self.estimation = run.sensing, run.estimation
        self.stages["estimation"] = run.estimation
        # Every walk by the manway, in order, for a scorer of all their footholds.
        self.stages.setdefault("walks", []).append(run)
        self.walking = run
        self.height_m = config.gait.height_m
        return run

    def _resume(self, crawl: bool) -> ApproachResume | None:
        """Where an approach begins again: where the robot observes itself. Outside the
        filter's ellipse the filter's walk goes on from there; inside it, the robot turns to
        the goal's heading and walks straight to the goal, if that line keeps clear of the
        manway (else None: no safe way on)."""
        assert self.watch is not None and self.watch.observation is not None
        q = self.watch.observation.state.q
        p = np.array(q[0:2], dtype=float)
        t, yaw = self.clock(), yaw_of(q)
        if enforced_barrier(self.config.approach).h(p) >= 0.0:
            return ApproachResume(t, (float(p[0]), float(p[1])), yaw, "approach", crawl)
        goal = self.manway.to_world(np.asarray(self.config.approach.mission.goal_m, dtype=float))
        line = p + np.linspace(0.0, 1.0, 32)[:, None] * (goal - p)
        if np.any(self.manway.contains(line, margin=_STRAIGHT_LINE_CLEARANCE_M)):
            return None
        return ApproachResume(t, (float(p[0]), float(p[1])), yaw, "turn", crawl)

    def approach(self, budget_s: float, stage: str = "approach") -> Outcome:
        """Walk to the goal (as ``stage``): from the start, or, once a stage has run, from
        where the robot observes itself."""
        resume = None
        if self.watch is not None:
            resume = self._resume(crawl=False)
            if resume is None:
                # The manway lies between the robot and the goal, and the filter cannot start
                # inside its ellipse (on the top tray after the climb back, the start is across
                # the manway): first out of the ellipse, then the filter's walk from there.
                start = self.clock()
                left = self._leave_ellipse(stage, budget_s)
                if left is not None:
                    return left
                budget_s -= self.clock() - start
                resume = self._resume(crawl=False)
                assert resume is not None
        run = self._walk(stage, self.config.approach, budget_s, resume)
        self.stages[stage] = run
        self._keep(stage, run.metrics)
        fault = self._fault_or_verdict(run.metrics)
        if fault is not None:
            return fault
        code = (run.metrics["failure_reason"] or {}).get("code")
        if self.watch is not None and self.watch.replan_failure:
            if code not in _APPROACH_SAFETY_CODES:
                return self._stop(REPLAN_FAILED, "replan_failed", self.watch.replan_failure)
        if run.metrics["success"]:
            return Outcome(ARRIVED, "at rest at the goal")
        return self._verdict(run.metrics, run.loop.stop is not None)

    def gather(self, budget_s: float) -> Outcome:
        assert self.walking is not None and self.sensing is not None
        assert self.estimation is not None
        spec = self.config.gather
        if budget_s < spec.timeout_s:
            spec = replace(spec, timeout_s=budget_s)
        self.log.begin_stage("gather")
        (watch,) = self._watch()
        metrics = _gather(
            self.plant,
            self.walking.controller,
            self.plan,
            self.robot,
            spec,
            self.recorder,
            self.sensing,
            self.estimation,
            self.log,
            watch,
            self.tray_z_m,
        )
        crawl = self.walking.controller.locomotion.gaits["crawl"]
        assert isinstance(crawl, Crawl)
        self.height_m = gather_command(self.plan, self.robot, crawl).height
        self._keep("gather", metrics)
        fault = self._fault_or_verdict(metrics)
        if fault is not None:
            return fault
        if metrics["success"]:
            return Outcome(GATHERED, "every foot where the plan starts, standing")
        reason = metrics["failure_reason"]
        if reason["code"] in _GATHER_RETRY_CODES:
            self.failure = reason
            return Outcome(GATHER_FAILED, reason["detail"])
        return self._verdict(metrics, True)

    def _away(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the robot observes itself (2,), and the unit direction from the manway's
        centre to there (2,)."""
        assert self.watch is not None and self.watch.observation is not None
        p = np.array(self.watch.observation.state.q[0:2], dtype=float)
        away = p - self.manway.center_array
        return p, away / np.linalg.norm(away)

    def _walk_away(
        self, distance_m: float, budget_s: float, face_manway: bool = False
    ) -> ApproachRun:
        """The crawl walks the base ``distance_m`` straight away from the manway's centre (a
        resumed approach whose goal is there), then stands: a back_off stage. It turns first
        to the goal's heading (by the manway's edge: the heading kept), or, ``face_manway``,
        to face the manway's centre, and walks backwards."""
        assert self.watch is not None and self.watch.observation is not None
        p, away = self._away()
        local = self.manway.to_local(p + distance_m * away)
        approach = self.config.approach
        mission = replace(approach.mission, goal_m=(float(local[0]), float(local[1])))
        if face_manway:
            facing = math.atan2(-away[1], -away[0]) - self.manway.yaw
            mission = replace(mission, goal_yaw_rad=wrap_angle(facing))
        config = replace(approach, mission=mission)
        yaw = yaw_of(self.watch.observation.state.q)
        resume = ApproachResume(self.clock(), (float(p[0]), float(p[1])), yaw, "turn", True)
        run = self._walk("back_off", config, budget_s, resume)
        self._keep("back_off", run.metrics)
        return run

    def back_off(self, budget_s: float) -> Outcome:
        """The crawl walks the base ``mission.back_off_m`` straight away from the manway's
        centre, then stands."""
        run = self._walk_away(self.config.mission.back_off_m, budget_s)
        fault = self._fault_or_verdict(run.metrics)
        if fault is not None:
            return fault
        if run.metrics["success"]:
            return Outcome(BACKED_OFF, f"{self.config.mission.back_off_m} m back, at rest")
        return self._verdict(run.metrics, run.loop.stop is not None)

    def _leave_ellipse(self, stage: str, budget_s: float) -> Outcome | None:
        """Inside the filter's ellipse with the manway between the robot and its goal: the
        crawl walks straight away from the manway's centre to ``_EXIT_BEYOND_M`` outside the
        ellipse, where the filter's walk can begin (None once it stands there), facing the
        manway: the filter's walk holds the heading it begins with, and a manway in view keeps
        the fix and so the estimate within the filter's budget while the robot walks round it
        (facing away, the walk home on the top tray stopped on estimate_unfit). Refused
        (no_safe_reapproach) where that point is not well inside the column."""
        p, away = self._away()
        distance = enforced_barrier(self.config.approach).exit_distance(p, away) + _EXIT_BEYOND_M
        column = self.plant.column
        out = p + distance * away
        if np.hypot(*(out - column.column_center_m)) > column.column_radius_m - WALL_CLEARANCE_M:
            self.stage = stage
            return self._stop(
                FAILED,
                "no_safe_reapproach",
                "the straight line from where the robot stands to the goal crosses the manway, "
                "inside the filter's ellipse, and the way out of the ellipse meets the column's "
                "wall",
            )
        run = self._walk_away(distance, budget_s, face_manway=True)
        fault = self._fault_or_verdict(run.metrics)
        if fault is not None:
            return fault
        if not run.metrics["success"]:
            return self._verdict(run.metrics, run.loop.stop is not None)
        return None

    def _track(self, stage: str, plan: TransitionPlan, config: TransitionRunConfig) -> Outcome:
        assert self.sensing is not None and self.estimation is not None
        self.log.begin_stage(stage)
        self.walking = None
        run = track(
            self.plant,
            self.scene,
            plan,
            config,
            self.recorder,
            self.progress,
            self.sensing,
            self.estimation,
            self.log,
            self._watch(),
            self.load,
        )
        if run.tracker.identified_applied:
            self.load = run.tracker.identified
        self.stages[stage] = run
        self._keep(stage, run.metrics)
        longest = int(run.metrics.get("qp_failures_max_consecutive", 0))
        if longest >= self.config.mission.max_qp_failures:
            return self._stop(
                FAULT,
                "qp_failed",
                f"the whole-body QP failed {longest} ticks in a row "
                f"(mission.max_qp_failures = {self.config.mission.max_qp_failures})",
            )
        if run.metrics["success"]:
            return Outcome(LANDED if stage == "descent" else CLIMBED, "four feet on the tray")
        return self._verdict(run.metrics, True)

    def _from_gather(self, config: TransitionRunConfig) -> TransitionRunConfig:
        """``config`` for a transition that starts where a gather left the feet: the robot is
        blended onto the plan's first pose over the gather's ``settle_s`` (its load identified
        there) before the clock starts."""
        tracking = replace(config.tracking, settle_s=self.config.gather.settle_s)
        return replace(config, tracking=tracking)

    def descend(self, budget_s: float) -> Outcome:
        return self._track("descent", self.plan, self._from_gather(self.config.descent))

    def ascend(self, budget_s: float) -> Outcome:
        assert self.up is not None
        return self._track("ascent", self.up, self.config.ascent)

    def run_table(
        self,
        table: MissionTable,
        timeouts_s: dict[str, float],
        attempts: tuple[int, int],
        guards: dict[str, Callable[[], bool]],
        handlers: dict[str, Callable[[float], Outcome]] | None = None,
    ) -> MissionRecord:
        """Run ``table`` on these stages (the main job's handlers, and ``handlers`` beside
        them) with each state's timeout and the (approaches, gathers) ``attempts``; the video
        is closed at the end, however the run ends."""
        machine = MissionMachine(
            table,
            handlers={
                "approach": self.approach,
                "gather": self.gather,
                "back_off": self.back_off,
                "descend": self.descend,
                "ascend": self.ascend,
                **(handlers or {}),
            },
            timeouts_s=timeouts_s,
            attempts={"re_approach": attempts[0] - 1, "back_off": attempts[1] - 1},
            guards=guards,
            clock=self.clock,
            on_enter={"safe_stop": self.safe_stop},
        )
        try:
            return machine.run()
        finally:
            if self.recorder is not None:
                self.recorder.close()

    def safe_stop(self, outcome: Outcome | None) -> None:
        """Stand still on four feet: after a walking stage, the running crawl brought to rest
        (zero command, the crawl held) within ``mission.safe_stop_s``; after a fall there is
        nothing to stand on, and on a plan the tracker's own stop holds where it is."""
        stop: dict[str, Any] = {"after": self.stage, "standing": False, "duration_s": 0.0}
        fell = self.failure is not None and self.failure["code"] == "fell"
        if self.walking is not None and self.stage in _WALKING and not fell:
            assert self.sensing is not None and self.estimation is not None
            controller = self.walking.controller
            policy = WalkingPolicy(
                controller,
                ConstantCommand(Command(height=self.height_m)),
                h_gait=-1.0,
                replanner=self.walking.replanner,
                height_m=self.height_m,
            )
            crawl = controller.locomotion.gaits["crawl"]
            assert isinstance(crawl, Crawl)
            self.log.begin_stage("safe_stop")
            start = self.clock()
            (watch,) = self._watch()
            loop = simulate(
                self.plant,
                policy,
                self.sensing,
                int(round(self.config.mission.safe_stop_s / _TICK_S)),
                hooks=(
                    FallMonitor(ground_z_m=self.tray_z_m),
                    self.estimation,
                    self.log,
                    watch,
                    _StandEnd(crawl),
                ),
                recorder=self.recorder,
            )
            stop.update(
                standing=loop.stop is not None and loop.stop.kind == "done",
                duration_s=self.clock() - start,
                fell=loop.fell,
                fall_reason=loop.fall_reason,
                qp_fault=watch.qp_fault,
            )
        self.metrics["safe_stop"] = stop


def run_descent(
    config: DescentConfig,
    out_dir: Path | None = None,
    progress: bool = False,
    plant: MuJoCoPlant | None = None,
) -> RunResult:
    """Approach, gather, descend (and climb back) in one plant, run by the mission state
    machine (:data:`~manway.mission.MAIN_JOB`, docs/mission.md); with ``out_dir``, write
    fig8.png (the approach), fig6.png (the descent), fig6_up.png (the ascent), estimation.png,
    replay.npz and run.mp4. ``plant`` (default: the nominal one on the approach's column) is
    where it runs: a campaign passes a perturbed one, whose column's spacing picks the plans."""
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
    tray, arm_pose = config.approach.tray, config.approach.controller.arm_pose
    plant.reset(q=start_q(RobotModel(), plant.column, tray, arm_pose))
    scene = SceneTruth(plant, column, tray)
    output = config.approach.output
    video = out_dir / "run.mp4" if out_dir is not None and output.video else None
    recorder = None
    if video is not None:
        scene.see_through_upper_tray()
        recorder = Recorder(plant.model, video, fps=output.fps)
    dt = plant.config.control_dt_s
    m = config.mission
    # One replay for the whole mission, sized for every attempt's budget.
    walks = m.approach_attempts + m.gather_attempts - 1
    log = RunLog(
        plant,
        walks * approach_ticks(config.approach, plant)
        + m.gather_attempts * int(round(config.gather.timeout_s / dt))
        + track_ticks(plan, config.descent, dt)
        + (track_ticks(up, config.ascent, dt) if up is not None else 0)
        + int(round(m.safe_stop_s / dt)),
    )
    job = MainJob(config, plant, scene, plan, up, recorder, log, progress)
    record = job.run_table(
        MAIN_JOB,
        m.timeout_s.by_state(),
        (m.approach_attempts, m.gather_attempts),
        guards={"climb_back": lambda: up is not None},
    )
    metrics: dict[str, Any] = {
        "success": False,
        "failed_stage": "",
        "failure_reason": None,
        **job.metrics,
        "state_transitions": [change.as_dict() for change in record.changes],
        "recoveries": record.recoveries,
        "earlier_attempts": job.earlier,
    }
    # Success: the mission ended in done, and so every stage's last verdict was good.
    metrics["success"] = record.final == "done" and all(
        metrics[name]["success"] for name in _STAGES if name in metrics
    )
    failed_stage = "" if metrics["success"] else job.stage
    reason = job.failure
    if reason is None and record.last_outcome is not None and not metrics["success"]:
        # The machine's own timeout cut a stage whose verdict was good.
        reason = failure(TIMEOUT, record.last_outcome.detail)
    return _finish(metrics, failed_stage, out_dir, job.stages, video, reason)


def run_safety(metrics: dict[str, Any]) -> dict[str, Any]:
    """The mission's safety figures at the top of its metrics, over every stage that ran and
    every attempt of it (``earlier_attempts``; a back-off is a walk by the manway too): the
    walks' feet on and over the manway and their least h_path on both ellipses (the stages
    after them stand at or pass through the hole by plan, checked by their own clearances), a
    fall in any stage, and the transitions' least clearances to the manway's edges, of the
    body and of the feet passing them (None if none ran). A campaign and a reader judge the
    run on these."""
    earlier = metrics.get("earlier_attempts", {})

    def attempts(name: str) -> list[dict[str, Any]]:
        return [*earlier.get(name, []), *([metrics[name]] if name in metrics else [])]

    walks = attempts("approach") + attempts("back_off")
    ran = [m for name in (*_STAGES, "back_off") for m in attempts(name)]
    codes = [(stage.get("failure_reason") or {}).get("code") for stage in ran]
    passes = [m for name in ("descent", "ascent") for m in attempts(name)]

    def least_pass(key: str) -> float | None:
        values = [m[key] for m in passes if m.get(key) is not None]
        return min(values) if values else None

    def least(key: str) -> float | None:
        values = [w[key] for w in walks if w.get(key) is not None]
        return min(values) if values else None

    return {
        "touchdowns_in_manway": sum(int(w.get("touchdowns_in_manway", 0)) for w in walks),
        "feet_into_manway": sum(int(w.get("feet_into_manway", 0)) for w in walks),
        "min_h_path_paper": least("min_h_path_paper"),
        "min_h_path_enforced": least("min_h_path_enforced"),
        "fell": any(bool(stage.get("fell")) for stage in ran)
        or "fell" in codes
        or bool(metrics.get("safe_stop", {}).get("fell")),
        "min_clearance_to_manway_edges_m": least_pass("min_clearance_to_manway_edges_m"),
        "min_foot_clearance_to_manway_edges_m": least_pass("min_foot_clearance_to_manway_edges_m"),
    }


def _finish(
    metrics: dict[str, Any],
    failed_stage: str,
    out_dir: Path | None,
    stages: dict[str, Any],
    video: Path | None,
    reason: dict[str, str] | None = None,
) -> RunResult:
    """The verdict (the failure the mission stopped on, default the failed stage's: its code,
    its sentence prefixed by the stage), the figures of the stages that ran (with
    ``out_dir``), and the result."""
    sentence = ""
    metrics.update(stages["estimation"].metrics(_TICK_S) if "estimation" in stages else {})
    metrics.update(run_safety(metrics))
    if failed_stage:
        failure = reason if reason is not None else metrics[failed_stage]["failure_reason"]
        metrics["failed_stage"] = failed_stage
        metrics["failure_reason"] = {
            "code": failure["code"],
            "detail": f"{failed_stage}: {failure['detail']}",
        }
        sentence = f"{failure['code']}: {failed_stage}: {failure['detail']}"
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
    return RunResult("descent", success, metrics, tuple(figures), video, sentence, stages)
