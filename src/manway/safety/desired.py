"""Desired controllers nu_d = k(x_phi, x_phi^d) of the reduced model, and the saddle tie-break.

The paper only asks k to be locally Lipschitz. Both controllers here are globally Lipschitz: they
are compositions of linear maps and the radial saturation sat(u, m) = u min(1, m / |u|) (the
projection onto the ball of radius m, 1-Lipschitz). All functions take one state or a batch:
positions and velocities have shape (..., 2), world frame, m and m/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from manway.errors import ConfigError
from manway.geometry import ellipse_scale
from manway.safety.barrier import Barrier
from manway.validation import positive

__all__ = ["SaturatedP", "SaturatedPD", "TangentialTieBreak", "saturate"]


def saturate(
    u: np.ndarray, limit: float, lateral_limit: float | None = None, yaw_rad: float = 0.0
) -> np.ndarray:
    """sat(u, m) = u min(1, m / |u|): scales each (..., 2) vector to norm <= m, keeps direction.

    With ``lateral_limit`` (one vector only), the limit is instead the ellipse of semi-axes
    ``limit`` along the heading ``yaw_rad`` and ``lateral_limit`` across it (a gait slower
    sideways than forwards); u is still only shortened along its own direction."""
    if lateral_limit is not None:
        ux, uy = np.asarray(u, dtype=float).tolist()
        return np.array([ux, uy]) * ellipse_scale(ux, uy, limit, lateral_limit, yaw_rad)
    u = np.asarray(u, dtype=float)
    if u.shape == (2,) and isinstance(limit, int | float):
        ux, uy = u.tolist()
        single = _saturate2(ux, uy, limit)
        if single is not None:
            return np.array(single)
    norm = np.sqrt((u * u).sum(axis=-1, keepdims=True))
    return u * np.minimum(1.0, limit / np.maximum(norm, 1e-300))


def _saturate2(ux: float, uy: float, limit: float) -> tuple[float, float] | None:
    """:func:`saturate` of one vector on floats, the same operations in the same order (so the
    same result to the bit); None when the norm or the factor is not finite (numpy's NaN
    rules then apply)."""
    norm = math.sqrt(ux * ux + uy * uy)
    if not math.isfinite(norm):
        return None
    factor = limit / max(norm, 1e-300)
    if not factor == factor:  # a NaN limit
        return None
    factor = min(1.0, factor)
    return ux * factor, uy * factor


def _check_positive(owner: str, instance: object, *names: str) -> None:
    for name in names:
        object.__setattr__(instance, name, positive(f"{owner}.{name}", getattr(instance, name)))


@dataclass(frozen=True)
class SaturatedPD:
    """Double-integrator controller nu_d = sat(K_d (v_ref - v), nu_max), m/s^2, with the velocity
    reference v_ref = sat(v_d + (K_p / K_d)(p_d - p), v_max).

    Unsaturated it is the PD law nu_d = K_p (p_d - p) + K_d (v_d - v). The inner saturation keeps
    the speed below v_max: if |v| <= v_max then v . nu_d <= 0 on |v| = v_max, so the speed stays
    bounded, which is what the braking-feasibility condition of the safety filter needs
    (``docs/safety.md``).

    Attributes:
        kp: K_p, 1/s^2.  kd: K_d, 1/s.  v_max_mps: v_max, m/s.  nu_max_mps2: nu_max, m/s^2.
    """

    kp: float = 2.0
    kd: float = 2.5
    v_max_mps: float = 0.4
    nu_max_mps2: float = 1.0

    def __post_init__(self) -> None:
        _check_positive("saturated_pd", self, "kp", "kd", "v_max_mps", "nu_max_mps2")

    def __call__(self, x: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """nu_d (..., 2) at states x (..., 4) = (p, v) for targets x_d (..., 2) = p_d or (..., 4)
        = (p_d, v_d)."""
        x = np.asarray(x, dtype=float)
        x_d = np.asarray(x_d, dtype=float)
        if x.shape == (4,) and x_d.shape in ((2,), (4,)):
            single = self.single(x.tolist(), x_d.tolist())
            if single is not None:
                return np.array(single)
        ff = x_d[..., 2:4] if x_d.shape[-1] == 4 else 0.0
        v_ref = saturate(ff + (self.kp / self.kd) * (x_d[..., :2] - x[..., :2]), self.v_max_mps)
        return saturate(self.kd * (v_ref - x[..., 2:4]), self.nu_max_mps2)

    def single(self, x: list[float], x_d: list[float]) -> tuple[float, float] | None:
        """nu_d for one state x = [p, v] and target x_d = [p_d] or [p_d, v_d] on floats, the
        same operations as the batch (the same result to the bit); None where a saturation
        meets a non-finite norm."""
        fx, fy = (x_d[2], x_d[3]) if len(x_d) == 4 else (0.0, 0.0)
        k = self.kp / self.kd
        v_ref = _saturate2(fx + k * (x_d[0] - x[0]), fy + k * (x_d[1] - x[1]), self.v_max_mps)
        if v_ref is None:
            return None
        kd = self.kd
        return _saturate2(kd * (v_ref[0] - x[2]), kd * (v_ref[1] - x[3]), self.nu_max_mps2)


@dataclass(frozen=True)
class SaturatedP:
    """Single-integrator (velocity-commanded) controller nu_d = sat(K_p (p_d - p), v_max), m/s.

    Attributes:
        kp: K_p, 1/s.  v_max_mps: v_max, m/s.
    """

    kp: float = 0.8
    v_max_mps: float = 0.4

    def __post_init__(self) -> None:
        _check_positive("saturated_p", self, "kp", "v_max_mps")

    def __call__(self, x: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """nu_d (..., 2) at positions x (..., 2) for target positions x_d (..., 2)."""
        p = np.asarray(x, dtype=float)[..., :2]
        return saturate(self.kp * (np.asarray(x_d, dtype=float)[..., :2] - p), self.v_max_mps)


class TangentialTieBreak:
    """Rotates nu_d away from a barrier's -grad h when the two are nearly antiparallel.

    Why: with the goal straight behind an ellipse, nu_d = -|nu_d| grad h / |grad h| and the CBF
    filter removes all of it: the closed loop stops at a saddle in front of the ellipse. Rotating
    nu_d clockwise by phi makes it gain a component along J grad h (J = rotation by +90 deg), the
    tangent that circulates counter-clockwise around the ellipse; the filter keeps that part, so
    the robot slides around the barrier (for the paper's scenario: along -y, the manway on its
    left). For each barrier, with cos = nu_d . grad h / (|nu_d| |grad h|),

        phi = max_angle_rad * clip((-cos - c_0) / (1 - c_0), 0, 1) * clip(1 - h / h_on, 0, 1),

    c_0 = ``cos_threshold``: zero unless nu_d is within acos(c_0) of -grad h and the state is near
    the barrier (h < h_on), largest exactly antiparallel at the barrier. phi is Lipschitz in
    (x, nu_d) away from nu_d = 0, so the command stays locally Lipschitz. A continuous feedback
    cannot remove the saddle of an obstacle, only move it: the stall point becomes the state where
    the command's own clockwise part cancels the rotation, off the line through the goal and the
    barrier's centre, so a straight approach no longer ends there. The barriers are applied in
    turn.

    Attributes:
        barriers: the barriers to circulate around.
        max_angle_rad: phi at full weight, rad (default 0.5).
        cos_threshold: c_0 in (0, 1) (default 0.9, about 26 deg).
        h_on: h below which the rotation is on (default 3: for an ellipse, within twice its size).
    """

    def __init__(
        self,
        barriers: Sequence[Barrier],
        max_angle_rad: float = 0.5,
        cos_threshold: float = 0.9,
        h_on: float = 3.0,
    ) -> None:
        max_angle_rad = positive("tie_break.max_angle_rad", max_angle_rad)
        cos_threshold = positive("tie_break.cos_threshold", cos_threshold)
        h_on = positive("tie_break.h_on", h_on)
        if not (cos_threshold < 1.0 and max_angle_rad <= math.pi / 2):
            raise ConfigError(
                "tie_break needs 0 < cos_threshold < 1 and 0 < max_angle_rad <= pi/2. "
                f"Got cos_threshold={cos_threshold!r}, max_angle_rad={max_angle_rad!r}"
            )
        self.barriers = tuple(barriers)
        for i, barrier in enumerate(self.barriers):
            if not isinstance(barrier, Barrier):
                raise ConfigError(f"tie_break.barriers[{i}] must be a Barrier. Got {barrier!r}")
        self.max_angle_rad = max_angle_rad
        self.cos_threshold = cos_threshold
        self.h_on = h_on

    def angle(self, barrier: Barrier, p: np.ndarray, nu_d: np.ndarray) -> np.ndarray:
        """phi (...), rad, for one barrier at positions p (..., 2) and commands nu_d (..., 2)."""
        g = barrier.grad(p)
        denom = np.sqrt((g * g).sum(axis=-1) * (nu_d * nu_d).sum(axis=-1))
        cos = (g * nu_d).sum(axis=-1) / np.maximum(denom, 1e-300)
        c0 = self.cos_threshold
        w_dir = np.clip((-cos - c0) / (1.0 - c0), 0.0, 1.0)
        w_near = np.clip(1.0 - barrier.h(p) / self.h_on, 0.0, 1.0)
        return self.max_angle_rad * w_dir * w_near

    def __call__(self, x: np.ndarray, nu_d: np.ndarray) -> np.ndarray:
        """nu_d rotated clockwise by phi (norm unchanged); x (..., 2 or 4), nu_d (..., 2)."""
        p = np.asarray(x, dtype=float)[..., :2]
        nu = np.asarray(nu_d, dtype=float)
        if p.shape == (2,) and nu.shape == (2,):
            single = self.single(p, *nu.tolist())
            if single is not None:
                return np.array(single)
        for barrier in self.barriers:
            phi = self.angle(barrier, p, nu)
            c, s = np.cos(phi), np.sin(phi)
            # R(-phi) nu = (c nu_x + s nu_y, -s nu_x + c nu_y).
            nu = np.stack([c * nu[..., 0] + s * nu[..., 1], c * nu[..., 1] - s * nu[..., 0]], -1)
        return nu

    def single(self, p: np.ndarray, nx: float, ny: float) -> tuple[float, float] | None:
        """The rotated command for one position p (2,) and command (nx, ny) on floats, the
        same operations as the batch (the same result to the bit); None where a non-finite
        value would meet numpy's NaN rules."""
        c0 = self.cos_threshold
        for barrier in self.barriers:
            gx, gy = barrier.grad(p).tolist()
            denom = math.sqrt((gx * gx + gy * gy) * (nx * nx + ny * ny))
            h = float(barrier.h(p))
            if not (math.isfinite(denom) and math.isfinite(h)):
                return None
            cos = (gx * nx + gy * ny) / max(denom, 1e-300)
            w_dir = min(max((-cos - c0) / (1.0 - c0), 0.0), 1.0)
            w_near = min(max(1.0 - h / self.h_on, 0.0), 1.0)
            phi = self.max_angle_rad * w_dir * w_near
            c, s = math.cos(phi), math.sin(phi)
            nx, ny = c * nx + s * ny, c * ny - s * nx
        return nx, ny
