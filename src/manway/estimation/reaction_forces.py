r"""The contact detector's torque-based reaction forces from the joints' residual torques,
compiled (numba): four 3 x 3 solves and one 5 x 3 least squares on Pinocchio's Jacobians, a
few hundred flops that cost more in numpy's per-call overhead than in arithmetic
(docs/estimation.md, "Cost")."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["leg_forces", "reaction_forces"]


@njit(cache=True)
def leg_forces(
    residual_nm: np.ndarray, jacobians: np.ndarray, leg_columns: np.ndarray
) -> np.ndarray:
    r"""(legs, 3) each leg's world force from :math:`J_i^\top f_i = r_i` (LAPACK's gesv):
    ``residual_nm`` the legs' residual torques (3 each, in order), ``jacobians`` (>= legs, 3,
    nv) the points' linear Jacobians (world axes), ``leg_columns`` (legs, 3) each leg's columns
    of v. Raises numpy's LinAlgError for a singular leg."""
    legs = leg_columns.shape[0]
    out = np.empty((legs, 3))
    jt = np.empty((3, 3))
    r = np.empty(3)
    for i in range(legs):
        for a in range(3):
            r[a] = residual_nm[3 * i + a]
            for b in range(3):
                jt[a, b] = jacobians[i, b, leg_columns[i, a]]
        out[i] = np.linalg.solve(jt, r)
    return out


@njit(cache=True)
def reaction_forces(
    residual_nm: np.ndarray,
    jacobians: np.ndarray,
    leg_columns: np.ndarray,
    arm_columns: np.ndarray,
    rcond: float,
) -> np.ndarray:
    r"""(5,) each foot's vertical world force and the roller's force magnitude, N.

    ``residual_nm``: :math:`\tau_{ID} - \tau` on the actuated joints (legs' 3 each, then the
    arm's); ``jacobians``: (5, 3, nv) the points' linear Jacobians (world axes);
    ``leg_columns``: (4, 3) each leg's columns of v, ``arm_columns`` the arm's. Leg i solves
    :math:`J_i^T f_i = r_i`, the arm :math:`\min \|J^T f - r\|` (LAPACK's gelsd, singular
    values below ``rcond`` times the largest dropped).
    """
    legs = leg_columns.shape[0]
    out = np.empty(legs + 1)
    out[:legs] = leg_forces(residual_nm, jacobians, leg_columns)[:, 2]
    arm = arm_columns.size
    jt_arm = np.empty((arm, 3))
    r_arm = np.empty(arm)
    for a in range(arm):
        r_arm[a] = residual_nm[3 * legs + a]
        for b in range(3):
            jt_arm[a, b] = jacobians[legs, b, arm_columns[a]]
    force = np.linalg.lstsq(jt_arm, r_arm, rcond)[0]
    out[legs] = np.sqrt(force[0] ** 2 + force[1] ** 2 + force[2] ** 2)
    return out
