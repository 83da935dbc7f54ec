"""Gait selection by h_gait and the :class:`Locomotion` object that runs both gaits.

The paper's law is Xi = Xi_trot if h_gait(x_phi) >= 0 and Xi_static (the crawl) if h_gait < 0.
Applied tick by tick it would chatter on a noisy h_gait near 0 and could cut a swing short, so
:class:`GaitSelector` adds hysteresis and :class:`Locomotion` defers every change to a safe
instant:

- the crawl is requested as soon as h_gait < 0 (the unsafe side wins at once);
- the trot is requested again only after h_gait >= delta has held for dwell_s without a break;
- a requested change is carried out at the first tick at which the running gait has all four
  feet planned in contact, as its detected contacts have it (a late foot is still in swing):
  to the crawl, a trot double support; to the trot, only a crawl at rest (between two of its
  steps, or standing), never in the middle of a body shift. While a change to the crawl is
  pending, the trot holds its next lift-off for a late foot of the pair that has just swung
  (:attr:`Trot.hold_for_landing`, at most the search timeout), so that four feet do come down.

Why the running gait keeps acting on detected contact while a change is pending: on the
schedule alone a foot that had not yet landed (10 cm short of its target, the trot at speed)
was handed to the crawl as a stance foot, so the crawl's support triangles held a foot in the
air and it tipped over; and on detected contact alone, a trot whose feet all land late (a
heavy, slow scene) never had four feet down in its double supports, and trotted on into
the crawl's region. Why the trot waits for a crawl at rest: a shift sways the base at up
to 0.5 m/s into the next support triangle, and a trot started in one carried that sway into its
first diagonal swing and fell (both in randomized campaigns, docs/campaign.md).

The new gait takes over the old one's reference at that tick (base pose, velocity and
acceleration, foot positions), so the references stay continuous across the switch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from manway.errors import CommandError
from manway.locomotion.crawl import Crawl, CrawlConfig
from manway.locomotion.footholds import ReplanFn, TouchdownRecord
from manway.locomotion.leg_ik import LegGeometry
from manway.locomotion.reference import (
    Command,
    Gait,
    GaitReference,
    as_foot_positions,
    measured_base,
)
from manway.locomotion.trot import Trot, TrotConfig
from manway.types import RobotState
from manway.validation import choice, nonnegative

__all__ = ["GAITS", "GaitDecision", "GaitSelector", "Locomotion", "SelectorConfig"]

#: The gaits' names.
GAITS: tuple[str, str] = ("trot", "crawl")


@dataclass(frozen=True)
class SelectorConfig:
    """Hysteresis of the gait selector.

    delta: h_gait must reach +delta (h_gait's units; dimensionless for the ellipse barriers)
        before the trot is requested back. 0.1 is about 2.5 cm outside the paper's h_gait
        ellipse (a = 0.49 m) along its axis.
    dwell_s: ... and stay there this long, s.
    initial_gait: the gait the robot starts in.
    """

    delta: float = 0.1
    dwell_s: float = 0.5
    initial_gait: str = "trot"

    def __post_init__(self) -> None:
        nonnegative("SelectorConfig.delta", self.delta)
        nonnegative("SelectorConfig.dwell_s", self.dwell_s)
        choice("SelectorConfig.initial_gait", self.initial_gait, GAITS)


@dataclass(frozen=True)
class GaitDecision:
    """One entry of the selector's log.

    t: time, s. from_gait, to_gait: gait names. h_gait: its value at t.
    event: "request" (the desired gait changed), "cancel" (the desired gait went back to the
    running one before the switch) or "switch" (the running gait changed).
    """

    t: float
    from_gait: str
    to_gait: str
    h_gait: float
    event: str


class GaitSelector:
    """The hysteresis law on h_gait; see the module docstring.

    Attributes:
        gait: the running gait. desired: the gait the law asks for.
        log: every request, cancellation and switch, in time order.
    """

    def __init__(self, config: SelectorConfig | None = None) -> None:
        self.config = config if config is not None else SelectorConfig()
        self.gait = self.config.initial_gait
        self.desired = self.gait
        self.log: list[GaitDecision] = []
        self._above_since: float | None = None

    def update(self, t: float, h_gait: float) -> str:
        """Feed h_gait at time t (s); returns the desired gait."""
        if h_gait < 0.0:
            self._above_since = None
            target = "crawl"
        elif h_gait >= self.config.delta:
            if self._above_since is None:
                self._above_since = t
            held = t - self._above_since >= self.config.dwell_s
            target = "trot" if held else self.desired
        else:
            self._above_since = None
            target = self.desired
        if target != self.desired:
            event = "cancel" if target == self.gait else "request"
            self.log.append(GaitDecision(t, self.desired, target, h_gait, event))
            self.desired = target
        return self.desired

    def switch(self, t: float, h_gait: float) -> None:
        """Record that the running gait became the desired one at time t."""
        self.log.append(GaitDecision(t, self.gait, self.desired, h_gait, "switch"))
        self.gait = self.desired

    @property
    def switches(self) -> list[GaitDecision]:
        """The "switch" entries of the log."""
        return [d for d in self.log if d.event == "switch"]


class Locomotion:
    """Both gaits and the selector: one :class:`GaitReference` per tick.

    Args:
        trot, crawl: the gaits' configs.
        selector: the selector's hysteresis.
        geometry: leg geometry shared by both gaits.
        replan: optional foothold re-planner hook for both gaits,
            ``replan(foot, p_touchdown_xy_world) -> p_safe_xy_world``.
        arm_pose: the arm's walking pose ("stowed" or "low"), for the crawl's CoM.
    """

    def __init__(
        self,
        trot: TrotConfig | None = None,
        crawl: CrawlConfig | None = None,
        selector: SelectorConfig | None = None,
        geometry: LegGeometry | None = None,
        replan: ReplanFn | None = None,
        arm_pose: str = "stowed",
    ) -> None:
        self.selector = GaitSelector(selector)
        self._trot = Trot(trot, geometry, replan)
        self.gaits: dict[str, Gait] = {
            "trot": self._trot,
            "crawl": Crawl(crawl, geometry, replan, arm_pose),
        }
        self._started = False

    @property
    def gait(self) -> str:
        """The running gait's name."""
        return self.selector.gait

    def set_replan(self, replan: ReplanFn | None) -> None:
        """Hand both gaits a new foothold re-planner hook (None: none), from their next
        planned touchdown on."""
        for gait in self.gaits.values():
            gait.replan = replan

    @property
    def log(self) -> list[GaitDecision]:
        """The selector's decisions."""
        return self.selector.log

    @property
    def touchdowns(self) -> list[TouchdownRecord]:
        """Both gaits' planned touchdowns, in lift-off order."""
        records = [r for gait in self.gaits.values() for r in gait.touchdowns]
        return sorted(records, key=lambda r: r.t_liftoff)

    def step(
        self,
        t: float,
        command: Command,
        state: RobotState,
        foot_positions_world: np.ndarray,
        h_gait: float | Callable[[np.ndarray], float | np.ndarray],
        contact: np.ndarray | None = None,
    ) -> GaitReference:
        """The gait reference at time t (s, non-decreasing).

        Args:
            command: Xi(H, vx, vy, wz) (each gait limits it to its own range).
            state: the measured state (Pinocchio convention).
            foot_positions_world: measured foot centres (4, 3), FEET order, world, m.
            h_gait: its value now, or a callable of the measured base position (x, y) world, m,
                such as an ellipse barrier's ``h``.
            contact: the detected foot contacts (4,) bool, FEET order; None trusts the
                schedule. A late touchdown keeps the foot in swing, searching down; an early
                one puts it in stance at once (see the gaits' ``step``).

        The first call starts the initial gait from the measured base pose (at rest) and feet.

        Raises:
            CommandError: a non-finite h_gait, bad foot positions or contacts, or time going
                backwards.
        """
        h = float(h_gait(np.array(state.q[0:2], dtype=float)) if callable(h_gait) else h_gait)
        if not math.isfinite(h):
            raise CommandError(f"h_gait must be finite. Got {h!r}")
        if not self._started:
            position, yaw, _, _ = measured_base(state)
            standing = GaitReference.standing(
                t, self.gait, position, yaw, as_foot_positions(foot_positions_world)
            )
            self.gaits[self.gait].start(standing)
            self._started = True
        desired = self.selector.update(t, h)
        self._trot.hold_for_landing = desired != self.gait
        reference = self.gaits[self.gait].step(t, command, state, foot_positions_world, contact)
        if desired != self.gait and (
            reference.at_rest if desired == "trot" else reference.all_in_contact
        ):
            self.gaits[desired].start(reference)
            self.selector.switch(t, h)
            reference = self.gaits[desired].step(t, command, state, foot_positions_world, contact)
        return reference
