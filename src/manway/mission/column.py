"""The column mission's table: down through manway after manway, inspecting each tray reached,
and back up to the top tray (docs/mission.md, "The column mission").

It keeps the main job's states, events and recoveries (:mod:`manway.mission.main_job`) and
adds three states: ``inspect`` (walk to each inspection point of the tray and take its
image), ``walk_to_next`` (walk on a lower tray to the next manway down, or, on the way back,
to where the up plan through the manway above starts) and ``return_to_start`` (walk on the top tray
back to where the mission started). Guards say which way the mission goes: ``going_down``
(the robot has not yet reached the deepest tray to visit) and ``on_top`` (it stands on the
top tray).
"""

from __future__ import annotations

from manway.mission.machine import MissionTable, State, Transition
from manway.mission.main_job import (
    ARRIVED,
    BACKED_OFF,
    CLIMBED,
    GATHER_FAILED,
    GATHERED,
    LANDED,
    REPLAN_FAILED,
    SAFE_STOP,
    safe_stops,
)

__all__ = ["COLUMN_MISSION", "INSPECTED"]

#: Every inspection point of the tray reached, at rest, and its image taken.
INSPECTED = "inspected"

_STATES = (
    State(
        "approach",
        "walk on the top tray to its manway's edge under the CBF filter, from where the robot "
        "stands",
    ),
    State("gather", "the crawl re-places each foot where the next transition plan starts"),
    State("back_off", "the crawl walks the base back from the manway, then the robot walks again"),
    State("descend", "track the down plan through the manway to the tray below"),
    State(
        "inspect",
        "walk to each of the tray's inspection points under the CBF filter and take its image",
    ),
    State(
        "walk_to_next",
        "walk on a lower tray under the CBF filter: to its manway's edge on the way down, to "
        "where the up plan through the manway above starts on the way back",
    ),
    State("ascend", "track the up plan through the manway above to the tray above"),
    State("return_to_start", "walk on the top tray back to where the mission started"),
    State("done", "the mission ended on the top tray, every stage's verdict good", terminal=True),
    SAFE_STOP,
)


def _replans(source: str) -> tuple[Transition, ...]:
    """A walking state's answer to a foothold the re-planner cannot make safe: walk again from
    where the robot stands (the state goes on where it stopped), while attempts are left."""
    return (
        Transition(
            source,
            REPLAN_FAILED,
            source,
            "no safe foothold: walk again from here",
            recovery="re_approach",
        ),
        Transition(source, REPLAN_FAILED, "safe_stop", "no safe foothold and no re-approach left"),
    )


#: The column mission (experiment = "column"). Recoveries as the main job's: ``re_approach``
#: (a foothold that cannot be re-planned: walk again from where the robot stands) and
#: ``back_off`` (a failed gather: walk back, walk to the goal again, gather again).
COLUMN_MISSION = MissionTable(
    initial="approach",
    states=_STATES,
    transitions=(
        Transition("approach", ARRIVED, "gather", "at the top manway's edge, at rest"),
        *_replans("approach"),
        *safe_stops("approach"),
        Transition(
            "gather", GATHERED, "descend", "feet where the plan starts, going down", "going_down"
        ),
        Transition("gather", GATHERED, "ascend", "feet where the plan starts, going up"),
        Transition(
            "gather", GATHER_FAILED, "back_off", "gather failed: back off", recovery="back_off"
        ),
        Transition("gather", GATHER_FAILED, "safe_stop", "gather failed and no retry left"),
        *safe_stops("gather"),
        Transition(
            "back_off", BACKED_OFF, "approach", "backed off: walk to the goal again", "on_top"
        ),
        Transition("back_off", BACKED_OFF, "walk_to_next", "backed off: walk to the goal again"),
        *safe_stops("back_off"),
        Transition("descend", LANDED, "inspect", "on the tray below"),
        *safe_stops("descend"),
        Transition("inspect", INSPECTED, "walk_to_next", "tray inspected"),
        *_replans("inspect"),
        *safe_stops("inspect"),
        Transition("walk_to_next", ARRIVED, "gather", "where the next plan starts, at rest"),
        *_replans("walk_to_next"),
        *safe_stops("walk_to_next"),
        Transition("ascend", CLIMBED, "return_to_start", "back on the top tray", "on_top"),
        Transition("ascend", CLIMBED, "walk_to_next", "on the tray above: on up"),
        *safe_stops("ascend"),
        Transition("return_to_start", ARRIVED, "done", "back where the mission started"),
        *_replans("return_to_start"),
        *safe_stops("return_to_start"),
    ),
)
