"""Walking in closed loop: MuJoCo as the plant, the whole-body QP in control at 1 kHz.

Each scenario is simulated once (module fixtures) on a tray without a manway, from the standing
keyframe; the tests check its physical outcome. The constant-command walks run through the walk
experiment's own loop (:func:`manway.experiments.walk.simulate_walk`); the gait switch and the
push run the same loop with their own command source and hook. Velocities are in the heading
(yaw-only) frame the command is given in, averaged after a 1 s settle
(:func:`manway.experiments.walk.walk_metrics`). Measured figures are attached to the test reports
as properties (``--junitxml`` shows them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from manway.controller import ConstantCommand, Controller, ControllerConfig, WalkingPolicy
from manway.experiments.specs import OutputConfig
from manway.experiments.walk import WalkConfig, WalkLog, simulate_walk, walk_metrics
from manway.locomotion import CRAWL_ORDER, Command, CrawlConfig, TrotConfig
from manway.polygon import support_margin
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.robot.names import FEET
from manway.sim.loop import FallMonitor, LoopResult, Stop, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import IdealSensing
from manway.types import Observation
from manway.world import ColumnConfig, TrayConfig

#: Mean velocity tolerance, relative to the command.
VELOCITY_RTOL = 0.2
#: Least distance (m) of the true CoM's ground projection inside the support triangle of the
#: measured feet while a leg swings. The crawl plans 3 cm on its latched stance feet; in closed
#: loop 2.0-2.2 cm is measured (a swing foot still in the air at its planned touchdown lands a
#: few cm from where its stance was latched), so 1.5 cm: half the plan, 5 mm under the data.
CRAWL_MARGIN_M = 0.015
#: The walking-speed push: 20 N along +y on the trunk for 0.1 s from PUSH_START_S.
PUSH_N = 20.0
PUSH_START_S = 2.0
PUSH_DURATION_S = 0.1


def _plant(start_xy: tuple[float, float]) -> MuJoCoPlant:
    """Two trays without a manway in a column of radius 3 m, the robot starting at
    ``start_xy``: room for 4.5 m of walking in one direction (15 s at 0.3 m/s)."""
    column = ColumnConfig(
        trays=(TrayConfig(manway=None), TrayConfig(manway=None)),
        column_center_m=(0.0, 0.0),
        column_radius_m=3.0,
        start_xy_m=start_xy,
    )
    plant = MuJoCoPlant(column=column)
    plant.reset()
    return plant


@dataclass
class _Run:
    log: WalkLog
    loop: LoopResult
    arrays: dict[str, np.ndarray]
    metrics: dict
    #: The walking controller, for the runs that build their own policy (None otherwise).
    controller: Controller | None = None


def _walk(config: WalkConfig, start_xy: tuple[float, float]) -> _Run:
    """The walk experiment's loop for ``config``, started at ``start_xy``."""
    log, loop = simulate_walk(config, plant=_plant(start_xy))
    return _Run(log, loop, log.arrays(), walk_metrics(log, loop))


def _simulate(commands, duration_s: float, plant: MuJoCoPlant, h_gait, hooks=()) -> _Run:
    """The walk experiment's loop with another command source, h_gait and extra hooks."""
    robot = RobotModel()
    controller = Controller(robot, ControllerConfig())
    policy = WalkingPolicy(controller, commands, h_gait)
    log = WalkLog(robot)
    ticks = int(round(duration_s / plant.config.control_dt_s))
    loop = simulate(plant, policy, IdealSensing(plant), ticks, hooks=(FallMonitor(), log, *hooks))
    return _Run(log, loop, log.arrays(), walk_metrics(log, loop), controller)


def _assert_walked(run: _Run, duration_s: float) -> None:
    """No fall and the whole duration simulated."""
    fell, reason, t_end = run.loop.fell, run.loop.fall_reason, float(run.arrays["t"][-1])
    assert not fell, f"fell at t = {t_end:.3f} s: {reason}"
    assert t_end == pytest.approx(duration_s - 1e-3, abs=1e-6)


