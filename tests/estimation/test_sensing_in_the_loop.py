"""The estimated sensing as every experiment's default, and what the safety layer does with its
uncertainty: the keep-out and the mission's error budget grow with it, the scores of a run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from manway.controller import ConstantCommand, Controller, ControllerConfig, WalkingPolicy
from manway.errors import ConfigError
from manway.experiments import load_experiment
from manway.experiments.approach import ApproachConfig, ApproachMission
from manway.experiments.descent import DescentConfig
from manway.experiments.estimation_score import EstimationScorer
from manway.experiments.transition import TransitionRunConfig
from manway.experiments.walk import WalkConfig, open_column
from manway.geometry import Manway
from manway.locomotion import Command, a1_legs
from manway.robot import FEET, STANDING_HEIGHT_M
from manway.safety import ReachableReplanner, ReplanContext
from manway.sim.loop import FallMonitor, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import EstimatedSensing, IdealSensing, SensingConfig, make_sensing
from manway.transition import load_default_plan
from manway.transition.tracking import PlanTracker
from manway.types import Observation, RobotState

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.parametrize(
    "path", ["approach.toml", "descent.toml", "column.toml", "transition_down.toml", "walk.toml"]
)
def test_every_experiment_observes_through_the_estimator_by_default(path):
    config = load_experiment(EXPERIMENTS / path)
    if isinstance(config, DescentConfig):
        sensing = config.approach.sensing
    elif config.experiment == "column":
        # Every walk's, and through the walks every stage's: one estimate spans the mission.
        sensing = config.walk.sensing
    else:
        sensing = config.sensing
    assert sensing.mode == "estimated" and sensing.manway_fix
    for schema in (ApproachConfig, TransitionRunConfig, WalkConfig):
        assert schema().sensing.mode == "estimated"


def test_the_descent_has_one_sensing_for_the_whole_mission():
    with pytest.raises(ConfigError, match=r"descent\.sensing is the approach's"):
        load_experiment(EXPERIMENTS / "descent.toml", ['descent.sensing.mode="ideal"'])
    with pytest.raises(ConfigError, match=r"sensing\.mode"):
        load_experiment(EXPERIMENTS / "approach.toml", ['sensing.mode="psychic"'])


def test_make_sensing_builds_what_the_config_names(robot):
    plant = MuJoCoPlant(column=open_column(1.0))
    plant.reset()
    manway = Manway(center=(2.0, 0.0), size_x=0.381, size_y=0.56)
    ideal = make_sensing(SensingConfig(mode="ideal"), plant, manway, robot=robot)
    assert isinstance(ideal, IdealSensing)
    assert ideal.observe(plant).position_std_m == 0.0
    estimated = make_sensing(SensingConfig(), plant, manway, robot=robot)
    assert isinstance(estimated, EstimatedSensing) and estimated.fix is not None
    no_fix = make_sensing(SensingConfig(manway_fix=False), plant, manway, robot=robot)
    assert isinstance(no_fix, EstimatedSensing) and no_fix.fix is None
    # The estimate starts at the plant's pose, exactly, with no uncertainty yet.
    observation = estimated.observe(plant)
    np.testing.assert_allclose(observation.state.q[:3], plant.state().q[:3], atol=1e-9)
    assert 0.0 <= observation.position_std_m < 1e-3


def _context(position_std_m: float, fl_xy: np.ndarray) -> ReplanContext:
    """The base at the origin, heading +x; FL where given, the other feet under their hips."""
    legs = a1_legs()
    feet = np.array([legs[f].geometry.neutral_xy_trunk(f) for f in FEET])
    feet[FEET.index("FL")] = fl_xy
    return ReplanContext(
        t_s=0.0,
        base_xy_world=np.zeros(2),
        yaw_rad=0.0,
        velocity_world=np.zeros(2),
        height_m=STANDING_HEIGHT_M,
        foot_xy_world=feet,
        position_std_m=position_std_m,
    )


def test_the_keep_out_grows_by_three_sigma_up_to_its_bound():
    # The manway ahead of the robot: its near (-x) edge at x = 0.30 m.
    manway = Manway(center=(0.30 + 0.1905, 0.13), size_x=0.381, size_y=0.56)
    replanner = ReachableReplanner(manway, a1_legs())
    cfg = replanner.config
    assert replanner.uncertainty_margin_m(0.0) == 0.0
    assert replanner.uncertainty_margin_m(0.004) == pytest.approx(0.012)
    assert replanner.uncertainty_margin_m(1.0) == pytest.approx(cfg.max_uncertainty_margin_m)
    # A foothold 6 cm before the edge: outside the 5 cm keep-out of an exact state...
    planned = np.array([0.30 - 0.06, 0.13])
    exact, record = replanner("FL", planned, _context(0.0, np.array([0.10, 0.13])))
    assert record.status == "outside"
    np.testing.assert_allclose(exact, planned)
    # ...inside it when the estimate is 1 cm uncertain (3 sigma: 3 cm more): moved out of it.
    moved, record = replanner("FL", planned, _context(0.01, np.array([0.10, 0.13])))
    assert record.moved
    assert 0.30 - moved[0] >= cfg.clearance_m + 0.03 - 1e-9 or abs(moved[1] - 0.13) > 0.3


def test_a_swing_over_the_hole_is_replaced_by_one_round_it():
    """A small hole under the FL hip: a foot behind it whose planned foothold, outside the
    keep-out, is ahead of it would swing straight over the hole; the re-planner picks a
    reachable foothold whose swing stays clear of it instead."""
    neutral = a1_legs()["FL"].geometry.neutral_xy_trunk("FL")
    manway = Manway(center=tuple(neutral), size_x=0.04, size_y=0.04)
    replanner = ReachableReplanner(manway, a1_legs())
    context = _context(0.0, neutral + np.array([-0.12, 0.0]))
    ahead = neutral + np.array([0.12, 0.0])
    assert not replanner.projection().contains(ahead)
    assert replanner.swing_crosses_hole("FL", ahead[None], context)[0]
    safe, record = replanner("FL", ahead, context)
    assert record.status in ("nearest_reachable", "stay") and record.moved
    assert not replanner.swing_crosses_hole("FL", safe[None], context)[0]
    assert not replanner.projection().contains(safe)
    # A foothold beside the start is reached without passing the hole: left as planned.
    beside = neutral + np.array([-0.12, 0.06])
    kept, record = replanner("FL", beside, context)
    assert record.status == "outside"
    np.testing.assert_allclose(kept, beside)


def test_the_tracker_expects_the_contacts_it_waits_for(robot):
    plan = load_default_plan("down")
    tracker = PlanTracker(robot, plan)
    lands = np.flatnonzero(np.any(plan.active[1:] & ~plan.active[:-1], axis=1))[0] + 1
    tracker.index = lands - 1
    expected = tracker.planned_contact
    # The contact set down at the next sample is expected now: the detector's prior leans to it.
    assert np.all(expected[plan.active[lands]]) and np.all(expected[plan.active[lands - 1]])


def test_the_mission_stops_when_its_estimate_exceeds_the_error_budget(robot):
    config = load_experiment(EXPERIMENTS / "approach.toml")
    mission = ApproachMission(config)
    budget = config.safety.estimate_margin_m / config.safety.estimate_sigmas
    # Beside the manway, 5 cm outside h_path: the budget decides.
    q = robot.standing_q.copy()
    q[0:2] = config.manway.manway().to_world(np.array([-config.safety.path_axes_m[0] - 0.05, 0]))
    state = RobotState(q=q, v=np.zeros(robot.nv), t=0.0)
    mission(Observation(state, np.ones(5, dtype=bool), position_std_m=0.5 * budget), "trot")
    assert not mission.unfit
    mission(Observation(state, np.ones(5, dtype=bool), position_std_m=1.1 * budget), "trot")
    assert "estimate_margin_m" in mission.unfit
    # The filter's ellipse is h_path grown by the filter margin and the error budget.
    a = config.safety.path_axes_m[0] + config.safety.filter_margin_m[0]
    assert mission.enforced.a == pytest.approx(a + config.safety.estimate_margin_m)


def test_far_from_the_manway_an_estimate_beyond_its_budget_walks_on(robot):
    # 3 sigma = 2 budgets: the robot may walk on where h_path is further than that and the
    # way it needs to stop, and must stop where it is nearer.
    config = load_experiment(EXPERIMENTS / "approach.toml")
    safety = config.safety
    spread = 2.0 * safety.estimate_margin_m
    need = spread + safety.estimate_stop_distance_m
    manway = config.manway.manway()
    shorter = int(np.argmin(safety.path_axes_m))
    for beyond, unfit in ((need + 0.01, False), (need - 0.01, True)):
        mission = ApproachMission(config)
        # Along the ellipse's shorter axis the clearance bound is the exact distance.
        local = np.zeros(2)
        local[shorter] = safety.path_axes_m[shorter] + beyond
        q = robot.standing_q.copy()
        q[0:2] = manway.to_world(local)
        state = RobotState(q=q, v=np.zeros(robot.nv), t=0.0)
        std = spread / safety.estimate_sigmas
        mission(Observation(state, np.ones(5, dtype=bool), position_std_m=std), "trot")
        assert bool(mission.unfit) == unfit, (beyond, mission.unfit)


def test_the_clearance_bound_never_exceeds_the_distance_to_h_path():
    config = load_experiment(EXPERIMENTS / "approach.toml")
    mission = ApproachMission(config)
    boundary = mission.h_path.boundary(2000)
    rng = np.random.default_rng(4)
    centre = np.asarray(config.manway.center_m)
    for p in centre + rng.uniform(-2.0, 2.0, size=(200, 2)):
        if mission.h_path.h(p) < 0.0:
            continue
        distance = float(np.min(np.linalg.norm(boundary - p, axis=1)))
        assert mission._path_clearance_m(p) <= distance + 1e-3


def test_a_run_scores_its_estimate_against_the_truth(robot):
    """Two short trots: on ideal sensing the observation is the truth (zero errors, contacts
    as MuJoCo loads them); on the estimator its errors are small but not zero."""
    for mode in ("ideal", "estimated"):
        plant = MuJoCoPlant(column=open_column(1.0))
        plant.reset()
        sensing = make_sensing(SensingConfig(mode=mode), plant, robot=robot)
        scorer = EstimationScorer(sensing)
        command = Command(height=STANDING_HEIGHT_M, vx=0.2, vy=0.0, wz=0.0)
        policy = WalkingPolicy(Controller(robot, ControllerConfig()), ConstantCommand(command))
        loop = simulate(plant, policy, sensing, 1500, hooks=(FallMonitor(), scorer))
        assert not loop.fell
        assert len(scorer.records) == loop.ticks and scorer.records["t"].shape == (loop.ticks,)
        m = scorer.metrics(1e-3)
        e, c = m["estimation"], m["contact_detection"]
        assert e["mode"] == mode and c["touchdowns"] >= 8
        if mode == "ideal":
            assert e["velocity_rms_mps"] == 0.0 and e["position_error_max_m"] == 0.0
            assert c["f1"] > 0.9
        else:
            assert 0.0 < e["velocity_rms_mps"] <= 0.05
            assert 0.0 < e["position_error_max_m"] <= 0.02
            assert e["yaw_error_max_rad"] <= math.radians(1.0)
            assert c["f1"] >= 0.95 and c["touchdown_delay_p95_ms"] <= 15.0
