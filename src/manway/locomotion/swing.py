"""Smooth time curves: the swing-foot trajectory and the quintic used for body shifts.

Every curve returns position, velocity and acceleration analytically (world frame, m, m/s, m/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from manway.validation import finite, finite_array, nonnegative, positive

__all__ = ["Quintic", "SwingTrajectory", "min_jerk"]

_Vec3 = tuple[float, float, float]


def min_jerk(s: float) -> tuple[float, float, float]:
    """The minimum-jerk blend b(s) = 10 s^3 - 15 s^4 + 6 s^5 and its first two derivatives.

    b(0) = 0, b(1) = 1, b' = b'' = 0 at both ends; s is clipped to [0, 1].
    """
    s = min(1.0, max(0.0, s))
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        30.0 * s2 * (1.0 - 2.0 * s + s2),
        60.0 * s * (1.0 - 3.0 * s + 2.0 * s2),
    )


def _frozen_vector(key: str, value: object, size: int) -> np.ndarray:
    """A read-only copy of ``value``, checked to be ``size`` finite numbers."""
    if (
        isinstance(value, np.ndarray)
        and value.shape == (size,)
        and value.dtype == np.float64
        and all(map(math.isfinite, value.tolist()))
    ):
        # The gaits' own vectors, every tick a curve is planned: the same checks as
        # finite_array's without its numpy reductions, which cost more on a few floats.
        array = value.copy()
    else:
        array = finite_array(key, value, (size,)).copy()
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class SwingTrajectory:
    """A swing foot's path from lift-off to touchdown, world frame.

    Horizontal (x, y): minimum-jerk from ``start_world`` to ``end_world``. Vertical: minimum-jerk
    up to the apex z_apex = max(z_start, z_end) + ``apex_height_m`` in the first half of the swing
    and down to z_end in the second, so the apex is exactly at mid-swing and the curve is C^2.
    Velocity and acceleration are zero at lift-off and at touchdown.

    t_start: lift-off time, s. duration_s: swing duration, s. start_world, end_world: (3,) foot
    centre at lift-off and at touchdown, m. apex_height_m: clearance above the higher end, m.
    """

    t_start: float
    duration_s: float
    start_world: np.ndarray
    end_world: np.ndarray
    apex_height_m: float
    # start_world and end_world as floats, derived in __post_init__.
    _ends: tuple[_Vec3, _Vec3] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        finite("SwingTrajectory.t_start", self.t_start)
        positive("SwingTrajectory.duration_s", self.duration_s)
        nonnegative("SwingTrajectory.apex_height_m", self.apex_height_m)
        for name in ("start_world", "end_world"):
            vector = _frozen_vector(f"SwingTrajectory.{name}", getattr(self, name), 3)
            object.__setattr__(self, name, vector)
        ends = (tuple(self.start_world.tolist()), tuple(self.end_world.tolist()))
        object.__setattr__(self, "_ends", ends)

    @property
    def t_end(self) -> float:
        """Touchdown time, s."""
        return self.t_start + self.duration_s

    @property
    def apex_z(self) -> float:
        """Height of the apex (world z), m."""
        return max(self.start_world[2], self.end_world[2]) + self.apex_height_m

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foot position (m), velocity (m/s), acceleration (m/s^2) at time t (s), clamped to the
        swing's interval."""
        p, v, a = self.evaluate_floats(t)
        return np.array(p), np.array(v), np.array(a)

    def evaluate_floats(self, t: float) -> tuple[_Vec3, _Vec3, _Vec3]:
        """:meth:`evaluate` as three (x, y, z) tuples of floats: the per-tick path, where numpy's
        call overhead on 3-vectors costs more than the arithmetic."""
        T = self.duration_s
        s = min(1.0, max(0.0, (t - self.t_start) / T))
        b, db, ddb = min_jerk(s)
        (x0, y0, z_start), (x1, y1, z_end) = self._ends
        dx, dy = x1 - x0, y1 - y0
        apex = max(z_start, z_end) + self.apex_height_m
        if s < 0.5:
            z0, dz = z_start, apex - z_start
            bz, dbz, ddbz = min_jerk(2.0 * s)
        else:
            z0, dz = apex, z_end - apex
            bz, dbz, ddbz = min_jerk(2.0 * s - 1.0)
        kv, ka = db / T, ddb / T**2
        return (
            (x0 + b * dx, y0 + b * dy, z0 + bz * dz),
            (kv * dx, kv * dy, dbz * dz * 2.0 / T),
            (ka * dx, ka * dy, ddbz * dz * 4.0 / T**2),
        )


@dataclass(frozen=True)
class Quintic:
    """The quintic x(t) on [t_start, t_start + duration_s] with given position, velocity and
    acceleration at both ends (vectors of any one size; units of x, x/s, x/s^2).

    Before the start it returns the start state (x0, v0, a0), after the end the end state.
    """

    t_start: float
    duration_s: float
    x0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    x1: np.ndarray
    v1: np.ndarray
    a1: np.ndarray
    # (c3, c4, c5), derived in __post_init__.
    _c: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        positive("Quintic.duration_s", self.duration_s)
        n = np.atleast_1d(np.asarray(self.x0)).shape[0]
        for name in ("x0", "v0", "a0", "x1", "v1", "a1"):
            vector = _frozen_vector(f"Quintic.{name}", np.atleast_1d(getattr(self, name)), n)
            object.__setattr__(self, name, vector)
        T = self.duration_s
        dx = self.x1 - self.x0 - self.v0 * T - 0.5 * self.a0 * T**2
        dv = self.v1 - self.v0 - self.a0 * T
        da = self.a1 - self.a0
        # Coefficients of tau^3, tau^4, tau^5 solving the three end conditions.
        c3 = (10.0 * dx - 4.0 * dv * T + 0.5 * da * T**2) / T**3
        c4 = (-15.0 * dx + 7.0 * dv * T - da * T**2) / T**4
        c5 = (6.0 * dx - 3.0 * dv * T + 0.5 * da * T**2) / T**5
        object.__setattr__(self, "_c", (c3, c4, c5))

    @property
    def t_end(self) -> float:
        """End time, s."""
        return self.t_start + self.duration_s

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at time t."""
        tau = t - self.t_start
        if tau >= self.duration_s:
            return self.x1.copy(), self.v1.copy(), self.a1.copy()
        tau = max(0.0, tau)
        c3, c4, c5 = self._c
        x = self.x0 + tau * (self.v0 + tau * (0.5 * self.a0 + tau * (c3 + tau * (c4 + tau * c5))))
        v = self.v0 + self.a0 * tau + 3 * c3 * tau**2 + 4 * c4 * tau**3 + 5 * c5 * tau**4
        a = self.a0 + 6 * c3 * tau + 12 * c4 * tau**2 + 20 * c5 * tau**3
        return x, v, a
