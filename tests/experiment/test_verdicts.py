"""The verdicts judge the pose a run ends in and the whole run: crafted records fed to the metric
functions (no simulation), each a case the old verdicts called a success."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from manway.experiments.approach import ApproachConfig, ApproachMission
from manway.experiments.approach_run import approach_metrics
from manway.experiments.descent import GatherConfig, _finish, gather_metrics
from manway.experiments.walk import walk_metrics
from manway.robot import FEET

CONFIG = ApproachConfig()


def _q(robot, xy, yaw):
    q = robot.standing_q.copy()
    q[0:2] = xy
    q[3:7] = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))  # Pinocchio: x, y, z, w
    return q


def _approach_run(robot, path, touchdowns=(), entries=(), phase="done"):
    """An approach that walked ``path`` (world (x, y), m, one row a tick), facing the goal at
    its end, the mission in ``phase``."""
    mission = ApproachMission(CONFIG)
    mission.phase = phase
    mission.phase_log.append((0.5, phase))
    for p in path:
        mission.p_ref_log.append(p_ref=p)
    n = len(path)
    scorer = SimpleNamespace(
        t=[1e-3 * k for k in range(n)],
        q=[_q(robot, p, mission.goal_yaw_world) for p in path],
        phases=["approach"] * (n // 2) + [phase] * (n - n // 2),
        wbc_ok=[True] * n,
        touchdowns=list(touchdowns),
        entries=list(entries),
        unplanned_ticks=0,
        unplanned_pairs={},
        self_contact_ticks=0,
        self_contact_pairs={},
    )
    loop = SimpleNamespace(fell=False, fall_reason="", wall_s=1.0, tick_s=np.full(n, 1e-4))
    controller = SimpleNamespace(locomotion=SimpleNamespace(log=[]))
    return SimpleNamespace(
        scorer=scorer, mission=mission, loop=loop, controller=controller, replanner=None
    )


def _path_to(goal, end_offset=(0.0, 0.0), via=None):
    """Start -> past the manway -> the goal, then ``end_offset`` from it at the end."""
    points = [np.zeros(2), np.array([0.3, -0.5]), np.array([0.75, -0.4])]
    if via is not None:
        points.append(np.asarray(via))
    points += [goal, goal + np.asarray(end_offset)]
    path = []
    for a, b in zip(points[:-1], points[1:], strict=True):
        path += [a + s * (b - a) for s in np.linspace(0.0, 1.0, 20, endpoint=False)]
    return path + [points[-1]]


def test_a_run_that_ends_at_the_goal_outside_h_path_succeeds(robot):
    mission = ApproachMission(CONFIG)
    run = _approach_run(robot, _path_to(mission.goal_world, (0.01, 0.0)))
    m = approach_metrics(run)
    assert m["min_h_path_paper"] > 0.0
    assert m["success"] and m["reached_goal"] and m["failure_reason"] is None
    assert m["goal_position_error_m"] == pytest.approx(0.01)


def test_a_foot_in_the_manway_fails_the_run_that_reached_the_goal(robot):
    mission = ApproachMission(CONFIG)
    centre = np.array([*mission.manway.center_array, 0.0])
    run = _approach_run(
        robot, _path_to(mission.goal_world), touchdowns=[(0.02, "FL", centre)], entries=[]
    )
    m = approach_metrics(run)
    assert m["reached_goal"] and not m["success"]
    assert m["failure_reason"]["code"] == "foot_in_manway"
    sunk = _approach_run(robot, _path_to(mission.goal_world), entries=[(0.03, "FR")])
    assert approach_metrics(sunk)["failure_reason"]["code"] == "foot_in_manway"


def test_a_goal_reached_on_the_way_but_missed_at_the_end_fails(robot):
    """The base passes through the goal, then ends 5.2 cm from it (the tolerance is 4 cm)."""
    mission = ApproachMission(CONFIG)
    run = _approach_run(robot, _path_to(mission.goal_world, (0.052, 0.0)))
    m = approach_metrics(run)
    assert not m["success"] and not m["reached_goal"]
    assert m["failure_reason"]["code"] == "goal_missed"
    assert "ended 0.052 m" in m["failure_reason"]["detail"]
    assert "tolerances 0.04 m" in m["failure_reason"]["detail"]


def test_the_base_inside_h_path_after_the_filter_is_off_fails(robot):
    """h_path counts over the whole run: an entry while walking the final leg fails."""
    mission = ApproachMission(CONFIG)
    inside = mission.manway.center_array + np.array([0.1, 0.0])
    run = _approach_run(robot, _path_to(mission.goal_world, via=inside), phase="done")
    m = approach_metrics(run)
    assert m["min_h_path_paper"] < 0.0 and m["min_h_path_enforced"] < m["min_h_path_paper"]
    assert m["failure_reason"]["code"] == "entered_h_path"


def test_a_body_on_the_tray_fails_the_run_that_reached_the_goal(robot):
    mission = ApproachMission(CONFIG)
    run = _approach_run(robot, _path_to(mission.goal_world))
    run.scorer.unplanned_ticks, run.scorer.unplanned_pairs = 3, {"world/FL_calf": 0.01}
    m = approach_metrics(run)
    assert m["reached_goal"] and m["failure_reason"]["code"] == "unplanned_collision"
    assert "world/FL_calf" in m["failure_reason"]["detail"]


def _gather(base_offset_m, foot_error_m=0.01):
    targets = np.array([[0.3, 0.1], [0.3, -0.1], [0.08, 0.1], [0.08, -0.1]])
    feet = targets + [foot_error_m, 0.0]
    start = np.array([0.2, 0.0])
    base = start + [base_offset_m, 0.0]
    return gather_metrics(feet, targets, base, start, set(FEET), True, "", GatherConfig())


def test_a_gather_whose_base_ends_6_cm_from_the_plan_start_fails():
    ok = _gather(0.02)
    assert ok["success"] and ok["failure_reason"] is None
    m = _gather(0.06)
    assert not m["success"]
    assert m["failure_reason"]["code"] == "start_offset"
    assert m["base_offset_from_plan_start_m"] == pytest.approx(0.06)
    assert _gather(0.02, foot_error_m=0.035)["failure_reason"]["code"] == "foot_error"
    # The descent's result carries the failed stage's code, then the stage and its sentence.
    result = _finish(
        {"success": False, "failure_reason": None, "gather": m}, "gather", None, {}, None
    )
    assert not result.success and result.metrics["failed_stage"] == "gather"
    assert result.failure_reason.startswith("start_offset: gather: the base ended 0.060 m")


def test_an_unfinished_gather_fails_even_with_the_feet_in_place():
    targets = np.zeros((4, 2))
    m = gather_metrics(
        targets, targets, np.zeros(2), np.zeros(2), {"FL"}, False, "", GatherConfig()
    )
    assert m["failure_reason"]["code"] == "incomplete"


def test_a_walk_that_fell_names_it(robot):
    log = SimpleNamespace(
        arrays=lambda: {
            "t": np.array([0.0, 1.0]),
            "q": np.array([robot.standing_q, robot.standing_q]),
            "v": np.zeros((2, robot.nv)),
            "wbc_ok": np.array([True, True]),
            "wbc_s": np.array([1e-4, 1e-4]),
        },
        torque_clipped_ticks={},
        estimation=None,
        clearance=None,
    )
    loop = SimpleNamespace(fell=True, fall_reason="tilt", wall_s=1.0, tick_s=np.array([1e-4]))
    m = walk_metrics(log, loop, settle_s=5.0)
    assert not m["success"] and m["failure_reason"] == {"code": "fell", "detail": "fell (tilt)"}


def test_the_main_job_puts_every_stage_s_safety_at_its_top():
    """A fall in a later stage, the approach's feet over the hole and its h_path, and the
    transitions' least clearance: read at the top of the record, where a campaign judges it."""
    from manway.experiments.descent import run_safety

    approach = {
        "touchdowns_in_manway": 1,
        "feet_into_manway": 0,
        "min_h_path_paper": 0.12,
        "min_h_path_enforced": 0.02,
        "fell": False,
    }
    descent = {
        "min_clearance_to_manway_edges_m": 0.011,
        "min_foot_clearance_to_manway_edges_m": 0.004,
        "failure_reason": None,
    }
    ascent = {
        "min_clearance_to_manway_edges_m": 0.008,
        "min_foot_clearance_to_manway_edges_m": 0.006,
        "failure_reason": {"code": "fell", "detail": "tilt"},
    }
    top = run_safety({"approach": approach, "descent": descent, "ascent": ascent})
    assert top["touchdowns_in_manway"] == 1 and top["feet_into_manway"] == 0
    assert (top["min_h_path_paper"], top["min_h_path_enforced"]) == (0.12, 0.02)
    assert top["fell"] is True
    assert top["min_clearance_to_manway_edges_m"] == 0.008
    assert top["min_foot_clearance_to_manway_edges_m"] == 0.004
    stopped = run_safety({"approach": {**approach, "fell": True}})
    assert stopped["fell"] is True and stopped["min_clearance_to_manway_edges_m"] is None
    assert run_safety({"approach": approach, "descent": descent})["fell"] is False
