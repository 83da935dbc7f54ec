r"""One predict-and-update step of the contact-aided Kalman filter, compiled (numba): the
equations of :class:`manway.estimation.StateEstimator`, written out on its sparse A and H.

Why compiled: the step is a few thousand flops on 18 states, but as numpy calls it was some
forty of them at 1-3 us each, a sixth of the closed loop's time; compiled it is one call of
about 8 us (docs/estimation.md, "Cost").
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["NOISE_FIELDS", "kalman_step"]

#: The entries of ``noise``, in order: process noise densities squared (base position, base
#: velocity; a foot's in swing, and swing minus stance), the measurements' variances (a foot's
#: position from the legs' kinematics, the base velocity from one leg, a foot's height on its
#: tray), the swing inflation, the foot radius (m) and gravity's z (m/s^2).
NOISE_FIELDS = (
    "position_q",
    "velocity_q",
    "swing_foot_q",
    "swing_minus_stance_q",
    "kinematics_r",
    "leg_velocity_r",
    "ground_r",
    "swing_inflation",
    "foot_radius_m",
    "gravity_z_mps2",
)


@njit(cache=True)
def kalman_step(
    x: np.ndarray,
    p: np.ndarray,
    dt_s: float,
    rotation: np.ndarray,
    accel_mps2: np.ndarray,
    omega_radps: np.ndarray,
    feet_body_m: np.ndarray,
    feet_velocity_body_mps: np.ndarray,
    feet_spin_body_radps: np.ndarray,
    trust: np.ndarray,
    ground_z_m: np.ndarray,
    noise: np.ndarray,
) -> None:
    r"""Advance ``x`` (18,) and ``p`` (18, 18) in place over ``dt_s`` (0: update only).

    Predict: :math:`p \leftarrow p + v\,dt + a\,dt^2/2`, :math:`v \leftarrow v + a\,dt`
    (:math:`a = R f + g`), each foot by its ball's rolling :math:`\rho\,(\omega_i \times e_z)`
    (:math:`\omega_i = R(\omega + \omega_{i,body})`), :math:`P \leftarrow A P A^T + Q\,dt`.
    Update: per foot :math:`p_i - p = R r_i`; the legs' base velocities fused into their
    inverse-variance mean; each foot of trust > 1/2 at the nearest tray height. Raises
    numpy's LinAlgError if the innovation covariance is not positive definite.
    """
    n = x.size
    feet = trust.size
    rho = noise[8]
    rolling = np.zeros((feet, 3))
    for i in range(feet):
        w0 = omega_radps[0] + feet_spin_body_radps[i, 0]
        w1 = omega_radps[1] + feet_spin_body_radps[i, 1]
        w2 = omega_radps[2] + feet_spin_body_radps[i, 2]
        rolling[i, 0] = rho * (rotation[1, 0] * w0 + rotation[1, 1] * w1 + rotation[1, 2] * w2)
        rolling[i, 1] = -rho * (rotation[0, 0] * w0 + rotation[0, 1] * w1 + rotation[0, 2] * w2)
    if dt_s > 0.0:
        for k in range(3):
            a = (
                rotation[k, 0] * accel_mps2[0]
                + rotation[k, 1] * accel_mps2[1]
                + rotation[k, 2] * accel_mps2[2]
            )
            if k == 2:
                a += noise[9]
            x[k] += dt_s * x[3 + k] + 0.5 * dt_s * dt_s * a
            x[3 + k] += dt_s * a
        for i in range(feet):
            for k in range(3):
                x[6 + 3 * i + k] += dt_s * rolling[i, k]
        # A = I + dt (rows 0-2 <- rows 3-5): A P A^T as two row and column updates.
        for k in range(3):
            for j in range(n):
                p[k, j] += dt_s * p[3 + k, j]
        for j in range(n):
            for k in range(3):
                p[j, k] += dt_s * p[j, 3 + k]
        for k in range(3):
            p[k, k] += noise[0] * dt_s
            p[3 + k, 3 + k] += noise[1] * dt_s
        for i in range(feet):
            q_foot = (noise[2] - noise[3] * trust[i]) * dt_s
            for k in range(3):
                p[6 + 3 * i + k, 6 + 3 * i + k] += q_foot

    # Every row of H is e_plus - e_minus (minus < 0: e_plus alone).
    rows = 3 * feet + 3 + feet
    plus = np.empty(rows, dtype=np.int64)
    minus = np.empty(rows, dtype=np.int64)
    y = np.empty(rows)
    r = np.empty(rows)
    weight_sum = 0.0
    velocity = np.zeros(3)
    for i in range(feet):
        inflation = 1.0 + noise[7] * (1.0 - trust[i])
        weight = 1.0 / inflation
        weight_sum += weight
        b = feet_body_m[i]
        # omega x r_i + J_i dq, body frame.
        c0 = omega_radps[1] * b[2] - omega_radps[2] * b[1] + feet_velocity_body_mps[i, 0]
        c1 = omega_radps[2] * b[0] - omega_radps[0] * b[2] + feet_velocity_body_mps[i, 1]
        c2 = omega_radps[0] * b[1] - omega_radps[1] * b[0] + feet_velocity_body_mps[i, 2]
        for k in range(3):
            row = 3 * i + k
            plus[row], minus[row] = 6 + 3 * i + k, k
            y[row] = rotation[k, 0] * b[0] + rotation[k, 1] * b[1] + rotation[k, 2] * b[2]
            r[row] = noise[4] * inflation
            leg = rolling[i, k] - (rotation[k, 0] * c0 + rotation[k, 1] * c1 + rotation[k, 2] * c2)
            velocity[k] += weight * leg
    for k in range(3):
        row = 3 * feet + k
        plus[row], minus[row] = 3 + k, -1
        y[row] = velocity[k] / weight_sum
        r[row] = noise[5] / weight_sum
    m = 3 * feet + 3
    if ground_z_m.size > 0:
        for i in range(feet):
            if trust[i] > 0.5:
                j = 6 + 3 * i + 2
                height = x[j] - rho
                surface = ground_z_m[0]
                for z in ground_z_m[1:]:
                    if abs(z - height) < abs(surface - height):
                        surface = z
                plus[m], minus[m] = j, -1
                y[m] = surface + rho
                r[m] = noise[6] / trust[i]
                m += 1

    hp = np.empty((m, n))
    innovation = np.empty(m)
    for row in range(m):
        a_, b_ = plus[row], minus[row]
        innovation[row] = y[row] - x[a_]
        if b_ >= 0:
            innovation[row] += x[b_]
            for j in range(n):
                hp[row, j] = p[a_, j] - p[b_, j]
        else:
            for j in range(n):
                hp[row, j] = p[a_, j]
    s = np.empty((m, m))
    for row in range(m):
        for col in range(m):
            a_, b_ = plus[col], minus[col]
            s[row, col] = hp[row, a_] - hp[row, b_] if b_ >= 0 else hp[row, a_]
        s[row, row] += r[row]
    # K^T = S^-1 H P through S's Cholesky factor (which fails unless S is positive definite).
    lower = np.linalg.cholesky(s)
    gain_t = np.linalg.solve(lower.T, np.linalg.solve(lower, hp))
    for col in range(n):
        total = 0.0
        for row in range(m):
            total += innovation[row] * gain_t[row, col]
        x[col] += total
    # P <- P - K H P, kept symmetric.
    for i in range(n):
        for j in range(i, n):
            total = 0.0
            for row in range(m):
                total += gain_t[row, i] * hp[row, j] + gain_t[row, j] * hp[row, i]
            value = 0.5 * (p[i, j] + p[j, i] - total)
            p[i, j] = value
            p[j, i] = value
