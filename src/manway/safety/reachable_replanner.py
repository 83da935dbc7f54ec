"""The foothold re-planner the runs use: the paper's projection out of the keep-out, checked
against the swing leg's reach at the predicted touchdown, with two fallbacks.

The order of :meth:`ReachableReplanner.__call__`: the nearer edge line, the other edge line of
the sub-region (both :class:`~manway.safety.footholds.FootholdReplanner`), the reachable free
point of a grid around the leg's neutral point that is nearest the planned foothold, and last
the foot's current place ("stay"), outside the keep-out because the foot stands there.

Every answer also keeps the swing's descent off the hole: a foothold whose straight swing from
where the foot stands passes over the manway (grown by the foot's radius) in its second half
is replaced by the nearest grid point whose swing does not. The swing descends over its second
half, so a foot coming down over the hole that lags its reference, or lands early, touches down
on the hole's rim or in it; rising over a corner of it in the first half is harmless.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from manway.errors import CommandError, ConfigError
from manway.geometry import Manway
from manway.robot.facts import FOOT_RADIUS_M
from manway.robot.names import FEET
from manway.safety.footholds import FootholdReplanner
from manway.validation import integer, nonnegative, positive

if TYPE_CHECKING:
    from manway.locomotion.leg_ik import LegKinematics

__all__ = [
    "ReachableReplanner",
    "ReachableReplannerConfig",
    "ReplanContext",
    "ReplanRecord",
]


@dataclass(frozen=True)
class ReachableReplannerConfig:
    """Parameters of :class:`ReachableReplanner`, validated on construction (``ConfigError``).

    Attributes:
        eps: the paper's eps of x_safe = x_f + (1 + eps)(x_proj - x_f).
        margin_m: the least clearance outside the keep-out, m (eps_abs of the projection).
        clearance_m: the keep-out is the manway grown by this on every side, m: a foot centre
            stays a foot radius plus the swing's tracking error from the edge.
        lookahead_s: the swing lasts about this long: the base moves on by v * this before
            touchdown, s.
        reach_x_m, reach_y_m: a foothold is reachable only this close (trunk frame) to the
            foot's neutral point under the hip, forward/back and sideways (sideways less: the
            foot never crosses under the body, where it would strike the other legs), m.
        grid: (n_x, n_y) points of the fallback grid over that box.
        path_samples: points along the second half of a swing's straight path (its descent)
            that are checked against the hole.
        uncertainty_sigmas: the keep-out grows by this many standard deviations of the base
            position estimate (the call's ``position_std_m``; docs/estimation.md, "The margin
            rule")...
        max_uncertainty_margin_m: ...up to this, m.
    """

    eps: float = 0.25
    margin_m: float = 0.01
    clearance_m: float = 0.05
    lookahead_s: float = 0.2
    reach_x_m: float = 0.16
    reach_y_m: float = 0.10
    grid: tuple[int, int] = (17, 9)
    path_samples: int = 16
    uncertainty_sigmas: float = 3.0
    max_uncertainty_margin_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("uncertainty_sigmas", "max_uncertainty_margin_m"):
            object.__setattr__(self, name, nonnegative(f"replanner.{name}", getattr(self, name)))
        for name in ("eps", "margin_m", "reach_x_m", "reach_y_m"):
            object.__setattr__(self, name, positive(f"replanner.{name}", getattr(self, name)))
        for name in ("clearance_m", "lookahead_s"):
            object.__setattr__(self, name, nonnegative(f"replanner.{name}", getattr(self, name)))
        if not isinstance(self.grid, tuple | list) or len(self.grid) != 2:
            raise ConfigError(f"replanner.grid must be two integers (n_x, n_y). Got {self.grid!r}")
        grid = tuple(integer(f"replanner.grid[{i}]", n, minimum=2) for i, n in enumerate(self.grid))
        object.__setattr__(self, "grid", grid)
        integer("replanner.path_samples", self.path_samples, minimum=2)


def _array(key: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise CommandError(f"{key} must be finite numbers of shape {shape}. Got {value!r}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ReplanContext:
    """The robot's state a re-planning call needs, world frame (checked: ``CommandError``).

    Attributes:
        t_s: time of the call, s (recorded).
        base_xy_world: the base position (x, y) now, m.
        yaw_rad: the base heading now, rad.
        velocity_world: the base velocity (vx, vy) the touchdown is predicted with, m/s.
        height_m: the body height the gaits walk at (base above the ground), m.
        foot_xy_world: (4, 2) where the feet stand now, in FEET order, m.
        position_std_m: the base position estimate's largest standard deviation, m (0: exact).
    """

    t_s: float
    base_xy_world: np.ndarray
    yaw_rad: float
    velocity_world: np.ndarray
    height_m: float
    foot_xy_world: np.ndarray
    position_std_m: float = 0.0

    def __post_init__(self) -> None:
        for name, shape in (
            ("base_xy_world", (2,)),
            ("velocity_world", (2,)),
            ("foot_xy_world", (4, 2)),
        ):
            object.__setattr__(
                self, name, _array(f"replan_context.{name}", getattr(self, name), shape)
            )
        for name in ("t_s", "yaw_rad", "position_std_m"):
            value = float(_array(f"replan_context.{name}", getattr(self, name), ()))
            object.__setattr__(self, name, value)
        if self.position_std_m < 0.0:
            raise CommandError(
                f"replan_context.position_std_m must be >= 0. Got {self.position_std_m!r}"
            )
        height = float(_array("replan_context.height_m", self.height_m, ()))
        if height <= FOOT_RADIUS_M:
            raise CommandError(
                f"replan_context.height_m must exceed the foot radius {FOOT_RADIUS_M} m. "
                f"Got {self.height_m!r}"
            )
        object.__setattr__(self, "height_m", height)


@dataclass(frozen=True, eq=False)
class ReplanRecord:
    """One re-planning call: time (s), foot, planned and safe (x, y) world (m), and status.

    status: ``"outside"`` (untouched), ``"moved"``, ``"moved_other_edge"`` (the paper's
    projection, nearer or other edge line), ``"nearest_reachable"`` (neither edge line was
    reachable, or its swing passed over the hole: the grid's nearest reachable free point with
    a clear swing), ``"stay"`` (nothing on the grid was: where the foot stands now),
    ``"invalid_input"`` (a non-finite planned foothold, returned unchanged).
    """

    t_s: float
    foot: str
    planned_xy: np.ndarray
    safe_xy: np.ndarray
    status: str

    @property
    def moved(self) -> bool:
        """The safe foothold is not the planned one."""
        return self.status not in ("outside", "invalid_input")


class ReachableReplanner:
    """safe_xy, record = replanner(foot, planned_xy, context): a touchdown out of the keep-out.

    Every call that moves a foothold is kept in :attr:`records` (for the metrics).

    Args:
        manway: the hole; the keep-out is it grown by ``config.clearance_m``, and by the
            estimate's uncertainty margin of each call (:meth:`uncertainty_margin_m`).
        legs: one leg's kinematics per FEET name (``manway.locomotion.a1_legs()``): its
            ``reachable(p_foot_trunk)`` and ``geometry.neutral_xy_trunk(foot)``.
        config: the parameters.
    """

    def __init__(
        self,
        manway: Manway,
        legs: Mapping[str, LegKinematics],
        config: ReachableReplannerConfig | None = None,
    ) -> None:
        config = ReachableReplannerConfig() if config is None else config
        if not isinstance(config, ReachableReplannerConfig):
            raise ConfigError(
                f"replanner.config must be a ReachableReplannerConfig. Got {config!r}"
            )
        missing = [f for f in FEET if f not in legs]
        if missing:
            raise ConfigError(f"replanner.legs lacks the kinematics of {missing}")
        self.config = config
        self.legs = dict(legs)
        self.manway = manway
        #: The region footholds are kept out of with an exact state: the manway grown by the
        #: clearance.
        self.keepout = self._keepout(0.0)
        self._projections: dict[int, FootholdReplanner] = {}
        nx, ny = config.grid
        gx, gy = np.meshgrid(
            np.linspace(-config.reach_x_m, config.reach_x_m, nx),
            np.linspace(-config.reach_y_m, config.reach_y_m, ny),
        )
        self._grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
        self.records: list[ReplanRecord] = []

    def _keepout(self, margin_m: float) -> Manway:
        c = self.config.clearance_m + margin_m
        m = self.manway
        return Manway(center=m.center, size_x=m.size_x + 2 * c, size_y=m.size_y + 2 * c, yaw=m.yaw)

    def uncertainty_margin_m(self, position_std_m: float) -> float:
        """How much the keep-out grows for a position estimate of this standard deviation:
        min(k sigma, the bound), rounded up to the millimetre (one keep-out per millimetre is
        built and kept), m."""
        c = self.config
        margin = min(c.uncertainty_sigmas * position_std_m, c.max_uncertainty_margin_m)
        return math.ceil(round(margin * 1e3, 6)) * 1e-3

    def projection(self, position_std_m: float = 0.0) -> FootholdReplanner:
        """The paper's projection out of the keep-out grown for ``position_std_m``."""
        key = round(self.uncertainty_margin_m(position_std_m) * 1e3)
        found = self._projections.get(key)
        if found is None:
            c = self.config
            found = FootholdReplanner.from_manway(self._keepout(key * 1e-3), c.eps, c.margin_m)
            self._projections[key] = found
        return found

    def _touchdown_base(self, context: ReplanContext) -> np.ndarray:
        """The base (x, y) at touchdown: base + v * lookahead_s, m."""
        return context.base_xy_world + context.velocity_world * self.config.lookahead_s

    def reachable(self, foot: str, p_xy: np.ndarray, context: ReplanContext) -> bool:
        """The foot can be placed at p_xy (world, on the ground) from the predicted touchdown
        pose: within the box around its neutral point, and ``legs[foot].reachable`` there."""
        base = self._touchdown_base(context)
        c, s = math.cos(context.yaw_rad), math.sin(context.yaw_rad)
        d = np.array([p_xy[0] - base[0], p_xy[1] - base[1]])
        p_trunk = np.array(
            [c * d[0] + s * d[1], -s * d[0] + c * d[1], -(context.height_m - FOOT_RADIUS_M)]
        )
        neutral = self.legs[foot].geometry.neutral_xy_trunk(foot)
        cfg = self.config
        if (
            abs(p_trunk[0] - neutral[0]) > cfg.reach_x_m
            or abs(p_trunk[1] - neutral[1]) > cfg.reach_y_m
        ):
            return False
        return bool(self.legs[foot].reachable(p_trunk))

    def swing_crosses_hole(
        self, foot: str, target_xy: np.ndarray, context: ReplanContext
    ) -> np.ndarray:
        """(n,) whether the straight swing from where ``foot`` stands to each of the (n, 2)
        targets descends over the manway grown by the foot's radius (and the estimate's
        margin): its second half passes over it."""
        start = context.foot_xy_world[FEET.index(foot)]
        s = np.linspace(0.5, 1.0, self.config.path_samples)[:, None, None]
        path = start + s * (np.asarray(target_xy, dtype=float) - start)
        margin = FOOT_RADIUS_M + self.uncertainty_margin_m(context.position_std_m)
        return np.any(self.manway.contains(path, margin=margin), axis=0)

    def nearest_reachable(
        self, foot: str, p_xy: np.ndarray, context: ReplanContext
    ) -> np.ndarray | None:
        """The grid point outside the keep-out, reachable and with a swing clear of the hole
        that is nearest p_xy, or None."""
        base = self._touchdown_base(context)
        yaw = context.yaw_rad
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        neutral = self.legs[foot].geometry.neutral_xy_trunk(foot)
        world = base + (neutral + self._grid) @ rot.T
        free = ~self.projection(context.position_std_m).contains(world)
        free &= ~self.swing_crosses_hole(foot, world, context)
        candidates = [w for w in world[free] if self.reachable(foot, w, context)]
        if not candidates:
            return None
        return min(candidates, key=lambda w: float(np.linalg.norm(w - p_xy))).copy()

    def __call__(
        self, foot: str, planned_xy: np.ndarray, context: ReplanContext
    ) -> tuple[np.ndarray, ReplanRecord]:
        """The safe touchdown (x, y) world, m, for ``foot``'s planned one, and what was done."""
        if foot not in self.legs:
            raise CommandError(f"replanner: unknown foot {foot!r} (one of {FEET})")
        if not isinstance(context, ReplanContext):
            raise CommandError(f"replanner: context must be a ReplanContext. Got {context!r}")
        try:
            raw = np.asarray(planned_xy)
        except (TypeError, ValueError):
            raw = np.asarray(None)
        if raw.dtype.kind not in "iuf" or raw.shape not in ((2,), (3,)):
            raise CommandError(
                f"replanner: the planned foothold must be numbers (x, y) or (x, y, z). "
                f"Got {planned_xy!r}"
            )
        p_xy = raw[:2].astype(float)
        projection = self.projection(context.position_std_m)
        safe, info = projection(p_xy, lambda x: self.reachable(foot, x, context))
        safe = np.asarray(safe, dtype=float)[:2]
        status = info.status
        if status != "invalid_input" and self.swing_crosses_hole(foot, safe[None], context)[0]:
            status = "unreachable"
        if status == "unreachable":
            nearest = self.nearest_reachable(foot, p_xy, context)
            if nearest is None:
                safe, status = context.foot_xy_world[FEET.index(foot)].copy(), "stay"
            else:
                safe, status = nearest, "nearest_reachable"
        record = ReplanRecord(context.t_s, foot, p_xy.copy(), safe.copy(), status)
        if record.moved:
            self.records.append(record)
        return safe, record
