"""Closed loop: StandController (whole-body QP + impedance) holding the A1 up in MuJoCo at 1 kHz."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from manway.control import StandController, WBCConfig
from manway.robot import RobotModel
from manway.robot.description import ARM_LOW_Q
from manway.sim.plant import MuJoCoPlant
from manway.types import MotorCommand
from manway.world import ColumnConfig

SETTLE_TICKS = 500  # 0.5 s at 1 kHz


@dataclass
class _Run:
    base_world: np.ndarray  # (T, 3) m
    roll_pitch: np.ndarray  # (T, 2) rad
    solved: np.ndarray  # (T,) bool
    start_world: np.ndarray  # (3,)


def _run(
    plant: MuJoCoPlant,
    controller,
    ticks: int,
    push_n: tuple[float, float, float] = (0.0, 0.0, 0.0),
    push_ticks: range = range(0),
) -> _Run:
    state = plant.reset()
    start = state.q[:3].copy()
    trunk = plant.model.body("trunk").id
    base, roll_pitch, solved = np.empty((ticks, 3)), np.empty((ticks, 2)), np.empty(ticks, bool)
    for k in range(ticks):
        plant.data.xfrc_applied[trunk, :3] = push_n if k in push_ticks else (0.0, 0.0, 0.0)
        command = controller(state)
        result = getattr(controller, "last_result", None)
        solved[k] = result is not None and result.ok
        state = plant.step(command)
        base[k] = state.q[:3]
        rotation = pin.Quaternion(state.q[6], *state.q[3:6]).toRotationMatrix()
        roll_pitch[k] = pin.rpy.matrixToRpy(rotation)[:2]
    return _Run(base, roll_pitch, solved, start)


@pytest.mark.slow
def test_stands_still_for_ten_seconds(robot: RobotModel) -> None:
    run = _run(MuJoCoPlant(), StandController(robot), 10_000)
    assert run.solved.all()
    drift = np.abs(run.base_world[SETTLE_TICKS:] - run.start_world)
    assert drift.max() < 0.01, f"base moved {drift.max(axis=0)} m from where it started"


@pytest.mark.slow
def test_survives_a_lateral_push(robot: RobotModel) -> None:
    """20 N on the trunk along +y for 0.1 s, then 2.9 s to recover."""
    push = range(1000, 1100)
    run = _run(MuJoCoPlant(), StandController(robot), 4000, (0.0, 20.0, 0.0), push)
    assert run.solved.all()
    after = slice(push.start, None)
    assert run.base_world[after, 2].min() > 0.2
    assert np.abs(run.roll_pitch[after]).max() < 0.2
    moved = run.base_world[push.stop + 100, 1] - run.start_world[1]
    assert moved > 1e-3, "the push should visibly move the base"
    np.testing.assert_allclose(run.base_world[-1], run.start_world, atol=5e-3)


def test_stands_with_proxsuite(robot: RobotModel) -> None:
    run = _run(MuJoCoPlant(), StandController(robot, WBCConfig(solver="proxsuite")), 2000)
    assert run.solved.all()
    assert np.abs(run.base_world[SETTLE_TICKS:] - run.start_world).max() < 0.01


def test_holds_a_turned_start_pose(robot: RobotModel) -> None:
    """The reference is anchored at the start's x, y and yaw, not at the origin."""
    column = ColumnConfig(start_xy_m=(-0.2, 0.1), start_yaw_rad=-0.6)
    plant = MuJoCoPlant(column=column)
    controller = StandController(robot)
    run = _run(plant, controller, 1500)
    assert run.solved.all()
    assert np.abs(run.base_world[SETTLE_TICKS:] - run.start_world).max() < 0.01
    yaw_d = 2 * np.arctan2(controller.q_d[5], controller.q_d[6])
    assert yaw_d == pytest.approx(-0.6, abs=1e-9)


def test_without_the_controller_the_robot_sags(robot: RobotModel) -> None:
    """The plant alone (zero command) does not stand: the tests above measure the controller."""
    run = _run(MuJoCoPlant(), lambda state: MotorCommand.torque_only(np.zeros(17)), 1000)
    assert run.start_world[2] - run.base_world[-1, 2] > 0.01


def test_stands_still_with_the_arm_held_low(robot: RobotModel) -> None:
    """From standing with the arm in its low pose (folded in front of the trunk, the CoM 18 mm
    further forward), the controller holds that pose, not the keyframe's stowed arm."""
    q = robot.standing_q.copy()
    arm = robot.actuated_q_index[12:]
    q[arm] = ARM_LOW_Q
    plant = MuJoCoPlant()
    state = plant.reset(q=q)
    controller = StandController(robot, arm_pose="low")
    start = state.q[:3].copy()
    for _ in range(2000):
        command = controller(state)
        assert controller.last_result is not None and controller.last_result.ok
        state = plant.step(command)
    assert np.abs(state.q[:3] - start).max() < 0.01
    np.testing.assert_allclose(state.q[arm], ARM_LOW_Q, atol=0.02)
