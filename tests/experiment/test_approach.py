"""The paper's experiment 2 end to end in MuJoCo: each safety layer is shown to matter."""

from pathlib import Path

import numpy as np
import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.experiments import load_experiment
from manway.experiments.approach_run import run_approach
from manway.robot import FOOT_RADIUS_M

EXPERIMENT = Path(__file__).resolve().parents[2] / "experiments" / "approach.toml"
NO_VIDEO = ["output.video=false"]


def _run(overrides: list[str]):
    return run_approach(load_experiment(EXPERIMENT, NO_VIDEO + overrides))


def _assert_safe_success(result):
    m = result.metrics
    assert result.success and m["failure_reason"] is None, result.failure_reason
    assert not m["fell"], m["fall_reason"]
    assert m["reached_goal"] and m["final_phase"] == "done"
    # At the end of the run, standing at rest: within the goal tolerances.
    assert m["goal_position_error_m"] <= 0.04
    assert m["goal_yaw_error_rad"] <= 0.08
    assert m["min_h_path_paper"] >= 0.0
    assert m["unplanned_collision_ticks"] == 0
    assert m["touchdowns_in_manway"] == 0
    assert m["feet_into_manway"] == 0
    # The gait ellipse is entered, so the robot must have switched to the crawl there.
    switches = [s for s in m["gait_switches"] if s[1:] == ["trot", "crawl"]]
    assert switches
    # The crawl is asked for once the observed base (the estimate) is inside h_gait, and the
    # switch follows at the next all-feet-down instant, before the trot is asked back.
    log = result.details.controller.locomotion.log
    delta = result.details.controller.locomotion.selector.config.delta
    for t_switch, _, _ in switches:
        request = [d for d in log if d.event == "request" and d.to_gait == "crawl"]
        asked = [d for d in request if d.t <= t_switch][-1]
        assert asked.h_gait < 0.0
        switch = next(d for d in log if d.event == "switch" and d.t == t_switch)
        assert switch.h_gait < delta


@pytest.fixture(scope="module")
def default_run():
    return _run([])


def test_default_experiment_is_safe_and_reaches_the_goal(default_run):
    _assert_safe_success(default_run)
    m = default_run.metrics
    # On the robot's own sensing (the default), with the manway fix.
    e, c = m["estimation"], m["contact_detection"]
    assert e["mode"] == "estimated"
    assert e["velocity_rms_mps"] <= 0.05 and e["yaw_error_max_rad"] <= np.radians(1.0)
    assert e["position_error_final_m"] <= 0.02
    assert c["f1"] >= 0.97 and c["touchdown_delay_p95_ms"] <= 15.0
    # The left feet are the ones moved out of the manway, as in the paper.
    assert m["replanned_footholds"] > 0
    assert m["replanned_by_foot"]["FL"] + m["replanned_by_foot"]["RL"] > 0
    # Every actual touchdown of the run is outside the manway rectangle.
    run = default_run.details
    assert run.scorer.touchdowns
    for _, _, p in run.scorer.touchdowns:
        assert not run.mission.manway.contains(p[:2])
    assert not _over_the_hole_at_the_goal(run)


def _over_the_hole_at_the_goal(run) -> list:
    """Touchdowns from the turn on (at the goal, on the manway's edge) whose foot sphere
    reaches over the hole."""
    turn = next(t for t, phase in run.mission.phase_log if phase == "turn")
    return [
        td
        for td in run.scorer.touchdowns
        if td[0] >= turn and run.mission.manway.contains(td[2][:2], margin=FOOT_RADIUS_M)
    ]


def test_without_replanning_the_feet_land_over_the_hole():
    """The same run: at the goal the front feet step at the manway's edge. Re-planned, no
    foot sphere reaches over the hole there; without re-planning they land on the edge with
    the sphere over it (their centres just outside, so the run itself may pass), or in it."""
    result = _run(["safety.replanning=false"])
    m = result.metrics
    assert _over_the_hole_at_the_goal(result.details) or m["touchdowns_in_manway"] or m["fell"]


def test_without_the_filter_the_base_enters_h_path_or_the_robot_falls_in():
    """Unfiltered, the reduced model's path crosses h_path; the robot follows it until its base
    enters h_path or, first, a foot goes into the manway and it falls. (When depends on how long
    the re-planner holds the front feet at the manway's edge: measured 10.6 s, then 18.9 s once
    the QP kept a least force on every stance foot.)"""
    result = _run(["governor.filter=false", "mission.timeout_s=30.0"])
    m = result.metrics
    assert m["min_h_path_reference"] < 0.0
    assert m["min_h_path_paper"] < 0.0 or (m["fell"] and m["feet_into_manway"] > 0)
    assert not result.success
    assert result.failure_reason.split(":")[0] in ("entered_h_path", "fell", "foot_in_manway")


