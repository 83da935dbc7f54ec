"""Running experiment 2: the loop's scorer (ground truth, for the metrics only), the metrics,
the verdict, and the run itself. The mission and its schema are in
:mod:`manway.experiments.approach`, which no simulator state reaches."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from manway.controller import Controller, TickInfo, WalkingPolicy
from manway.experiments.approach import (
    ApproachConfig,
    ApproachMission,
    ApproachResume,
    MissionConfig,
    approach_column,
)
from manway.experiments.estimation_score import EstimationScorer
from manway.experiments.result import RunResult, deadline_metrics, failure
from manway.experiments.walk import TrayAboveClearance, start_q
from manway.locomotion import a1_legs
from manway.robot import FEET, RobotModel, wrap_angle, yaw_of
from manway.safety import ReachableReplanner
from manway.sim.ground_truth import feet_touching, unplanned_contacts
from manway.sim.loop import FallMonitor, LoopHook, LoopResult, Stop, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.render import Recorder
from manway.sim.run_log import RunLog
from manway.sim.sensing import Sensing, make_sensing
from manway.sim.tick_records import TickRecords
from manway.types import Observation

__all__ = [
    "ApproachRun",
    "approach_metrics",
    "approach_ticks",
    "approach_verdict",
    "run_approach",
    "save_replay",
    "simulate_approach",
]

#: A touchdown is a contact that begins after the foot was off this long: a stance foot that
#: flickers for a tick is not a new step, s.
_DEBOUNCE_S = 0.03
#: A foot centre this far below its tray's surface (m) is below the surface.
_SUNK_DEPTH_M = 0.01
#: A touchdown this far below the tray's surface (m) is on no tray surface: in the hole.
_HOLE_DEPTH_M = 0.05


class _ApproachScorer:
    """The loop's hook for experiment 2: per-tick records from the simulator (ground truth:
    touchdowns, feet sunk into the hole) and the mission's end."""

    def __init__(
        self,
        mission: ApproachMission,
        robot: RobotModel,
        progress: Any,
        capacity: int = 4096,
        tray_z_m: float = 0.0,
    ) -> None:
        self.mission, self.robot, self.progress = mission, robot, progress
        #: The surface of the tray the robot walks on (world z, m).
        self.tray_z_m = tray_z_m
        #: Per tick: time (s), the true q, the gait running ("crawl" or "trot") and whether
        #: the whole-body QP solved.
        self.records = TickRecords(
            {
                "t": ((), float),
                "q": ((robot.nq,), float),
                "crawl": ((), bool),
                "wbc_ok": ((), bool),
            },
            capacity,
        )
        self.touchdowns: list[tuple[float, str, np.ndarray]] = []
        self.entries: list[tuple[float, str]] = []
        self._last_contact_t = np.zeros(4)
        self._sunk = np.zeros(4, dtype=bool)
        self._at_rest = False
        self._observed_xy = np.zeros(2)
        #: Ticks with a contact of the world other than a foot's (or the roller's).
        self.unplanned_ticks = 0
        #: Each such pair ("body/body") and when it was first seen, s.
        self.unplanned_pairs: dict[str, float] = {}
        #: The same for contacts between two robot bodies (reported, not a failure: see
        #: docs/approach.md).
        self.self_contact_ticks = 0
        self.self_contact_pairs: dict[str, float] = {}

    @property
    def t(self) -> np.ndarray:
        """(n,) time of each tick, s."""
        return self.records["t"]

    @property
    def q(self) -> np.ndarray:
        """(n, nq) the true configuration of each tick."""
        return self.records["q"]

    @property
    def wbc_ok(self) -> np.ndarray:
        """(n,) whether each tick's QP solved."""
        return self.records["wbc_ok"]

    def before_step(
        self, tick: int, observation: Observation, info: TickInfo, plant: MuJoCoPlant
    ) -> None:
        truth = plant.state()
        t = truth.t
        self.records.append(
            t=t, q=truth.q, crawl=info.reference.gait == "crawl", wbc_ok=bool(info.wbc.ok)
        )
        # The mission's end is the robot's own decision: on what it observes, not the truth.
        self._observed_xy = observation.state.q[0:2]
        ref = info.reference
        # The crawl is at rest only once it stands: between two of its steps its base stops
        # too, swayed several cm into the next support triangle, and a rest judged there sent
        # the mission back to ``final`` from wherever the sway had put it, over and over.
        self._at_rest = ref.at_rest and (ref.gait != "crawl" or ref.phase == "stand")
        feet = self.robot.foot_positions(truth.q)
        # A foot whose centre sinks below the tray surface over the hole has stepped into the
        # manway even if it never touches anything (it hangs in the hole): once per entry.
        sunk = feet[:, 2] < self.tray_z_m - _SUNK_DEPTH_M
        below = sunk & self.mission.manway.contains(feet[:, :2])
        for i in np.flatnonzero(below & ~self._sunk):
            self.entries.append((t, FEET[i]))
        self._sunk = below
        pairs = unplanned_contacts(plant)
        world = [pair for pair in pairs if "world" in pair]
        self.unplanned_ticks += bool(world)
        self.self_contact_ticks += len(world) < len(pairs)
        for pair in pairs:
            seen = self.unplanned_pairs if "world" in pair else self.self_contact_pairs
            seen.setdefault("/".join(pair), t)
        touching = feet_touching(plant)
        new = touching & (t - self._last_contact_t > _DEBOUNCE_S)
        for i in np.flatnonzero(new):
            self.touchdowns.append((t, FEET[i], feet[i].copy()))
        self._last_contact_t[touching] = t
        if self.progress is not None and tick % 1000 == 0:
            self.progress.n = int(t)
            self.progress.set_postfix(phase=self.mission.phase, gait=info.reference.gait)
            self.progress.refresh()

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        if self.mission.unsafe or self.mission.unfit:
            return Stop("abort", self.mission.unsafe or self.mission.unfit)
        if self.mission.finished(self.records["t"][-1], self._observed_xy, self._at_rest):
            return Stop("done", "at the goal for mission.hold_s, at rest")
        return None


