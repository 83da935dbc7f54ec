"""The data that crosses layer boundaries: plain frozen dataclasses of numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.errors import CommandError

__all__ = ["Contact", "MotorCommand", "Observation", "RobotState"]


def _float_vector(key: str, value: object) -> np.ndarray:
    """``value`` as a float array; CommandError if it is not numbers (booleans are not)."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # a ragged nesting
        raw = None
    if raw is None or raw.dtype.kind not in "iuf":
        raise CommandError(f"{key} must be numbers. Got {value!r}")
    return raw.astype(float, copy=False)


@dataclass(frozen=True)
class RobotState:
    """Full robot state in Pinocchio's conventions (see :mod:`manway.robot.conventions`).

    q: (nq,) free flyer [x, y, z (world, m), quaternion x, y, z, w] then joints (rad, m).
    v: (nv,) base linear velocity (body frame, m/s), base angular velocity (body frame,
       rad/s), then joint velocities.
    t: time, s.
    """

    q: np.ndarray
    v: np.ndarray
    t: float

    @property
    def base_position_world(self) -> np.ndarray:
        """Base position [x, y, z] in the world frame, m."""
        return self.q[0:3]


@dataclass(frozen=True)
class MotorCommand:
    """The Unitree low-level command, one entry per actuated joint (legs then arm).

    The motor driver applies ``tau + kp (q - q_meas) + kd (dq - dq_meas)``, saturated at the
    motor's limit, at its own rate (8 kHz in the plant). Units: rad or m, rad/s or m/s,
    N m/rad or N/m, N m s/rad or N s/m, N m or N.
    """

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray

    @classmethod
    def torque_only(cls, tau: np.ndarray) -> MotorCommand:
        """A pure feed-forward torque command (zero gains)."""
        tau = np.asarray(tau, dtype=float)
        z = np.zeros_like(tau)
        return cls(q=z, dq=z, kp=z, kd=z, tau=tau)

    def validated(self, n: int) -> MotorCommand:
        """This command with every field checked to be a finite (n,) vector, gains >= 0.

        Raises:
            CommandError: naming the field, its shape or its first bad entry.
        """
        fields = {}
        for name in ("q", "dq", "kp", "kd", "tau"):
            value = _float_vector(f"MotorCommand.{name}", getattr(self, name))
            if value.shape != (n,):
                raise CommandError(f"MotorCommand.{name} must have shape ({n},). Got {value.shape}")
            bad = np.flatnonzero(~np.isfinite(value))
            if bad.size:
                raise CommandError(
                    f"MotorCommand.{name}[{bad[0]}] is not finite: {value[bad[0]]!r}"
                )
            fields[name] = value
        for name in ("kp", "kd"):
            neg = np.flatnonzero(fields[name] < 0.0)
            if neg.size:
                raise CommandError(
                    f"MotorCommand.{name}[{neg[0]}] must be >= 0. Got {fields[name][neg[0]]!r}"
                )
        return MotorCommand(**fields)


@dataclass(frozen=True)
class Contact:
    """One contact seen by the plant.

    body1, body2: names of the bodies in contact (``world`` for static geometry).
    geom1, geom2: geometry names (empty for unnamed geoms).
    position_world: contact point, m. force_world: force on body2 from body1... see plant docs.
    """

    body1: str
    body2: str
    geom1: str
    geom2: str
    position_world: np.ndarray
    normal_world: np.ndarray
    force_world: np.ndarray


@dataclass(frozen=True)
class Observation:
    """What a policy is given each tick (see :mod:`manway.sim.sensing`): state, the robot state
    it acts on (Pinocchio conventions, estimated or exact); contact, (5,) bool in
    CONTACT_POINTS order, which contact points are detected on a tray; position_std_m, the
    largest standard deviation of the base position's uncertainty, m (0: the exact state), which
    the safety layer grows its margins by (docs/estimation.md, "The margin rule")."""

    state: RobotState
    contact: np.ndarray
    position_std_m: float = 0.0
