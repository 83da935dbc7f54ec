"""The one closed loop: plant -> sensing -> policy -> plant, once per 1 ms tick.

Every experiment runs through :func:`simulate`. Per tick:

1. ``observation = sensing.observe(plant)``: what the policy may know (the A1's simulated
   sensors, the contact detector and the state estimator by default,
   :class:`~manway.sim.sensing.EstimatedSensing`; :class:`~manway.sim.sensing.IdealSensing`
   reads the simulator); its cost to the robot (``sensing.compute_s``) is recorded;
2. ``motor, info = policy.step(observation)``, timed; then the policy's planned contacts go
   to ``sensing.set_plan`` (the contact detector's prior for the next tick);
3. every hook's ``before_step``: scorers read ground truth here (never the policy);
4. the recorder captures a frame when one is due;
5. ``plant.step(motor)``: the only call of it in the package;
6. every hook's ``after_step``: the first :class:`Stop` it returns ends the run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from manway.robot.conventions import roll_pitch
from manway.sim.ground_truth import unplanned_contacts
from manway.sim.plant import MuJoCoPlant
from manway.sim.render import Recorder
from manway.sim.sensing import Sensing
from manway.types import MotorCommand, Observation
from manway.validation import positive

__all__ = [
    "FallConfig",
    "FallMonitor",
    "LoopHook",
    "LoopResult",
    "Policy",
    "Stop",
    "simulate",
]


class Policy(Protocol):
    """Anything that turns an observation into a motor command: the walking controller with its
    command source, the transition plan tracker."""

    @property
    def planned_contact(self) -> np.ndarray | None:
        """The contact set (5,) bool, CONTACT_POINTS order, its schedule plans for the tick it
        last stepped (None: no schedule)."""

    def step(self, observation: Observation) -> tuple[MotorCommand, Any]: ...


@dataclass(frozen=True)
class Stop:
    """Why a run ended before its tick budget. kind: ``"fall"``, ``"abort"`` (a layer gave
    up: a failure) or ``"done"`` (the mission finished: not a failure); reason: one sentence."""

    kind: str
    reason: str

    @property
    def failed(self) -> bool:
        return self.kind != "done"


class LoopHook(Protocol):
    """A per-tick observer of the loop: logs, scorers, abort rules, the mission's end."""

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None: ...

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None: ...


@dataclass(frozen=True)
class LoopResult:
    """ticks: ticks run; stop: why it ended early (None: the budget ran out);
    policy_s: (ticks,) wall time of each policy step, s; sensing_s: (ticks,) what the
    observation each step acted on cost the robot (contact detection, estimator; not the
    sensors' simulation), s; wall_s: the whole loop, s."""

    ticks: int
    stop: Stop | None
    policy_s: np.ndarray
    wall_s: float
    sensing_s: np.ndarray

    @property
    def tick_s(self) -> np.ndarray:
        """(ticks,) what the robot computes each tick: its observation and its policy step, s."""
        return self.policy_s + self.sensing_s

    @property
    def fell(self) -> bool:
        return self.stop is not None and self.stop.kind == "fall"

    @property
    def fall_reason(self) -> str:
        return self.stop.reason if self.fell and self.stop is not None else ""


@dataclass(frozen=True)
class FallConfig:
    """The robot has fallen when its base drops below ``min_height_m`` above the tray it stands
    on, tilts past ``max_tilt_rad`` (roll or pitch), or a body other than a foot (or the roller)
    touches the world."""

    min_height_m: float = 0.18
    max_tilt_rad: float = 0.35

    def __post_init__(self) -> None:
        positive("fall.min_height_m", self.min_height_m)
        positive("fall.max_tilt_rad", self.max_tilt_rad)


class FallMonitor:
    """Stops the run (``kind="fall"``) when the simulated robot meets :class:`FallConfig`;
    ``ground_z_m`` is the height of the tray it walks on. Ground truth: a scorer."""

    def __init__(self, criteria: FallConfig = FallConfig(), ground_z_m: float = 0.0) -> None:
        self.criteria = criteria
        self.ground_z_m = ground_z_m

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        return None

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        q, c = plant.state().q, self.criteria
        height = q[2] - self.ground_z_m
        if height < c.min_height_m:
            return Stop("fall", f"base height {height:.3f} m < {c.min_height_m} m")
        roll, pitch = roll_pitch(q)
        if max(abs(roll), abs(pitch)) > c.max_tilt_rad:
            return Stop(
                "fall", f"tilt roll={roll:.2f} pitch={pitch:.2f} rad > {c.max_tilt_rad} rad"
            )
        bad = [p for p in unplanned_contacts(plant) if "world" in p]
        if bad:
            return Stop("fall", f"non-foot contact with the world: {bad[0]}")
        return None


def simulate(
    plant: MuJoCoPlant,
    policy: Policy,
    sensing: Sensing,
    max_ticks: int,
    hooks: tuple[LoopHook, ...] = (),
    recorder: Recorder | None = None,
) -> LoopResult:
    """Run the loop for at most ``max_ticks`` control ticks (see the module docstring)."""
    clock = time.perf_counter
    policy_s = np.empty(max_ticks)
    sensing_s = np.empty(max_ticks)
    stop: Stop | None = None
    ticks = 0
    wall_start = clock()
    observation = sensing.observe(plant)
    sensing_s[0] = sensing.compute_s
    for tick in range(max_ticks):
        start = clock()
        motor, info = policy.step(observation)
        sensing.set_plan(policy.planned_contact)
        policy_s[tick] = clock() - start
        for hook in hooks:
            hook.before_step(tick, observation, info, plant)
        if recorder is not None:
            recorder.maybe_capture(plant.data)
        plant.step(motor)
        ticks = tick + 1
        for hook in hooks:
            stop = hook.after_step(tick, plant)
            if stop is not None:
                break
        if stop is not None:
            break
        observation = sensing.observe(plant)
        if tick + 1 < max_ticks:
            sensing_s[tick + 1] = sensing.compute_s
    return LoopResult(
        ticks=ticks,
        stop=stop,
        policy_s=policy_s[:ticks],
        wall_s=clock() - wall_start,
        sensing_s=sensing_s[:ticks],
    )
