"""One control tick, from a body-velocity command to the MotorCommand (layers 4 and 5), and the
walking policy that feeds it from a command source.

Command Xi(H, vx, vy, wz) + h_gait
  -> Locomotion (gait selector, trot | crawl, Raibert footholds, re-planner hook)
  -> GaitReference -> leg IK -> q_d, qd_d
  -> WholeBodyQP (full model, planned stance contacts) -> qdd*, tau*
  -> ImpedanceIntegrator (Euler step, gamma) -> MotorCommand
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from manway.control.impedance import ImpedanceConfig, ImpedanceIntegrator
from manway.control.wbc import WBCConfig, WBCResult, WholeBodyQP
from manway.locomotion import (
    Command,
    CrawlConfig,
    GaitReference,
    Locomotion,
    ReplanFn,
    SelectorConfig,
    TrotConfig,
    a1_legs,
    arm_pose_q,
    joint_targets,
)
from manway.robot import STANDING_HEIGHT_M, RobotModel, yaw_of
from manway.safety import ReachableReplanner, ReplanContext
from manway.types import MotorCommand, Observation, RobotState

__all__ = ["CommandSource", "Controller", "ControllerConfig", "TickInfo", "WalkingPolicy"]


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of every layer the controller strings together.

    arm_pose: the pose the arm is held in while walking, a name of
    :data:`~manway.robot.description.ARM_POSES`: "stowed" (folded back over the trunk, the
    robot 0.48 m tall) or "low" (folded in front of the trunk, 0.38 m: under a tray, where there
    is 0.438 m of room). The gaits' joint targets hold it and the crawl plans with its CoM.
    """

    wbc: WBCConfig = field(default_factory=WBCConfig)
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    trot: TrotConfig = field(default_factory=TrotConfig)
    crawl: CrawlConfig = field(default_factory=CrawlConfig)
    selector: SelectorConfig = field(default_factory=SelectorConfig)
    arm_pose: str = "stowed"

    def __post_init__(self) -> None:
        arm_pose_q(self.arm_pose, "controller.arm_pose")


@dataclass(frozen=True)
class TickInfo:
    """What one tick decided, for logs: the command, the gait reference, the QP's result and
    timings (s): the whole tick and, in order, its layers (the measured feet's kinematics, the
    locomotion, the joint targets, the QP, the impedance step)."""

    command: Command
    reference: GaitReference
    wbc: WBCResult
    tick_s: float
    wbc_s: float
    kinematics_s: float = 0.0
    locomotion_s: float = 0.0
    targets_s: float = 0.0
    impedance_s: float = 0.0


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
            trot=config.trot,
            crawl=config.crawl,
            selector=config.selector,
            replan=replan,
            arm_pose=config.arm_pose,
        )
        #: The arm's joint targets while walking (ARM_JOINTS order), held at rest.
        self.arm_q = [float(x) for x in arm_pose_q(config.arm_pose)]
        self.wbc = WholeBodyQP(robot, config.wbc)
        self.impedance = ImpedanceIntegrator(robot, config.impedance)
        self._contacts = np.zeros(5, dtype=bool)
        self._qdd_ff = np.zeros(robot.nv)
        #: The measured foot centres of the running (or last) tick, (4, 3), world, m.
        self.foot_positions_world = np.zeros((4, 3))

    def step(
        self,
        state: RobotState,
        command: Command,
        h_gait: float | Callable[[np.ndarray], float | np.ndarray] = 1.0,
        contact: np.ndarray | None = None,
    ) -> tuple[MotorCommand, TickInfo]:
        """One tick at ``state.t``: the motor command and what led to it; ``contact``, the
        detected contacts ((5,) bool, CONTACT_POINTS order; None: trust the schedule), lets the
        gaits hold a late foot in swing and put an early one in stance.

        The tick's one kinematics pass at the measured q gives the feet
        (:attr:`foot_positions_world`), for the gaits and a re-planner hook alike; the leg IK is
        analytic and the QP evaluates its own terms.
        """
        clock = time.perf_counter
        start = clock()
        self.foot_positions_world = self.robot.foot_positions(state.q)
        kinematics_end = clock()
        reference = self.locomotion.step(
            state.t,
            command,
            state,
            self.foot_positions_world,
            h_gait,
            None if contact is None else contact[:4],
        )
        locomotion_end = clock()
        q_d, v_d = joint_targets(reference, self.robot, self.legs, self.arm_q)
        # R^T a for R = R_z(yaw), written out (a 3 x 3 product costs more than the arithmetic).
        c, s = math.cos(reference.base_yaw), math.sin(reference.base_yaw)
        ax, ay, az = reference.base_acceleration_world.tolist()
        self._qdd_ff[0:3] = (c * ax + s * ay, -s * ax + c * ay, az)
        self._qdd_ff[5] = reference.base_yaw_acceleration
        self._contacts[:4] = reference.in_contact
        wbc_start = clock()
        result = self.wbc.solve(state, q_d, v_d, self._contacts, qdd_ff=self._qdd_ff)
        wbc_end = clock()
        motor = self.impedance.step(state, result.qdd, result.tau)
        end = clock()
        info = TickInfo(
            command=command,
            reference=reference,
            wbc=result,
            tick_s=end - start,
            wbc_s=wbc_end - wbc_start,
            kinematics_s=kinematics_end - start,
            locomotion_s=locomotion_end - kinematics_end,
            targets_s=wbc_start - locomotion_end,
            impedance_s=end - wbc_end,
        )
        return motor, info


