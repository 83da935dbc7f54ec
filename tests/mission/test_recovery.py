"""The main job's recoveries on the simulated robot, each forced by an injected fault: the
stages run for real on one plant; only the fault is injected (a QP reported unsolved, a
verdict forced, a re-planner that gives up once), and the transitions after the walks are
stood in for where the path under test is over by then."""

from __future__ import annotations

import itertools
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from manway.experiments import descent, load_experiment
from manway.experiments.result import failure
from manway.mission import StageWatch
from manway.robot import FEET
from manway.safety import ReachableReplanner, ReplanRecord

EXPERIMENT = Path(__file__).resolve().parents[2] / "experiments" / "descent.toml"


def _config(*overrides: str):
    return load_experiment(EXPERIMENT, ["approach.output.video=false", *overrides])


def _fake_track(plant, scene, plan, config, *args, **kwargs):
    """A transition that succeeds at once (the paths under test end before it)."""
    metrics = {
        "success": True,
        "failure_reason": None,
        "min_clearance_to_manway_edges_m": 0.01,
        "qp_failures_max_consecutive": 0,
    }
    # What the mission reads of a run: its metrics, and the trunk load its tracker identified.
    tracker = SimpleNamespace(identified=None, identified_applied=False)
    return SimpleNamespace(metrics=metrics, tracker=tracker)


@pytest.mark.slow
def test_a_qp_that_keeps_failing_stops_the_robot_standing_and_says_why(monkeypatch):
    """The QP reported unsolved for 60 ticks from t = 1.5 s of the approach (the walking
    controller's own fallback runs meanwhile): a fault, no recovery; the crawl stands."""
    ticks = itertools.count()
    monkeypatch.setattr(
        StageWatch, "_solved", staticmethod(lambda info: not 1500 <= next(ticks) < 1560)
    )
    result = descent.run_descent(_config())
    m = result.metrics
    assert not result.success and not m["success"]
    assert m["failed_stage"] == "approach"
    assert m["failure_reason"]["code"] == "qp_failed"
    assert "50 ticks in a row" in m["failure_reason"]["detail"]
    assert [c["state"] for c in m["state_transitions"]] == ["approach", "safe_stop"]
    assert m["state_transitions"][1]["t_s"] == pytest.approx(1.55, abs=2e-3)
    assert m["recoveries"] == {"back_off": 0, "re_approach": 0}
    stop = m["safe_stop"]
    assert stop["after"] == "approach" and stop["standing"] and not stop["fell"]
    assert not m["fell"] and "gather" not in m


@pytest.mark.slow
def test_a_replan_give_up_and_a_failed_gather_are_recovered_and_the_mission_succeeds(
    monkeypatch,
):
    """The re-planner gives up on one swing at t > 3 s (it keeps the foot where it stands, as
    it does when nothing is reachable): the approach stops and starts again from where the
    robot stands. The first gather's verdict is forced to fail (its feet really moved): the
    crawl backs off 0.15 m, walks back onto the goal and gathers again, for real."""
    real_call = ReachableReplanner.__call__
    given_up: list[ReplanRecord] = []

    def gives_up_once(self, foot, planned_xy, context):
        if given_up or context.t_s < 3.0:
            return real_call(self, foot, planned_xy, context)
        stay = context.foot_xy_world[FEET.index(foot)].copy()
        record = ReplanRecord(context.t_s, foot, np.asarray(planned_xy)[:2], stay, "stay")
        self.records.append(record)
        given_up.append(record)
        return stay, record

    real_gather = descent._gather
    gathers: list[dict] = []

    def fails_once(*args, **kwargs):
        metrics = real_gather(*args, **kwargs)
        gathers.append(metrics)
        if len(gathers) == 1:
            forced = failure("foot_error", "forced by the test")
            return {**metrics, "success": False, "failure_reason": forced}
        return metrics

    monkeypatch.setattr(ReachableReplanner, "__call__", gives_up_once)
    monkeypatch.setattr(descent, "_gather", fails_once)
    monkeypatch.setattr(descent, "track", _fake_track)
    result = descent.run_descent(_config())
    m = result.metrics
    assert [c["state"] for c in m["state_transitions"]] == [
        "approach",
        "approach",
        "gather",
        "back_off",
        "approach",
        "gather",
        "descend",
        "ascend",
        "done",
    ]
    assert m["recoveries"] == {"back_off": 1, "re_approach": 1}
    assert len(given_up) == 1 and len(gathers) == 2
    # Four walks by the manway on one controller: two approaches, the back-off, the walk back.
    walks = result.details["walks"]
    assert len(walks) == 4 and len({id(w.controller) for w in walks}) == 1
    assert m["state_transitions"][1]["cause"].startswith("no safe foothold")
    # The re-approach began where the first one stopped, not at the start.
    assert m["earlier_attempts"]["approach"][0]["sim_duration_s"] < 4.0
    assert m["success"] and result.success and m["failure_reason"] is None
    # The back-off walked away from the manway and stood; the second gather is the verdict.
    back = m["back_off"]
    assert back["success"] and back["touchdowns_in_manway"] == 0
    assert m["gather"]["success"] and m["gather"]["base_offset_from_plan_start_m"] <= 0.05
    assert m["touchdowns_in_manway"] == 0 and m["feet_into_manway"] == 0 and not m["fell"]
    assert m["min_h_path_paper"] >= 0.0
