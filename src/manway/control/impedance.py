r"""Joint impedance on top of the whole-body QP: the Euler step with smoothing weight gamma.

From the QP's :math:`\ddot q^\star` and :math:`\tau^\star` (Sec. III-E), on the 17 actuated
joints:

.. math::

    \dot q^n = (1 - \gamma) \dot q + \gamma \dot q^n_{prev} + \Delta t\, \ddot q^\star

    q^n = q + \Delta t\, ((1 - \gamma) \dot q + \gamma \dot q^n_{prev})
          + \tfrac12 \Delta t^2 \ddot q^\star

    \tau_{cmd} = \tau^\star + K_p^{imp} (q^n - q) + K_d^{imp} (\dot q^n - \dot q)

:math:`\dot q^n_{prev}` is the previous tick's :math:`\dot q^n` (the measured :math:`\dot q`
on the first tick), so gamma low-pass filters the noisy measured velocity. :math:`q^n` is
clipped to the joint range and :math:`\tau^\star` to the effort limits. The motor drivers
evaluate :math:`\tau_{cmd}` themselves at 8 kHz against their own measurements, so the step
returns the ingredients, not the sum:
``MotorCommand(q=q^n, dq=qd^n, kp=K_p^imp, kd=K_d^imp, tau=tau*)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from manway.errors import CommandError
from manway.robot import RobotModel
from manway.robot.names import ARM_JOINTS, LEG_JOINTS
from manway.types import MotorCommand, RobotState
from manway.validation import in_range, nonnegative, positive

__all__ = ["ImpedanceConfig", "ImpedanceIntegrator"]

#: The prismatic joint of the arm, its last (its gains are in N/m, N s/m).
_EXTENDER = ARM_JOINTS[-1]


@dataclass(frozen=True)
class ImpedanceConfig:
    r"""Integrator step and impedance gains (validated at construction).

    dt_s: :math:`\Delta t`, the control period, s (> 0). gamma: smoothing weight in [0, 1].
    :math:`K_p^{imp}` (N m/rad) and :math:`K_d^{imp}` (N m s/rad) of the leg joints and the
    revolute arm joints; kp_extend (N/m) and kd_extend (N s/m) of the prismatic extender.
    """

    dt_s: float = 0.001
    gamma: float = 0.5
    kp_leg: float = 20.0
    kd_leg: float = 1.0
    kp_arm: float = 20.0
    kd_arm: float = 1.0
    kp_extend: float = 500.0
    kd_extend: float = 20.0

    def __post_init__(self) -> None:
        for f in fields(self):
            nonnegative(f"impedance.{f.name}", getattr(self, f.name))
        positive("impedance.dt_s", self.dt_s)
        in_range("impedance.gamma", self.gamma, 0.0, 1.0)


def _vector(key: str, value: object, size: int) -> np.ndarray:
    """``value`` as a (size,) float array (NaN allowed); CommandError naming ``key`` if not."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f"ImpedanceIntegrator.step: {key} must be numbers") from None
    if array.shape != (size,):
        raise CommandError(
            f"ImpedanceIntegrator.step: {key} must have shape ({size},). Got {array.shape}"
        )
    return array


