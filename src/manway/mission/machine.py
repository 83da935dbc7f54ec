"""A data-driven mission state machine: a table of states and transitions, and its runner.

A :class:`MissionTable` holds the states and, in order, the transitions (from-state, event,
guard, to-state, cause). :class:`MissionMachine` runs one: in each state it calls that state's
handler with the state's timeout, the handler runs the stage and answers an :class:`Outcome`
(an event and a sentence), and the first transition of the state on that event whose guard
holds is taken. A transition may count a recovery: it is taken only while that kind of
recovery has attempts left. Every state change is logged with its simulated time and cause.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from manway.errors import ConfigError, ManwayError

__all__ = [
    "TIMEOUT",
    "MissionError",
    "MissionMachine",
    "MissionRecord",
    "MissionTable",
    "Outcome",
    "State",
    "StateChange",
    "Transition",
]

#: The event a state ends on when it outlives its timeout (the machine's, whatever the
#: handler answered).
TIMEOUT = "timeout"


class MissionError(ManwayError):
    """A mission table or machine that cannot run: a transition to an unknown state, a
    state without a handler or a timeout, an event no transition of the state takes."""


@dataclass(frozen=True)
class State:
    """One state. name: its name; doc: what the robot does in it (one sentence); terminal:
    the mission ends in it (no timeout, no way out)."""

    name: str
    doc: str
    terminal: bool = False


@dataclass(frozen=True)
class Transition:
    """source --event [guard] / recovery--> target, logged with ``cause``.

    guard: the name of a condition of the mission's (``""``: none) that must hold;
    recovery: the kind of recovery this transition is (``""``: none): it is taken only while
    that kind has attempts left, and taking it counts one.
    """

    source: str
    event: str
    target: str
    cause: str
    guard: str = ""
    recovery: str = ""

    @property
    def conditions(self) -> str:
        """The guard and the recovery's budget, as the diagram writes them ("" if none)."""
        parts = [self.guard] if self.guard else []
        parts += [f"{self.recovery} left"] if self.recovery else []
        return ", ".join(parts)