def _assert_wbc_in_control(run: _Run, record_property) -> None:
    """The QP is solved at every tick but a few isolated ones: its fallback (the previous
    tau held for one 1 ms tick) is never taken twice in a row, and at under 0.1 % of ticks."""
    failed = ~run.arrays["wbc_ok"]
    record_property("qp_fallback_ticks", int(failed.sum()))
    consecutive = int(np.max(np.diff(np.flatnonzero(np.r_[True, ~failed, True])) - 1))
    assert consecutive <= 1, f"{consecutive} fallbacks in a row"
    assert failed.mean() < 1e-3, f"{failed.sum()} fallbacks in {len(failed)} ticks"


def _record(record_property, run: _Run) -> None:
    record_property("mean_velocity_body", [round(x, 4) for x in run.metrics["mean_velocity_body"]])
    record_property("wall_time_s", round(run.metrics["wall_time_s"], 1))


def _config(gait: str, duration_s: float, **command: float) -> WalkConfig:
    return WalkConfig(gait=gait, duration_s=duration_s, output=OutputConfig(video=False), **command)


# --- trot ----------------------------------------------------------------------------------------

#: name: (walk, start (x, y) opposite to the walking direction).
TROT_CASES = {
    "forward": (_config("trot", 15.0, vx_mps=0.3), (-2.4, 0.0)),
    "sideways": (_config("trot", 7.0, vx_mps=0.0, vy_mps=0.2), (0.0, -1.0)),
    "yaw": (_config("trot", 7.0, vx_mps=0.0, wz_radps=0.5), (0.0, 0.0)),
}


@pytest.fixture(scope="module", params=list(TROT_CASES))
def trot(request) -> tuple[str, _Run]:
    config, start = TROT_CASES[request.param]
    return request.param, _walk(config, start)


def test_trot_tracks_the_command_without_falling(trot, record_property) -> None:
    name, run = trot
    _record(record_property, run)
    config, _ = TROT_CASES[name]
    _assert_walked(run, config.duration_s)
    assert set(run.arrays["gait"]) == {"trot"}
    mean = np.asarray(run.metrics["mean_velocity_body"])
    target = np.array([config.vx_mps, config.vy_mps, config.wz_radps])
    axis = int(np.argmax(np.abs(target)))
    assert mean[axis] == pytest.approx(target[axis], rel=VELOCITY_RTOL), (
        f"{name}: mean (vx, vy, wz) = {mean} for a command of {target}"
    )
    # The other components stay small: linear ones within 20 % of the commanded speed (0.04 m/s
    # for a turn on the spot), the yaw rate within 0.1 rad/s.
    speed = float(np.hypot(config.vx_mps, config.vy_mps))
    off_linear = VELOCITY_RTOL * speed if speed > 0.0 else 0.04
    for i, bound in ((0, off_linear), (1, off_linear), (2, 0.1)):
        if i != axis:
            assert abs(mean[i]) < bound, f"{name}: component {i} of {mean} exceeds {bound}"


def test_trot_moves_diagonal_pairs_together(trot) -> None:
    """The plan is a trot: FR with RL, FL with RR, never both pairs up, swings (1 - D) of the
    time. Each foot's touchdown follows its detected contact (early on the way down, or late
    by at most the double support), so pairs lift off together and land within it."""
    _, run = trot
    planned = run.arrays["planned_contact"]
    config = TrotConfig()
    fr, fl, rr, rl = (FEET.index(f) for f in ("FR", "FL", "RR", "RL"))
    liftoff = planned[:-1] & ~planned[1:]
    np.testing.assert_array_equal(liftoff[:, fr], liftoff[:, rl])
    np.testing.assert_array_equal(liftoff[:, fl], liftoff[:, rr])
    assert (planned[:, fr] | planned[:, fl]).all()
    assert (planned[:, rl] | planned[:, rr]).all()
    swing_fraction = (~planned).mean(axis=0)
    shortest = config.touchdown.early_fraction * config.swing_duration_s / config.period_s
    longest = (config.swing_duration_s + config.double_support_s) / config.period_s
    assert np.all((shortest <= swing_fraction) & (swing_fraction <= longest)), swing_fraction


def test_trot_wbc_stays_in_control(trot, record_property) -> None:
    _assert_wbc_in_control(trot[1], record_property)


# --- crawl ---------------------------------------------------------------------------------------

CRAWL = _config("crawl", 20.0, vx_mps=0.1)
CRAWL_DURATION_S = CRAWL.duration_s


@pytest.fixture(scope="module")
def crawl() -> _Run:
    return _walk(CRAWL, (-1.0, 0.0))


