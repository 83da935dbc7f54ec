"""The mission's watchdog on a stage's loop: the whole-body QP failing tick after tick, a
foothold the re-planner cannot make safe, and the last observation the policy acted on."""

from __future__ import annotations

from typing import Any

from manway.safety import ReachableReplanner
from manway.sim.loop import Stop
from manway.sim.plant import MuJoCoPlant
from manway.types import Observation
from manway.validation import integer

__all__ = ["StageWatch"]

#: The re-planner's status for a swing it found no safe foothold for: the foot stays where it
#: stands (:class:`~manway.safety.ReplanRecord`).
_GAVE_UP = "stay"


class StageWatch:
    """A loop hook that stops a stage (``Stop("abort")``) on a fault the mission acts on.

    - ``max_qp_failures`` ticks in a row whose whole-body QP did not solve (the tick's
      ``info.wbc.ok``; the walking controller and the plan tracker both report it):
      :attr:`qp_fault` says so;
    - with a ``replanner``, its first record (from this stage on) whose swing it could not make
      safe (status ``"stay"``): :attr:`replan_failure` says which foot and when.

    :attr:`observation` is the last observation the policy acted on: where the robot believes
    it stands when the stage stops.
    """

    def __init__(self, max_qp_failures: int, replanner: ReachableReplanner | None = None) -> None:
        self.max_qp_failures = integer("mission.max_qp_failures", max_qp_failures, minimum=1)
        self.replanner = replanner
        self._first = 0 if replanner is None else len(replanner.records)
        self.consecutive_qp_failures = 0
        self.qp_fault = ""
        self.replan_failure = ""
        self.observation: Observation | None = None

    @staticmethod
    def _solved(info: Any) -> bool:
        """Whether this tick's whole-body QP solved."""
        return bool(info.wbc.ok)

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        self.observation = observation
        if self._solved(info):
            self.consecutive_qp_failures = 0
        else:
            self.consecutive_qp_failures += 1

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        t = float(plant.data.time)
        if self.consecutive_qp_failures >= self.max_qp_failures:
            self.qp_fault = (
                f"the whole-body QP failed {self.consecutive_qp_failures} ticks in a row "
                f"(mission.max_qp_failures = {self.max_qp_failures}) at t={t:.3f} s"
            )
            return Stop("abort", self.qp_fault)
        if self.replanner is not None:
            records = self.replanner.records
            for record in records[self._first :]:
                if record.status == _GAVE_UP:
                    self.replan_failure = (
                        f"no safe foothold for {record.foot} at t={record.t_s:.3f} s (the "
                        f"re-planner kept it where it stood)"
                    )
                    return Stop("abort", self.replan_failure)
            self._first = len(records)
        return None
