"""The compiled filter step against the textbook Kalman filter written with dense A, B, H, Q, R
(StateEstimator's docstring), on random states, rotations and trusts."""

from __future__ import annotations

import numpy as np
import pytest

from manway.estimation.kalman_step import NOISE_FIELDS, kalman_step

FEET = 4
N = 6 + 3 * FEET
RHO_M = 0.02
GRAVITY_Z = -9.81
NOISE = dict(
    position_q=1e-4,
    velocity_q=3.6e-3,
    swing_foot_q=1.0,
    swing_minus_stance_q=1.0 - 2.5e-5,
    kinematics_r=4e-6,
    leg_velocity_r=1.44e-4,
    ground_r=9e-6,
    swing_inflation=1e4,
    foot_radius_m=RHO_M,
    gravity_z_mps2=GRAVITY_Z,
)


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _dense_step(x, p, dt, rot, accel, omega, r_body, rdot_body, spin_body, trust, ground):
    """Predict and update with explicit matrices."""
    n = NOISE
    e_z = np.array([0.0, 0.0, 1.0])
    rolling = np.array([RHO_M * np.cross(rot @ (omega + s), e_z) for s in spin_body])
    if dt > 0.0:
        a = np.eye(N)
        a[0:3, 3:6] = dt * np.eye(3)
        b = np.zeros((N, 3 + 3 * FEET))
        b[0:3, 0:3] = 0.5 * dt * dt * np.eye(3)
        b[3:6, 0:3] = dt * np.eye(3)
        b[6:, 3:] = dt * np.eye(3 * FEET)
        u = np.r_[rot @ accel + [0.0, 0.0, GRAVITY_Z], rolling.ravel()]
        q = np.r_[
            np.full(3, n["position_q"]),
            np.full(3, n["velocity_q"]),
            np.repeat(n["swing_foot_q"] - n["swing_minus_stance_q"] * trust, 3),
        ]
        x = a @ x + b @ u
        p = a @ p @ a.T + np.diag(q) * dt
    inflation = 1.0 + n["swing_inflation"] * (1.0 - trust)
    weight = 1.0 / inflation
    legs = np.array(
        [rolling[i] - rot @ (np.cross(omega, r_body[i]) + rdot_body[i]) for i in range(FEET)]
    )
    rows, y, r = [], [], []
    for i in range(FEET):
        for k in range(3):
            h = np.zeros(N)
            h[k], h[6 + 3 * i + k] = -1.0, 1.0
            rows.append(h)
            y.append((rot @ r_body[i])[k])
            r.append(n["kinematics_r"] * inflation[i])
    for k in range(3):
        h = np.zeros(N)
        h[3 + k] = 1.0
        rows.append(h)
        y.append(weight @ legs[:, k] / weight.sum())
        r.append(n["leg_velocity_r"] / weight.sum())
    for i in range(FEET):
        if ground.size and trust[i] > 0.5:
            j = 6 + 3 * i + 2
            h = np.zeros(N)
            h[j] = 1.0
            rows.append(h)
            y.append(ground[np.argmin(np.abs(ground - (x[j] - RHO_M)))] + RHO_M)
            r.append(n["ground_r"] / trust[i])
    h, y, r = np.array(rows), np.array(y), np.array(r)
    s = h @ p @ h.T + np.diag(r)
    k = p @ h.T @ np.linalg.inv(s)
    return x + k @ (y - h @ x), (np.eye(N) - k @ h) @ p


@pytest.mark.parametrize("dt", [0.001, 0.0])
@pytest.mark.parametrize("ground", [(), (0.0,), (-0.458, 0.0, 0.458)])
@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_step_equals_the_dense_kalman_filter(dt, ground, seed):
    rng = np.random.default_rng(seed)
    noise = np.array([NOISE[name] for name in NOISE_FIELDS])
    g = rng.normal(size=(N, N))
    p = 1e-4 * (g @ g.T / N + np.eye(N))
    x = rng.normal(size=N) * 0.1
    x[8::3] = rng.choice([0.02, 0.478, 0.03], size=FEET)  # feet near a tray and above one
    args = (
        dt,
        _rotation(rng),
        rng.normal(size=3) + [0.0, 0.0, 9.81],
        rng.normal(size=3),
        rng.normal(size=(FEET, 3)) * 0.2,
        rng.normal(size=(FEET, 3)),
        rng.normal(size=(FEET, 3)),
        rng.choice([0.0, 0.3, 0.7, 1.0], size=FEET),
        np.array(ground, dtype=float),
    )
    want_x, want_p = _dense_step(x, p, *args)
    got_x, got_p = x.copy(), p.copy()
    kalman_step(got_x, got_p, *args, noise)
    np.testing.assert_allclose(got_x, want_x, rtol=0, atol=1e-9 * max(1.0, np.abs(want_x).max()))
    np.testing.assert_allclose(got_p, want_p, rtol=0, atol=1e-9 * np.abs(want_p).max())
    np.testing.assert_array_equal(got_p, got_p.T)


def test_a_covariance_that_is_not_positive_definite_is_refused():
    noise = np.array([NOISE[name] for name in NOISE_FIELDS])
    x, p = np.zeros(N), -np.eye(N)
    zeros = np.zeros((FEET, 3))
    with pytest.raises(np.linalg.LinAlgError):
        kalman_step(
            x,
            p,
            0.0,
            np.eye(3),
            np.zeros(3),
            np.zeros(3),
            zeros,
            zeros,
            zeros,
            np.ones(FEET),
            np.zeros(0),
            noise,
        )