def test_crawl_walks_without_falling(crawl, record_property) -> None:
    _record(record_property, crawl)
    _assert_walked(crawl, CRAWL_DURATION_S)
    assert set(crawl.arrays["gait"]) == {"crawl"}
    vx, vy, wz = crawl.metrics["mean_velocity_body"]
    assert vx == pytest.approx(CRAWL.vx_mps, rel=VELOCITY_RTOL)
    assert abs(vy) < VELOCITY_RTOL * CRAWL.vx_mps
    assert abs(wz) < 0.05


def test_crawl_never_plans_two_feet_in_the_air(crawl) -> None:
    airborne = (~crawl.arrays["planned_contact"]).sum(axis=1)
    assert airborne.max() == 1
    assert (airborne == 1).any()


def test_crawl_swings_fl_rr_fr_rl_in_turn(crawl) -> None:
    planned = crawl.arrays["planned_contact"]
    swinging = [tuple(np.flatnonzero(~p)) for p in planned]
    starts = [FEET[s[0]] for k, s in enumerate(swinging) if s and (k == 0 or swinging[k - 1] != s)]
    assert len(starts) >= 4 * 4, f"only {len(starts)} swings in {CRAWL_DURATION_S} s"
    expected = (list(CRAWL_ORDER) * len(starts))[: len(starts)]
    assert starts == expected


def test_crawl_keeps_the_com_inside_the_support_triangle(crawl, robot, record_property) -> None:
    """While a leg is up (planned and measured), the true CoM (Pinocchio, measured q) projects
    at least CRAWL_MARGIN_M inside the triangle of the other three measured feet."""
    a = crawl.arrays
    swinging = ~a["planned_contact"] & ~a["actual_contact"]
    ticks = np.flatnonzero(swinging.any(axis=1))
    assert len(ticks) > 0.2 * len(a["t"])
    margins = np.empty(len(ticks))
    for n, k in enumerate(ticks):
        leg = int(np.flatnonzero(swinging[k])[0])
        triangle = np.delete(a["foot_position"][k, :, :2], leg, axis=0)
        com = pin.centerOfMass(robot.model, robot.data, a["q"][k])
        margins[n] = support_margin(com[:2], triangle)
    worst = int(np.argmin(margins))
    record_property("crawl_swing_ticks", int(len(ticks)))
    record_property("crawl_com_margin_min_m", round(float(margins.min()), 4))
    record_property("crawl_com_margin_p50_m", round(float(np.median(margins)), 4))
    assert margins.min() >= CRAWL_MARGIN_M, (
        f"CoM {margins.min() * 100:.2f} cm inside the triangle at t = {a['t'][ticks[worst]]:.3f} s"
    )


def test_crawl_wbc_stays_in_control(crawl, record_property) -> None:
    _assert_wbc_in_control(crawl, record_property)


# --- trot -> crawl -> trot -----------------------------------------------------------------------

SWITCH_COMMAND = Command(height=STANDING_HEIGHT_M, vx=0.1)
CRAWL_FROM_S = 3.0
TROT_FROM_S = 8.0
SWITCH_DURATION_S = 11.0


class _GaitSchedule:
    """h_gait of time: +1 (trot) before CRAWL_FROM_S, -1 (crawl) until TROT_FROM_S, +1 after.

    The controller hands an h_gait callable the base position only, so the schedule is also the
    command source: called with the observed state just before each controller tick, it sets
    the clock.
    """

    def __init__(self) -> None:
        self.t = 0.0
        self.velocity_world = np.zeros(2)

    def __call__(self, observation: Observation, gait: str) -> Command:
        self.t = observation.state.t
        return SWITCH_COMMAND

    def h_gait(self, base_xy_world: np.ndarray) -> float:
        return -1.0 if CRAWL_FROM_S <= self.t < TROT_FROM_S else 1.0


@pytest.fixture(scope="module")
def switching() -> _Run:
    schedule = _GaitSchedule()
    return _simulate(schedule, SWITCH_DURATION_S, _plant((-0.5, 0.0)), h_gait=schedule.h_gait)


def test_switching_gaits_while_walking_does_not_fall(switching, record_property) -> None:
    _record(record_property, switching)
    t, q = switching.arrays["t"], switching.arrays["q"]
    advance = (q[-1, 0] - q[0, 0]) / (t[-1] - t[0])
    record_property("mean_advance_mps", round(float(advance), 4))
    _assert_walked(switching, SWITCH_DURATION_S)
    assert advance == pytest.approx(SWITCH_COMMAND.vx, rel=VELOCITY_RTOL)


