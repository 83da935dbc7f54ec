"""One control tick, from a body-velocity command to the MotorCommand (layers 4 and 5).

Command Xi(H, vx, vy, wz) + h_gait
  -> Locomotion (gait selector, trot | crawl, Raibert footholds, re-planner hook)
  -> GaitReference -> leg IK -> q_d, qd_d
  -> WholeBodyQP (full model, planned stance contacts) -> qdd*, tau*
  -> ImpedanceIntegrator (Euler step, gamma) -> MotorCommand
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from manway.control.impedance import ImpedanceConfig, ImpedanceIntegrator
from manway.control.wbc import WBCConfig, WBCResult, WholeBodyQP
from manway.locomotion import (
    Command,
    CrawlParams,
    GaitReference,
    Locomotion,
    ReplanFn,
    SelectorParams,
    TrotParams,
    a1_legs,
    joint_targets,
)
from manway.robot import RobotModel
from manway.types import MotorCommand, RobotState

__all__ = ["Controller", "ControllerConfig", "TickInfo"]


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of every layer the controller strings together."""

    wbc: WBCConfig = field(default_factory=WBCConfig)
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    trot: TrotParams = field(default_factory=TrotParams)
    crawl: CrawlParams = field(default_factory=CrawlParams)
    selector: SelectorParams = field(default_factory=SelectorParams)


@dataclass(frozen=True)
class TickInfo:
    """What one tick decided, for logs: the gait reference, the QP's result and timings (s)."""

    reference: GaitReference
    wbc: WBCResult
    tick_s: float
    wbc_s: float


class Controller:
    """Body-velocity command in, MotorCommand out; owns the gaits, the QP and the integrator.

    Args:
        robot: the controller's model.
        config: parameters.
        replan: foothold re-planner hook handed to both gaits (see manway.locomotion).
    """

    def __init__(
        self,
        robot: RobotModel,
        config: ControllerConfig = ControllerConfig(),
        replan: ReplanFn | None = None,
    ) -> None:
        self.robot = robot
        self.config = config
        self.legs = a1_legs()
        self.locomotion = Locomotion(
            trot=config.trot, crawl=config.crawl, selector=config.selector, replan=replan
        )
        self.wbc = WholeBodyQP(robot, config.wbc)
        self.impedance = ImpedanceIntegrator(robot, config.impedance)
        self._contacts = np.zeros(5, dtype=bool)
        self._qdd_ff = np.zeros(robot.nv)

    def step(
        self,
        state: RobotState,
        command: Command,
        h_gait: float | Callable[[np.ndarray], float] = 1.0,
    ) -> tuple[MotorCommand, TickInfo]:
        """One tick at ``state.t``: the motor command and what led to it."""
        start = time.perf_counter()
        feet = self.robot.foot_positions(state.q)
        reference = self.locomotion.step(state.t, command, state, feet, h_gait)
        q_d, v_d = joint_targets(reference, self.robot, self.legs)
        rot = reference.base_rotation
        self._qdd_ff[0:3] = rot.T @ reference.base_acceleration_world
        self._qdd_ff[5] = reference.base_yaw_acceleration
        self._contacts[:4] = reference.in_contact
        wbc_start = time.perf_counter()
        result = self.wbc.solve(state, q_d, v_d, self._contacts, qdd_ff=self._qdd_ff)
        wbc_s = time.perf_counter() - wbc_start
        motor = self.impedance.step(state, result.qdd, result.tau)
        info = TickInfo(
            reference=reference, wbc=result, tick_s=time.perf_counter() - start, wbc_s=wbc_s
        )
        return motor, info
