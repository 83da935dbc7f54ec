"""Experiment 2 (``experiment = "approach"``): walk past the manway under the CBF filter, crawl
near it, keep every foot out of it, then turn and stop on its edge.

Phases (:class:`ApproachMission` decides which, every tick):

1. ``approach``: walk to the intermediate position past the manway; the reference governor
   (:class:`~manway.safety.ReferenceGovernor`: desired controller, tie-break, CBF filter on
   the enforced ellipse, reduced-model integration, tracking pull) gives the gaits their
   velocity. The heading is held at the start yaw.
2. ``turn``: filter off; turn in place to the goal yaw (facing the manway).
3. ``final``: a reference walks to the goal on the manway's edge (the pose a descent starts
   from) and the gaits are commanded its velocity, open loop: the crawl's sway is not fed back.
4. ``done``: a zero command, so the crawl settles its feet and stands still. The run ends at
   rest after ``mission.hold_s``; a robot standing more than half the goal tolerance off the
   goal goes back to ``final`` from where it stands.

The verdict (:func:`approach_verdict`) is taken on the pose the run ends in and on the whole
run.

The gait follows h_gait throughout (trot where h_gait >= 0, crawl where < 0). The filter's
ellipse is the paper's h_path grown by ``safety.filter_margin_m`` along the manway's axes (see
docs/approach.md for why). Intermediate position and goal are given in the manway's frame.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from manway.controller import ControllerConfig
from manway.errors import ConfigError, GeometryError
from manway.experiments.specs import ManwayConfig, OutputConfig, StartConfig
from manway.geometry import Manway
from manway.locomotion import Command
from manway.robot import FEET, FOOT_RADIUS_M, STANDING_HEIGHT_M, RobotModel, wrap_angle, yaw_of
from manway.safety import (
    EllipseBarrier,
    GovernorConfig,
    ReachableReplannerConfig,
    ReferenceGovernor,
    SaturatedP,
    saturate,
)
from manway.sim.plant import PlantConfig
from manway.sim.sensing import SensingConfig
from manway.sim.tick_records import TickRecords
from manway.types import Observation
from manway.validation import choice, in_range, integer, nonnegative, positive
from manway.world import ColumnConfig, manway_column

__all__ = [
    "ApproachConfig",
    "ApproachMission",
    "ApproachResume",
    "GaitConfig",
    "MissionConfig",
    "SafetyConfig",
    "approach_column",
    "enforced_barrier",
]

#: The mission's phases, in the order it goes through them.
PHASES = ("approach", "turn", "final", "done")
#: The final reference has arrived when it is this fraction of the goal tolerance from the goal.
_ARRIVED = 0.1
#: A robot at rest further than this fraction of the goal tolerance from the goal walks back.
_RECENTRE = 0.5
#: The control period, s.
_TICK_S = PlantConfig().control_dt_s


@dataclass(frozen=True)
class SafetyConfig:
    """replanning: footholds out of the manway. path_axes_m, gait_axes_m: (a, b) of h_path and
    h_gait, m, a along the manway's x. filter_margin_m: added to h_path's (a, b) in the filter,
    m. estimate_margin_m: added to both as well, m: the budget for the position estimate's
    error, which the mission checks every tick (3 sigma of the estimate must stay within it,
    or the run stops: docs/estimation.md, "The margin rule"), unless the estimated base is
    further from h_path than 3 sigma and estimate_stop_distance_m (m, the way the robot needs
    to come to rest) together: there the budget does not matter. The filter itself (on/off,
    poles, input bound, tie-break) is ``governor``'s; the re-planner's push and keep-out are
    ``replanner``'s."""

    RENAMED: ClassVar[dict[str, str]] = {
        "path_axes": "path_axes_m",
        "gait_axes": "gait_axes_m",
        "filter": "../governor.filter",
        "poles": "../governor.poles_per_s",
        "accel_bound": "../governor.accel_bound_mps2",
        "tie_break": "../governor.tie_break",
        "replan_eps": "../replanner.eps",
        "replan_margin_m": "../replanner.margin_m",
        "foothold_clearance_m": "../replanner.clearance_m",
    }

    replanning: bool = True
    path_axes_m: tuple[float, float] = (0.19, 0.31)
    gait_axes_m: tuple[float, float] = (0.49, 0.88)
    filter_margin_m: tuple[float, float] = (0.25, 0.14)
    estimate_margin_m: float = 0.05
    estimate_sigmas: float = 3.0
    estimate_stop_distance_m: float = 0.2

    def __post_init__(self) -> None:
        nonnegative("safety.estimate_margin_m", self.estimate_margin_m)
        nonnegative("safety.estimate_stop_distance_m", self.estimate_stop_distance_m)
        positive("safety.estimate_sigmas", self.estimate_sigmas)
        for i, axis in enumerate("ab"):
            positive(f"safety.path_axes_m[{i}] ({axis})", self.path_axes_m[i])
            positive(f"safety.gait_axes_m[{i}] ({axis})", self.gait_axes_m[i])
            nonnegative(f"safety.filter_margin_m[{i}]", self.filter_margin_m[i])


