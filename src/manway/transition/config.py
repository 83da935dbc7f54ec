"""Everything that defines a transition problem: its cost weights, IPOPT's settings, the rest."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from manway.errors import ConfigError
from manway.robot.description import LEAST_FOOT_FRICTION, MJCF_PATH
from manway.transition.compiled import COMPILE_FLAGS
from manway.transition.phases import PhaseDurationsConfig
from manway.transition.poses import PoseConfig, TransitionGeometry
from manway.validation import choice, in_range, integer, nonnegative, positive
from manway.world import ColumnConfig

__all__ = ["CostConfig", "SolverConfig", "TransitionConfig"]


@dataclass(frozen=True)
class CostConfig:
    """Weights of the cost terms of :meth:`~manway.transition.problem.TransitionProblem.cost`
    (dimensionless: every term is scaled)."""

    tau: float = 1.0
    acc: float = 0.05
    vel: float = 0.02
    posture: float = 0.02
    dtau: float = 0.02
    dforce: float = 0.05

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            nonnegative(f"weights.{name}", value)


@dataclass(frozen=True)
class SolverConfig:
    """IPOPT settings. ``tol``/``constr_viol_tol`` are IPOPT's (scaled problem); the plan is
    accepted when the unscaled violation is below ``accept_violation``.

    compile: ``"none"`` evaluates the per-interval derivatives in CasADi's virtual machine;
    ``"O0"``/``"O1"`` compiles them with the system C compiler at that optimisation level
    (about 20 s / 60 s once, then 5x / 10x faster per iteration) and caches the library (see
    :mod:`~manway.transition.compiled`); without a compiler it falls back to ``"none"``.
    threads: CasADi map parallelism.
    """

    max_iter: int = 1000
    tol: float = 1e-6
    constr_viol_tol: float = 1e-7
    accept_violation: float = 1e-4
    mu_init_warm: float = 1e-5
    threads: int = 1
    compile: str = "O0"

    def __post_init__(self) -> None:
        choice("solver.compile", self.compile, COMPILE_FLAGS)
        integer("solver.max_iter", self.max_iter, minimum=1)
        integer("solver.threads", self.threads, minimum=1)
        for name in ("tol", "constr_viol_tol", "accept_violation", "mu_init_warm"):
            positive(f"solver.{name}", getattr(self, name))


@dataclass(frozen=True)
class TransitionConfig:
    """Everything that defines a transition problem (SI units).

    column, tray: the transition goes through the manway of ``column.trays[tray]`` to the tray
    below; below the column's top (tray > 0) the tray above bounds the robot from above, and
    the poses' arms must fit under it (``poses.upper_arm_q`` = ARM_LOW_Q: see
    :func:`~manway.transition.library.transition_config`).
    dt_s: the knot spacing. mu: the foot's friction coefficient (the plant's,
    ContactConfig.foot_friction); mu_plan: the one planned with (<= mu; by default
    LEAST_FOOT_FRICTION, the least a tray may have, so that the plan holds on any tray).
    min_foot_force_n / min_roller_force_n: the least normal force of a foot / the roller in
    stance, so that each is a support the body leans on: the roller's is 13 % of the robot's
    weight (planned at 2 N, it carried next to nothing while two feet were up, and a few per
    cent of model error tipped the body), a foot's 10 % (planned at 5 N, the ascent's rear feet
    lifted off the upper tray under a payload: docs/transition.md). support_margin_m: how far
    inside the support polygon the CoM stays. env_clearance_m / self_clearance_m: gaps between
    the body proxies and the trays / each other on the knots. midpoint_clearance_m: the gap to
    the trays half-way between knots, where it only guards against a link cutting past an edge
    (or through the plate) between two knots that each hold the full gap. roller_edge_gap_m: the
    roller's centre stays this far past the far edge; roller_touch_gap_m: where it is set down.
    limit_margin: the fraction of each joint range, velocity and torque limit kept in reserve.
    spline_velocity_reserve: knot velocities are kept below limit / reserve so that the 1 ms
    cubic spline through the knots stays within the limit.
    """

    column: ColumnConfig = field(default_factory=ColumnConfig)
    tray: int = 0
    poses: PoseConfig = field(default_factory=PoseConfig)
    durations: PhaseDurationsConfig = field(default_factory=PhaseDurationsConfig)
    dt_s: float = 0.1
    mu: float = 0.8
    mu_plan: float = LEAST_FOOT_FRICTION
    min_foot_force_n: float = 15.0
    min_roller_force_n: float = 20.0
    support_margin_m: float = 0.02
    env_clearance_m: float = 0.02
    midpoint_clearance_m: float = 0.01
    self_clearance_m: float = 0.01
    roller_edge_gap_m: float = 0.05
    roller_touch_gap_m: float = 0.08
    limit_margin: float = 0.02
    spline_velocity_reserve: float = 1.35
    weights: CostConfig = field(default_factory=CostConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    mjcf_path: Path = MJCF_PATH

    def __post_init__(self) -> None:
        integer("tray", self.tray, minimum=0)
        # A tray out of the column, or one without a manway, is refused here, before a solve.
        TransitionGeometry.from_column(self.column, self.tray)
        positive("dt_s", self.dt_s)
        mu = positive("mu", self.mu)
        in_range("mu_plan", self.mu_plan, 0.0, mu)
        positive("mu_plan", self.mu_plan)
        for name in (
            "min_foot_force_n",
            "min_roller_force_n",
            "support_margin_m",
            "env_clearance_m",
            "midpoint_clearance_m",
            "self_clearance_m",
            "roller_edge_gap_m",
            "roller_touch_gap_m",
        ):
            nonnegative(name, getattr(self, name))
        in_range("spline_velocity_reserve", self.spline_velocity_reserve, 1.0, 3.0)
        in_range("limit_margin", self.limit_margin, 0.0, 0.5)
        if self.roller_touch_gap_m < self.roller_edge_gap_m:
            raise ConfigError(
                f"roller_touch_gap_m={self.roller_touch_gap_m} must be >= "
                f"roller_edge_gap_m={self.roller_edge_gap_m}"
            )
        object.__setattr__(self, "mjcf_path", Path(self.mjcf_path))