@dataclass
class ApproachRun:
    """Everything an approach produced: its metrics, its records and the controller still
    driving the robot (a longer mission goes on with it)."""

    metrics: dict[str, Any]
    loop: LoopResult
    scorer: _ApproachScorer
    mission: ApproachMission
    controller: Controller
    replanner: ReachableReplanner | None
    sensing: Sensing
    estimation: EstimationScorer


def simulate_approach(
    config: ApproachConfig,
    plant: MuJoCoPlant,
    recorder: Recorder | None = None,
    progress: Any = None,
    sensing: Sensing | None = None,
    estimation: EstimationScorer | None = None,
    run_log: RunLog | None = None,
    controller: Controller | None = None,
    resume: ApproachResume | None = None,
    hooks: Callable[[ApproachMission, ReachableReplanner | None], tuple[LoopHook, ...]]
    | None = None,
) -> ApproachRun:
    """Run the approach on ``plant`` (built on :func:`approach_column`, at the start pose).

    ``sensing`` (default: ``config.sensing``'s, started at the plant's pose) is what the robot
    observes and ``estimation`` scores it; a longer mission hands both on from stage to stage,
    and its ``run_log`` (the replay) too. A mission that approaches again from where the robot
    stands passes the ``controller`` already driving it (its gaits go on) and the ``resume``
    point (:class:`ApproachResume`); ``hooks`` gives it more loop hooks, built once the
    approach's mission and re-planner exist (its own watchdogs).
    """
    robot = RobotModel()
    mission = ApproachMission(config, dt_s=plant.config.control_dt_s, resume=resume)
    replanner = (
        ReachableReplanner(mission.manway, a1_legs(), config.replanner)
        if config.safety.replanning
        else None
    )
    if controller is None:
        controller = Controller(robot, config.controller)
    policy = WalkingPolicy(
        controller, mission, mission.gait_h, replanner=replanner, height_m=config.gait.height_m
    )
    tray_z_m = plant.column.tray_top_z(config.tray)
    if sensing is None:
        sensing = make_sensing(config.sensing, plant, mission.manway, tray_z_m, robot)
    ticks = approach_ticks(config, plant)
    if estimation is None:
        estimation = EstimationScorer(sensing, ticks)
    scorer = _ApproachScorer(mission, robot, progress, ticks, tray_z_m)
    above = TrayAboveClearance(plant, config.tray) if config.tray > 0 else None
    clipped = plant.clipped_ticks, controller.impedance.clipped_ticks
    extra = hooks(mission, replanner) if hooks is not None else ()
    loop = simulate(
        plant,
        policy,
        sensing,
        ticks,
        hooks=(
            FallMonitor(ground_z_m=tray_z_m),
            scorer,
            estimation,
            *((run_log,) if run_log else ()),
            *((above,) if above else ()),
            *extra,
        ),
        recorder=recorder,
    )
    run = ApproachRun({}, loop, scorer, mission, controller, replanner, sensing, estimation)
    run.metrics = approach_metrics(run)
    if above is not None:
        run.metrics.update(above.metrics())
    run.metrics.update(estimation.metrics(plant.config.control_dt_s))
    run.metrics["torque_clipped_ticks"] = {
        "plant": plant.clipped_ticks - clipped[0],
        "integrator": controller.impedance.clipped_ticks - clipped[1],
    }
    return run


