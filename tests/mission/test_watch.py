"""The mission's watch on a stage's loop: the QP failing tick after tick, a foothold the
re-planner gives up on, the last observation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from manway.errors import ConfigError
from manway.geometry import Manway
from manway.locomotion import a1_legs
from manway.mission import StageWatch
from manway.safety import ReachableReplanner, ReplanRecord

PLANT = SimpleNamespace(data=SimpleNamespace(time=1.25))


def tick(ok: bool) -> SimpleNamespace:
    return SimpleNamespace(wbc=SimpleNamespace(ok=ok))


def test_the_qp_failing_max_ticks_in_a_row_stops_the_stage():
    watch = StageWatch(max_qp_failures=3)
    observation = object()
    # Two failures, a solve, two failures: never three in a row.
    for k, ok in enumerate([False, False, True, False, False]):
        watch.before_step(k, observation, tick(ok), PLANT)
        assert watch.after_step(k, PLANT) is None
    assert watch.consecutive_qp_failures == 2 and watch.observation is observation
    watch.before_step(5, observation, tick(False), PLANT)
    stop = watch.after_step(5, PLANT)
    assert stop is not None and stop.kind == "abort"
    assert "failed 3 ticks in a row" in watch.qp_fault and "t=1.250 s" in watch.qp_fault


def test_a_foothold_the_replanner_kept_in_place_stops_the_stage_once_it_is_recorded():
    replanner = ReachableReplanner(Manway(center=(0.5, 0.0), size_x=0.381, size_y=0.56), a1_legs())
    xy = np.zeros(2)
    # A record from before the stage is not this stage's.
    replanner.records.append(ReplanRecord(0.1, "FL", xy, xy, "stay"))
    watch = StageWatch(max_qp_failures=5, replanner=replanner)
    watch.before_step(0, object(), tick(True), PLANT)
    assert watch.after_step(0, PLANT) is None
    replanner.records.append(ReplanRecord(1.0, "RR", xy, xy + 0.05, "nearest_reachable"))
    assert watch.after_step(1, PLANT) is None and watch.replan_failure == ""
    replanner.records.append(ReplanRecord(1.2, "FR", xy, xy, "stay"))
    stop = watch.after_step(2, PLANT)
    assert stop is not None and stop.kind == "abort"
    assert watch.replan_failure.startswith("no safe foothold for FR at t=1.200 s")


def test_a_watch_needs_at_least_one_failure_to_count():
    with pytest.raises(ConfigError, match="max_qp_failures"):
        StageWatch(max_qp_failures=0)