@dataclass(frozen=True)
class MissionConfig:
    """intermediate_m, goal_m: (x, y) in the manway's frame, m; goal_yaw_rad: heading in the
    manway's frame (pi: facing the manway from its +x side). Tolerances end each phase, and
    goal_tolerance_m, yaw_tolerance_rad judge the pose the run ends in.
    crawl_from: the phase from which the crawl is held wherever h_gait would trot: ``"done"``
    (at the goal: a trot there only steps in place), or ``"turn"`` (the turn and the walk onto
    the goal too: a trot turning or stepping onto a goal far from the manway sways some
    10 cm about it and bounces 4-5 cm, which under a tray above with the arm low costs the
    clearance to that tray); ``"final"`` between the two.
    yaw_gain (1/s) and max_yaw_rate_radps of the heading loop; hold_s: least time at the goal
    before the run may end (at rest); hold_gain (1/s): the final reference's gain when it walks
    a robot that stands off the goal back onto it; timeout_s: the whole run. The reduced
    model's speed, gains and pull are ``governor``'s."""

    RENAMED: ClassVar[dict[str, str]] = {
        "intermediate": "intermediate_m",
        "goal": "goal_m",
        "goal_yaw": "goal_yaw_rad",
        "max_yaw_rate": "max_yaw_rate_radps",
        "speed_mps": "../governor.speed_mps",
        "kp": "../governor.kp",
        "kd": "../governor.kd",
        "track_gain": "../governor.track_gain",
        "track_speed_mps": "../governor.track_speed_mps",
        "track_filter_s": "../governor.track_filter_s",
    }

    intermediate_m: tuple[float, float] = (0.56, -0.45)
    goal_m: tuple[float, float] = (0.37, 0.0)
    goal_yaw_rad: float = math.pi
    crawl_from: str = "done"
    intermediate_tolerance_m: float = 0.06
    goal_tolerance_m: float = 0.04
    yaw_tolerance_rad: float = 0.08
    yaw_gain: float = 1.5
    max_yaw_rate_radps: float = 0.5
    hold_s: float = 1.0
    hold_gain: float = 2.0
    timeout_s: float = 90.0

    def __post_init__(self) -> None:
        for name in (
            "intermediate_tolerance_m",
            "goal_tolerance_m",
            "yaw_tolerance_rad",
            "yaw_gain",
            "max_yaw_rate_radps",
            "hold_s",
            "hold_gain",
            "timeout_s",
        ):
            positive(f"mission.{name}", getattr(self, name))
        choice("mission.crawl_from", self.crawl_from, PHASES[1:])