class ImpedanceIntegrator:
    r"""The Euler step and impedance command above, with :math:`\dot q^n_{prev}` as state.

    Args:
        robot: gives the actuated joints' indices in q and v, their position range and effort
            limits.
        config: dt, gamma, gains.

    Attributes:
        clipped_ticks: ticks since construction or :meth:`reset` on which :math:`\tau^\star`
            was clipped to the effort limits.
    """

    def __init__(self, robot: RobotModel, config: ImpedanceConfig = ImpedanceConfig()) -> None:
        self.config = config
        self._q_index = robot.actuated_q_slots
        self._v_index = robot.actuated_v_slots
        self.q_lower = np.asarray(robot.limits.q_lower, dtype=float)
        self.q_upper = np.asarray(robot.limits.q_upper, dtype=float)
        self.effort_limit = np.asarray(robot.limits.effort, dtype=float)
        self._minus_effort_limit = -self.effort_limit
        self._effort_limits = self.effort_limit.tolist()
        self._sizes = (robot.nq, robot.nv)
        self.clipped_ticks = 0
        c = config
        gains = {
            "leg": (c.kp_leg, c.kd_leg),
            "arm": (c.kp_arm, c.kd_arm),
            "extend": (c.kp_extend, c.kd_extend),
        }
        kinds = [
            "leg" if name in LEG_JOINTS else "extend" if name == _EXTENDER else "arm"
            for name in robot.actuated_joints
        ]
        #: :math:`K_p^{imp}`, :math:`K_d^{imp}` per actuated joint (read-only: shared by commands).
        self.kp = np.array([gains[k][0] for k in kinds])
        self.kd = np.array([gains[k][1] for k in kinds])
        self.kp.flags.writeable = False
        self.kd.flags.writeable = False
        self._qd_prev: np.ndarray | None = None
        self._last: MotorCommand | None = None

    def reset(self) -> None:
        r"""Forget :math:`\dot q^n_{prev}` and the last command; zero ``clipped_ticks``."""
        self._qd_prev = None
        self._last = None
        self.clipped_ticks = 0

    def step(self, state: RobotState, qdd_star: np.ndarray, tau_star: np.ndarray) -> MotorCommand:
        r"""One control tick.

        Args:
            state: measured state (Pinocchio order); its actuated q, v are :math:`q, \dot q`.
            qdd_star: :math:`\ddot q^\star`, (nv,) the QP's accelerations (actuated part used).
            tau_star: :math:`\tau^\star`, (17,) N m / N.

        Raises:
            CommandError: an argument is not numbers or has the wrong shape.

        Returns:
            ``MotorCommand(q^n, qd^n, K_p^imp, K_d^imp, tau*)``, tau* clipped to the effort
            limits. If the measurement, the QP output or :math:`\dot q^n` is not finite, a hold
            command instead: the last :math:`q^n` with zero velocity (zero stiffness before any
            valid tick), the configured gains, and the finite part of :math:`\tau^\star`,
            clipped; :math:`\dot q^n_{prev}` is left unchanged.
        """
        nq, nv = self._sizes
        q = _vector("state.q", state.q, nq)[self._q_index]
        qd = _vector("state.v", state.v, nv)[self._v_index]
        qdd = _vector("qdd_star", qdd_star, nv)[self._v_index]
        tau = self._clipped(_vector("tau_star", tau_star, self.kp.size))
        # One test over every input (numpy's reductions cost more than the math on 68 floats).
        if not all(map(math.isfinite, (*q.tolist(), *qd.tolist(), *qdd.tolist(), *tau.tolist()))):
            return self._hold(tau)
        dt, gamma = self.config.dt_s, self.config.gamma
        qd_prev = qd if self._qd_prev is None else self._qd_prev
        qd_blend = (1.0 - gamma) * qd + gamma * qd_prev
        # Huge finite inputs may overflow to inf: that is the hold, not a warning.
        with np.errstate(over="ignore", invalid="ignore"):
            qd_n = qd_blend + dt * qdd
            q_n = q + dt * qd_blend + 0.5 * dt * dt * qdd
            # np.clip's own checks cost more than the two ufuncs it comes down to.
            np.minimum(np.maximum(q_n, self.q_lower, out=q_n), self.q_upper, out=q_n)
        if not all(map(math.isfinite, (*qd_n.tolist(), *q_n.tolist()))):
            return self._hold(tau)
        self._qd_prev = qd_n
        self._last = MotorCommand(q=q_n, dq=qd_n, kp=self.kp, kd=self.kd, tau=tau)
        return self._last

    def _clipped(self, tau_star: np.ndarray) -> np.ndarray:
        """tau* clipped to the effort limits (a copy; NaN stays NaN), counted in clipped_ticks."""
        tau = np.minimum(np.maximum(tau_star, self._minus_effort_limit), self.effort_limit)
        # On floats: numpy's reductions cost more than 17 comparisons (NaN is never beyond).
        limits = self._effort_limits
        if any(abs(t) > limits[i] for i, t in enumerate(tau_star.tolist())):
            self.clipped_ticks += 1
        return tau

    def _hold(self, tau_star: np.ndarray) -> MotorCommand:
        tau = np.where(np.isfinite(tau_star), tau_star, 0.0)
        zero = np.zeros_like(self.kp)
        if self._last is None:
            return MotorCommand(q=zero, dq=zero, kp=zero, kd=self.kd, tau=tau)
        return MotorCommand(q=self._last.q, dq=zero, kp=self.kp, kd=self.kd, tau=tau)