def approach_ticks(config: ApproachConfig, plant: MuJoCoPlant) -> int:
    """The approach's tick budget: its timeout."""
    return int(round(config.mission.timeout_s / plant.config.control_dt_s))


def save_replay(log: RunLog, run: ApproachRun, out_dir: Path, experiment: str) -> None:
    """The replay of a run that walked the approach (docs/viewer.md): its ellipses, footholds
    and re-plans."""
    m = run.mission
    log.save(
        out_dir,
        barriers={"h_path": m.h_path, "h_path_enforced": m.enforced, "h_gait": m.h_gait},
        touchdowns=run.controller.locomotion.touchdowns,
        replans=run.replanner.records if run.replanner is not None else (),
        experiment=experiment,
    )


def approach_metrics(run: ApproachRun) -> dict[str, Any]:
    """The experiment's figures of merit, measured on the simulated robot, and its verdict
    (:func:`approach_verdict`)."""
    sc, mission = run.scorer, run.mission
    q = np.asarray(sc.q)
    p = q[:, 0:2]
    in_manway = [
        td
        for td in sc.touchdowns
        if mission.manway.contains(td[2][:2]) or td[2][2] < sc.tray_z_m - _HOLE_DEPTH_M
    ]
    # A resumed approach drives a controller that walked before it: its own switches only.
    switches = [
        [float(d.t), d.from_gait, d.to_gait]
        for d in run.controller.locomotion.log
        if d.event == "switch" and d.t >= sc.t[0]
    ]
    records = run.replanner.records if run.replanner is not None else []
    metrics: dict[str, Any] = {
        "success": False,
        "failure_reason": None,
        "reached_goal": False,
        "goal_position_error_m": float(np.linalg.norm(p[-1] - mission.goal_world)),
        "goal_yaw_error_rad": abs(wrap_angle(yaw_of(q[-1]) - mission.goal_yaw_world)),
        "min_h_path_paper": float(np.min(mission.h_path.h(p))),
        "min_h_path_enforced": float(np.min(mission.enforced.h(p))),
        "min_h_path_reference": float(np.min(mission.h_path.h(mission.p_ref_log["p_ref"]))),
        "touchdowns_in_manway": len(in_manway),
        "touchdowns": len(sc.touchdowns),
        "feet_into_manway": len(sc.entries),
        "unplanned_collision_ticks": int(sc.unplanned_ticks),
        "unplanned_pairs_first_t_s": dict(sc.unplanned_pairs),
        "self_contact_ticks": int(sc.self_contact_ticks),
        "self_contact_pairs_first_t_s": dict(sc.self_contact_pairs),
        "replanned_footholds": len(records),
        "replanned_by_foot": {f: sum(r.foot == f for r in records) for f in FEET},
        "gait_switches": switches,
        "fell": bool(run.loop.fell),
        "fall_reason": run.loop.fall_reason,
        "phases": [[float(t), name] for t, name in mission.phase_log],
        "final_phase": mission.phase,
        "filter_modified_ticks": mission.filter_modified,
        "filter_fallback_ticks": mission.filter_fallbacks,
        "stopped_by_filter": mission.unsafe,
        "stopped_by_estimate": mission.unfit,
        "qp_failures": int(np.sum(~np.asarray(sc.wbc_ok))),
        "sim_duration_s": float(sc.t[-1] - sc.t[0]),
        "wall_time_s": run.loop.wall_s,
        **deadline_metrics(run.loop.tick_s),
    }
    failure = approach_verdict(metrics, run.mission.config.mission)
    metrics["reached_goal"] = failure is None or failure["code"] != "goal_missed"
    metrics["success"] = failure is None
    metrics["failure_reason"] = failure
    return metrics


