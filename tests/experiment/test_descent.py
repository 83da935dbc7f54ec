"""The whole way down and back up in one simulation: approach (experiment 2), gather, descent
and ascent (experiment 1)."""

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.experiments import load_experiment
from manway.experiments.campaign_run import PlantPerturbation, run_perturbed
from manway.experiments.descent import DescentConfig, ascent_plan, descent_plan, run_descent
from manway.geometry import TRAY_SPACING_M
from manway.robot.description import LEAST_FOOT_FRICTION
from manway.sim.physics import PhysicsConfig
from manway.sim.run_log import load_replay
from manway.transition import default_plan_path, load_plan, save_plan

EXPERIMENT = Path(__file__).resolve().parents[2] / "experiments" / "descent.toml"


@pytest.mark.slow
def test_approach_gather_descend_and_climb_back(tmp_path):
    out = tmp_path / "descent"
    args = ["run", str(EXPERIMENT), "--out", str(out), "--quiet"]
    assert main(args + ["--set", "approach.output.video=false"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] and metrics["failed_stage"] == ""
    approach, gather = metrics["approach"], metrics["gather"]
    assert metrics["failure_reason"] is None
    assert approach["success"] and approach["feet_into_manway"] == 0
    assert approach["goal_position_error_m"] <= 0.04
    assert approach["min_h_path_paper"] >= 0.0
    assert gather["success"] and not gather["fell"]
    assert max(gather["foot_error_m"].values()) <= 0.03
    # It stands on the plan's first base (0.2 cm measured), not where the walk stopped.
    assert gather["base_offset_from_plan_start_m"] <= 0.01
    for name in ("descent", "ascent"):
        stage = metrics[name]
        assert stage["success"] and stage["unplanned_collisions"] == 0, name
        assert stage["final_feet_on_target_tray"] == ["FL", "FR", "RL", "RR"]
        assert stage["min_clearance_to_manway_edges_m"] > 0.0
        assert stage["max_torque_ratio"] <= 1.0
        assert stage["final_base_position_error_m"] < 0.01
    for figure in ("fig8.png", "fig6.png", "fig6_up.png", "estimation.png"):
        assert (out / figure).stat().st_size > 10_000
    # On the robot's own sensing (the default), one estimate for the whole mission.
    e, c = metrics["estimation"], metrics["contact_detection"]
    assert e["mode"] == "estimated"
    assert e["velocity_rms_mps"] <= 0.05 and e["yaw_error_max_rad"] <= math.radians(1.0)
    assert e["position_error_final_m"] <= 0.02
    assert c["f1"] >= 0.97 and c["touchdown_delay_p95_ms"] <= 15.0
    # The replay holds the whole mission, every stage named.
    replay = load_replay(out)
    assert [name for _, name in replay.meta["stages"]] == [
        "approach",
        "gather",
        "descent",
        "ascent",
    ]
    # The mission machine ran the four stages in order, no recovery needed.
    assert [c["state"] for c in metrics["state_transitions"]] == [
        "approach",
        "gather",
        "descend",
        "ascend",
        "done",
    ]
    assert metrics["recoveries"] == {"back_off": 0, "re_approach": 0}
    assert metrics["earlier_attempts"] == {} and "safe_stop" not in metrics
    entered = [c["t_s"] for c in metrics["state_transitions"]]
    assert entered[1] == pytest.approx(approach["sim_duration_s"], abs=2e-3)
    assert entered[2] - entered[1] == pytest.approx(gather["duration_s"], abs=2e-3)
    simulated = (
        approach["sim_duration_s"]
        + gather["duration_s"]
        + metrics["descent"]["simulated_s"]
        + metrics["ascent"]["simulated_s"]
    )
    assert replay.t_s[-1] == pytest.approx(simulated, abs=0.05)


@pytest.mark.slow
def test_on_a_tray_as_slippery_as_the_controllers_plan_for_the_main_job_succeeds(tmp_path):
    """The feet's friction on the plant at LEAST_FOOT_FRICTION (0.4, a wet tray), the rest
    nominal. The walking QP's friction cone and the transition plans' are that friction, so no
    force they ask for slides a foot (planned with 0.6, a foot slid on a tray of 0.57 in a trot
    turn, and the robot fell: docs/campaign.md)."""
    config = load_experiment(EXPERIMENT, ["approach.output.video=false"])
    slippery = PlantPerturbation(
        PhysicsConfig(foot_friction=LEAST_FOOT_FRICTION), (), TRAY_SPACING_M
    )
    result = run_perturbed(config, slippery, tmp_path)
    m = result.metrics
    assert result.success, result.failure_reason
    assert not m["fell"] and m["feet_into_manway"] == 0 and m["touchdowns_in_manway"] == 0
    assert m["min_h_path_paper"] >= 0.0
    assert m["recoveries"] == {"back_off": 0, "re_approach": 0}
    for name in ("descent", "ascent"):
        stage = m[name]
        assert stage["success"] and stage["unplanned_collisions"] == 0, name
        assert stage["final_base_position_error_m"] < 0.01
        assert stage["min_clearance_to_manway_edges_m"] > 0.0


@pytest.mark.slow
def test_under_a_payload_at_the_rear_the_gather_puts_the_feet_where_the_plan_starts(tmp_path):
    """A 2.85 kg payload behind the trunk's centre, its centre of mass 1.8 cm back and 1.6 cm
    low, and joints with 10 % more friction and damping (a campaign's scene whose gather
    failed three times: a rear foot 3.0-3.2 cm from its target). The trunk sags 1.7 cm, and
    each rear foot steps 10 cm forward. With the swinging legs' joint friction made up, the
    feet end within 1.5 cm of the plan's first stance (measured 1.0 and 1.5 cm at the rear);
    without it, 2.1 and 2.4 cm."""
    config = load_experiment(EXPERIMENT, ["approach.output.video=false", "climb_back=false"])
    assert config.gather.joint_friction
    physics = PhysicsConfig(
        payload_kg=2.85,
        payload_position_m=(-0.07, -0.016, 0.002),
        base_com_offset_m=(-0.018, -0.007, -0.016),
        joint_friction_scale=1.1,
        joint_damping_scale=1.1,
    )
    result = run_perturbed(config, PlantPerturbation(physics, (), TRAY_SPACING_M), tmp_path)
    gather = result.metrics["gather"]
    assert result.success, result.failure_reason
    assert gather["success"] and result.metrics["recoveries"]["back_off"] == 0
    assert max(gather["foot_error_m"].values()) <= 0.015, gather["foot_error_m"]


def test_configuration_errors_are_named():
    with pytest.raises(ConfigError, match="descent.direction"):
        load_experiment(EXPERIMENT, ["descent.direction='up'"])
    with pytest.raises(ConfigError, match="ascent.direction"):
        load_experiment(EXPERIMENT, ["ascent.direction='down'"])
    with pytest.raises(ConfigError, match="ascent.manway"):
        load_experiment(EXPERIMENT, ["ascent.manway.center_m=[0.0,0.0]"])
    with pytest.raises(ConfigError, match="approach.manway"):
        load_experiment(EXPERIMENT, ["descent.manway.yaw_rad=1.0"])
    with pytest.raises(ConfigError, match="gather.timeout_s"):
        load_experiment(EXPERIMENT, ["gather.timeout_s=0"])
    assert main(["run", str(EXPERIMENT), "--set", "gather.settle_s=-1"]) == 2
    with pytest.raises(ConfigError, match="mission.gather_attempts"):
        load_experiment(EXPERIMENT, ["mission.gather_attempts=0"])
    with pytest.raises(ConfigError, match="mission.approach_attempts"):
        load_experiment(EXPERIMENT, ["mission.approach_attempts=1.5"])
    with pytest.raises(ConfigError, match="mission.back_off_m"):
        load_experiment(EXPERIMENT, ["mission.back_off_m=0"])
    with pytest.raises(ConfigError, match="mission.timeout_s.back_off"):
        load_experiment(EXPERIMENT, ["mission.timeout_s.back_off=-1"])
    with pytest.raises(ConfigError, match="mission.max_qp_failures"):
        load_experiment(EXPERIMENT, ["mission.max_qp_failures=0"])


def test_an_approach_goal_away_from_the_plan_start_is_refused():
    config = load_experiment(EXPERIMENT, ["approach.mission.goal_m=[0.5,0.2]"])
    with pytest.raises(ConfigError, match="max_start_offset_m"):
        descent_plan(config)
    # A manway of another size needs its own plan.
    config = load_experiment(EXPERIMENT, ["approach.manway.size_m=[0.45,0.6]"])
    with pytest.raises(ConfigError, match="new plan"):
        descent_plan(config)
    assert DescentConfig().descent.direction == "down"


def test_the_ascent_must_start_where_the_descent_ends(tmp_path):
    """An up plan for other trays does not chain onto the shipped down plan."""
    config = load_experiment(EXPERIMENT)
    down = descent_plan(config)
    assert ascent_plan(config, down).q[0] == pytest.approx(down.q[-1], abs=1e-9)
    shifted = load_plan(default_plan_path("up"))
    moved = shifted.q.copy()
    moved[:, 2] += 0.01
    save_plan(replace(shifted, q=moved), tmp_path / "up")
    config = load_experiment(EXPERIMENT, [f"ascent.plan='{tmp_path / 'up'}'"])
    with pytest.raises(ConfigError, match="does not start where"):
        ascent_plan(config, down)


def test_a_plan_for_other_trays_is_refused_before_anything_runs(tmp_path):
    plan = load_plan(default_plan_path("down"))
    metadata = dict(plan.metadata)
    metadata["geometry"] = dict(metadata["geometry"], d_L_m=0.5)
    save_plan(replace(plan, metadata=metadata), tmp_path / "down")
    config = load_experiment(EXPERIMENT, [f"descent.plan='{tmp_path / 'down'}'"])
    with pytest.raises(ConfigError, match="apart"):
        run_descent(config)


LOWER_TRAY = ["approach.tray=1", 'approach.controller.arm_pose="low"']


def test_on_a_lower_tray_the_plans_are_the_ones_made_below_the_top():
    """The main job on the second tray: its plans are the library's made under a tray above,
    placed at the approach's manway in that tray, and they chain; the robot starts standing
    on that tray with the arm low."""
    from manway.experiments.approach import approach_column
    from manway.experiments.transition import plan_tray
    from manway.experiments.walk import start_q
    from manway.robot import RobotModel
    from manway.robot.description import ARM_LOW_Q

    config = load_experiment(EXPERIMENT, LOWER_TRAY)
    column = approach_column(config.approach)
    down = descent_plan(config, column.spacing_m)
    up = ascent_plan(config, down, column.spacing_m)
    assert plan_tray(down) == plan_tray(up) == 1
    assert down.metadata["geometry"]["tray_above"] and up.metadata["geometry"]["tray_above"]
    top = descent_plan(load_experiment(EXPERIMENT))
    assert down.q[0, 2] == pytest.approx(top.q[0, 2] - column.spacing_m, abs=0.02)
    robot = RobotModel()
    q = start_q(robot, column, 1, "low")
    assert q[2] == pytest.approx(robot.standing_q[2] - column.spacing_m)
    assert q[robot.actuated_q_index[12:]] == pytest.approx(ARM_LOW_Q)


def test_on_a_lower_tray_a_plan_made_at_the_top_is_refused(tmp_path):
    save_plan(load_plan(default_plan_path("down")), tmp_path / "down")
    config = load_experiment(EXPERIMENT, [*LOWER_TRAY, f"descent.plan='{tmp_path / 'down'}'"])
    with pytest.raises(ConfigError, match="no tray"):
        descent_plan(config)