def _rotated(yaw: float) -> list[str]:
    """The default scene turned by ``yaw`` about the manway's centre: the manway, and the start
    with it (the intermediate position and the goal are in the manway's frame already)."""
    c, s = np.cos(yaw), np.sin(yaw)
    start = np.array([0.5, 0.0]) - 0.5 * np.array([c, s])
    return [
        f"manway.yaw_rad={yaw}",
        f"start.position_m=[{start[0]}, {start[1]}]",
        f"start.yaw_rad={yaw}",
    ]


@pytest.mark.parametrize(
    "overrides",
    [
        _rotated(0.6),
        ["start.position_m=[0.0, 0.1]", "start.yaw_rad=-0.1"],
        ["manway.center_m=[0.6, 0.1]"],
    ],
    ids=["rotated-manway", "other-start", "other-centre"],
)
def test_scenarios(overrides):
    _assert_safe_success(_run(overrides))


def test_every_manway_fix_lost_stays_safe():
    """The 10 Hz manway fix drops out for the whole run: odometry alone. The estimate's
    uncertainty grows; the keep-out grows with it, and should 3 sigma outgrow the filter's error
    budget the mission stops (estimate_unfit) rather than walk on. Either way no safety metric
    is broken."""
    m = _run(["sensing.fix.dropout_probability=1.0"]).metrics
    assert m["estimation"]["mode"] == "estimated"
    assert m["success"] or m["failure_reason"]["code"] == "estimate_unfit", m["failure_reason"]
    assert not m["fell"] and m["min_h_path_paper"] >= 0.0
    assert m["touchdowns_in_manway"] == 0 and m["feet_into_manway"] == 0
    assert m["estimation"]["position_std_max_m"] > 0.01


def test_the_ideal_sensing_ablation_still_runs():
    m = _run(['sensing.mode="ideal"']).metrics
    assert m["success"], m["failure_reason"]
    assert m["estimation"]["mode"] == "ideal" and m["estimation"]["position_error_max_m"] == 0.0


@pytest.mark.slow
def test_on_a_lower_tray_with_the_low_arm_the_approach_succeeds_and_clears_the_tray_above():
    """The approach on the second tray of three, under the top one, the arm low, on the robot's
    own sensing: the same checks as on the top tray, and it ends before its timeout (judged
    between two crawl steps, where the base also stops but swayed, its rests were never close
    enough and it ran out the 90 s). Nothing touches the tray above, which stays more than
    4 cm over the robot."""
    result = _run(["tray=1", 'controller.arm_pose="low"'])
    _assert_safe_success(result)
    m = result.metrics
    assert m["sim_duration_s"] < 0.9 * load_experiment(EXPERIMENT).mission.timeout_s
    assert m["tray_above_contact_ticks"] == 0
    assert m["min_clearance_to_tray_above_m"] > 0.04
    assert m["replanned_footholds"] > 0


def test_below_the_top_the_arm_must_be_low():
    with pytest.raises(ConfigError, match="arm_pose"):
        load_experiment(EXPERIMENT, ["tray=1"])
    with pytest.raises(ConfigError, match="tray must be >= 0"):
        load_experiment(EXPERIMENT, ["tray=-1", 'controller.arm_pose="low"'])


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        (["governor.filter=1"], "governor.filter"),
        (["manway.center_m=[0.5]"], "manway.center_m"),
        (["manway.size_m=[0.0, 0.56]"], "size_x"),
        (["mission.goal_m=[0.0, 0.0]"], "mission.goal_m"),
        (["governor.speed_mps=-1"], "speed_mps"),
        (["safety.colour=3"], "safety.colour"),
        (["start.yaw_rad=nan"], "start.yaw_rad"),
    ],
)
def test_bad_overrides_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_experiment(EXPERIMENT, overrides)