@dataclass(frozen=True)
class GaitConfig:
    """height_m: the body height both gaits walk at, m; crawl_speed_mps, trot_speed_mps: the
    reduced model's speed limit while each gait runs (within the gait's own limit), m/s;
    crawl_lateral_speed_mps: its sideways limit (body frame) while the crawl runs, which steps
    sideways far slower than forwards (CrawlConfig.max_lateral_stride_m), m/s."""

    RENAMED: ClassVar[dict[str, str]] = {"height": "height_m"}

    height_m: float = STANDING_HEIGHT_M
    crawl_speed_mps: float = 0.08
    crawl_lateral_speed_mps: float = 0.04
    trot_speed_mps: float = 0.25

    def __post_init__(self) -> None:
        positive("gait.height_m", self.height_m)
        positive("gait.crawl_speed_mps", self.crawl_speed_mps)
        positive("gait.crawl_lateral_speed_mps", self.crawl_lateral_speed_mps)
        positive("gait.trot_speed_mps", self.trot_speed_mps)

    def speed_limits_mps(self, gait: str) -> tuple[float, float | None]:
        """(forward, sideways) speed limits while ``gait`` runs, m/s; sideways None: the same
        as forward (the trot's limit is a disc)."""
        if gait == "crawl":
            return self.crawl_speed_mps, self.crawl_lateral_speed_mps
        return self.trot_speed_mps, None