def approach_verdict(metrics: dict[str, Any], mission: MissionConfig) -> dict[str, str] | None:
    """None when the run succeeded, else its first failure as ``{"code", "detail"}``.

    Success: at the end of the run the base is within ``goal_tolerance_m`` of the goal and its
    heading within ``yaw_tolerance_rad``; over the whole run no touchdown in the manway, no foot
    into it, the base outside h_path (the paper's ellipse, h >= 0), no fall, no unplanned
    collision (a contact of the world other than a foot's or the roller's), and the filter never
    stopped the mission. Codes, in the order checked:
    ``stopped_by_filter``, ``estimate_unfit``, ``fell``, ``foot_in_manway``, ``entered_h_path``,
    ``unplanned_collision``, ``goal_missed``.
    """
    m = metrics
    if m["stopped_by_filter"]:
        return failure("stopped_by_filter", m["stopped_by_filter"])
    if m["stopped_by_estimate"]:
        return failure("estimate_unfit", m["stopped_by_estimate"])
    if m["fell"]:
        return failure("fell", f"fell ({m['fall_reason']})")
    if m["touchdowns_in_manway"] or m["feet_into_manway"]:
        return failure(
            "foot_in_manway",
            f"{m['touchdowns_in_manway']} touchdowns in the manway, "
            f"{m['feet_into_manway']} feet sunk into it",
        )
    if not m["min_h_path_paper"] >= 0.0:
        return failure(
            "entered_h_path",
            f"the base entered h_path (the paper's ellipse): min h = {m['min_h_path_paper']:.3f}",
        )
    if m["unplanned_collision_ticks"]:
        pairs = ", ".join(m["unplanned_pairs_first_t_s"])
        return failure(
            "unplanned_collision",
            f"{m['unplanned_collision_ticks']} ticks of unplanned contact ({pairs})",
        )
    position, yaw = m["goal_position_error_m"], m["goal_yaw_error_rad"]
    if not (position <= mission.goal_tolerance_m and yaw <= mission.yaw_tolerance_rad):
        return failure(
            "goal_missed",
            f"ended {position:.3f} m and {yaw:.3f} rad from the goal (tolerances "
            f"{mission.goal_tolerance_m} m, {mission.yaw_tolerance_rad} rad), in phase "
            f"{m['final_phase']}",
        )
    return None


def run_approach(
    config: ApproachConfig,
    out_dir: Path | None = None,
    progress: bool = False,
    plant: MuJoCoPlant | None = None,
) -> RunResult:
    """The experiment on its own: simulate; with ``out_dir``, write metrics.json, fig8.png,
    estimation.png, replay.npz and run.mp4. ``plant`` (default: the nominal one on
    :func:`approach_column`) is where it runs: a campaign passes a perturbed one."""
    from tqdm import tqdm

    from manway.experiments.figures import plot_fig8

    if plant is None:
        plant = MuJoCoPlant(column=approach_column(config))
    plant.reset(q=start_q(RobotModel(), plant.column, config.tray, config.controller.arm_pose))
    video = out_dir / "run.mp4" if out_dir is not None and config.output.video else None
    recorder = Recorder(plant.model, video, fps=config.output.fps) if video else None
    bar = tqdm(total=int(config.mission.timeout_s), unit="sim s", disable=not progress)
    log = RunLog(plant, approach_ticks(config, plant))
    try:
        run = simulate_approach(config, plant, recorder, bar, run_log=log)
    finally:
        bar.close()
        if recorder is not None:
            recorder.close()
    figures: tuple[Path, ...] = ()
    if out_dir is not None:
        plot_fig8(run, out_dir / "fig8.png")
        run.estimation.plot(out_dir / "estimation.png")
        save_replay(log, run, out_dir, "approach")
        figures = (out_dir / "fig8.png", out_dir / "estimation.png")
    failure = run.metrics["failure_reason"]
    reason = "" if failure is None else f"{failure['code']}: {failure['detail']}"
    return RunResult("approach", run.metrics["success"], run.metrics, figures, video, reason, run)
