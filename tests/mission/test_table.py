"""The main job's table: its structure, its timeouts in the file, and the diagram that
docs/mission.md draws from it."""

from __future__ import annotations

import re
from pathlib import Path

from manway.experiments.descent import DescentConfig
from manway.mission import MAIN_JOB, TIMEOUT

DOC = Path(__file__).resolve().parents[2] / "docs" / "mission.md"


def test_every_state_is_reachable_from_the_initial_one():
    assert MAIN_JOB.reachable() == frozenset(MAIN_JOB.names)


def test_every_non_terminal_state_has_a_timeout_and_a_way_out():
    timeouts = DescentConfig().mission.timeout_s.by_state()
    running = [s.name for s in MAIN_JOB.states if not s.terminal]
    assert sorted(timeouts) == sorted(running)
    for name in running:
        out = MAIN_JOB.outgoing(name)
        assert out, name
        assert any(t.event == TIMEOUT and t.target == "safe_stop" for t in out), name
        # Every event the state answers has a transition that no guard or budget can refuse.
        for event in {t.event for t in out}:
            assert any(t.event == event and not t.guard and not t.recovery for t in out), (
                name,
                event,
            )


def test_terminal_states_have_no_way_out_and_no_timeout():
    assert set(MAIN_JOB.terminal) == {"done", "safe_stop"}
    timeouts = DescentConfig().mission.timeout_s.by_state()
    for name in MAIN_JOB.terminal:
        assert MAIN_JOB.outgoing(name) == () and name not in timeouts


def test_only_the_done_state_is_reached_on_the_nominal_events():
    # arrived, gathered, landed (climb back), climbed: the main job's one path to done.
    nominal = ("arrived", "gathered", "landed", "climbed")
    state = MAIN_JOB.initial
    for event in nominal:
        (taken,) = [t for t in MAIN_JOB.outgoing(state) if t.event == event][:1]
        state = taken.target
    assert state == "done"


def test_the_doc_draws_the_table_the_code_runs():
    blocks = re.findall(r"```mermaid\n(.*?)```", DOC.read_text(), flags=re.S)
    # The main job's diagram first, the column mission's after it.
    assert blocks[0] == MAIN_JOB.mermaid()
    # Each transition appears on its arrow.
    for t in MAIN_JOB.transitions:
        assert f"{t.source} --> {t.target}: " in blocks[0]
        assert t.event in blocks[0]
