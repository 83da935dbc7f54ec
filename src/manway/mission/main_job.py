"""The main job's table: walk to the manway, gather, descend, climb back, with its recoveries.

The column mission extends this table (docs/mission.md): it keeps these states and events and
adds inspect, the walk to the next manway (an ``approach`` on the tray below) and the return.
"""

from __future__ import annotations

from manway.mission.machine import TIMEOUT, MissionTable, State, Transition

__all__ = [
    "ARRIVED",
    "BACKED_OFF",
    "CLIMBED",
    "FAILED",
    "FAULT",
    "GATHERED",
    "GATHER_FAILED",
    "LANDED",
    "MAIN_JOB",
    "REPLAN_FAILED",
    "SAFE_STOP",
    "safe_stops",
]

#: The approach stood at rest on its goal, its verdict good.
ARRIVED = "arrived"
#: The re-planner found no safe foothold for a swing (it kept the foot where it stood).
REPLAN_FAILED = "replan_failed"
#: Every foot re-placed where the plan starts, standing, within the gather's limits.
GATHERED = "gathered"
#: The gather's verdict failed on a recoverable code: incomplete, foot_error, start_offset.
GATHER_FAILED = "gather_failed"
#: The back-off stood at rest where it walked to.
BACKED_OFF = "backed_off"
#: The descent's verdict is good: four feet on the lower tray.
LANDED = "landed"
#: The ascent's verdict is good: four feet on the upper tray.
CLIMBED = "climbed"
#: A stage's verdict failed on a code no recovery handles.
FAILED = "failed"
#: An unrecoverable fault: a fall, or the whole-body QP failing tick after tick.
FAULT = "fault"

#: Where every unrecoverable outcome ends a mission.
SAFE_STOP = State(
    "safe_stop", "the robot stands still on its four feet; the run reports why", terminal=True
)

_STATES = (
    State(
        "approach", "walk to the manway's edge under the CBF filter, from where the robot stands"
    ),
    State("gather", "the crawl re-places each foot where the descent plan starts"),
    State(
        "back_off", "the crawl walks the base back from the manway, then the robot re-approaches"
    ),
    State("descend", "track the down plan through the manway"),
    State("ascend", "track the up plan back to the upper tray"),
    State("done", "the mission ended, every stage's verdict good", terminal=True),
    SAFE_STOP,
)


def safe_stops(source: str) -> tuple[Transition, ...]:
    """A state's ways to the safe stop: its verdict failed, a fault, its timeout."""
    return (
        Transition(source, FAILED, "safe_stop", f"{source} failed"),
        Transition(source, FAULT, "safe_stop", f"fault in {source}"),
        Transition(source, TIMEOUT, "safe_stop", f"{source} timed out"),
    )


#: The main job (experiment = "descent"). Recoveries: ``re_approach`` (a foothold that cannot
#: be re-planned: stop and approach again from where the robot stands) and ``back_off`` (a
#: failed gather: walk back, approach the goal again, gather again).
MAIN_JOB = MissionTable(
    initial="approach",
    states=_STATES,
    transitions=(
        Transition("approach", ARRIVED, "gather", "at the goal, at rest"),
        Transition(
            "approach",
            REPLAN_FAILED,
            "approach",
            "no safe foothold: approach again from here",
            recovery="re_approach",
        ),
        Transition(
            "approach", REPLAN_FAILED, "safe_stop", "no safe foothold and no re-approach left"
        ),
        *safe_stops("approach"),
        Transition("gather", GATHERED, "descend", "feet where the plan starts"),
        Transition(
            "gather", GATHER_FAILED, "back_off", "gather failed: back off", recovery="back_off"
        ),
        Transition("gather", GATHER_FAILED, "safe_stop", "gather failed and no retry left"),
        *safe_stops("gather"),
        Transition("back_off", BACKED_OFF, "approach", "backed off: approach the goal again"),
        *safe_stops("back_off"),
        Transition(
            "descend", LANDED, "ascend", "on the lower tray: climb back", guard="climb_back"
        ),
        Transition("descend", LANDED, "done", "on the lower tray"),
        *safe_stops("descend"),
        Transition("ascend", CLIMBED, "done", "back on the upper tray"),
        *safe_stops("ascend"),
    ),
)