def test_bad_file_and_cli_errors(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "approach"\n[safety]\npath_axes_m = [0.19, -0.31]\n')
    with pytest.raises(ConfigError, match=r"safety\.path_axes_m\[1\] \(b\)"):
        load_experiment(bad)
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "safety.path_axes_m[1] (b)" in capsys.readouterr().err
    assert main(["run", str(EXPERIMENT), "--set", "manway.yaw_rad=[1]"]) == 2


def test_a_start_inside_the_filters_ellipse_is_refused():
    with pytest.raises(ConfigError, match=r"inside the filter's ellipse"):
        load_experiment(EXPERIMENT, ["start.position_m=[0.15,0.25]", "start.yaw_rad=1.5708"])


def test_the_mission_stops_when_the_filter_cannot_guarantee_safety():
    """The reduced model inside the enforced ellipse (but outside the manway): the filter brakes
    with status outside_safe_set, and the mission stops the run with that reason."""
    from manway.experiments.approach import ApproachMission
    from manway.experiments.approach_run import _ApproachScorer
    from manway.robot import RobotModel
    from manway.types import Observation, RobotState

    mission = ApproachMission(load_experiment(EXPERIMENT))
    inside = np.array([0.15, 0.25])
    assert mission.enforced.h(inside) < 0.0 < mission.h_path.h(inside)
    mission.governor.reset(inside)
    robot = RobotModel()
    q = robot.standing_q.copy()
    q[0:2] = inside
    state = RobotState(q=q, v=np.zeros(robot.nv), t=0.0)
    mission(Observation(state, np.ones(5, dtype=bool)), "trot")
    assert "outside_safe_set" in mission.unsafe

    class _Plant:  # the scorer's end rule reads nothing else of the plant here
        pass

    stop = _ApproachScorer(mission, robot, None).after_step(0, _Plant())
    assert stop is not None and stop.failed and "cannot guarantee safety" in stop.reason


def test_at_its_goal_the_robot_stands_on_the_crawl_wherever_the_goal_is():
    """A goal far from the manway, where h_gait picks the trot: once the mission is done the
    crawl is held (h_gait = -1), so the robot comes to rest on four feet rather than trot in
    place, and it stays held if the mission walks back onto the goal."""
    from manway.experiments.approach import ApproachMission, ApproachResume
    from manway.robot import RobotModel
    from manway.types import Observation, RobotState

    far = ["mission.goal_m=[-1.0, 0.0]", "mission.intermediate_m=[-1.0, 0.0]"]
    config = load_experiment(EXPERIMENT, far)
    goal = config.manway.manway().to_world(np.array([-1.0, 0.0]))
    # Resumed at the goal, facing its heading (pi in the manway's frame): turn, final, done.
    resume = ApproachResume(0.0, (float(goal[0]), float(goal[1])), np.pi, "turn")
    mission = ApproachMission(config, resume=resume)
    assert mission.gait_h(goal) > 0.0
    robot = RobotModel()
    q = robot.standing_q.copy()
    q[0:2] = goal
    q[3:7] = (0.0, 0.0, 1.0, 0.0)
    observe = Observation(RobotState(q=q, v=np.zeros(robot.nv), t=0.0), np.ones(5, dtype=bool))
    mission(observe, "trot")
    assert mission.phase == "done"
    assert mission.gait_h(goal) == -1.0
    np.testing.assert_array_equal(mission.gait_h(np.zeros((3, 2))), -np.ones(3))
    # Standing off the goal: back to final, the crawl still held.
    assert not mission.finished(10.0, goal + 0.05, at_rest=True)
    assert mission.phase == "final" and mission.gait_h(goal) == -1.0


@pytest.mark.parametrize(("crawl_from", "held"), [("done", False), ("turn", True)])
def test_the_crawl_is_held_from_the_phase_the_file_names(crawl_from, held):
    """Resumed in the turn at a goal far from the manway (where h_gait trots): the default
    holds the crawl only once done; ``crawl_from = "turn"`` from the turn on."""
    from manway.experiments.approach import ApproachMission, ApproachResume

    far = [
        "mission.goal_m=[-1.0, 0.0]",
        "mission.intermediate_m=[-1.0, 0.0]",
        f'mission.crawl_from="{crawl_from}"',
    ]
    config = load_experiment(EXPERIMENT, far)
    goal = config.manway.manway().to_world(np.array([-1.0, 0.0]))
    resume = ApproachResume(0.0, (float(goal[0]), float(goal[1])), 0.0, "turn")
    mission = ApproachMission(config, resume=resume)
    assert bool(mission.gait_h(goal) == -1.0) is held
    assert mission.h_gait.h(goal) > 0.0


def test_a_crawl_from_that_is_no_later_phase_is_refused():
    with pytest.raises(ConfigError, match="mission.crawl_from"):
        load_experiment(EXPERIMENT, ['mission.crawl_from="approach"'])