def test_gait_switches_happen_at_all_feet_down(switching, record_property) -> None:
    a = switching.arrays
    switches = [d for d in switching.controller.locomotion.log if d.event == "switch"]
    changed = np.flatnonzero(a["gait"][1:] != a["gait"][:-1]) + 1
    record_property("switch_times_s", [round(d.t, 3) for d in switches])
    record_property(
        "measured_contact_at_switches", [a["actual_contact"][k].tolist() for k in changed]
    )
    assert [(d.from_gait, d.to_gait) for d in switches] == [("trot", "crawl"), ("crawl", "trot")]
    trot_to_crawl, crawl_to_trot = switches
    # The crawl is requested at once and waits at most for the trot's swing to end and its late
    # feet to land (held down for them up to the search's timeout); the trot is requested after
    # the selector's dwell and waits at most one crawl step, for the crawl at rest.
    trot = TrotConfig()
    late = trot.swing_duration_s + trot.touchdown.search_timeout_s
    assert CRAWL_FROM_S <= trot_to_crawl.t <= CRAWL_FROM_S + late + 1e-3
    requested = TROT_FROM_S + ControllerConfig().selector.dwell_s
    assert requested <= crawl_to_trot.t <= requested + CrawlConfig().step_duration_s + 1e-3
    # The crawl takes over on four feet that are on the tray, not on one still in the air.
    k = int(np.searchsorted(a["t"], trot_to_crawl.t - 1e-9))
    assert a["actual_contact"][k].all(), a["actual_contact"][k]
    # The logged gait changes exactly at the switch ticks, each with all four feet planned down.
    np.testing.assert_allclose(a["t"][changed], [d.t for d in switches], atol=1e-9)
    for k, d in zip(changed, switches, strict=True):
        assert (a["gait"][k - 1], a["gait"][k]) == (d.from_gait, d.to_gait)
        assert a["planned_contact"][k].all(), f"switch at t = {d.t} s with a foot planned up"


def test_switching_wbc_stays_in_control(switching, record_property) -> None:
    _assert_wbc_in_control(switching, record_property)


# --- standing push -------------------------------------------------------------------------------

STAND_DURATION_S = 5.0


class _Push:
    """A loop hook: PUSH_N along +y on the trunk from PUSH_START_S for PUSH_DURATION_S."""

    def __init__(self, plant: MuJoCoPlant) -> None:
        self.trunk = plant.model.body("trunk").id

    def before_step(self, tick: int, observation: Observation, info, plant: MuJoCoPlant) -> None:
        t = observation.state.t
        on = PUSH_START_S <= t < PUSH_START_S + PUSH_DURATION_S
        plant.data.xfrc_applied[self.trunk, 1] = PUSH_N if on else 0.0

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        return None


@pytest.fixture(scope="module")
def pushed() -> _Run:
    """Zero command: the controller has no standing gait, so the trot steps in place."""
    plant = _plant((0.0, 0.0))
    stand = ConstantCommand(Command(height=STANDING_HEIGHT_M))
    return _simulate(stand, STAND_DURATION_S, plant, h_gait=1.0, hooks=(_Push(plant),))


def test_stands_through_a_lateral_push(pushed, record_property) -> None:
    a = pushed.arrays
    t, q = a["t"], a["q"]
    y = q[:, 1] - q[0, 1]
    before, after = t < PUSH_START_S, t >= PUSH_START_S
    excursion = float(np.abs(y[after]).max() - np.abs(y[before]).max())
    offset = q[-1, :3] - q[0, :3]
    record_property("push_lateral_excursion_m", round(excursion, 4))
    record_property("push_final_offset_m", offset.round(4).tolist())
    _assert_walked(pushed, STAND_DURATION_S)
    assert excursion > 5e-3, "the push should visibly move the base"
    # It recovers: the base ends near where it stood, at the height it stood.
    assert np.abs(offset).max() < 0.05, f"base moved {offset} m"
    assert np.abs(q[after, 2] - q[0, 2]).max() < 0.05


def test_pushed_wbc_stays_in_control(pushed, record_property) -> None:
    _assert_wbc_in_control(pushed, record_property)
