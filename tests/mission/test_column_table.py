"""The column mission's table: its structure, its timeouts in the file, its diagram in
docs/mission.md, and the machine on fake stages along the whole column and its recoveries."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest

from manway.experiments.column import ColumnMissionConfig
from manway.mission import (
    ARRIVED,
    BACKED_OFF,
    CLIMBED,
    FAULT,
    GATHER_FAILED,
    GATHERED,
    LANDED,
    REPLAN_FAILED,
    TIMEOUT,
    MissionMachine,
    Outcome,
)
from manway.mission.column import COLUMN_MISSION, INSPECTED

DOC = Path(__file__).resolve().parents[2] / "docs" / "mission.md"
TIMEOUTS = ColumnMissionConfig().mission.timeout_s.by_state()


def test_every_state_is_reachable_and_every_running_state_has_a_timeout_and_a_way_out():
    assert COLUMN_MISSION.reachable() == frozenset(COLUMN_MISSION.names)
    running = [s.name for s in COLUMN_MISSION.states if not s.terminal]
    assert sorted(TIMEOUTS) == sorted(running)
    for name in running:
        out = COLUMN_MISSION.outgoing(name)
        assert any(t.event == TIMEOUT and t.target == "safe_stop" for t in out), name
        for event in {t.event for t in out}:
            assert any(t.event == event and not t.guard and not t.recovery for t in out), (
                name,
                event,
            )
    assert set(COLUMN_MISSION.terminal) == {"done", "safe_stop"}


def test_the_doc_draws_the_table_the_code_runs():
    blocks = re.findall(r"```mermaid\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks[1:] == [COLUMN_MISSION.mermaid()]


class Column:
    """Fake stages on a column: each handler answers its script's next event, moves a clock,
    and moves the robot up or down a tray on a landing or a climb, as the real job does."""

    def __init__(self, descents: int, scripts: dict[str, Iterable[str]]) -> None:
        self.t, self.tray, self.descents, self.deepest = 0.0, 0, descents, False
        self.scripts = {name: iter(script) for name, script in scripts.items()}
        self.stopped: list[Outcome | None] = []

    def handler(self, name: str) -> Callable[[float], Outcome]:
        def run(timeout_s: float) -> Outcome:
            event = next(self.scripts.get(name, iter(())), None)
            if event is None:
                event = {
                    "approach": ARRIVED,
                    "gather": GATHERED,
                    "back_off": BACKED_OFF,
                    "descend": LANDED,
                    "inspect": INSPECTED,
                    "walk_to_next": ARRIVED,
                    "ascend": CLIMBED,
                    "return_to_start": ARRIVED,
                }[name]
            self.t += 1.0
            if name == "descend" and event == LANDED:
                self.tray += 1
                self.deepest = self.tray >= self.descents
            if name == "ascend" and event == CLIMBED:
                self.tray -= 1
            return Outcome(event, f"{name} answered {event}")

        return run

    def run(self, re_approaches: int = 2, back_offs: int = 2):
        machine = MissionMachine(
            COLUMN_MISSION,
            handlers={name: self.handler(name) for name in TIMEOUTS},
            timeouts_s=TIMEOUTS,
            attempts={"re_approach": re_approaches, "back_off": back_offs},
            guards={"going_down": lambda: not self.deepest, "on_top": lambda: self.tray == 0},
            clock=lambda: self.t,
            on_enter={"safe_stop": self.stopped.append},
        )
        return machine.run()


def states(record) -> list[str]:
    return [change.state for change in record.changes]


@pytest.mark.parametrize("descents", [1, 2, 3])
def test_the_nominal_mission_goes_down_every_manway_inspects_and_climbs_back_to_the_top(
    descents,
):
    column = Column(descents, {})
    record = column.run()
    down = ["approach", "gather", "descend", "inspect"]
    down += ["walk_to_next", "gather", "descend", "inspect"] * (descents - 1)
    up = ["walk_to_next", "gather", "ascend"] * descents
    assert states(record) == [*down, *up, "return_to_start", "done"]
    assert column.tray == 0 and column.stopped == []


def test_a_failed_gather_on_a_lower_tray_backs_off_and_walks_there_again():
    # The second gather (on tray 1, going down) fails once.
    column = Column(2, {"gather": [GATHERED, GATHER_FAILED]})
    record = column.run()
    seq = states(record)
    i = seq.index("back_off")
    assert seq[i - 1 : i + 3] == ["gather", "back_off", "walk_to_next", "gather"]
    assert record.final == "done" and record.recoveries["back_off"] == 1


def test_a_failed_gather_on_the_top_tray_backs_off_and_approaches_again():
    column = Column(1, {"gather": [GATHER_FAILED]})
    seq = states(column.run())
    assert seq[:5] == ["approach", "gather", "back_off", "approach", "gather"]


@pytest.mark.parametrize("state", ["approach", "inspect", "walk_to_next", "return_to_start"])
def test_a_foothold_that_cannot_be_replanned_walks_again_from_where_the_robot_stands(state):
    column = Column(1, {state: [REPLAN_FAILED]})
    record = column.run()
    seq = states(record)
    i = seq.index(state)
    assert seq[i + 1] == state and record.final == "done"
    assert record.recoveries["re_approach"] == 1


def test_walks_stop_safely_once_the_re_approaches_are_used_up():
    column = Column(2, {"inspect": [REPLAN_FAILED, REPLAN_FAILED, REPLAN_FAILED]})
    record = column.run(re_approaches=2)
    assert record.final == "safe_stop" and column.stopped[0].event == REPLAN_FAILED
    assert states(record)[-2:] == ["inspect", "safe_stop"]


@pytest.mark.parametrize("state", sorted(TIMEOUTS))
def test_a_fault_anywhere_stops_the_mission_safely(state):
    # The back-off runs only after a failed gather.
    before = {"gather": [GATHER_FAILED]} if state == "back_off" else {}
    column = Column(2, {**before, state: [FAULT]})
    record = column.run()
    assert record.final == "safe_stop" and column.stopped[0].event == FAULT
