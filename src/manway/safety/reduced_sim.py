"""Closed-loop rollouts of the reduced-order model alone, and the figure of the paper's scenario.

The plant is the paper's eq. 4 double integrator (or the single integrator), integrated exactly
for a command held over each step of T = ``sample_time_s`` (1 ms by default):

    p <- p + v T + nu T^2 / 2,   v <- v + nu T          (double integrator)
    p <- p + nu T                                        (single integrator)

so the only discretisation is the zero-order hold of nu, as on the robot's 1 kHz loop.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from manway.errors import ConfigError
from manway.geometry import Manway
from manway.safety.barrier import Barrier, paper_barriers
from manway.safety.desired import SaturatedPD, TangentialTieBreak
from manway.safety.filter import (
    SafetyFilter,
    SafetyFilterConfig,
    braking_command,
    cbf_constraint,
    project_halfspace_box,
)

__all__ = [
    "BatchResult",
    "Rollout",
    "plot_reduced_scenario",
    "simulate",
    "simulate_batch",
    "step_double_integrator",
    "step_single_integrator",
]

#: The scenario counts as reached when the base ends within this distance of the goal, m.
REACH_TOLERANCE_M = 0.02

Controller = Callable[[np.ndarray, np.ndarray], np.ndarray]
CommandShaper = Callable[[np.ndarray, np.ndarray], np.ndarray]


def step_double_integrator(x: np.ndarray, nu: np.ndarray, dt: float) -> np.ndarray:
    """Exact step of the double integrator: x (..., 4) = (p, v), nu (..., 2) m/s^2 held dt s."""
    if x.shape == (4,) and nu.shape == (2,):
        # One state on floats, the same operations in the same order as below.
        px, py, vx, vy = x.tolist()
        ax, ay = nu.tolist()
        half = 0.5 * dt * dt
        return np.array(
            [px + vx * dt + half * ax, py + vy * dt + half * ay, vx + dt * ax, vy + dt * ay]
        )
    p, v = x[..., :2], x[..., 2:4]
    return np.concatenate([p + v * dt + 0.5 * dt * dt * nu, v + dt * nu], axis=-1)


def step_single_integrator(x: np.ndarray, nu: np.ndarray, dt: float) -> np.ndarray:
    """Exact step of the single integrator: x (..., 2) = p, nu (..., 2) m/s held dt s."""
    return x + dt * nu


@dataclass(frozen=True, eq=False)
class Rollout:
    """One closed-loop trajectory through a :class:`SafetyFilter`.

    Attributes:
        t_s: (K + 1,) times, s.
        x: (K + 1, n) states, world frame (m, m/s).
        nu: (K, 2) applied (filtered) commands.
        nu_d: (K, 2) desired commands (after the tie-break, if any).
        h: (K + 1, m) h_i of the filter's barriers along the trajectory.
        solvers: how many steps each solver ("closed_form", "osqp", "fallback") served.
        statuses: how many steps ended with each ``FilterInfo.status``.
    """

    t_s: np.ndarray
    x: np.ndarray
    nu: np.ndarray
    nu_d: np.ndarray
    h: np.ndarray
    solvers: dict[str, int]
    statuses: dict[str, int]


def simulate(
    safety_filter: SafetyFilter,
    controller: Controller,
    x0: np.ndarray,
    x_d: np.ndarray,
    duration_s: float,
    tie_break: CommandShaper | None = None,
) -> Rollout:
    """Roll out nu = filter(x, b(x, k(x, x_d))) for ``duration_s`` s, one step per filter period T.

    ``controller`` is k(x, x_d) (e.g. :class:`SaturatedPD`); ``tie_break`` is b, an optional map
    (x, nu_d) -> nu_d applied before the filter (e.g. :class:`TangentialTieBreak`), identity if
    None.
    """
    config = safety_filter.config
    dt = config.sample_time_s
    step = step_double_integrator if config.model == "double_integrator" else step_single_integrator
    steps = int(round(duration_s / dt))
    x = np.empty((steps + 1, config.state_dim))
    x[0] = np.asarray(x0, dtype=float)
    nu = np.empty((steps, 2))
    nu_d = np.empty((steps, 2))
    solvers: Counter[str] = Counter()
    statuses: Counter[str] = Counter()
    for k in range(steps):
        command = controller(x[k], x_d)
        if tie_break is not None:
            command = tie_break(x[k], command)
        nu_d[k] = command
        nu[k], info = safety_filter(x[k], command)
        solvers[info.solver] += 1
        statuses[info.status] += 1
        x[k + 1] = step(x[k], nu[k], dt)
    h = np.empty((steps + 1, len(safety_filter.barriers)))
    for i, barrier in enumerate(safety_filter.barriers):
        h[:, i] = barrier.h(x[:, :2])
    return Rollout(dt * np.arange(steps + 1), x, nu, nu_d, h, dict(solvers), dict(statuses))


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Outcome of :func:`simulate_batch`.

    Attributes:
        h_min: (N,) smallest h over each rollout's samples.
        x_final: (N, 4) final states.
        fallback_steps: (N,) steps where the QP was infeasible or h < -h_tolerance and the
            braking fallback was applied.
    """

    h_min: np.ndarray
    x_final: np.ndarray
    fallback_steps: np.ndarray