@dataclass(frozen=True)
class ApproachConfig:
    """experiments/approach.toml: every parameter of the experiment, the controller's too.

    tray: the column's tray the robot walks on and whose manway it walks to (0: the top one;
    below it, under as many solid trays, with the arm in its low pose: stowed, the robot does
    not fit under the tray above).
    """

    experiment: str = "approach"
    tray: int = 0
    manway: ManwayConfig = field(default_factory=ManwayConfig)
    start: StartConfig = field(default_factory=StartConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    governor: GovernorConfig = field(default_factory=GovernorConfig)
    replanner: ReachableReplannerConfig = field(default_factory=ReachableReplannerConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        if self.experiment != "approach":
            raise ConfigError(f"experiment must be 'approach'. Got {self.experiment!r}")
        integer("tray", self.tray, minimum=0)
        if self.tray > 0 and self.controller.arm_pose != "low":
            raise ConfigError(
                f"tray={self.tray} is under another tray, where the arm must be low: set "
                f'controller.arm_pose = "low" (got {self.controller.arm_pose!r})'
            )
        # At least one control tick (the plant's period), so that a run has a state to judge.
        in_range("mission.timeout_s", self.mission.timeout_s, _TICK_S, math.inf, "s")
        trot, crawl = self.controller.trot, self.controller.crawl
        low = max(trot.height_range_m[0], crawl.height_range_m[0])
        high = min(trot.height_range_m[1], crawl.height_range_m[1])
        # The gaits would clip a height outside their range: refuse it instead.
        in_range("gait.height_m", self.gait.height_m, low, high, "m (both gaits' range)")
        in_range("gait.trot_speed_mps", self.gait.trot_speed_mps, 0.0, trot.max_speed_mps, "m/s")
        in_range("gait.crawl_speed_mps", self.gait.crawl_speed_mps, 0.0, crawl.max_speed_mps, "m/s")
        in_range(
            "gait.crawl_lateral_speed_mps",
            self.gait.crawl_lateral_speed_mps,
            0.0,
            crawl.max_lateral_speed_mps,
            "m/s",
        )
        # The reduced model never runs faster than the faster gait would follow.
        fastest = max(self.gait.trot_speed_mps, self.gait.crawl_speed_mps)
        in_range("governor.speed_mps", self.governor.speed_mps, 0.0, fastest, "m/s (the gaits')")
        manway = self.manway.manway()
        _check_start(self.start, manway)
        start = np.asarray(self.start.position_m, dtype=float)
        if enforced_barrier(self).h(start) < 0.0:
            raise ConfigError(
                f"start.position_m={self.start.position_m} is inside the filter's ellipse "
                f"(h_path grown by safety.filter_margin_m and safety.estimate_margin_m) round "
                f"manway.center_m={self.manway.center_m}: the filter cannot certify a start "
                f"inside its own safe set; start further from the manway"
            )
        try:
            approach_column(self)
        except GeometryError as exc:
            raise ConfigError(
                f"start.position_m={self.start.position_m} with manway.center_m="
                f"{self.manway.center_m}: {exc}"
            ) from None
        for name in ("intermediate_m", "goal_m"):
            local = np.asarray(getattr(self.mission, name))
            if manway.contains(manway.to_world(local), margin=0.05):
                raise ConfigError(
                    f"mission.{name}={tuple(local)} (manway frame) is inside the manway"
                )


@functools.cache
def _standing_feet_body() -> np.ndarray:
    """(4, 2) foot-centre positions of the standing keyframe in the base's yaw frame, m."""
    robot = RobotModel()
    return robot.foot_positions(robot.standing_q)[:, :2] - robot.standing_q[:2]


def _check_start(start: StartConfig, manway: Manway) -> None:
    """ConfigError if the start pose puts a foot (its sphere) over the manway."""
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    feet = np.asarray(start.position_m) + _standing_feet_body() @ np.array([[c, s], [-s, c]])
    over = manway.contains(feet, margin=FOOT_RADIUS_M)
    if np.any(over):
        foot = FEET[int(np.flatnonzero(over)[0])]
        raise ConfigError(
            f"start.position_m={start.position_m}, start.yaw_rad={start.yaw_rad} put the "
            f"{foot} foot over the manway: start the robot on the tray"
        )


@dataclass(frozen=True)
class ApproachResume:
    """Where an approach that does not begin at the configured start begins: a mission that
    approaches again from where the robot stands.

    t_s: the time it begins, s. position_m: the base (x, y) world, m, and yaw_rad: its heading,
    rad, as the robot observes them. phase: ``"approach"`` (the filter's walk past the manway
    from there, the heading held at yaw_rad) or ``"turn"`` (the turn to the goal's heading, then
    the final walk to the goal). crawl: hold the crawl (h_gait = -1) throughout, not the gait
    h_gait picks.
    """

    t_s: float
    position_m: tuple[float, float]
    yaw_rad: float
    phase: str = "approach"
    crawl: bool = False

    def __post_init__(self) -> None:
        if self.phase not in ("approach", "turn"):
            raise ConfigError(f"resume.phase must be 'approach' or 'turn'. Got {self.phase!r}")


class ApproachMission:
    """The phase machine above: each tick, the measured state and the running gait in, the
    gait command out. It records the phases; the reduced-order layer is the governor's.
    ``resume`` (default: none, the configured start at t = 0) begins it elsewhere."""

    def __init__(
        self, config: ApproachConfig, dt_s: float = 1e-3, resume: ApproachResume | None = None
    ) -> None:
        self.config = config
        manway = config.manway.manway()
        self.manway = manway
        s, m, g = config.safety, config.mission, config.governor
        self.h_path = EllipseBarrier(manway.center_array, *s.path_axes_m, manway.yaw)
        self.h_gait = EllipseBarrier(manway.center_array, *s.gait_axes_m, manway.yaw)
        #: The ellipse the filter enforces.
        self.enforced = enforced_barrier(config)
        self.governor = ReferenceGovernor(self.enforced, g, dt_s)
        start = config.start.position_m if resume is None else resume.position_m
        self.governor.reset(np.asarray(start, dtype=float))
        self.goto = SaturatedP(kp=g.kp / g.kd, v_max_mps=g.speed_mps)
        self.hold = SaturatedP(kp=m.hold_gain, v_max_mps=g.speed_mps)
        self.dt_s = dt_s
        #: How often the standing robot was found off the goal and walked back onto it.
        self._recentred = 0
        self.intermediate_world = manway.to_world(np.asarray(m.intermediate_m))
        self.goal_world = manway.to_world(np.asarray(m.goal_m))
        self.goal_yaw_world = wrap_angle(manway.yaw + m.goal_yaw_rad)
        #: The heading the approach phase holds, rad.
        self.heading_rad = config.start.yaw_rad if resume is None else resume.yaw_rad
        #: The crawl is held (h_gait = -1) from the start for a resume that asks for it, and
        #: for everyone from ``mission.crawl_from`` on (at the latest once the mission is
        #: ``done``: at its goal the robot stands on the crawl, wherever the goal is; a trot
        #: only steps in place).
        self._hold_crawl = resume is not None and resume.crawl
        self.phase = "approach" if resume is None else resume.phase
        self._hold_crawl |= PHASES.index(self.phase) >= PHASES.index(m.crawl_from)
        self.p_ref = np.asarray(start, dtype=float).copy()
        #: The velocity the base is commanded to move at (world, m/s): the reduced model's.
        self.velocity_world = np.zeros(2)
        self.filter_modified = 0
        self.filter_fallbacks = 0
        self.phase_log: list[tuple[float, str]] = [
            (0.0 if resume is None else resume.t_s, self.phase)
        ]
        #: The reduced model's position p_ref (x, y), world, m, one row per tick.
        self.p_ref_log = TickRecords(
            {"p_ref": ((2,), float)}, int(math.ceil(config.mission.timeout_s / dt_s))
        )
        self._done_since: float | None = None
        self._final_ref = np.zeros(2)
        #: Why the mission stopped on the filter's word ("" while it has not).
        self.unsafe = ""
        #: Why it stopped because its estimate was unfit to walk by the manway ("": it was fit).
        self.unfit = ""

    def gait_h(self, p: np.ndarray) -> float | np.ndarray:
        """h_gait as the gaits see it: the ellipse's, or -1 (the crawl) while it is held."""
        if self._hold_crawl:
            return np.full(np.shape(p)[:-1], -1.0)
        return self.h_gait.h(p)

    def _path_clearance_m(self, p: np.ndarray) -> float:
        """A lower bound of the distance from ``p`` (outside it) to h_path's ellipse, m: a
        point on the ellipse scaled by s about its centre is at least (s - 1) times the
        shorter semi-axis from it (the ellipse contains the disc of that radius)."""
        scale = math.sqrt(max(float(self.h_path.h(p)) + 1.0, 0.0))
        return (scale - 1.0) * min(self.config.safety.path_axes_m)

    def _set_phase(self, t: float, phase: str) -> None:
        self.phase = phase
        self.phase_log.append((t, phase))
        if PHASES.index(phase) >= PHASES.index(self.config.mission.crawl_from):
            self._hold_crawl = True

    def __call__(self, observation: Observation, gait: str) -> Command:
        """The gait command for this tick (and the phase transitions it implies)."""
        state = observation.state
        m, t = self.config.mission, state.t
        p = state.q[0:2]
        safety = self.config.safety
        spread = safety.estimate_sigmas * observation.position_std_m
        if spread > safety.estimate_margin_m and not self.unfit:
            # The filter's guarantee holds for the true base only while the estimate's error
            # stays within the budget its ellipse was grown by, or while the base is so far
            # from h_path that the larger error cannot reach it before the robot could stop:
            # else stop rather than walk on.
            clearance = self._path_clearance_m(p)
            if clearance < spread + safety.estimate_stop_distance_m:
                self.unfit = (
                    f"the position estimate's {safety.estimate_sigmas:g} sigma "
                    f"({spread:.3f} m) exceeds safety.estimate_margin_m at t={t:.3f} s, "
                    f"{clearance:.3f} m from h_path"
                )
        yaw = yaw_of(state.q)
        yaw_d = self.heading_rad
        limit, lateral = self.config.gait.speed_limits_mps(gait)
        v_cmd = np.zeros(2)
        if self.phase == "approach":
            if np.linalg.norm(self.p_ref - self.intermediate_world) < m.intermediate_tolerance_m:
                self._set_phase(t, "turn")
            else:
                step = self.governor.step(self.intermediate_world, p, limit, lateral, yaw)
                self.p_ref, self.velocity_world = step.p_ref_world, step.v_ref_world
                v_cmd = step.v_command_world
                self.filter_modified += int(step.modified)
                self.filter_fallbacks += int(step.fallback)
                info = step.filter_info
                if info is not None and info.status != "ok" and not self.unsafe:
                    # The filter braked because it cannot certify this state: stop the run
                    # and say so, rather than walk on without the guarantee.
                    self.unsafe = (
                        f"the safety filter cannot guarantee safety at t={t:.3f} s ({info.status})"
                    )
        if self.phase != "approach":
            self.p_ref = p.copy()
            yaw_d = self.goal_yaw_world
        if self.phase == "turn":
            self.velocity_world = np.zeros(2)
            if abs(wrap_angle(yaw_d - yaw)) < m.yaw_tolerance_rad:
                self._set_phase(t, "final")
                self._final_ref = p.copy()
        if self.phase == "final":
            # The reference walks to the goal and the gaits integrate the same command, so
            # their base reference arrives with it; the measured base, which the crawl sways
            # into each support triangle, is not fed back while walking.
            gain = self.goto if self._recentred == 0 else self.hold
            # Within the gait's own sideways limit too, so that the reference walks with its base.
            self.velocity_world = saturate(
                gain(self._final_ref, self.goal_world), limit, lateral, yaw
            )
            self._final_ref = self._final_ref + self.velocity_world * self.dt_s
            if np.linalg.norm(self._final_ref - self.goal_world) < _ARRIVED * m.goal_tolerance_m:
                self._set_phase(t, "done")
                self._done_since = t
        if self.phase == "done":
            # A zero command with the crawl held: the crawl settles its feet and stands (a
            # trot there switches to it first); it holds the base reference where it is (a
            # position, it does not drift).
            self.velocity_world = np.zeros(2)
        if self.phase != "approach":
            v_cmd = self.velocity_world
        self.p_ref_log.append(p_ref=self.p_ref)
        c, s = math.cos(yaw), math.sin(yaw)
        vx = c * v_cmd[0] + s * v_cmd[1]
        vy = -s * v_cmd[0] + c * v_cmd[1]
        wz = 0.0
        if self.phase != "done":
            wz = float(
                np.clip(
                    m.yaw_gain * wrap_angle(yaw_d - yaw),
                    -m.max_yaw_rate_radps,
                    m.max_yaw_rate_radps,
                )
            )
        return Command(height=self.config.gait.height_m, vx=vx, vy=vy, wz=wz)

    def finished(self, t: float, p_world: np.ndarray, at_rest: bool) -> bool:
        """Once per tick, with the measured base (x, y) and whether the gait is at rest (all
        four feet down, the base reference still): True when the run ends, at rest at the
        goal after at least hold_s in ``done``.

        At rest, the base no longer sways, so its position is the one to judge: when it is
        more than half the goal tolerance off the goal, the mission goes back to ``final``
        from there (with ``hold_gain``), rather than end short of the goal."""
        m = self.config.mission
        if not at_rest or self._done_since is None or t - self._done_since < m.hold_s:
            return False
        if np.linalg.norm(p_world - self.goal_world) <= _RECENTRE * m.goal_tolerance_m:
            return True
        self._recentred += 1
        self._done_since = None
        self._final_ref = np.asarray(p_world, dtype=float).copy()
        self._set_phase(t, "final")
        return False


def enforced_barrier(config: ApproachConfig) -> EllipseBarrier:
    """The ellipse the filter enforces: h_path grown by the filter margin and the estimate's
    error budget."""
    s, manway = config.safety, config.manway.manway()
    mx, my = np.asarray(s.filter_margin_m) + s.estimate_margin_m
    return EllipseBarrier(
        manway.center_array, s.path_axes_m[0] + mx, s.path_axes_m[1] + my, manway.yaw
    )


def approach_column(config: ApproachConfig) -> ColumnConfig:
    """The column of the experiment: its manway in tray ``config.tray`` under that many solid
    trays, a solid tray below."""
    return manway_column(
        config.manway.manway(),
        config.start.position_m,
        config.start.yaw_rad,
        trays_above=config.tray,
    )
