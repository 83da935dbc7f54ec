"""One short recorded run for the viewer's tests: a 1 s trot at 0.3 m/s with the RunLog
attached, saved to a run directory."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from manway.controller import ConstantCommand, Controller, WalkingPolicy
from manway.experiments.walk import open_column
from manway.locomotion import Command
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.sim.loop import FallMonitor, LoopResult, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.run_log import RunLog
from manway.sim.sensing import IdealSensing

#: The walk: 1 s (1000 ticks) logged at 50 Hz.
TICKS = 1000
RATE_HZ = 50.0


@dataclass
class RecordedWalk:
    directory: Path
    log: RunLog
    loop: LoopResult
    plant: MuJoCoPlant
    controller: Controller


@pytest.fixture(scope="session")
def walk_run(tmp_path_factory: pytest.TempPathFactory) -> RecordedWalk:
    plant = MuJoCoPlant(column=open_column(1.0))
    plant.reset()
    controller = Controller(RobotModel())
    command = ConstantCommand(Command(height=STANDING_HEIGHT_M, vx=0.3))
    policy = WalkingPolicy(controller, command, h_gait=1.0)
    log = RunLog(plant, TICKS, rate_hz=RATE_HZ)
    loop = simulate(plant, policy, IdealSensing(plant), TICKS, hooks=(FallMonitor(), log))
    directory = tmp_path_factory.mktemp("walk")
    log.save(directory, touchdowns=controller.locomotion.touchdowns, experiment="walk")
    return RecordedWalk(directory, log, loop, plant, controller)
