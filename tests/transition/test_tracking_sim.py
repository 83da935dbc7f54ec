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
