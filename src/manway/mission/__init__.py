"""The mission state machine: a table of states and transitions, its runner, the main job's
table and the watchdog its stages run under (docs/mission.md)."""

from manway.mission.machine import (
    TIMEOUT,
    MissionError,
    MissionMachine,
    MissionRecord,
    MissionTable,
    Outcome,
    State,
    StateChange,
    Transition,
)
from manway.mission.main_job import (
    ARRIVED,
    BACKED_OFF,
    CLIMBED,
    FAILED,
    FAULT,
    GATHER_FAILED,
    GATHERED,
    LANDED,
    MAIN_JOB,
    REPLAN_FAILED,
)
from manway.mission.watch import StageWatch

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
    "TIMEOUT",
    "MissionError",
    "MissionMachine",
    "MissionRecord",
    "MissionTable",
    "Outcome",
    "StageWatch",
    "State",
    "StateChange",
    "Transition",
]
