r"""A simulated exteroceptive fix of the manway's pose relative to the base (a camera or a
lidar matching the hole), and its fusion into the estimator as a position and heading
measurement (docs/estimation.md, "Manway fix").

The fix is a sensor model: it reads the true base pose from the plant and the true manway from
the scene's geometry. The estimator sees only :class:`ManwayFixReading`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manway.estimation.kalman import StateEstimator
from manway.geometry import Manway
from manway.robot.conventions import base_rotation, yaw_of
from manway.sim.plant import MuJoCoPlant
from manway.validation import finite, in_range, integer, positive

__all__ = ["ManwayFix", "ManwayFixConfig", "ManwayFixReading", "fuse_manway_fix"]


@dataclass(frozen=True)
class ManwayFixConfig:
    """rate_hz: fixes per second; position_noise_m: per-axis standard deviation of the
    manway centre in the base frame, m; yaw_noise_rad: standard deviation of its relative
    heading, rad; dropout_probability: chance that a due fix is lost; fov_half_angle_rad: the
    manway centre must lie within this angle of the base's forward axis (horizontal plane);
    max_range_m: and this close; seed: of the noise and dropouts."""

    rate_hz: float = 10.0
    position_noise_m: float = 0.01
    yaw_noise_rad: float = math.radians(1.0)
    dropout_probability: float = 0.1
    fov_half_angle_rad: float = math.radians(60.0)
    max_range_m: float = 3.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rate_hz", "position_noise_m", "yaw_noise_rad", "max_range_m"):
            object.__setattr__(self, name, positive(f"manway_fix.{name}", getattr(self, name)))
        object.__setattr__(
            self,
            "dropout_probability",
            in_range("manway_fix.dropout_probability", self.dropout_probability, 0.0, 1.0),
        )
        object.__setattr__(
            self,
            "fov_half_angle_rad",
            in_range("manway_fix.fov_half_angle_rad", self.fov_half_angle_rad, 0.0, math.pi, "rad"),
        )
        object.__setattr__(self, "seed", integer("manway_fix.seed", self.seed, minimum=0))


@dataclass(frozen=True)
class ManwayFixReading:
    """t_s: time of the fix, s; center_base_m: (3,) manway centre in the base frame, m;
    yaw_rad: the manway's heading minus the base's, rad; position_variance_m2,
    yaw_variance_rad2: the sensor's stated noise."""

    t_s: float
    center_base_m: np.ndarray
    yaw_rad: float
    position_variance_m2: float
    yaw_variance_rad2: float


class ManwayFix:
    """Fixes of one manway at ``rate_hz``; :meth:`read` returns None when none is due, the
    fix dropped out or the manway is outside the field of view."""

    def __init__(
        self, manway: Manway, tray_z_m: float, config: ManwayFixConfig = ManwayFixConfig()
    ) -> None:
        self.config = config
        self.retarget(manway, tray_z_m)
        self.reset()

    def retarget(self, manway: Manway, tray_z_m: float) -> None:
        """Match ``manway`` (on the tray at ``tray_z_m``) from now on; the noise and the clock
        go on."""
        self.manway = manway
        self.center_world_m = np.array([*manway.center, finite("manway_fix.tray_z_m", tray_z_m)])

    def reset(self) -> None:
        """Restart the noise generator and the fix clock."""
        self._rng = np.random.default_rng(self.config.seed)
        self._next_t_s = 0.0

    def read(self, plant: MuJoCoPlant) -> ManwayFixReading | None:
        """The fix taken now, if one is due and seen."""
        t = float(plant.data.time)
        if t + 1e-9 < self._next_t_s:
            # measure() would return at once: the plant's state (its conversion) is not needed.
            return None
        return self.measure(plant.state().q, t)

    def measure(self, q: np.ndarray, t: float) -> ManwayFixReading | None:
        """The fix of a base at the true Pinocchio configuration ``q`` at time ``t`` (s)."""
        c = self.config
        if t + 1e-9 < self._next_t_s:
            return None
        self._next_t_s = t + 1.0 / c.rate_hz
        # Drawn every due fix, seen or not, so the dropouts do not depend on the trajectory.
        lost = self._rng.random() < c.dropout_probability
        noise = self._rng.standard_normal(4)
        r = base_rotation(q)
        center = r.T @ (self.center_world_m - q[0:3])
        bearing = math.atan2(center[1], center[0])
        if lost or abs(bearing) > c.fov_half_angle_rad or np.hypot(*center[:2]) > c.max_range_m:
            return None
        relative_yaw = self.manway.yaw - yaw_of(q)
        return ManwayFixReading(
            t_s=t,
            center_base_m=center + c.position_noise_m * noise[:3],
            yaw_rad=math.remainder(relative_yaw + c.yaw_noise_rad * noise[3], 2 * math.pi),
            position_variance_m2=c.position_noise_m**2,
            yaw_variance_rad2=c.yaw_noise_rad**2,
        )


def fuse_manway_fix(
    estimator: StateEstimator, reading: ManwayFixReading, manway: Manway, tray_z_m: float
) -> None:
    r"""Fuse a fix of ``manway`` (the map: its centre at height ``tray_z_m``): first the
    heading :math:`\psi = \psi_{manway} - \psi_{rel}`, then the base position
    :math:`p = c_{world} - R c_{base}`, its variance grown by the heading's share
    :math:`|c_{base}|^2 P_\psi`."""
    estimator.fuse_yaw(
        math.remainder(manway.yaw - reading.yaw_rad, 2 * math.pi), reading.yaw_variance_rad2
    )
    att = estimator.attitude
    c_base = reading.center_base_m
    variance = reading.position_variance_m2 + float(c_base @ c_base) * att.yaw_variance_rad2
    center_world = np.array([*manway.center, tray_z_m])
    estimator.fuse_position(center_world - att.rotation @ c_base, variance)