class CommandSource(Protocol):
    """What drives the walking controller: the gait command for an observation and the running
    gait, and the world velocity (m/s, (2,)) the base is being commanded to move at."""

    velocity_world: np.ndarray

    def __call__(self, observation: Observation, gait: str) -> Command: ...


class ConstantCommand:
    """A :class:`CommandSource` that always gives the same command."""

    def __init__(self, command: Command) -> None:
        self.command = command
        self.velocity_world = np.zeros(2)

    def __call__(self, observation: Observation, gait: str) -> Command:
        return self.command


class WalkingPolicy:
    """The walking controller as a loop policy: each tick, the command source's command for the
    observed state, then :meth:`Controller.step`.

    With a ``replanner`` (:class:`~manway.safety.ReachableReplanner`), every planned touchdown
    goes through it, with the tick's context handed over explicitly: the observed base pose,
    the commanded velocity of the tick before (the base moves on at it until touchdown), the
    walking height, where the feet stand and the observation's position uncertainty (the
    keep-out grows by it).
    """

    def __init__(
        self,
        controller: Controller,
        commands: CommandSource,
        h_gait: float | Callable[[np.ndarray], float | np.ndarray] = 1.0,
        replanner: ReachableReplanner | None = None,
        height_m: float = STANDING_HEIGHT_M,
    ) -> None:
        self.controller = controller
        self.commands = commands
        self.h_gait = h_gait
        self.replanner = replanner
        self.height_m = height_m
        self._context: ReplanContext | None = None
        self._state: RobotState | None = None
        self._velocity_world = np.zeros(2)
        self._position_std_m = 0.0
        #: The gaits' planned contacts of the last tick, (5,) CONTACT_POINTS order (the roller
        #: never: walking keeps the arm free).
        self.planned_contact = np.ones(5, dtype=bool)
        self.planned_contact[4] = False
        if replanner is not None:
            controller.locomotion.set_replan(self._replan)

    def _replan(self, foot: str, planned_xy: np.ndarray) -> np.ndarray:
        # Built on the tick's first touchdown only: most ticks plan none.
        assert self.replanner is not None and self._state is not None
        if self._context is None:
            state = self._state
            self._context = ReplanContext(
                t_s=state.t,
                base_xy_world=state.q[0:2].copy(),
                yaw_rad=yaw_of(state.q),
                velocity_world=self._velocity_world,
                height_m=self.height_m,
                foot_xy_world=self.controller.foot_positions_world[:, :2].copy(),
                position_std_m=self._position_std_m,
            )
        safe_xy, _ = self.replanner(foot, planned_xy, self._context)
        return safe_xy

    def step(self, observation: Observation) -> tuple[MotorCommand, TickInfo]:
        state = observation.state
        self._state, self._context = state, None
        self._position_std_m = observation.position_std_m
        self._velocity_world = np.array(self.commands.velocity_world, dtype=float)
        command = self.commands(observation, self.controller.locomotion.gait)
        motor, info = self.controller.step(state, command, self.h_gait, observation.contact)
        self.planned_contact[:4] = info.reference.in_contact
        return motor, info
