"""Experiment 1 in closed loop: the shipped plans tracked in MuJoCo, and plans for trays 2 in
closer or further apart (from the plan cache, solved first if it has none: slow).

Each run must end with all four feet on the target tray, the trunk level and where the plan
ends, with no contact other than feet and roller on a tray, nothing but the contact points
within reach of the manway's edges, and the drivers inside their torque limits.
"""

import json
import math
from pathlib import Path

import pytest

from manway.cli import main
from manway.experiments import load_experiment
from manway.experiments.transition import TransitionRunConfig, run_transition
from manway.geometry import TRAY_SPACING_M
from manway.transition import TransitionConfig, save_plan
from manway.transition.library import plan_for_spacing
from manway.world import ColumnConfig

from .transition_checks import check_tracked, tray_gap

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
INCH_M = 0.0254


def test_down_through_the_cli(tmp_path):
    out = tmp_path / "down"
    path = EXPERIMENTS / "transition_down.toml"
    assert (
        main(["run", str(path), "--out", str(out), "--quiet", "--set", "output.video=false"]) == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    check_tracked(metrics, "down")
    # The rear feet's touch-down is caught, not waited for: a clock stopped there let the trunk
    # run on 2.8 cm off the plan.
    assert metrics["max_base_position_error_m"] < 0.02
    assert (out / "fig6.png").stat().st_size > 10_000
    assert metrics["config"]["direction"] == "down"


def test_up():
    config = load_experiment(EXPERIMENTS / "transition_up.toml", ["output.video=false"])
    check_tracked(run_transition(config).metrics, "up")


def test_down_at_another_manway_placement():
    """The shipped plan, moved to a manway turned round (the side the approach experiment stops
    on) and shifted: the same run."""
    overrides = ["output.video=false", "manway.center_m=[0.8,-0.1]", f"manway.yaw_rad={math.pi}"]
    config = load_experiment(EXPERIMENTS / "transition_down.toml", overrides)
    check_tracked(run_transition(config).metrics, "down")


def test_bad_experiment_files_are_rejected(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "transition"\ndirection = "sideways"\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    run = ["run", str(EXPERIMENTS / "transition_down.toml"), "--out", str(tmp_path / "o")]
    assert main(run + ["--set", "tracking.max_wait_s=0"]) == 2
    assert main(run + ["--set", "tracking.wbc.kp_leg=-1"]) == 2
    assert main(run + ["--set", "plan='missing_plan'"]) == 2
    assert main(run + ["--set", "tracking.velocity=1"]) == 2
    # Another manway size needs another plan: refused before anything runs.
    assert main(run + ["--set", "manway.size_m=[0.45,0.56]"]) == 2


def test_a_plan_for_the_other_direction_is_rejected():
    from manway.errors import ConfigError
    from manway.transition import default_plan_path

    config = TransitionRunConfig(direction="down", plan=str(default_plan_path("up")))
    with pytest.raises(ConfigError, match="goes up"):
        run_transition(config)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["down", "up"])
@pytest.mark.parametrize("change_in", [-2, 2])
def test_trays_two_inches_closer_or_further_apart(tmp_path, direction, change_in):
    column = ColumnConfig(spacing_m=TRAY_SPACING_M + change_in * INCH_M)
    plan = plan_for_spacing(direction, column.spacing_m)
    assert plan.metadata["geometry"]["d_L_m"] == pytest.approx(column.spacing_m)
    # The links keep clear of the trays between knots too, in MuJoCo's geometry.
    gap, pair, sample = tray_gap(plan, column=column)
    assert gap >= 0.25 * TransitionConfig().env_clearance_m, (pair, sample)
    path = tmp_path / f"transition_{direction}"
    save_plan(plan, path)
    config = load_experiment(
        EXPERIMENTS / f"transition_{direction}.toml", [f"plan='{path}'", "output.video=false"]
    )
    check_tracked(run_transition(config).metrics, direction)


def _down_with_a_payload(overrides):
    """The down plan tracked with 2.9 kg the controller does not know of, at the trunk's front
    (a campaign's draw): its metrics."""
    from manway.experiments.transition import column_for, plan_tray, track
    from manway.sim.ground_truth import SceneTruth
    from manway.sim.physics import DisturbedPlant, PhysicsConfig, apply_physics
    from manway.transition import load_default_plan
    from manway.transition.placement import place_plan
    from manway.world import build_scene

    path = EXPERIMENTS / "transition_down.toml"
    config = load_experiment(path, ["output.video=false", *overrides])
    plan = place_plan(load_default_plan("down"), config.manway.manway())
    column = column_for(plan)
    model = build_scene(column)
    apply_physics(model, PhysicsConfig(payload_kg=2.9, payload_position_m=(0.1, -0.03, 0.05)))
    plant = DisturbedPlant(model, column)
    plant.reset(q=plan.q[0])
    return track(plant, SceneTruth(plant, column, plan_tray(plan)), plan, config).metrics


def test_an_unmodelled_payload_is_taken_out_by_the_trunks_error_integral():
    """Without the integral the payload holds the trunk 0.03 rad off the plan's orientation at
    the end; with it the error is a fifth of that, and the run still succeeds."""
    with_integral = _down_with_a_payload([])
    without = _down_with_a_payload(["tracking.ki_base=0"])
    assert with_integral["success"] and with_integral["unplanned_collisions"] == 0
    assert without["final_base_orientation_error_rad"] > 0.025
    assert with_integral["final_base_orientation_error_rad"] < 0.012
    assert with_integral["max_base_orientation_error_rad"] < 0.03
