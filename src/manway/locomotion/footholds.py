"""Raibert footholds, planar base prediction and the hook for the foothold re-planner.

All positions and velocities here are horizontal (x, y), world frame, m and m/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from manway.errors import CommandError
from manway.validation import nonnegative

__all__ = [
    "RaibertConfig",
    "ReplanFn",
    "TouchdownRecord",
    "apply_replan",
    "predict_base",
    "predict_base_xy",
    "raibert_foothold",
    "rotation_2d",
]

#: The foothold re-planner's signature: (foot name, planned touchdown (x, y) world, m) -> safe
#: touchdown (x, y) world, m (see manway.safety.footholds).
ReplanFn = Callable[[str, np.ndarray], np.ndarray]


def rotation_2d(yaw: float) -> np.ndarray:
    """(2, 2) rotation by ``yaw`` (rad): body (x, y) -> world (x, y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def predict_base_xy(
    p_xy_world: np.ndarray,
    yaw: float,
    v_xy_body: np.ndarray,
    yaw_rate: float,
    horizon_s: float,
) -> tuple[np.ndarray, float]:
    """Base (x, y) world (m) and yaw (rad) after ``horizon_s`` s of a constant body-frame velocity
    ``v_xy_body`` (m/s) and yaw rate (rad/s), integrated exactly:

    .. math::

        p(\\tau) = p_0 + \\int_0^\\tau R(\\psi_0 + \\omega s)\\,ds\\; v_b
                 = p_0 + \\tau\\,\\frac{\\sin\\theta}{\\theta}\\,R(\\psi_0 + \\theta)\\,v_b,
        \\quad \\theta = \\omega\\tau / 2.
    """
    px, py = np.asarray(p_xy_world, dtype=float).tolist()
    vx, vy = np.asarray(v_xy_body, dtype=float).tolist()
    x, y, yaw_end = predict_base(px, py, yaw, vx, vy, yaw_rate, horizon_s)
    return np.array([x, y]), yaw_end


def predict_base(
    x: float, y: float, yaw: float, vx: float, vy: float, yaw_rate: float, horizon_s: float
) -> tuple[float, float, float]:
    """:func:`predict_base_xy` on floats (the per-tick path): base (x, y) world (m) and yaw
    (rad) after ``horizon_s`` of the body-frame velocity (vx, vy) (m/s) and yaw rate (rad/s)."""
    half = 0.5 * yaw_rate * horizon_s
    sinc = math.sin(half) / half if abs(half) > 1e-6 else 1.0 - half * half / 6.0
    scale = horizon_s * sinc
    c, s = math.cos(yaw + half), math.sin(yaw + half)
    return x + scale * (c * vx - s * vy), y + scale * (s * vx + c * vy), yaw + yaw_rate * horizon_s


@dataclass(frozen=True)
class RaibertConfig:
    """Raibert foothold rule.

    gain_s: k, the velocity-feedback gain, s (m of foot offset per m/s of velocity error). Small
        values (a few hundredths of a second) correct a velocity error over a few steps without
        amplifying measurement noise into the footholds.
    max_offset_m: the foothold's horizontal distance from the hip point is clipped to this, m,
        so that a large velocity error never asks for a foothold out of the leg's reach.
    """

    gain_s: float = 0.03
    max_offset_m: float = 0.12

    def __post_init__(self) -> None:
        nonnegative("RaibertConfig.gain_s", self.gain_s)
        nonnegative("RaibertConfig.max_offset_m", self.max_offset_m)


def raibert_foothold(
    config: RaibertConfig,
    hip_xy_world: np.ndarray,
    base_xy_world: np.ndarray,
    stance_duration_s: float,
    velocity_xy_world: np.ndarray,
    velocity_cmd_xy_world: np.ndarray,
    yaw_rate_cmd: float,
) -> np.ndarray:
    """Touchdown (x, y), world, m, by the Raibert rule

    .. math::

        p_{td} = p_{hip}(t_{td}) + \\frac{T_{st}}{2}\\,(v + \\omega_z \\times r) + k\\,(v - v_{cmd})

    with p_hip(t_td) the hip point (the standing foot's place under the hip) projected on the
    ground at touchdown, r = p_hip - p_base its lever arm at touchdown, v the measured base
    velocity and v_cmd the desired one (horizontal, world). The offset p_td - p_hip is clipped to
    ``config.max_offset_m``.
    """
    # On floats: numpy's call overhead on 2-vectors costs more than the arithmetic.
    hx, hy = np.asarray(hip_xy_world, dtype=float).tolist()
    bx, by = np.asarray(base_xy_world, dtype=float).tolist()
    vx, vy = np.asarray(velocity_xy_world, dtype=float).tolist()
    cx, cy = np.asarray(velocity_cmd_xy_world, dtype=float).tolist()
    lever_x, lever_y = hx - bx, hy - by
    half = 0.5 * stance_duration_s
    ox = half * (vx + yaw_rate_cmd * -lever_y) + config.gain_s * (vx - cx)
    oy = half * (vy + yaw_rate_cmd * lever_x) + config.gain_s * (vy - cy)
    norm = math.sqrt(ox * ox + oy * oy)
    if norm > config.max_offset_m:
        scale = config.max_offset_m / norm
        ox, oy = ox * scale, oy * scale
    return np.array([hx + ox, hy + oy])


@dataclass(frozen=True)
class TouchdownRecord:
    """One planned touchdown, for plots of planned vs re-planned footholds.

    foot: FEET name. t_liftoff, t_touchdown: s. planned_xy: the gait's foothold, world, m.
    safe_xy: the foothold after the re-planner (equal to planned_xy without one), world, m.
    """

    foot: str
    t_liftoff: float
    t_touchdown: float
    planned_xy: np.ndarray
    safe_xy: np.ndarray

    @property
    def replanned(self) -> bool:
        """True if the re-planner moved the foothold."""
        return not np.array_equal(self.planned_xy, self.safe_xy)


def apply_replan(replan: ReplanFn | None, foot: str, planned_xy: np.ndarray) -> np.ndarray:
    """The re-planner's foothold for ``planned_xy`` (or ``planned_xy`` without a re-planner).

    Raises:
        CommandError: the re-planner returned anything but two finite numbers.
    """
    if replan is None:
        return planned_xy.copy()
    safe = np.asarray(replan(foot, planned_xy.copy()), dtype=float)
    if safe.shape != (2,) or not np.all(np.isfinite(safe)):
        raise CommandError(
            f"replan({foot!r}, {planned_xy.tolist()}) must return 2 finite "
            f"numbers (x, y) in m. Got {safe!r}"
        )
    return safe
