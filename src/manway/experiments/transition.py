"""Experiment 1 (``experiment = "transition"``): a tray-to-tray plan tracked in MuJoCo.

A shipped (or given) plan, moved to the experiment's manway
(:mod:`manway.transition.placement`), is tracked by
:class:`~manway.transition.tracking.PlanTracker` in that column from the plan's first
configuration, then its last sample is held for ``hold_s``. :func:`track` is the loop alone,
for a mission that arrives at the plan's start by other means
(:mod:`manway.experiments.descent`). The run is judged on the simulated robot
(:func:`transition_metrics`):

- ``success``: the plan clock reached the end without a touch-down timeout, the base never
  strayed more than ``abort_base_error_m`` from the plan, no unplanned collision, and at the
  end all four feet touch the target tray (the lower one going down, the upper one going up)
  with the trunk level (tilt < ``max_final_tilt_rad``) and the base at least 0.18 m above it;
  else ``failure_reason`` is the first failure's code and sentence (:func:`transition_verdict`);
- tracking errors: base position and orientation against the plan at the tracked sample
  (while settling, against the blend onto the plan's start, see
  :class:`~manway.transition.tracking.TrackingConfig`); the controller's own joint error
  against the reference it was given (the plan plus the stance-leg and probing corrections,
  see :mod:`manway.transition.tracking`); and the joints' deviation from the plan itself
  (which includes those corrections);
- ``unplanned_collisions``: ticks with any contact other than a foot or the roller on a tray
  (robot against robot included), or with a foot against one of the plates that border the
  hole from its side or below (its centre under the plate's top: struck against the edge, not
  set down on the plate), with the pairs seen;
- ``min_clearance_to_manway_edges_m``: the smallest distance between a robot collision geom
  other than the feet and the roller (trunk, hips, thighs, calves, arm links: what must never
  touch) and the upper tray's plates that border the hole, sampled every
  ``clearance_every_ms``. The feet and the roller stand on those plates, so their distance is
  zero whenever they do; ``min_foot_clearance_to_manway_edges_m``: the feet's least distance
  to those plates while passing them (a foot's centre under a plate's top), same sampling;
- ``max_torque_ratio``: the largest |tau| / limit the drivers applied; the duration (simulated
  and wall clock), the time the plan clock waited for touch-downs, the time a caught
  touch-down's contact was late (the clock running on: ``late_touchdown_s``), and the time it
  held lift-offs with the base off the plan (``liftoffs_held_s``; ``liftoff_holds_run_on``:
  holds that ran out and lifted off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from manway.control.trunk_load import TrunkLoad
from manway.errors import ConfigError, GeometryError
from manway.experiments.estimation_score import EstimationScorer
from manway.experiments.result import RunResult, deadline_metrics, failure
from manway.experiments.specs import ManwayConfig, OutputConfig
from manway.robot import CONTACT_POINTS, RobotModel
from manway.robot.conventions import base_rotation, roll_pitch
from manway.sim.ground_truth import SceneTruth, unplanned_contacts
from manway.sim.loop import LoopHook, LoopResult, Stop, simulate
from manway.sim.plant import MuJoCoPlant, PlantConfig
from manway.sim.render import Recorder
from manway.sim.run_log import RunLog
from manway.sim.sensing import Sensing, SensingConfig, make_sensing
from manway.sim.tick_records import TickRecords
from manway.transition.placement import place_plan
from manway.transition.plan_file import TransitionPlan, load_default_plan, load_plan
from manway.transition.poses import TransitionGeometry
from manway.transition.tracking import PlanTracker, TrackerTick, TrackingConfig
from manway.types import Observation
from manway.validation import choice, in_range, integer, positive
from manway.world import ColumnConfig, manway_column

__all__ = [
    "TransitionRun",
    "TransitionRunConfig",
    "column_for",
    "plan_tray",
    "run_transition",
    "track",
    "track_ticks",
    "transition_failure",
    "transition_metrics",
    "transition_verdict",
]

_MIN_FINAL_HEIGHT_M = 0.18


#: The control period, s.
_TICK_S = PlantConfig().control_dt_s


@dataclass(frozen=True)
class TransitionRunConfig:
    """experiments/transition_*.toml: every parameter of the run.

    direction: ``down`` or ``up``. plan: path of a plan file (``.npz``/``.json`` or their
    stem); empty for the shipped plan of ``direction``. manway: where the manway is (world);
    the plan is moved there rigidly (:func:`~manway.transition.placement.place_plan`), so its
    size must be the plan's. hold_s: how long the last sample is held after the plan ends, s.
    abort_base_error_m: the run stops (failed) when the base is this far from the plan.
    max_final_tilt_rad: roll and pitch bound of the final pose. clearance_every_ms: sampling
    period of the edge clearance, ms. sensing: what the robot observes (docs/estimation.md;
    the fix is of the plan's manway).
    """

    RENAMED: ClassVar[dict[str, str]] = {"touch_tolerance_m": "sensing.touch_tolerance_m"}

    experiment: str = "transition"
    direction: str = "down"
    plan: str = ""
    manway: ManwayConfig = field(default_factory=ManwayConfig)
    hold_s: float = 1.5
    abort_base_error_m: float = 0.10
    max_final_tilt_rad: float = 0.15
    clearance_every_ms: int = 10
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        choice("experiment", self.experiment, ("transition",))
        choice("direction", self.direction, ("down", "up"))
        for name in ("abort_base_error_m", "max_final_tilt_rad"):
            positive(name, getattr(self, name))
        # At least one control tick of holding the plan's end, where the verdict is taken.
        in_range("hold_s", self.hold_s, _TICK_S, math.inf, "s")
        integer("clearance_every_ms", self.clearance_every_ms, minimum=1)


def _geometry(plan: TransitionPlan) -> TransitionGeometry:
    """The plan's geometry, its upper tray one of a column whose top is at z = 0."""
    try:
        geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
        geometry.tray_index()
    except (KeyError, TypeError, GeometryError) as exc:
        raise ConfigError(f"the plan's metadata has no usable geometry: {exc}") from None
    return geometry


def plan_tray(plan: TransitionPlan) -> int:
    """The index of the tray whose manway ``plan`` goes through (0: the column's top)."""
    return _geometry(plan).tray_index()


def column_for(plan: TransitionPlan) -> ColumnConfig:
    """The column a plan was made in: its manway in the tray it names (under solid trays when it
    is not the top one), a solid tray below."""
    geometry = _geometry(plan)
    return manway_column(
        geometry.manway,
        spacing_m=geometry.spacing_m,
        thickness_m=geometry.thickness_m,
        trays_above=geometry.tray_index(),
    )


class TransitionLog:
    """Per-tick records: the true q, the plan sample tracked and its q_d, the base's error
    against it (m, rad), the stance set, the detected contacts, whether the clock waited, the
    QP's success, the largest torque ratio and unplanned contact after the step; and, every
    ``clearance_every_ms``, the clearance to the manway's edges (m)."""

    def __init__(self, nq: int, capacity: int) -> None:
        n = len(CONTACT_POINTS)
        self.ticks = TickRecords(
            {
                "t": ((), float),
                "q": ((nq,), float),
                "index": ((), int),
                "q_d": ((nq,), float),
                "base_error": ((2,), float),
                "stance": ((n,), bool),
                "touching": ((n,), bool),
                "waiting": ((), bool),
                "wbc_ok": ((), bool),
                "torque_ratio": ((), float),
                "unplanned": ((), bool),
            },
            capacity,
        )
        self.clearance = TickRecords(
            {
                "clearance_t": ((), float),
                "clearance_m": ((), float),
                "foot_clearance_m": ((), float),
            }
        )

    def arrays(self) -> dict[str, np.ndarray]:
        return {**self.ticks.arrays(), **self.clearance.arrays()}


class _TransitionScorer:
    """The loop's hook for a transition: logs against the plan, the edge clearance and the
    unplanned contacts (ground truth), and the abort and end rules."""

    def __init__(
        self,
        scene: SceneTruth,
        tracker: PlanTracker,
        config: TransitionRunConfig,
        dt_s: float,
        progress: Any,
        capacity: int,
    ) -> None:
        self.scene, self.tracker, self.config = scene, tracker, config
        self.log = TransitionLog(tracker.robot.nq, capacity)
        self.unplanned_pairs: dict[str, float] = {}
        self.aborted = ""
        self.progress = progress
        self._hold_ticks = int(round(config.hold_s / dt_s))
        self._held = 0
        self._dt_s = dt_s

    def before_step(
        self, tick: int, observation: Observation, info: TrackerTick, plant: MuJoCoPlant
    ) -> None:
        log, truth = self.log, plant.state()
        log.ticks.append(
            t=truth.t,
            q=truth.q,
            index=info.index,
            q_d=info.q_d,
            # The base's reference is the plan's sample (or, while settling, the blend onto it).
            base_error=_base_error(info.q_d, truth.q),
            stance=info.stance,
            touching=observation.contact,
            waiting=bool(info.waiting),
            wbc_ok=info.wbc.ok,
        )
        if tick % self.config.clearance_every_ms == 0:
            log.clearance.append(
                clearance_t=truth.t,
                clearance_m=self.scene.clearance(),
                foot_clearance_m=self.scene.feet_below_edges_clearance(),
            )
        if self.progress is not None and tick % 100 == 0:
            plan = self.tracker.plan
            elapsed = self.tracker.index * plan.dt + self._held * self._dt_s
            self.progress.n = round(min(elapsed, self.progress.total), 1)
            self.progress.refresh()

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        log, tracker = self.log, self.tracker
        pairs = unplanned_contacts(plant) + self.scene.feet_against_edges()
        log.ticks.amend(
            torque_ratio=float(np.max(np.abs(plant.actuator_force) / plant.effort_limit)),
            unplanned=bool(pairs),
        )
        for pair in pairs:
            self.unplanned_pairs.setdefault("/".join(pair), float(plant.data.time))
        error = log.ticks["base_error"][-1, 0]
        if error > self.config.abort_base_error_m:
            self.aborted = f"base {error:.3f} m from the plan at t={log.ticks['t'][-1]:.3f} s"
        elif tracker.timed_out:
            self.aborted = f"no touch-down of {tracker.timed_out} within max_wait_s"
        if self.aborted:
            return Stop("abort", self.aborted)
        if tracker.done:
            self._held += 1
            if self._held >= self._hold_ticks:
                return Stop("done", "held the plan's end for hold_s")
        return None


@dataclass
class TransitionRun:
    """One tracked plan: its metrics, the loop's result, the log and the tracker."""

    metrics: dict[str, Any]
    loop: LoopResult
    log: TransitionLog
    plan: TransitionPlan
    tracker: PlanTracker
    estimation: EstimationScorer
    aborted: str = ""
    unplanned_pairs: dict[str, float] = field(default_factory=dict)
    final_tray_feet: list[str] = field(default_factory=list)


def _plan(config: TransitionRunConfig) -> TransitionPlan:
    plan = load_plan(config.plan) if config.plan else load_default_plan(config.direction)
    if plan.direction != config.direction:
        raise ConfigError(
            f"plan {config.plan} goes {plan.direction}, the experiment says {config.direction}"
        )
    try:
        return place_plan(plan, config.manway.manway())
    except GeometryError as exc:
        raise ConfigError(f"manway: {exc}") from None


def run_transition(
    config: TransitionRunConfig, out_dir: Path | None = None, progress: bool = False
) -> RunResult:
    """Track the plan in MuJoCo; with ``out_dir``, write fig6.png and run.mp4."""
    from manway.experiments.figures import plot_fig6

    plan = _plan(config)
    column = column_for(plan)
    plant = MuJoCoPlant(column=column)
    plant.reset(q=plan.q[0])
    scene = SceneTruth(plant, column, plan_tray(plan))
    video = out_dir / "run.mp4" if out_dir is not None and config.output.video else None
    recorder = None
    if video is not None:
        scene.see_through_upper_tray()
        recorder = Recorder(plant.model, video, fps=config.output.fps, camera="side")
    log = RunLog(plant, track_ticks(plan, config, plant.config.control_dt_s))
    try:
        run = track(plant, scene, plan, config, recorder, progress, run_log=log)
    finally:
        if recorder is not None:
            recorder.close()
    figures: tuple[Path, ...] = ()
    if out_dir is not None:
        plot_fig6(run, RobotModel(), out_dir / "fig6.png")
        run.estimation.plot(out_dir / "estimation.png")
        figures = (out_dir / "fig6.png", out_dir / "estimation.png")
        log.save(out_dir, column=column, experiment="transition")
    success = bool(run.metrics["success"])
    reason = "" if success else transition_failure(run)
    return RunResult("transition", success, run.metrics, figures, video, reason, run)


def transition_failure(run: TransitionRun) -> str:
    """``"<code>: <sentence>"``: why a tracked plan failed (empty if it did not)."""
    failure = run.metrics["failure_reason"]
    return "" if failure is None else f"{failure['code']}: {failure['detail']}"


def transition_verdict(
    result: TransitionRun, height_m: float, tilt_rad: float, config: TransitionRunConfig
) -> dict[str, str] | None:
    """None when the tracked plan succeeded, else its first failure as ``{"code", "detail"}``.
    Codes, in the order checked: ``touchdown_timeout``, ``off_plan`` (aborted: the base too far
    from the plan), ``plan_incomplete``, ``unplanned_collision``, ``not_on_target_tray``,
    ``not_level``, ``too_low``; all but the collisions judge the pose the run ends in."""
    if result.tracker.timed_out:
        return failure("touchdown_timeout", result.aborted)
    if result.aborted:
        return failure("off_plan", result.aborted)
    if not result.tracker.done:
        return failure("plan_incomplete", "the plan clock did not reach the plan's end")
    if result.unplanned_pairs:
        return failure(
            "unplanned_collision", f"unplanned contacts: {', '.join(result.unplanned_pairs)}"
        )
    if len(result.final_tray_feet) != 4:
        return failure(
            "not_on_target_tray", f"feet on the target tray at the end: {result.final_tray_feet}"
        )
    if not tilt_rad < config.max_final_tilt_rad:
        return failure(
            "not_level",
            f"ended tilted {tilt_rad:.3f} rad (max_final_tilt_rad = {config.max_final_tilt_rad})",
        )
    if not height_m >= _MIN_FINAL_HEIGHT_M:
        return failure(
            "too_low",
            f"the base ended {height_m:.3f} m above the target tray (at least "
            f"{_MIN_FINAL_HEIGHT_M} m)",
        )
    return None


def track(
    plant: MuJoCoPlant,
    scene: SceneTruth,
    plan: TransitionPlan,
    config: TransitionRunConfig,
    recorder: Recorder | None = None,
    progress: bool = False,
    sensing: Sensing | None = None,
    estimation: EstimationScorer | None = None,
    run_log: RunLog | None = None,
    hooks: tuple[LoopHook, ...] = (),
    load: TrunkLoad | None = None,
) -> TransitionRun:
    """Track ``plan`` from the plant's current state, then hold its end for ``hold_s``; the
    result carries the log and :func:`transition_metrics`. ``sensing`` (default:
    ``config.sensing``'s, started at the plant's pose) is what the robot observes and
    ``estimation`` scores it; a longer mission hands both on from stage to stage, and its
    ``run_log`` (the replay) too, may watch the loop with more ``hooks``, and hands on the
    trunk ``load`` an earlier transition identified (the tracker's QP starts with it)."""
    from tqdm import tqdm

    robot = RobotModel()
    tracker = PlanTracker(robot, plan, config.tracking, load)
    dt = plant.config.control_dt_s
    ticks = track_ticks(plan, config, dt)
    bar = tqdm(
        total=round(plan.duration_s + config.hold_s, 1),
        unit="sim s",
        disable=not progress,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s",
    )
    scorer = _TransitionScorer(scene, tracker, config, dt, bar, ticks)
    if sensing is None:
        tray_z_m = float(plan.metadata["geometry"]["upper_z_m"])
        sensing = make_sensing(config.sensing, plant, config.manway.manway(), tray_z_m, robot)
    if estimation is None:
        estimation = EstimationScorer(sensing, ticks)
    clipped = plant.clipped_ticks
    try:
        loop = simulate(
            plant,
            tracker,
            sensing,
            ticks,
            hooks=(scorer, estimation, *((run_log,) if run_log else ()), *hooks),
            recorder=recorder,
        )
    finally:
        bar.close()
    run = TransitionRun(
        metrics={},
        loop=loop,
        log=scorer.log,
        plan=plan,
        tracker=tracker,
        estimation=estimation,
        aborted=scorer.aborted,
        unplanned_pairs=scorer.unplanned_pairs,
    )
    target = plan_tray(plan) + (1 if plan.direction == "down" else 0)
    run.final_tray_feet = scene.feet_on_tray(target)
    run.metrics = transition_metrics(run, robot, config, target)
    run.metrics["torque_clipped_ticks"] = {
        "plant": plant.clipped_ticks - clipped,
        "integrator": tracker.integrator.clipped_ticks,
    }
    run.metrics.update(estimation.metrics(dt))
    return run


def _load_metrics(tracker: PlanTracker) -> dict[str, Any]:
    """The trunk load the tracker identified during its settle and the one its QP ended with
    (docs/transition.md, "An unmodelled load")."""
    out: dict[str, Any] = {"identified": tracker.identified is not None}
    if tracker.identified is not None:
        out["applied"] = tracker.identified_applied
        out["samples"] = tracker.identified.samples
    load = tracker.load
    out["mass_kg"] = 0.0 if load is None else load.mass_kg
    out["first_moment_kgm"] = [0.0] * 3 if load is None else load.first_moment_kgm.tolist()
    return out


def track_ticks(plan: TransitionPlan, config: TransitionRunConfig, dt_s: float) -> int:
    """The tick budget of tracking ``plan``: the plan, the settle, four waits at most, the
    hold."""
    t = config.tracking
    return int(round((plan.duration_s + t.settle_s + 4 * t.max_wait_s + config.hold_s) / dt_s))


def _base_error(q_ref: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(position error m, orientation error rad) of the base against a reference."""
    rotation = base_rotation(q_ref).T @ base_rotation(q)
    return float(np.linalg.norm(q[:3] - q_ref[:3])), float(np.linalg.norm(pin.log3(rotation)))


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in a boolean array."""
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def _transition_time(t: np.ndarray, idx: np.ndarray, plan: TransitionPlan) -> float:
    """Time from the start until the plan clock reached its last sample (NaN if it did not), s."""
    end = np.flatnonzero(idx == plan.t.size - 1)
    return float(t[end[0]] - t[0]) if end.size else math.nan


def transition_metrics(
    result: TransitionRun, robot: RobotModel, config: TransitionRunConfig, target_tray: int
) -> dict[str, Any]:
    """The experiment's figures of merit, measured on the simulated robot."""
    a = result.log.arrays()
    plan, tracker = result.plan, result.tracker
    q, idx = a["q"], a["index"]
    errors = a["base_error"]
    iq = robot.actuated_q_index
    revolute = np.array([name != "arm_extend" for name in robot.actuated_joints])
    own = np.abs(q[:, iq] - a["q_d"][:, iq])
    from_plan = np.abs(q[:, iq] - plan.q[idx][:, iq])
    roll, pitch = roll_pitch(q[-1])
    ground = -target_tray * plan.metadata["geometry"]["d_L_m"]
    height = float(q[-1, 2] - ground)
    unplanned = int(np.sum(a["unplanned"]))
    final_pos_err, final_rot_err = _base_error(plan.q[-1], q[-1])
    failure = transition_verdict(result, height, max(abs(roll), abs(pitch)), config)
    return {
        "success": failure is None,
        "failure_reason": failure,
        "direction": plan.direction,
        "aborted": result.aborted,
        "plan_completed": bool(tracker.done),
        "touchdown_timeout": tracker.timed_out,
        "final_feet_on_target_tray": result.final_tray_feet,
        "final_base_height_above_target_m": height,
        "final_tilt_rad": [float(roll), float(pitch)],
        "final_base_position_error_m": final_pos_err,
        "final_base_orientation_error_rad": final_rot_err,
        "max_base_position_error_m": float(errors[:, 0].max()),
        "max_base_orientation_error_rad": float(errors[:, 1].max()),
        "max_joint_error_rad": float(own[:, revolute].max()),
        "max_extender_error_m": float(own[:, ~revolute].max()),
        "max_joint_deviation_from_plan_rad": float(from_plan[:, revolute].max()),
        "unplanned_collisions": unplanned,
        "unplanned_pairs_first_t_s": result.unplanned_pairs,
        "min_clearance_to_manway_edges_m": float(np.min(a["clearance_m"])),
        "min_foot_clearance_to_manway_edges_m": float(np.min(a["foot_clearance_m"])),
        "max_torque_ratio": float(np.max(a["torque_ratio"])),
        "qp_failures": int(np.sum(~a["wbc_ok"])),
        "qp_failures_max_consecutive": _longest_run(~a["wbc_ok"]),
        "waited_for_touchdown_s": float(tracker.waited_s),
        "late_touchdown_s": float(tracker.late_s),
        "waits_run_on": int(tracker.run_on),
        "liftoffs_held_s": float(tracker.held_s),
        "liftoff_holds_run_on": int(tracker.held_run_on),
        "trunk_load": _load_metrics(tracker),
        "duration_s": _transition_time(a["t"], idx, plan),
        "simulated_s": float(a["t"][-1] - a["t"][0]) + plan.dt,
        "plan_duration_s": plan.duration_s,
        "wall_time_s": result.loop.wall_s,
        **deadline_metrics(result.loop.tick_s),
    }
