"""Walking controller tick time per layer, on recorded closed-loop trot and crawl trajectories.

Each gait is run once in MuJoCo through :func:`manway.sim.loop.simulate` (the trot at 0.3 m/s, the
crawl at 0.1 m/s, on an open column) and its observations (state and detected contacts)
recorded; fresh controllers then replay them in order, acting on the contacts as the walking
policy does, so every layer sees the ticks of a real walk. Per tick, the layers of
:meth:`Controller.step` as its :class:`TickInfo` times them (kinematics of the measured feet,
locomotion, joint targets, whole-body QP, impedance step), their sum outside the QP, and a floor
measured in the same run at the same state: one Pinocchio ``forwardKinematics`` at q. The pass
with the lowest tick p99 is reported; "x floor" is each layer's p50 over the floor's p50.

    python benchmarks/tick.py [--seconds 3] [--passes 3]
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np
import pinocchio as pin

from manway.controller import ConstantCommand, Controller, ControllerConfig, WalkingPolicy
from manway.experiments.walk import open_column
from manway.locomotion import Command, SelectorConfig
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.sim.loop import simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import IdealSensing
from manway.types import MotorCommand, Observation

#: (gait, forward speed m/s, h_gait): the selector starts in the gait and h_gait keeps it there.
GAITS = (("trot", 0.3, 1.0), ("crawl", 0.1, -1.0))
LAYERS = ("kinematics", "locomotion", "targets", "wbc", "impedance")


class _Recording:
    """A policy that records every observation on its way to the walking policy."""

    def __init__(self, policy: WalkingPolicy) -> None:
        self.policy = policy
        self.observations: list[Observation] = []

    @property
    def planned_contact(self) -> np.ndarray | None:
        return getattr(self.policy, "planned_contact", None)

    def step(self, observation: Observation) -> tuple[MotorCommand, object]:
        self.observations.append(observation)
        return self.policy.step(observation)


def _controller(robot: RobotModel, gait: str) -> Controller:
    return Controller(robot, ControllerConfig(selector=SelectorConfig(initial_gait=gait)))


def record(robot: RobotModel, gait: str, vx: float, h_gait: float, ticks: int) -> list[Observation]:
    """The observations of a closed-loop walk of ``ticks`` ticks."""
    plant = MuJoCoPlant(column=open_column(3.0))
    plant.reset()
    command = ConstantCommand(Command(height=STANDING_HEIGHT_M, vx=vx))
    policy = _Recording(WalkingPolicy(_controller(robot, gait), command, h_gait=h_gait))
    simulate(plant, policy, IdealSensing(plant), ticks)
    return policy.observations


def replay(
    robot: RobotModel, gait: str, vx: float, h_gait: float, observations: list[Observation]
) -> np.ndarray:
    """Per-tick times (s): columns LAYERS, the tick, outside the QP, the FK floor."""
    controller = _controller(robot, gait)
    command = Command(height=STANDING_HEIGHT_M, vx=vx)
    model, data = robot.model, robot.model.createData()
    times = np.empty((len(observations), len(LAYERS) + 3))
    gc.disable()  # a collection inside one tick says nothing about the tick
    try:
        for k, observation in enumerate(observations):
            state = observation.state
            _, info = controller.step(state, command, h_gait, observation.contact)
            start = time.perf_counter()
            pin.forwardKinematics(model, data, state.q)
            floor = time.perf_counter() - start
            layers = [getattr(info, f"{name}_s") for name in LAYERS]
            times[k] = [*layers, info.tick_s, info.tick_s - info.wbc_s, floor]
    finally:
        gc.enable()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="walk duration per gait, s")
    parser.add_argument("--passes", type=int, default=3, help="replays per gait")
    args = parser.parse_args()
    robot = RobotModel()
    ticks = int(round(args.seconds / 1e-3))
    names = (*LAYERS, "tick", "outside QP", "FK floor")
    for gait, vx, h_gait in GAITS:
        observations = record(robot, gait, vx, h_gait, ticks)
        runs = [replay(robot, gait, vx, h_gait, observations) for _ in range(args.passes)]
        best = min(runs, key=lambda t: float(np.percentile(t[:, len(LAYERS)], 99)))
        floor = float(np.percentile(best[:, -1], 50))
        print(f"{gait} at {vx} m/s, {len(observations)} ticks, best of {args.passes} passes (us):")
        print(f"  {'layer':12s} {'p50':>8s} {'p99':>8s} {'max':>8s} {'x floor':>8s}")
        for j, name in enumerate(names):
            p50, p99 = np.percentile(best[:, j], [50, 99]) * 1e6
            peak = best[:, j].max() * 1e6
            print(f"  {name:12s} {p50:8.1f} {p99:8.1f} {peak:8.1f} {p50 / (floor * 1e6):8.1f}")


if __name__ == "__main__":
    main()