@dataclass(frozen=True)
class MissionTable:
    """The machine's states, its initial state and its transitions (tried in order).

    Checked on construction (:class:`MissionError`): state names unique, the initial state and
    every transition's ends known, no transition out of a terminal state.
    """

    initial: str
    states: tuple[State, ...]
    transitions: tuple[Transition, ...]

    def __post_init__(self) -> None:
        names = [s.name for s in self.states]
        if len(set(names)) != len(names):
            raise MissionError(f"mission table: state names repeat: {names}")
        if self.initial not in names:
            raise MissionError(f"mission table: initial state {self.initial!r} is not a state")
        for t in self.transitions:
            for end in (t.source, t.target):
                if end not in names:
                    raise MissionError(f"mission table: {t} names an unknown state {end!r}")
            if self.state(t.source).terminal:
                raise MissionError(f"mission table: {t} leaves terminal state {t.source!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def terminal(self) -> tuple[str, ...]:
        """The terminal states' names."""
        return tuple(s.name for s in self.states if s.terminal)

    @property
    def guards(self) -> frozenset[str]:
        return frozenset(t.guard for t in self.transitions if t.guard)

    @property
    def recoveries(self) -> frozenset[str]:
        return frozenset(t.recovery for t in self.transitions if t.recovery)

    def state(self, name: str) -> State:
        for s in self.states:
            if s.name == name:
                return s
        raise MissionError(f"mission table: no state {name!r} (states: {self.names})")

    def outgoing(self, name: str) -> tuple[Transition, ...]:
        """The transitions out of ``name``, in the order they are tried."""
        return tuple(t for t in self.transitions if t.source == name)

    def reachable(self) -> frozenset[str]:
        """The states some path of transitions leads to from the initial state."""
        seen = {self.initial}
        frontier = [self.initial]
        while frontier:
            for t in self.outgoing(frontier.pop()):
                if t.target not in seen:
                    seen.add(t.target)
                    frontier.append(t.target)
        return frozenset(seen)

    def mermaid(self) -> str:
        """The table as a mermaid ``stateDiagram-v2``: docs/mission.md shows exactly this.

        One arrow per (from-state, to-state), labelled with its events in table order, each
        with its conditions; an event an earlier transition of the state also takes, on a
        condition, is marked ``[else]``.
        """
        labels: dict[tuple[str, str], list[str]] = {}
        for i, t in enumerate(self.transitions):
            shadowed = any(
                u.source == t.source and u.event == t.event for u in self.transitions[:i]
            )
            conditions = t.conditions or ("else" if shadowed else "")
            label = t.event + (f" [{conditions}]" if conditions else "")
            labels.setdefault((t.source, t.target), []).append(label)
        lines = ["stateDiagram-v2", f"    [*] --> {self.initial}"]
        lines += [f"    {a} --> {b}: {' / '.join(e)}" for (a, b), e in labels.items()]
        lines += [f"    {name} --> [*]" for name in self.terminal]
        return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Outcome:
    """How a state's stage ended: the event (a transition's), and one sentence why."""

    event: str
    detail: str


@dataclass(frozen=True)
class StateChange:
    """One entry of the log: the state entered, when (simulated time, s), and why."""

    state: str
    t_s: float
    cause: str

    def as_dict(self) -> dict[str, object]:
        """For metrics.json: the time to the microsecond (the plant's clock sums 1 ms steps)."""
        return {"state": self.state, "t_s": round(self.t_s, 6), "cause": self.cause}


@dataclass(frozen=True)
class MissionRecord:
    """What a run of the machine did: the state it ended in, every state change, the recoveries
    taken by kind, and the outcome that led to the final state (None if the initial state is
    terminal)."""

    final: str
    changes: tuple[StateChange, ...]
    recoveries: dict[str, int] = field(default_factory=dict)
    last_outcome: Outcome | None = None


#: A state's handler: run the stage for at most the timeout given (simulated s), say how it
#: ended.
Handler = Callable[[float], Outcome]


class MissionMachine:
    """Runs a :class:`MissionTable` with the mission's handlers and limits.

    Args:
        table: the states and transitions.
        handlers: one per non-terminal state: called with the state's timeout, returns the
            stage's :class:`Outcome`.
        timeouts_s: one per non-terminal state, simulated s: a state that lasts longer ends
            on :data:`TIMEOUT`, whatever its handler answered.
        attempts: per recovery kind, how many times it may be taken (>= 0).
        guards: per guard name, the condition (evaluated when a transition is tried).
        clock: the simulated time now, s.
        on_enter: per terminal state, what the robot does on entering it (e.g. stand still).
    """

    def __init__(
        self,
        table: MissionTable,
        handlers: Mapping[str, Handler],
        timeouts_s: Mapping[str, float],
        attempts: Mapping[str, int],
        guards: Mapping[str, Callable[[], bool]],
        clock: Callable[[], float],
        on_enter: Mapping[str, Callable[[Outcome | None], None]] | None = None,
    ) -> None:
        on_enter = {} if on_enter is None else dict(on_enter)
        for state in table.states:
            if state.terminal:
                continue
            if state.name not in handlers:
                raise MissionError(f"mission: no handler for state {state.name!r}")
            timeout = timeouts_s.get(state.name)
            if timeout is None or not timeout > 0.0:
                raise ConfigError(f"mission: state {state.name!r} needs a timeout > 0 s")
        unlimited = sorted(table.recoveries - set(attempts))
        if unlimited:
            raise MissionError(f"mission: no attempt limit for recoveries {unlimited}")
        if table.guards - set(guards):
            raise MissionError(
                f"mission: no condition for guards {sorted(table.guards - set(guards))}"
            )
        if set(on_enter) - set(table.terminal):
            raise MissionError(
                f"mission: on_enter for {sorted(set(on_enter) - set(table.terminal))}, which "
                f"are not terminal states"
            )
        self.table = table
        self.handlers = dict(handlers)
        self.timeouts_s = dict(timeouts_s)
        self.attempts = dict(attempts)
        self.guards = dict(guards)
        self.clock = clock
        self.on_enter = on_enter
        self.recoveries = {name: 0 for name in sorted(table.recoveries)}
        self.changes: list[StateChange] = []
        #: The state the machine is in (the initial one before :meth:`run`).
        self.state = table.initial

    def _next(self, outcome: Outcome) -> Transition:
        for t in self.table.outgoing(self.state):
            if t.event != outcome.event:
                continue
            if t.guard and not self.guards[t.guard]():
                continue
            if t.recovery and self.recoveries[t.recovery] >= self.attempts[t.recovery]:
                continue
            return t
        raise MissionError(
            f"mission: no transition of state {self.state!r} takes event {outcome.event!r}"
        )

    def run(self) -> MissionRecord:
        """From the initial state to a terminal one."""
        self.state = self.table.initial
        self.changes.append(StateChange(self.state, self.clock(), "mission start"))
        outcome: Outcome | None = None
        while not self.table.state(self.state).terminal:
            timeout = self.timeouts_s[self.state]
            entered = self.clock()
            outcome = self.handlers[self.state](timeout)
            elapsed = self.clock() - entered
            if elapsed > timeout and outcome.event != TIMEOUT:
                outcome = Outcome(
                    TIMEOUT, f"{self.state} lasted {elapsed:.3f} s (timeout {timeout} s)"
                )
            transition = self._next(outcome)
            if transition.recovery:
                self.recoveries[transition.recovery] += 1
            self.state = transition.target
            self.changes.append(
                StateChange(self.state, self.clock(), f"{transition.cause}: {outcome.detail}")
            )
        action = self.on_enter.get(self.state)
        if action is not None:
            action(outcome)
        return MissionRecord(self.state, tuple(self.changes), dict(self.recoveries), outcome)
