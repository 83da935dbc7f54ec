"""The whole way down in one simulation: approach (experiment 2), gather, descent (experiment 1)."""

import json
from pathlib import Path

import pytest

from manway.cli import main
from manway.descent import DescentExperiment, load_descent
from manway.errors import ConfigError

EXPERIMENT = Path(__file__).resolve().parents[2] / "experiments" / "descent.toml"


@pytest.mark.slow
def test_approach_gather_and_descend(tmp_path):
    out = tmp_path / "descent"
    args = ["run", str(EXPERIMENT), "--out", str(out), "--quiet"]
    assert main(args + ["--set", "approach.output.video=false"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] and metrics["failed_stage"] == ""
    approach, gather, descent = metrics["approach"], metrics["gather"], metrics["descent"]
    assert approach["reached_goal"] and approach["feet_into_manway"] == 0
    assert approach["min_h_path"] >= 0.0
    assert gather["ok"] and not gather["fell"]
    assert max(gather["foot_error_m"].values()) < 0.03
    assert descent["success"] and descent["unplanned_collisions"] == 0
    assert descent["final_feet_on_target_tray"] == ["FL", "FR", "RL", "RR"]
    assert descent["min_clearance_to_manway_edges_m"] > 0.0
    assert descent["max_torque_ratio"] <= 1.0
    for figure in ("fig8.png", "fig6.png"):
        assert (out / figure).stat().st_size > 10_000


def test_configuration_errors_are_named():
    with pytest.raises(ConfigError, match="direction"):
        load_descent(EXPERIMENT, ["descent.direction='up'"])
    with pytest.raises(ConfigError, match="approach.manway"):
        load_descent(EXPERIMENT, ["descent.manway.yaw=1.0"])
    with pytest.raises(ConfigError, match="gather.timeout_s"):
        load_descent(EXPERIMENT, ["gather.timeout_s=0"])
    assert main(["run", str(EXPERIMENT), "--set", "gather.settle_s=-1"]) == 2


def test_an_approach_goal_away_from_the_plan_start_is_refused():
    from manway.descent import descent_plan

    config = load_descent(EXPERIMENT, ["approach.mission.goal=[0.5,0.2]"])
    with pytest.raises(ConfigError, match="max_start_offset_m"):
        descent_plan(config)
    # A manway of another size needs its own plan.
    config = load_descent(EXPERIMENT, ["approach.manway.size=[0.45,0.6]"])
    with pytest.raises(ConfigError, match="new plan"):
        descent_plan(config)
    assert DescentExperiment().descent.direction == "down"
