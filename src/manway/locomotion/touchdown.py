"""How a gait acts on detected contact at the end of a swing: a late foot searches straight down,
an early one goes to stance at once (see docs/locomotion.md, *Touchdown on detected contact*)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manway.errors import ConfigError
from manway.validation import finite, nonnegative, positive

__all__ = [
    "GroundSearch",
    "TouchdownConfig",
    "early_stance",
    "early_touchdown",
    "late_stance",
    "search_down",
]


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
    blocked_s, blocked_step_m: a searching foot whose measured centre has not gone
        ``blocked_step_m`` lower for ``blocked_s`` while its reference still goes down has
        found the ground, detected or not (the
        legs' kinematics as a contact cue: a foot resting lightly on the tray carries too little
        to pass the force cues, and a reference driven on down into the tray would lift the
        body on that leg and tip it). In free air a foot follows the search at ~0.45 m/s, 9 mm
        in 20 ms, so it is never taken for blocked.
    search_timeout_s: the crawl searches at most this long after the curve ended, s; then the
        foot goes to stance as on the schedule alone (latched at its measured (x, y), on the
        gait's ground) and the crawl steps on. A foot that cannot find the ground (its leg
        at the end of its reach, short of the tray) must not hold the robot on three legs for
        ever: the next steps move the base on and this foot with it.
    early_fraction: a contact detected once this fraction of the swing has passed is a
        touchdown (an early one, before the curve ends): the foot goes to stance at once. Before
        it a detected contact is taken for lift-off's own contact, not yet released, or for a
        false detection.
    early_max_height_m: ... if the measured foot centre is at most this far above the planned
        touchdown, m; a foot higher still is in the air whatever the detector says...
    early_max_offset_m: ... and at most this far from it horizontally, m: ground higher than
        planned meets the foot over its target. A foot lagging its swing (a long, fast step)
        that brushes the tray short of its target is not a touchdown there: latched, it would
        shrink the support polygon the next shifts rely on; it swings on.
    ground_tolerance_m: a late foot found within this of the planned touchdown height is
        latched on the gait's ground, as on the schedule alone, m: the height error of an
        estimated foot position (a few mm, drifting) must not accumulate into the stance
        references, which are the next swings' starts.

    Defaults: in closed loop a swinging foot ends its curve some 2 cm behind its reference (the
    QP tracks the legs without a feed-forward), so most touchdowns are late by that; a
    reference that goes on down at 1 m/s pulls the foot to the ground within the trot's 67.5 ms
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
    early_max_offset_m: float = 0.03
    ground_tolerance_m: float = 0.01
    search_timeout_s: float = 0.2
    blocked_s: float = 0.02
    blocked_step_m: float = 0.002

    def __post_init__(self) -> None:
        positive("TouchdownConfig.search_speed_mps", self.search_speed_mps)
        positive("TouchdownConfig.search_timeout_s", self.search_timeout_s)
        positive("TouchdownConfig.blocked_s", self.blocked_s)
        positive("TouchdownConfig.blocked_step_m", self.blocked_step_m)
        nonnegative("TouchdownConfig.search_depth_m", self.search_depth_m)
        nonnegative("TouchdownConfig.early_max_height_m", self.early_max_height_m)
        nonnegative("TouchdownConfig.early_max_offset_m", self.early_max_offset_m)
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


class GroundSearch:
    """Each foot's progress down while it searches: its lowest measured height so far (beyond
    ``blocked_step_m`` steps) and when it got there."""

    def __init__(self, config: TouchdownConfig, n: int) -> None:
        self.config = config
        self._low_z = np.full(n, math.inf)
        self._low_t = np.zeros(n)

    def begin(self, i: int, t: float, z_m: float) -> None:
        """Foot i starts searching at time t (s), its centre at height z_m (world, m)."""
        self._low_z[i], self._low_t[i] = z_m, t

    def blocked(self, i: int, t: float, z_m: float) -> bool:
        """Whether foot i, measured at z_m now, has stopped going down (see TouchdownConfig)."""
        if z_m < self._low_z[i] - self.config.blocked_step_m:
            self._low_z[i], self._low_t[i] = z_m, t
        return t - self._low_t[i] >= self.config.blocked_s


def early_touchdown(
    config: TouchdownConfig,
    t: float,
    t_liftoff: float,
    duration_s: float,
    measured_world: np.ndarray,
    touchdown_world: np.ndarray,
) -> bool:
    """Whether a contact detected at time ``t`` (s) in a swing from ``t_liftoff`` (s) lasting
    ``duration_s`` is a touchdown: late enough in the swing, and the measured foot centre
    (``measured_world``, (3,) m) low enough above the planned touchdown (``touchdown_world``)
    and near it horizontally."""
    dx = float(measured_world[0] - touchdown_world[0])
    dy = float(measured_world[1] - touchdown_world[1])
    return (
        t >= t_liftoff + config.early_fraction * duration_s
        and float(measured_world[2] - touchdown_world[2]) <= config.early_max_height_m
        and dx * dx + dy * dy <= config.early_max_offset_m**2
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
