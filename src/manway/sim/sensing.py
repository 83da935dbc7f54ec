"""What the policy is given each tick: the slot between the plant and the policy.

:class:`IdealSensing` reads the simulator directly: the exact state, and contact flags from
MuJoCo's contact list plus a proximity test straight down to a tray. It is an oracle that no
robot has; it stays as the ablation for :class:`EstimatedSensing`: the A1's simulated sensors, the
contact detector and the state estimator in the same :class:`Sensing` slot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from manway.estimation import (
    ContactConfig,
    ContactDetector,
    Estimate,
    EstimatorConfig,
    ManwayFix,
    ManwayFixConfig,
    StateEstimator,
    fuse_manway_fix,
)
from manway.geometry import Manway
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, FEET
from manway.sim.ground_truth import bodies_touching_world
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensors import A1Sensors, SensorConfig
from manway.types import Observation
from manway.validation import boolean, choice, positive

__all__ = [
    "EstimatedSensing",
    "IdealSensing",
    "Observation",
    "Sensing",
    "SensingConfig",
    "make_sensing",
]

#: The sensing modes: the robot's own sensors and estimator, or the simulator's exact state.
MODES = ("estimated", "ideal")

_DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class SensingConfig:
    """The ``[sensing]`` table of every experiment (docs/estimation.md).

    mode: ``"estimated"`` (the default: the A1's simulated sensors, the contact detector and
    the state estimator) or ``"ideal"`` (the simulator's exact state and contacts: the ablation).
    manway_fix: fuse the simulated fix of the manway's pose (``fix``); without it the position
    is odometry alone. The rest configures each part; ``touch_tolerance_m`` is the ideal
    contact test's.
    """

    mode: str = "estimated"
    manway_fix: bool = True
    sensors: SensorConfig = field(default_factory=SensorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    fix: ManwayFixConfig = field(default_factory=ManwayFixConfig)
    touch_tolerance_m: float = 0.002

    def __post_init__(self) -> None:
        choice("sensing.mode", self.mode, MODES)
        boolean("sensing.manway_fix", self.manway_fix)
        positive("sensing.touch_tolerance_m", self.touch_tolerance_m)


class Sensing(Protocol):
    """Turns the plant's outputs into an :class:`Observation`; :meth:`set_plan` hands it the
    policy's planned contact set, (5,) bool CONTACT_POINTS order (None: no schedule), each
    tick, for the contact detector's prior. ``compute_s``: the wall time the last observation
    cost the robot (its estimator and detector, s), apart from the sensors' simulation.
    :meth:`set_map` names the manway the robot now navigates by (a mission that moves from
    tray to tray changes it)."""

    compute_s: float

    def observe(self, plant: MuJoCoPlant) -> Observation: ...

    def set_plan(self, planned: np.ndarray | None) -> None: ...

    def set_map(self, manway: Manway, tray_z_m: float) -> None: ...


def make_sensing(
    config: SensingConfig,
    plant: MuJoCoPlant,
    manway: Manway | None = None,
    tray_z_m: float = 0.0,
    robot: RobotModel | None = None,
) -> IdealSensing | EstimatedSensing:
    """The loop's sensing for ``config``, on ``plant`` at its current (start) pose. The map:
    ``manway`` (on the tray at ``tray_z_m``) is what the fix is matched to (None or
    ``manway_fix = false``: no fix), and the plant's column gives the trays' surfaces, which
    the estimator holds the stance feet to."""
    if config.mode == "ideal":
        return IdealSensing(plant, config.touch_tolerance_m)
    robot = RobotModel() if robot is None else robot
    fix = (
        ManwayFix(manway, tray_z_m, config.fix)
        if manway is not None and config.manway_fix
        else None
    )
    estimator = StateEstimator(robot, config.estimator)
    column = plant.column
    estimator.set_ground(np.array([column.tray_top_z(k) for k in range(len(column.trays))]))
    return EstimatedSensing(
        plant,
        A1Sensors(plant, config.sensors),
        estimator,
        ContactDetector(robot, config.contact),
        fix,
        tray_z_m,
    )


class IdealSensing:
    """The simulator's exact state; a contact point is detected when it is in MuJoCo's contact
    list with a tray, or less than ``touch_tolerance_m`` above one (straight down from its
    sphere's centre).

    The tolerance matters at a planned touch-down: the plan sets the contact down at zero
    force, and an unloaded ball resting on the tray flickers in and out of MuJoCo's contact list.
    """

    def __init__(self, plant: MuJoCoPlant, touch_tolerance_m: float = 0.002) -> None:
        self.touch_tolerance_m = positive("touch_tolerance_m", touch_tolerance_m)
        #: The oracle costs the robot nothing: the simulator does its work.
        self.compute_s = 0.0
        m = plant.model
        self._bodies = [c if c == "roller" else f"{c}_foot" for c in CONTACT_POINTS]
        self._geoms = [m.geom(name).id for name in self._bodies]
        self._trays = {g for g in range(m.ngeom) if m.geom(g).name.startswith("tray")}
        self._hit = np.zeros(1, dtype=np.int32)

    def observe(self, plant: MuJoCoPlant) -> Observation:
        return Observation(state=plant.state(), contact=self._touching(plant))

    def set_plan(self, planned: np.ndarray | None) -> None:
        """The exact contacts need no prior."""

    def set_map(self, manway: Manway, tray_z_m: float) -> None:
        """The exact state needs no map."""

    def _touching(self, plant: MuJoCoPlant) -> np.ndarray:
        out = bodies_touching_world(plant, self._bodies)
        m, d = plant.model, plant.data
        for i in np.flatnonzero(~out):
            g = self._geoms[i]
            x = mujoco.mj_ray(
                m, d, d.geom_xpos[g], _DOWN, None, 1, int(m.geom_bodyid[g]), self._hit
            )
            if x >= 0.0 and int(self._hit[0]) in self._trays:
                out[i] = x - m.geom_size[g][0] < self.touch_tolerance_m
        return out


class EstimatedSensing:
    """What the robot itself would know: a LowState from ``sensors``, contacts from
    ``detector`` and the state from ``estimator`` (docs/estimation.md); with ``fix``, the
    manway fixes fused as they arrive (its manway is the map).

    The estimate starts at the plant's pose at construction (the mission's known start pose);
    after that only the sensors' readings reach it. :meth:`set_plan` hands the detector the
    schedule's planned contact set (5,), CONTACT_POINTS order, for its prior.

    Attributes:
        estimate: the last :class:`~manway.estimation.Estimate` (state and covariance).
    """

    def __init__(
        self,
        plant: MuJoCoPlant,
        sensors: A1Sensors,
        estimator: StateEstimator,
        detector: ContactDetector,
        fix: ManwayFix | None = None,
        tray_z_m: float = 0.0,
    ) -> None:
        self.sensors = sensors
        self.estimator = estimator
        self.detector = detector
        self.fix = fix
        self.tray_z_m = tray_z_m
        self._planned: np.ndarray | None = None
        sensors.reset()
        estimator.reset(plant.state().q)
        detector.reset()
        if fix is not None:
            fix.reset()
        self.estimate: Estimate | None = None
        self.compute_s = 0.0

    def set_plan(self, planned: np.ndarray | None) -> None:
        """The schedule's planned contacts (5,) bool, or None when there is no schedule."""
        self._planned = None if planned is None else np.asarray(planned, dtype=bool)

    def set_map(self, manway: Manway, tray_z_m: float) -> None:
        """From now on the fix matches ``manway``, on the tray whose surface is at
        ``tray_z_m`` (the mission's map says which manway the robot walks by); its noise
        stream and clock go on. Without a fix, nothing changes."""
        self.tray_z_m = tray_z_m
        if self.fix is not None:
            self.fix.retarget(manway, tray_z_m)

    def observe(self, plant: MuJoCoPlant) -> Observation:
        # The sensors and the fix are the simulation's; what follows them is the robot's work.
        low = self.sensors.read(plant)
        reading = self.fix.read(plant) if self.fix is not None else None
        start = time.perf_counter()
        if reading is not None and self.fix is not None:
            fuse_manway_fix(self.estimator, reading, self.fix.manway, self.tray_z_m)
        contact = self.detector.update(low, self.estimator.attitude.rotation, self._planned)
        self.estimate = self.estimator.update(low, self.detector.probability[: len(FEET)])
        self.compute_s = time.perf_counter() - start
        return Observation(
            state=self.estimator.state,
            contact=contact,
            position_std_m=self.estimator.position_std_m,
        )
