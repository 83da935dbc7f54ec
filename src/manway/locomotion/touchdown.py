"""How a gait acts on detected contact at the end of a swing: a late foot searches straight down,
an early one goes to stance at once (see docs/locomotion.md, *Touchdown on detected contact*)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.errors import ConfigError
from manway.validation import finite, nonnegative, positive

__all__ = ["TouchdownConfig", "early_stance", "early_touchdown", "late_stance", "search_down"]


@dataclass(frozen=True)
class TouchdownConfig:
    """What a gait does when the detected contact disagrees with its schedule.

    search_speed_mps: a foot whose swing curve has ended without a detected contact (a late
        touchdown) keeps swinging: its reference goes straight down from the planned touchdown
        at this speed, m/s ...
    search_depth_m: ... down to this far below it, m, then holds there until contact is
        detected. The trot searches at most until its next lift-off, the other pair's: the
        foot is then in stance as planned, its reference where the search has got to, so no
        more than one pair is ever planned in the air.
    early_fraction: a contact detected once this fraction of the swing has passed is a
        touchdown (an early one, before the curve ends): the foot goes to stance at once. Before
        it a detected contact is taken for lift-off's own contact, not yet released, or for a
        false detection.
    early_max_height_m: ... if the measured foot centre is at most this far above the planned
        touchdown, m; a foot higher still is in the air whatever the detector says.
    ground_tolerance_m: a late foot found within this of the planned touchdown height is
        latched on the gait's ground, as on the schedule alone, m: the height error of an
        estimated foot position (a few mm, drifting) must not accumulate into the stance
        references, which are the next swings' starts.

    Defaults: in closed loop a swinging foot ends its curve some 2 cm behind its reference (the
    QP tracks the legs without a feed-forward), so most touchdowns are late by that; a
    reference that goes on down at 1 m/s pulls the foot to the ground within the trot's 45 ms
    double support (0.5 m/s does not: the foot follows at its own ~0.45 m/s), below the swing
    curve's own peak vertical speed (~1.5 m/s). 4 cm covers twice the tray unevenness the
    gaits are meant to absorb. The trot's swing curve is 2 cm above its touchdown at 0.82 of
    the swing, so 0.75 and 3 cm take a tray 2 cm high early; the estimated contact detector
    reports contact with the foot 3-5 cm up in the first half of the descent (measured:
    0.53-0.6 of the swing), which they reject.
    """

    search_speed_mps: float = 1.0
    search_depth_m: float = 0.04
    early_fraction: float = 0.75
    early_max_height_m: float = 0.03
    ground_tolerance_m: float = 0.01

    def __post_init__(self) -> None:
        positive("TouchdownConfig.search_speed_mps", self.search_speed_mps)
        nonnegative("TouchdownConfig.search_depth_m", self.search_depth_m)
        nonnegative("TouchdownConfig.early_max_height_m", self.early_max_height_m)
        nonnegative("TouchdownConfig.ground_tolerance_m", self.ground_tolerance_m)
        fraction = finite("TouchdownConfig.early_fraction", self.early_fraction)
        if not 0.0 < fraction <= 1.0:
            raise ConfigError(
                f"TouchdownConfig.early_fraction must be in (0, 1]. Got {self.early_fraction!r}"
            )


def search_down(config: TouchdownConfig, elapsed_s: float) -> tuple[float, float]:
    """The late foot's search, ``elapsed_s`` s after its swing curve ended: how far below the
    planned touchdown its reference is (m, >= 0) and its vertical velocity (m/s, <= 0)."""
    depth = config.search_speed_mps * max(elapsed_s, 0.0)
    if depth >= config.search_depth_m:
        return config.search_depth_m, 0.0
    return depth, -config.search_speed_mps


def early_touchdown(
    config: TouchdownConfig,
    t: float,
    t_liftoff: float,
    duration_s: float,
    foot_z_m: float,
    touchdown_z_m: float,
) -> bool:
    """Whether a contact detected at time ``t`` (s) in a swing from ``t_liftoff`` (s) lasting
    ``duration_s`` is a touchdown: late enough in the swing, and the measured foot centre
    (``foot_z_m``) low enough above the planned touchdown (``touchdown_z_m``), world z, m."""
    return (
        t >= t_liftoff + config.early_fraction * duration_s
        and foot_z_m - touchdown_z_m <= config.early_max_height_m
    )


def early_stance(measured_world: np.ndarray, touchdown_world: np.ndarray) -> np.ndarray:
    """Where a foot found early is latched (3,), world, m: at its measured (x, y), and in z no
    higher than the planned touchdown, so that a contact reported with the foot still in the
    air (a detector's false positive) never holds it up there; on higher ground the foot
    presses on it, as a foot on the schedule alone does."""
    return np.array([*measured_world[:2], min(float(measured_world[2]), float(touchdown_world[2]))])


def late_stance(
    config: TouchdownConfig, measured_world: np.ndarray, touchdown_world: np.ndarray
) -> np.ndarray:
    """Where a foot found by the search is latched (3,), world, m: at its measured (x, y), and
    in z where it was found, unless that is within ``ground_tolerance_m`` of the planned
    touchdown height, which it then keeps."""
    z, z_planned = float(measured_world[2]), float(touchdown_world[2])
    if abs(z - z_planned) <= config.ground_tolerance_m:
        z = z_planned
    return np.array([*measured_world[:2], z])
