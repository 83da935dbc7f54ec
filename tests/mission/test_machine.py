"""The mission machine on fake stages: every transition of the main job's table, each
recovery and its limit, the machine's own timeout, and tables or machines that cannot run."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import pytest

from manway.errors import ConfigError
from manway.mission import (
    ARRIVED,
    BACKED_OFF,
    CLIMBED,
    FAULT,
    GATHER_FAILED,
    GATHERED,
    LANDED,
    MAIN_JOB,
    REPLAN_FAILED,
    TIMEOUT,
    MissionError,
    MissionMachine,
    MissionTable,
    Outcome,
    State,
    Transition,
)

TIMEOUTS = {"approach": 100.0, "gather": 15.0, "back_off": 20.0, "descend": 40.0, "ascend": 40.0}


class FakeStages:
    """Each state's handler answers the next event of its script and advances a simulated
    clock by the given time."""

    def __init__(self, scripts: dict[str, Iterable[tuple[str, float]]]) -> None:
        self.t = 0.0
        self.scripts = {name: iter(script) for name, script in scripts.items()}
        self.calls: list[tuple[str, float]] = []
        self.stopped: list[Outcome | None] = []

    def handler(self, name: str) -> Callable[[float], Outcome]:
        def run(timeout_s: float) -> Outcome:
            self.calls.append((name, timeout_s))
            event, duration_s = next(self.scripts[name])
            self.t += duration_s
            return Outcome(event, f"{name} answered {event}")

        return run

    def machine(self, climb_back: bool = True, attempts: dict[str, int] | None = None):
        return MissionMachine(
            MAIN_JOB,
            handlers={name: self.handler(name) for name in TIMEOUTS},
            timeouts_s=TIMEOUTS,
            attempts=attempts or {"re_approach": 2, "back_off": 2},
            guards={"climb_back": lambda: climb_back},
            clock=lambda: self.t,
            on_enter={"safe_stop": self.stopped.append},
        )


def states(record) -> list[str]:
    return [change.state for change in record.changes]


def test_the_nominal_mission_walks_gathers_descends_and_climbs_back():
    stages = FakeStages(
        {
            "approach": [(ARRIVED, 30.0)],
            "gather": [(GATHERED, 2.5)],
            "descend": [(LANDED, 11.0)],
            "ascend": [(CLIMBED, 10.0)],
        }
    )
    record = stages.machine().run()
    assert record.final == "done" and stages.stopped == []
    assert states(record) == ["approach", "gather", "descend", "ascend", "done"]
    # Each change at the simulated time the state was entered, with its cause.
    assert [c.t_s for c in record.changes] == [0.0, 30.0, 32.5, 43.5, 53.5]
    assert record.changes[0].cause == "mission start"
    assert record.changes[1].cause.startswith("at the goal, at rest: approach answered arrived")
    assert record.recoveries == {"back_off": 0, "re_approach": 0}
    # Every handler was given its own state's timeout.
    assert stages.calls == [(name, TIMEOUTS[name]) for name in states(record)[:-1]]


def test_without_the_climb_back_the_descent_ends_the_mission():
    stages = FakeStages(
        {"approach": [(ARRIVED, 1.0)], "gather": [(GATHERED, 1.0)], "descend": [(LANDED, 1.0)]}
    )
    record = stages.machine(climb_back=False).run()
    assert states(record) == ["approach", "gather", "descend", "done"]


def test_a_gather_that_fails_once_backs_off_re_approaches_and_gathers_again():
    stages = FakeStages(
        {
            "approach": [(ARRIVED, 30.0), (ARRIVED, 6.0)],
            "gather": [(GATHER_FAILED, 3.0), (GATHERED, 2.5)],
            "back_off": [(BACKED_OFF, 4.0)],
            "descend": [(LANDED, 11.0)],
            "ascend": [(CLIMBED, 10.0)],
        }
    )
    record = stages.machine().run()
    assert record.final == "done"
    assert states(record) == [
        "approach",
        "gather",
        "back_off",
        "approach",
        "gather",
        "descend",
        "ascend",
        "done",
    ]
    assert record.recoveries == {"back_off": 1, "re_approach": 0}
    assert record.changes[2].cause.startswith("gather failed: back off")


def test_gathers_stop_safely_once_their_attempts_are_used_up():
    stages = FakeStages(
        {
            "approach": [(ARRIVED, 1.0)] * 3,
            "gather": [(GATHER_FAILED, 1.0)] * 3,
            "back_off": [(BACKED_OFF, 1.0)] * 2,
        }
    )
    record = stages.machine(attempts={"re_approach": 2, "back_off": 1}).run()
    assert record.final == "safe_stop"
    assert states(record).count("gather") == 2 and record.recoveries["back_off"] == 1
    assert record.changes[-1].cause.startswith("gather failed and no retry left")
    assert stages.stopped == [record.last_outcome]
    assert record.last_outcome is not None and record.last_outcome.event == GATHER_FAILED


def test_a_foothold_that_cannot_be_replanned_re_approaches_up_to_its_limit():
    stages = FakeStages(
        {
            "approach": [(REPLAN_FAILED, 5.0), (ARRIVED, 28.0)],
            "gather": [(GATHERED, 2.5)],
            "descend": [(LANDED, 11.0)],
            "ascend": [(CLIMBED, 10.0)],
        }
    )
    record = stages.machine().run()
    assert record.final == "done" and record.recoveries == {"back_off": 0, "re_approach": 1}
    assert states(record)[:3] == ["approach", "approach", "gather"]
    stages = FakeStages({"approach": [(REPLAN_FAILED, 5.0)] * 3})
    record = stages.machine(attempts={"re_approach": 2, "back_off": 2}).run()
    assert states(record) == ["approach", "approach", "approach", "safe_stop"]
    assert record.changes[-1].cause.startswith("no safe foothold and no re-approach left")


#: Per state, the scripts that lead to it and then fault in it.
FAULTS = {
    "approach": {"approach": [(FAULT, 1.0)]},
    "gather": {"approach": [(ARRIVED, 1.0)], "gather": [(FAULT, 1.0)]},
    "back_off": {
        "approach": [(ARRIVED, 1.0)],
        "gather": [(GATHER_FAILED, 1.0)],
        "back_off": [(FAULT, 1.0)],
    },
    "descend": {
        "approach": [(ARRIVED, 1.0)],
        "gather": [(GATHERED, 1.0)],
        "descend": [(FAULT, 1.0)],
    },
    "ascend": {
        "approach": [(ARRIVED, 1.0)],
        "gather": [(GATHERED, 1.0)],
        "descend": [(LANDED, 1.0)],
        "ascend": [(FAULT, 1.0)],
    },
}


@pytest.mark.parametrize("state", sorted(FAULTS))
def test_a_fault_stops_the_mission_at_once_whatever_attempts_are_left(state):
    stages = FakeStages(FAULTS[state])
    record = stages.machine().run()
    assert record.final == "safe_stop"
    assert states(record)[-2] == state
    assert record.changes[-1].cause.startswith(f"fault in {state}")
    assert stages.stopped[0] is not None and stages.stopped[0].event == FAULT


def test_a_state_that_outlives_its_timeout_ends_on_timeout_whatever_it_answered():
    stages = FakeStages({"approach": [(ARRIVED, 30.0)], "gather": [(GATHERED, 15.5)]})
    record = stages.machine().run()
    assert states(record) == ["approach", "gather", "safe_stop"]
    assert record.last_outcome is not None and record.last_outcome.event == TIMEOUT
    assert "gather lasted 15.500 s (timeout 15.0 s)" in record.changes[-1].cause


def test_an_event_the_state_has_no_transition_for_is_an_error():
    stages = FakeStages({"approach": [(LANDED, 1.0)]})
    with pytest.raises(MissionError, match="no transition of state 'approach' takes event"):
        stages.machine().run()


def test_tables_and_machines_that_cannot_run_are_refused():
    ok = (State("a", "runs"), State("end", "ends", terminal=True))
    with pytest.raises(MissionError, match="unknown state"):
        MissionTable("a", ok, (Transition("a", "go", "nowhere", "x"),))
    with pytest.raises(MissionError, match="leaves terminal state"):
        MissionTable("a", ok, (Transition("end", "go", "a", "x"),))
    with pytest.raises(MissionError, match="repeat"):
        MissionTable("a", (*ok, State("a", "again")), ())
    with pytest.raises(MissionError, match="initial state"):
        MissionTable("b", ok, ())
    stages = FakeStages({})
    handlers = {name: stages.handler(name) for name in TIMEOUTS}
    args = dict(attempts={"re_approach": 1, "back_off": 1}, guards={"climb_back": lambda: True})
    with pytest.raises(MissionError, match="no handler for state 'ascend'"):
        MissionMachine(
            MAIN_JOB,
            {k: v for k, v in handlers.items() if k != "ascend"},
            TIMEOUTS,
            clock=lambda: 0.0,
            **args,
        )
    with pytest.raises(ConfigError, match="'gather' needs a timeout"):
        MissionMachine(MAIN_JOB, handlers, {**TIMEOUTS, "gather": 0.0}, clock=lambda: 0.0, **args)
    with pytest.raises(MissionError, match="no attempt limit for recoveries \\['back_off'\\]"):
        MissionMachine(
            MAIN_JOB, handlers, TIMEOUTS, {"re_approach": 1}, args["guards"], lambda: 0.0
        )
    with pytest.raises(MissionError, match="no condition for guards \\['climb_back'\\]"):
        MissionMachine(MAIN_JOB, handlers, TIMEOUTS, args["attempts"], {}, lambda: 0.0)
    with pytest.raises(MissionError, match="not terminal"):
        MissionMachine(
            MAIN_JOB, handlers, TIMEOUTS, clock=lambda: 0.0, on_enter={"gather": print}, **args
        )