def simulate_batch(
    barrier: Barrier,
    config: SafetyFilterConfig,
    controller: Controller,
    x0: np.ndarray,
    x_d: np.ndarray,
    duration_s: float,
    tie_break: CommandShaper | None = None,
) -> BatchResult:
    """N double-integrator rollouts with one barrier, vectorised over the batch.

    Each step solves the same QP as :class:`SafetyFilter` (one row of :func:`cbf_constraint` and
    the box U) exactly with :func:`project_halfspace_box`, with the same braking fallback, so a
    batch of 10^4 rollouts costs about as much as a few single ones. x0 (N, 4), x_d (N, 2) or
    (N, 4).
    """
    if config.model != "double_integrator":
        raise ConfigError(f"simulate_batch needs model='double_integrator'. Got {config.model!r}")
    dt = config.sample_time_s
    x = np.array(x0, dtype=float)
    h_min = np.asarray(barrier.h(x[:, :2]), dtype=float).copy()
    fallback_steps = np.zeros(len(x), dtype=int)
    for _ in range(int(round(duration_s / dt))):
        nu_d = controller(x, x_d)
        if tie_break is not None:
            nu_d = tie_break(x, nu_d)
        g, r, h = cbf_constraint(barrier, x, config)
        nu, feasible = project_halfspace_box(nu_d, g, r, config.bound)
        fallback = ~feasible | (h < -config.h_tolerance)
        if np.any(fallback):
            nu[fallback] = braking_command(x[fallback, 2:4], config)
            fallback_steps += fallback
        x = step_double_integrator(x, nu, dt)
        np.minimum(h_min, barrier.h(x[:, :2]), out=h_min)
    return BatchResult(h_min, x, fallback_steps)


def plot_reduced_scenario(
    out_path: str | Path,
    goal: tuple[float, float] = (1.1, 0.0),
    start: tuple[float, float] = (0.0, 0.0),
    duration_s: float = 15.0,
    manway: Manway | None = None,
    tie_break: bool = True,
) -> dict[str, float | int | bool | str]:
    """Draw the paper's walk past the manway on the reduced model and return its metrics.

    The base starts at rest at ``start``, the manway (default: centre (0.5, 0) m, 0.381 m along x,
    0.56 m along y) has the paper's h_path (a = 0.19, b = 0.31 m) and h_gait (a = 0.49,
    b = 0.88 m) ellipses; :class:`SaturatedPD` drives to ``goal`` through a :class:`SafetyFilter`
    on h_path, with the :class:`TangentialTieBreak` so that a goal straight behind the manway is
    reached. The figure (PNG, Agg backend) shows the path (red where h_gait < 0, i.e. where the
    gait is the quasi-static crawl), both ellipses, the shaded region h_gait < 0 and the manway.

    Returns min_h_path, min_h_gait, reached (final error < 2 cm), final_error_m,
    time_to_goal_s (NaN if never within 2 cm), crawl_time_s (time with h_gait < 0),
    fallback_steps, out_path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    manway = Manway() if manway is None else manway
    h_path, h_gait = paper_barriers(manway)
    safety_filter = SafetyFilter([h_path])
    shaper = TangentialTieBreak([h_path]) if tie_break else None
    x0 = np.array([start[0], start[1], 0.0, 0.0])
    goal_array = np.asarray(goal, dtype=float)
    rollout = simulate(safety_filter, SaturatedPD(), x0, goal_array, duration_s, shaper)

    p = rollout.x[:, :2]
    error = np.linalg.norm(p - goal_array, axis=-1)
    within = np.flatnonzero(error < REACH_TOLERANCE_M)
    hg = h_gait.h(p)
    dt = safety_filter.config.sample_time_s
    metrics: dict[str, float | int | bool | str] = {
        "min_h_path": float(rollout.h[:, 0].min()),
        "min_h_gait": float(hg.min()),
        "reached": bool(error[-1] < REACH_TOLERANCE_M),
        "final_error_m": float(error[-1]),
        "time_to_goal_s": float(rollout.t_s[within[0]]) if within.size else float("nan"),
        "crawl_time_s": float(dt * np.count_nonzero(hg[:-1] < 0.0)),
        "fallback_steps": rollout.solvers.get("fallback", 0),
        "out_path": str(out_path),
    }

    fig = Figure(figsize=(8.0, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    gait_boundary = h_gait.boundary()
    ax.add_patch(
        Polygon(gait_boundary, closed=True, facecolor="tab:red", alpha=0.12, edgecolor="none")
    )
    ax.plot(*gait_boundary.T, color="tab:red", lw=1.2, label="h_gait = 0 (crawl inside)")
    ax.plot(*h_path.boundary().T, color="tab:blue", lw=1.2, label="h_path = 0 (CBF)")
    ax.add_patch(
        Polygon(manway.vertices(), closed=True, facecolor="gold", edgecolor="k", alpha=0.6)
    )
    # 10 ms segments: sub-millimetre ones would be washed out by antialiasing.
    q = p[np.unique(np.append(np.arange(0, len(p), 10), len(p) - 1))]
    segments = np.stack([q[:-1], q[1:]], axis=1)
    crawl = h_gait.h(0.5 * (q[:-1] + q[1:])) < 0.0
    colours = np.where(crawl[:, None], [[0.8, 0.1, 0.1, 1.0]], [[0.1, 0.3, 0.8, 1.0]])
    ax.add_collection(LineCollection(list(segments), colors=colours, linewidths=2.0, zorder=3))
    ax.plot([], [], color=(0.1, 0.3, 0.8), lw=2, label="base path, trot (h_gait >= 0)")
    ax.plot([], [], color=(0.8, 0.1, 0.1), lw=2, label="base path, crawl (h_gait < 0)")
    ax.plot(*p[0], "ko", label="start")
    ax.plot(*goal_array, "k*", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"Reduced model: min h_path = {metrics['min_h_path']:.4f}, "
        f"final error = {metrics['final_error_m'] * 100:.1f} cm"
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    margin = 0.2
    lo = np.minimum(gait_boundary.min(axis=0), p.min(axis=0)) - margin
    hi = np.maximum(gait_boundary.max(axis=0), p.max(axis=0)) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150, bbox_inches="tight")
    return metrics
