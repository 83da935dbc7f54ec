r"""The trunk's unmodelled load (a payload, a centre of mass off the model's) from the torques
the motors apply while the robot stands still: the static balance of the model's base rows
(docs/transition.md, "An unmodelled load")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manway.errors import ConfigError, SolveError
from manway.estimation.reaction_forces import leg_forces
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, FEET
from manway.validation import finite_array

__all__ = ["TrunkLoad", "TrunkLoadEstimator", "loaded_inertia"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class TrunkLoad:
    """What the trunk carries beyond the model: ``mass_kg`` added to its mass (negative:
    less), ``first_moment_kgm`` (3,) added to its first moment of mass m c (trunk frame, kg m;
    z is 0: standing level, a height does not change the balance), from ``samples`` ticks."""

    mass_kg: float
    first_moment_kgm: np.ndarray
    samples: int


def loaded_inertia(inertia: pin.Inertia, load: TrunkLoad) -> pin.Inertia:
    """``inertia`` (the trunk's, trunk frame) with ``load`` added: mass m + dm, centre
    (m c + d(mc)) / (m + dm), rotational inertia about the centre kept (a static balance does
    not see it).

    Raises:
        ConfigError: the load leaves the trunk no mass.
    """
    mass = inertia.mass + load.mass_kg
    if not mass > 0.0:
        raise ConfigError(
            f"a trunk load of {load.mass_kg:.3f} kg leaves the trunk no mass ({inertia.mass} kg)"
        )
    lever = (inertia.mass * inertia.lever + load.first_moment_kgm) / mass
    return pin.Inertia(mass, lever, inertia.inertia)


class TrunkLoadEstimator:
    r"""Least squares over standstill ticks of the trunk's extra mass and horizontal first
    moment.

    At rest, :math:`g(q) = S^\top \tau + \sum_i J_i^\top F_i` (world-frame contact forces).
    Each stance leg's rows give its force, :math:`J_{i,leg}^\top F_i = g_{leg} - \tau_{leg}`
    (the roller's, the arm's rows by least squares along its normal); the base's six rows then
    hold :math:`\sum_i J_{i,base}^\top F_i - g_{base}(q) = Y_{base}(q)\,\Delta\pi`, with
    :math:`Y` Pinocchio's joint-torque regressor and :math:`\Delta\pi = (\Delta m, \Delta(mc)_x,
    \Delta(mc)_y)` the trunk's missing dynamic parameters. The torques are what the motors
    apply (:meth:`add`'s caller knows them: its own command and the measured joints).
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self._model = robot.model
        self._data = self._model.createData()
        self._frames = tuple(robot.foot_frames) + (robot.roller_frames[0],)
        vi = robot.actuated_v_index
        self._leg_columns = np.array([vi[3 * i : 3 * i + 3] for i in range(len(FEET))])
        self._arm_v = vi[3 * len(FEET) :]
        self._jacobians = np.zeros((len(self._frames), 3, self._model.nv))
        self._gravity_z = float(self._model.gravity.linear[2])
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._normal = np.zeros((3, 3))
        self._rhs = np.zeros(3)
        self.samples = 0

    def add(
        self,
        q: np.ndarray,
        tau_nm: np.ndarray,
        stance: np.ndarray,
        roller_normal_world: np.ndarray = np.array([0.0, 0.0, 1.0]),
    ) -> None:
        """One standstill tick: configuration ``q`` (nq,), the actuated joints' applied torques
        ``tau_nm`` (17,, N m / N), ``stance`` (5,) bool, CONTACT_POINTS order (the feet in
        stance carry the robot; the roller, if in stance, pushes along its normal).

        Raises:
            ConfigError: a non-finite or misshaped input, or fewer than three feet in stance
                (the balance then holds the legs' forces, not the load).
            SolveError: a stance leg's Jacobian is singular (stretched straight); nothing is
                added.
        """
        model, data = self._model, self._data
        q = finite_array("trunk_load.q", q, (model.nq,))
        tau = finite_array("trunk_load.tau_nm", tau_nm, (len(self.robot.actuated_joints),))
        stance = np.asarray(stance, dtype=bool)
        if stance.shape != (len(CONTACT_POINTS),) or int(stance[: len(FEET)].sum()) < 3:
            raise ConfigError(
                f"trunk_load.stance must be 5 booleans with at least three feet. Got {stance}"
            )
        gravity = pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobians(model, data, q)
        residual = gravity[self.robot.actuated_v_index] - tau
        jacobians = self._jacobians
        for i, frame in enumerate(self._frames):
            jacobians[i] = pin.getFrameJacobian(model, data, frame, _LWA)[0:3]
        n = 3 * len(FEET)
        try:
            forces = leg_forces(residual[:n], jacobians, self._leg_columns)
        except np.linalg.LinAlgError as error:
            raise SolveError(f"trunk load: a stance leg's Jacobian is singular: {error}") from error
        # sum_i J_i,base^T F_i over the stance feet: (6, 3 x 4) @ (3 x 4,).
        feet = np.repeat(stance[: len(FEET)], 3)
        base = jacobians[: len(FEET), :, 0:6].reshape(n, 6)[feet].T @ forces.reshape(n)[feet]
        base -= gravity[0:6]
        if stance[-1]:
            along = jacobians[-1].T @ finite_array(
                "trunk_load.roller_normal_world", roller_normal_world, (3,)
            )
            arm = along[self._arm_v]
            magnitude = float(arm @ residual[n:]) / float(arm @ arm)
            base += along[0:6] * magnitude
        columns = self.base_columns(q)
        self._normal += columns.T @ columns
        self._rhs += columns.T @ base
        self.samples += 1

    def base_columns(self, q: np.ndarray) -> np.ndarray:
        r"""(6, 3) the base rows of the joint-torque regressor at rest for the trunk's
        :math:`(m, (mc)_x, (mc)_y)`: the root body's gravity wrench, force :math:`m a` and
        moment :math:`(mc) \times a` with :math:`a = -R^\top g` (base frame). Written out:
        Pinocchio's ``computeJointTorqueRegressor`` gives the same columns (the tests check
        it) but costs 0.15 ms, too much for a tick."""
        x, y, z, w = q[3:7].tolist()
        # R^T e_z of the unit quaternion (x, y, z, w): R's third row.
        up = np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])
        a = -self._gravity_z * up
        columns = np.zeros((6, 3))
        columns[0:3, 0] = a
        columns[3:6, 1] = (0.0, -a[2], a[1])  # e_x x a
        columns[3:6, 2] = (a[2], 0.0, -a[0])  # e_y x a
        return columns

    def estimate(self) -> TrunkLoad:
        """The least-squares load over the samples so far (none, or a degenerate set of
        them: no load, zero samples)."""
        if self.samples == 0:
            return TrunkLoad(0.0, np.zeros(3), 0)
        try:
            dm, mcx, mcy = np.linalg.solve(self._normal, self._rhs)
        except np.linalg.LinAlgError:
            return TrunkLoad(0.0, np.zeros(3), 0)
        if not all(map(math.isfinite, (dm, mcx, mcy))):
            return TrunkLoad(0.0, np.zeros(3), 0)
        return TrunkLoad(float(dm), np.array([mcx, mcy, 0.0]), self.samples)
