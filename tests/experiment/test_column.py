"""The column mission's file: everything it sets is checked before anything runs (a clear
ConfigError naming the tray, exit 2), the legs it makes, and the whole mission (slow)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.experiments import load_experiment
from manway.experiments.column import column_legs
from manway.robot import RobotModel, yaw_of

FILE = Path(__file__).resolve().parents[2] / "experiments" / "column.toml"


def legs_of(*overrides: str):
    return column_legs(load_experiment(FILE, list(overrides)))


def test_the_file_makes_a_walk_and_a_plan_for_every_manway_both_ways():
    config = load_experiment(FILE)
    legs = column_legs(config)
    assert len(legs.down) == config.descents == 2
    robot = RobotModel()
    for k, leg in enumerate(legs.down):
        plan = leg.plan
        # Each down plan starts on tray k and ends on tray k + 1, at its manway.
        assert plan.q[0, 2] > config.spacing_m * -k and plan.q[-1, 2] < config.spacing_m * -k
        manway = config.trays[k].manway.manway()
        assert manway.contains(plan.q[len(plan.q) // 2, :2], margin=0.1)
        # Its up plan starts where it lands: the walk there ends at that pose.
        up = legs.up[k + 1]
        np.testing.assert_allclose(up.plan.q[0], plan.q[-1], atol=1e-6)
        walk = up.config.approach
        assert walk.tray == k + 1 and walk.controller.arm_pose == "low"
        goal = walk.manway.manway().to_world(np.asarray(walk.mission.goal_m))
        np.testing.assert_allclose(goal, up.plan.q[0, :2], atol=1e-9)
        heading = walk.manway.yaw_rad + walk.mission.goal_yaw_rad
        assert math.cos(heading - yaw_of(up.plan.q[0])) == pytest.approx(1.0)
        # Every foot of the landing pose on the tray, outside its manway.
        feet = robot.foot_positions(plan.q[-1])[:, :2]
        below = config.trays[k + 1].manway.manway()
        assert not np.any(below.contains(feet, margin=0.05))
    assert legs.down[0].config.approach.controller.arm_pose == "stowed"
    assert legs.down[1].config.approach.controller.arm_pose == "low"
    assert [len(points) for points in legs.inspect] == [0, 2, 1]
    home = legs.home.config.approach
    assert home.tray == 0
    goal = home.manway.manway().to_world(np.asarray(home.mission.goal_m))
    np.testing.assert_allclose(goal, config.start.position_m, atol=1e-9)


def test_a_manway_where_the_plan_above_lands_is_refused_before_anything_runs():
    # Tray 1's manway right under where the descent through tray 0's lands.
    with pytest.raises(ConfigError, match=r"trays\[1\]\.manway .* lands the .* no plan fits"):
        legs_of("trays[1].manway.center_m=[0.75, 0.0]")


def test_a_weir_in_a_plans_way_is_refused():
    # Tray 2's weir moved to the south side, under manway 1's far edge: the descent through it
    # would put the FL hip on the weir (it did, before this check).
    with pytest.raises(ConfigError, match=r"trays\[2\]\.weir stands .* trays\[1\]\.manway"):
        legs_of("trays[2].weir.direction_yaw_rad=-1.5707963267948966")


def test_a_manway_of_another_size_than_the_plans_is_refused():
    with pytest.raises(ConfigError, match=r"trays\[1\]\.manway"):
        legs_of("trays[1].manway.size_m=[0.5, 0.6]")


def test_an_inspection_point_in_a_manway_or_out_of_the_column_is_refused():
    with pytest.raises(ConfigError, match=r"trays\[1\]\.inspect 'weir_west'.*inside the manway"):
        legs_of("trays[1].inspect=[{name='weir_west', position_m=[0.5, -0.7], yaw_rad=0.0}]")
    with pytest.raises(ConfigError, match=r"trays\[2\]\.inspect 'far'.*does not fit"):
        legs_of("trays[2].inspect=[{name='far', position_m=[0.5, 1.5], yaw_rad=0.0}]")


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("descents=3", "needs 5 trays"),
        ("trays[1].manway=false", "must be a table"),
        ("trays[1].inspect=[{name='a b', position_m=[0.1, 0.45]}]", "letters, digits"),
        ("walk.start.position_m=[-0.3, 0.1]", "walk.start is the mission's"),
        ("walk.controller.arm_pose='low'", "arm_pose is the mission's"),
        ("ascent.tracking.settle_s=0.5", "ascent.tracking.settle_s is the gather's"),
    ],
)
def test_a_malformed_column_file_is_a_clear_error(override, message):
    with pytest.raises(ConfigError, match=message):
        legs_of(override)


def test_a_solid_tray_the_mission_walks_on_is_refused(tmp_path):
    text = FILE.read_text()
    # Tray 2 loses its manway (and its inspection points walk by nothing).
    start = text.index("[[trays]]                     # tray 2")
    end = text.index("[[trays]]                     # tray 3")
    path = tmp_path / "column.toml"
    path.write_text(text[:start] + "[[trays]]\n\n" + text[end:])
    with pytest.raises(ConfigError, match=r"trays\[2\] has no manway"):
        load_experiment(path)


def test_the_cli_exits_2_on_a_column_where_no_plan_fits(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(FILE), "--out", str(out), "--set", "trays[1].manway.center_m=[0.75,0]"])
    assert code == 2
    assert "no plan fits" in capsys.readouterr().err
    assert not (out / "metrics.json").exists()


@pytest.mark.slow
def test_the_column_mission_goes_down_two_manways_inspects_and_returns_to_the_top(tmp_path):
    """The default file, video off, on the robot's own sensing: down through both manways,
    every image taken at its point, back up both and home, with no foot in a manway, no
    unplanned contact, no fall, and the low arm clear of the tray above on every lower tray."""
    out = tmp_path / "column"
    code = main(["run", str(FILE), "--out", str(out), "--set", "walk.output.video=false"])
    m = json.loads((out / "metrics.json").read_text())
    assert code == 0 and m["success"], m["failure_reason"]
    assert (m["final_state"], m["final_tray"]) == ("done", 0)
    assert (m["trays_visited"], m["descents"], m["ascents"]) == (3, 2, 2)
    assert m["inspections_taken"] == m["inspections_planned"] == 3
    for shot in m["inspections"]:
        assert (out / "inspection" / shot["image"]).is_file()
        # Taken standing at the point, looking its way, and not a blank frame.
        assert shot["position_error_m"] < 0.03 and shot["view_yaw_error_rad"] < 0.05
        assert shot["image_std"] > 10.0
    assert m["touchdowns_in_manway"] == m["feet_into_manway"] == 0
    assert m["unplanned_collision_ticks"] == 0 and not m["fell"]
    for k in (1, 2):
        assert m["per_tray"][f"tray{k}"]["min_clearance_to_tray_above_m"] > 0.005
    states = [change["state"] for change in m["state_transitions"]]
    assert states[0] == "approach" and states[-1] == "done"
    assert {"gather", "descend", "inspect", "walk_to_next", "ascend", "return_to_start"} <= set(
        states
    )
    assert all(change["cause"] for change in m["state_transitions"])
    # Every transition starts from a gather, so each identifies its own trunk load.
    transitions = [s for s in m["stages"] if s["stage"] in ("descent", "ascent")]
    assert len(transitions) == 4
    assert all(s["metrics"]["trunk_load"]["identified"] for s in transitions)
    for name in ("column", "fig8_tray0", "fig8_tray1", "fig6_tray0_down", "fig6_tray1_up"):
        assert (out / f"{name}.png").is_file()
