"""The standing controller: the whole-body QP and the impedance layer holding one pose."""

from __future__ import annotations

import math

import numpy as np

from manway.control.impedance import ImpedanceConfig, ImpedanceIntegrator
from manway.control.wbc import WBCConfig, WBCResult, WholeBodyQP
from manway.locomotion import arm_pose_q
from manway.robot import FEET, RobotModel, yaw_of
from manway.robot.names import LEG_JOINTS
from manway.types import MotorCommand, RobotState

__all__ = ["StandController"]


class StandController:
    r"""Holds the standing pose: the WBC's reference user.

    :math:`q^d` is ``robot.standing_q`` (legs at the standing angles) with the arm in
    ``arm_pose`` (a name of :data:`~manway.robot.description.ARM_POSES`: "stowed", the
    keyframe's, or "low", under a tray) and the base
    at the x, y and yaw it had at :meth:`reset`, and at the standing height above the ground
    the feet stood on then; :math:`\dot q^d = 0`; all four feet in stance, roller not.
    Each tick: :class:`WholeBodyQP` then :class:`~manway.control.impedance.ImpedanceIntegrator`.

    Attributes:
        last_result: the last tick's :class:`WBCResult` (None before the first tick).
    """

    def __init__(
        self,
        robot: RobotModel,
        wbc_config: WBCConfig = WBCConfig(),
        impedance_config: ImpedanceConfig = ImpedanceConfig(),
        arm_pose: str = "stowed",
    ) -> None:
        self.robot = robot
        self.standing_q = np.asarray(robot.standing_q, dtype=float).copy()
        self.standing_q[robot.actuated_q_index[len(LEG_JOINTS) :]] = arm_pose_q(
            arm_pose, "StandController.arm_pose"
        )
        self.wbc = WholeBodyQP(robot, wbc_config)
        self.integrator = ImpedanceIntegrator(robot, impedance_config)
        self.q_d: np.ndarray | None = None
        self.v_d = np.zeros(robot.nv)
        self.contacts = np.array([True] * len(FEET) + [False])
        self.last_result: WBCResult | None = None

    def reset(self, state: RobotState) -> None:
        """Anchor the reference at this state's base x, y, yaw and ground height."""
        standing = self.standing_q
        q_d = standing.copy()
        q_d[0:2] = state.q[0:2]
        yaw = yaw_of(state.q)
        q_d[3:7] = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
        ground_now = self.robot.foot_positions(state.q)[:, 2].mean()
        ground_standing = self.robot.foot_positions(standing)[:, 2].mean()
        q_d[2] = standing[2] + ground_now - ground_standing
        self.q_d = q_d
        self.wbc.reset()
        self.integrator.reset()
        self.last_result = None

    def __call__(self, state: RobotState) -> MotorCommand:
        """The MotorCommand for this tick (resets on the first call)."""
        if self.q_d is None:
            self.reset(state)
        # reset() sets q_d.
        assert self.q_d is not None
        result = self.wbc.solve(state, self.q_d, self.v_d, self.contacts)
        self.last_result = result
        return self.integrator.step(state, result.qdd, result.tau)
