"""Solving the transition problem: IPOPT from the initial guess or a warm start, the check of
its answer, the 1 ms plan, and the plan written to disk."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin

from manway.errors import ConfigError, SolveError
from manway.polygon import convex_hull_ccw, support_margin
from manway.robot import RobotModel
from manway.transition.config import TransitionConfig
from manway.transition.initial_guess import initial_guess
from manway.transition.plan_file import (
    TransitionPlan,
    default_plan_path,
    mjcf_sha256,
    save_plan,
)
from manway.transition.poses import TransitionGeometry
from manway.transition.problem import TransitionProblem
from manway.transition.spline import ConfigurationSpline, interpolate_within_phases, sample_times

__all__ = [
    "SavedPlan",
    "SolveProgress",
    "TransitionSolution",
    "TransitionSolveError",
    "check_solution",
    "main_plan",
    "plan_transition",
    "solve",
    "support_margins",
    "to_plan",
]


class TransitionSolveError(SolveError):
    """IPOPT did not return a plan within the accepted constraint violation."""


@dataclass
class TransitionSolution:
    """The optimiser's result on the knots (Pinocchio conventions, SI units).

    t (N+1,), q (N+1, nq), v (N+1, nv), a (N+1, nv) with a_N = 0, tau (N+1, 17) and forces
    (N+1, 5, 3) (world frame, at the contact points; the values of interval k, the last knot
    repeating interval N-1's), active (N+1, 5) bool, phase (N+1,) phase index per knot/interval,
    held (N+1, 5) whether each contact point is held at a target on each knot, stats: solver
    statistics and constraint-violation report; w, lam_g, lam_x: IPOPT's primal-dual point.
    """

    direction: str
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    forces: np.ndarray
    active: np.ndarray
    phase: np.ndarray
    held: np.ndarray
    stats: dict
    w: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    lam_g: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    lam_x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class SolveProgress:
    """One IPOPT iteration, as a progress callback receives it: ``label`` (``"transition
    down"``), ``iteration`` (from 1) of at most ``max_iter``, the cost, and the largest
    violation of the (scaled) constraint rows."""

    label: str
    iteration: int
    max_iter: int
    cost: float
    violation: float


ProgressFn = Callable[[SolveProgress], None]


class SavedPlan(NamedTuple):
    """A plan and the two files it was written to."""

    plan: TransitionPlan
    npz: Path
    json: Path


class _IterationCallback(ca.Callback):
    """IPOPT's iteration callback: hands each iteration's cost and violation to ``progress``."""

    def __init__(
        self, problem: TransitionProblem, lbg: np.ndarray, label: str, progress: ProgressFn
    ) -> None:
        ca.Callback.__init__(self)
        self._nx, self._ng = problem.n_w, lbg.size
        self._lbg, self._ubg = lbg, problem.ubg
        self._label = label
        self._max_iter = problem.config.solver.max_iter
        self._progress = progress
        self._iteration = 0
        self.construct("progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = float(np.max(np.maximum(self._lbg - g, 0.0) + np.maximum(g - self._ubg, 0.0)))
        self._iteration += 1
        cost = float(arg[ca.nlpsol_out().index("f")])
        self._progress(SolveProgress(self._label, self._iteration, self._max_iter, cost, viol))
        return [0]


def _solver(
    problem: TransitionProblem, warm: bool, lbg: np.ndarray, label: str, progress: ProgressFn | None
) -> tuple[ca.Function, _IterationCallback | None]:
    settings = problem.config.solver
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": settings.max_iter,
        "ipopt.tol": settings.tol,
        "ipopt.constr_viol_tol": settings.constr_viol_tol,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.linear_solver": "mumps",
        # AMD ordering: ~20 % faster factorisations than MUMPS' automatic choice here.
        "ipopt.mumps_pivot_order": 0,
        **problem.nlp_functions,
    }
    if warm:
        opts.update(
            {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": settings.mu_init_warm,
                "ipopt.warm_start_bound_push": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9,
            }
        )
    callback = None
    if progress is not None:
        # Kept alive beside the solver: CasADi holds only a reference to it.
        callback = _IterationCallback(problem, lbg, label, progress)
        opts["iteration_callback"] = callback
    return ca.nlpsol("transition", "ipopt", problem.nlp, opts), callback


def solve(
    problem: TransitionProblem,
    warm_start: TransitionSolution | None = None,
    progress: ProgressFn | None = None,
) -> TransitionSolution:
    """Run IPOPT from the initial guess of :mod:`~manway.transition.initial_guess` (or from
    ``warm_start``'s primal-dual point), calling ``progress`` after every iteration.

    From the initial guess the solve takes two stages: first with the knots' rows alone (the
    midpoint rows relaxed), then with every row, warm-started from the first. The guess's links
    cut past edges between knots; held to the midpoint rows from there, IPOPT wandered (costs
    15x the optimum's) or stopped in a point of local infeasibility. From the knots' optimum the
    second stage moves the few links that cut past an edge (13-45 iterations here).

    Raises:
        ConfigError: ``warm_start`` comes from a problem of another size.
        TransitionSolveError: IPOPT stopped on an error (an unconverged solve is returned, with
            its status: see :func:`check_solution`).
    """
    t0 = time.perf_counter()
    stages: list[dict] = []
    if warm_start is None:
        guess = initial_guess(problem)
        qbar = guess.qbar
        t_guess = time.perf_counter() - t0
        p = problem.parameters(qbar)
        first = _ipopt(problem, guess.w, p, {}, problem.lbg_knots_only, "knots", progress)
        stages.append(first.report)
        w0, lam = first.w, first.lam
    else:
        if warm_start.w.size != problem.n_w:
            raise ConfigError(
                f"warm start has {warm_start.w.size} variables, the problem "
                f"{problem.n_w}: it comes from another configuration"
            )
        w0, qbar = warm_start.w, warm_start.stats["qbar"]
        lam = {"lam_g0": warm_start.lam_g, "lam_x0": warm_start.lam_x}
        t_guess = 0.0
        p = problem.parameters(qbar)
    last = _ipopt(problem, w0, p, lam, problem.lbg, "all rows", progress)
    stages.append(last.report)
    violation = problem.violation(last.w, p)
    report = {
        "status": last.report["status"],
        "success": last.report["success"],
        "iterations": sum(stage["iterations"] for stage in stages),
        "cost": last.report["cost"],
        "stages": stages,
        "wall_time_guess_s": t_guess,
        "wall_time_solve_s": sum(stage["wall_time_s"] for stage in stages),
        "wall_time_total_s": time.perf_counter() - t0,
        "warm_start": warm_start is not None,
        "violation": violation,
        "initial_guess": guess.summary() if warm_start is None else None,
        "qbar": np.asarray(qbar),
        "solver": f"ipopt (casadi {ca.CasadiMeta.version()}), mumps",
    }
    return _solution(problem, last.w, p, report, last.lam["lam_g0"], last.lam["lam_x0"])


class _Stage(NamedTuple):
    """One IPOPT run: its primal point, its multipliers (as a warm start's keywords), and its
    report (status, success, iterations, cost, wall time)."""

    w: np.ndarray
    lam: dict
    report: dict


def _ipopt(
    problem: TransitionProblem,
    w0: np.ndarray,
    p: np.ndarray,
    lam: dict,
    lbg: np.ndarray,
    rows: str,
    progress: ProgressFn | None,
) -> _Stage:
    """IPOPT from ``w0`` (warm when ``lam`` holds multipliers) on the rows' lower bounds
    ``lbg``."""
    label = f"transition {problem.direction} ({rows})"
    solver, _callback = _solver(problem, bool(lam), lbg, label, progress)
    t1 = time.perf_counter()
    try:
        sol = solver(x0=w0, p=p, lbx=problem.lbw, ubx=problem.ubw, lbg=lbg, ubg=problem.ubg, **lam)
    except RuntimeError as exc:
        raise TransitionSolveError(f"{label}: IPOPT failed: {exc}") from None
    stats = solver.stats()
    return _Stage(
        w=np.array(sol["x"]).ravel(),
        lam={
            "lam_g0": np.array(sol["lam_g"]).ravel(),
            "lam_x0": np.array(sol["lam_x"]).ravel(),
        },
        report={
            "rows": rows,
            "status": stats["return_status"],
            "success": bool(stats["success"]),
            "iterations": int(stats["iter_count"]),
            "cost": float(sol["f"]),
            "wall_time_s": time.perf_counter() - t1,
        },
    )


def _solution(
    problem: TransitionProblem,
    w: np.ndarray,
    p: np.ndarray,
    report: dict,
    lam_g: np.ndarray,
    lam_x: np.ndarray,
) -> TransitionSolution:
    N, dt = problem.N, problem.config.dt_s
    Q, V, F_local, tau = problem.unpack(w)
    A = np.zeros_like(V)
    A[:N] = (V[1:] - V[:N]) / dt
    tau[N] = tau[N - 1]
    forces = F_local @ problem.geometry.world_rotation().T
    forces[N] = forces[N - 1]
    active = np.array([problem.schedule.active(min(k, N - 1)) for k in range(N + 1)])
    phase = np.array([problem.schedule.phase_of_interval(min(k, N - 1)) for k in range(N + 1)])
    Q[:, 3:7] /= np.linalg.norm(Q[:, 3:7], axis=1, keepdims=True)
    return TransitionSolution(
        direction=problem.direction,
        t=np.arange(N + 1) * dt,
        q=Q,
        v=V,
        a=A,
        tau=tau,
        forces=forces,
        active=active,
        phase=phase,
        held=~np.isnan(problem.targets[:, :, 0]),
        stats=report,
        w=w,
        lam_g=lam_g,
        lam_x=lam_x,
    )


def to_plan(
    problem: TransitionProblem, solution: TransitionSolution, dt: float = 0.001
) -> TransitionPlan:
    """Resample a solution at ``dt`` (cubic spline of :mod:`~.spline`) with its metadata."""
    model = problem.robot.model
    t = sample_times(solution.t[-1], dt)
    spline = ConfigurationSpline(model, solution.t, solution.q)
    q, v, a = spline.sample(t)
    # A cubic through knots that stop at a joint's limit rings past it by a fraction of a
    # millimetre/milliradian; the samples are clipped to the range and the clip recorded.
    lim = problem.robot.limits
    qi = problem.robot.actuated_q_index
    clipped = np.clip(q[:, qi], lim.q_lower, lim.q_upper)
    max_clip = float(np.max(np.abs(clipped - q[:, qi])))
    q[:, qi] = clipped
    tau = interpolate_within_phases(solution.t, solution.tau, solution.phase, t)
    forces = interpolate_within_phases(solution.t, solution.forces, solution.phase, t)
    k = np.clip(np.floor(t / problem.config.dt_s + 1e-9).astype(int), 0, problem.N - 1)
    active = solution.active[k]
    phase = solution.phase[k]
    forces[~active] = 0.0
    stats = {key: value for key, value in solution.stats.items() if key != "qbar"}
    starts = problem.schedule.phase_start_knots()
    metadata = {
        "geometry": problem.geometry.as_dict(),
        "model": {
            "mjcf": problem.config.mjcf_path.name,
            "mjcf_sha256": mjcf_sha256(problem.config.mjcf_path),
            "nq": model.nq,
            "nv": model.nv,
            "actuated_joints": list(problem.robot.actuated_joints),
            "total_mass_kg": problem.robot.total_mass,
        },
        "phases": [
            {
                "name": ph.name,
                "start_s": starts[i] * problem.config.dt_s,
                "duration_s": ph.duration_s,
                "contacts": list(ph.contacts),
            }
            for i, ph in enumerate(problem.schedule.phases)
        ],
        "solver": stats,
        "config": asdict(problem.config),
        "spline": {
            "method": "clamped cubic spline of q (-) q_0 (pinocchio.difference), "
            "tau and forces linear within a phase",
            "knot_dt_s": problem.config.dt_s,
            "max_range_clip": max_clip,
        },
        "conventions": {
            "q": "pinocchio (x y z, qx qy qz qw, joints)",
            "v": "pinocchio (base linear and angular velocity in the base frame)",
            "forces": "world frame, on the robot, at the contact points",
        },
    }
    return TransitionPlan(
        direction=solution.direction,
        dt=dt,
        t=t,
        q=q,
        v=v,
        a=a,
        tau=tau,
        forces=forces,
        active=active,
        phase=phase,
        knot_t=solution.t,
        knot_q=solution.q,
        knot_v=solution.v,
        knot_a=solution.a,
        knot_tau=solution.tau,
        knot_forces=solution.forces,
        knot_active=solution.active,
        knot_phase=solution.phase,
        knot_held=solution.held,
        metadata=metadata,
    )


def check_solution(solution: TransitionSolution, config: TransitionConfig) -> None:
    """Raise :class:`TransitionSolveError` unless the solve succeeded within tolerance."""
    stats = solution.stats
    worst = stats["violation"]["max"]
    if not stats["success"] or worst > config.solver.accept_violation:
        blocks = {k: f"{v:.2e}" for k, v in stats["violation"].items() if k != "max"}
        raise TransitionSolveError(
            f"transition {solution.direction}: IPOPT returned {stats['status']} after "
            f"{stats['iterations']} iterations; largest violation {worst:.2e} "
            f"(accepted {config.solver.accept_violation:.0e}) by block {blocks}"
        )


def support_margins(
    robot: RobotModel, geometry: TransitionGeometry, q: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """Signed distance (m, > 0 inside) of the horizontal CoM to the support polygon's boundary
    at each configuration of q (K, nq), for contact sets active (K, 5); computed with Pinocchio
    from the contact sites (a check independent of the optimiser's rows)."""
    out = np.empty(len(q))
    frames = tuple(robot.foot_frames) + tuple(robot.roller_frames)
    for i, (qi, act) in enumerate(zip(q, active, strict=True)):
        robot.forward(qi)
        pts = geometry.to_local(np.array([robot.data.oMf[f].translation for f in frames]))[act]
        com = geometry.to_local(pin.centerOfMass(robot.model, robot.data, qi))[:2]
        out[i] = support_margin(com, pts[convex_hull_ccw(pts[:, :2]), :2])
    return out


def plan_transition(
    direction: str,
    config: TransitionConfig = TransitionConfig(),
    progress: ProgressFn | None = None,
    warm_start: TransitionSolution | None = None,
) -> TransitionPlan:
    """Solve the transition problem of ``direction`` and resample it to 1 ms.

    Raises:
        TransitionSolveError: IPOPT failed or the largest constraint violation exceeds
            ``config.solver.accept_violation``.
    """
    problem = TransitionProblem(direction, config)
    solution = solve(problem, warm_start=warm_start, progress=progress)
    check_solution(solution, config)
    return to_plan(problem, solution)


def main_plan(
    direction: str,
    out_path: Path | str | None = None,
    progress: ProgressFn | None = None,
    config: TransitionConfig = TransitionConfig(),
) -> SavedPlan:
    """``manway transition plan --direction down|up [--out PATH]``: plan and save.

    Without ``out_path`` the plan replaces the shipped default (``manway/data``).
    """
    plan = plan_transition(direction, config, progress=progress)
    target = default_plan_path(direction) if out_path is None else Path(out_path)
    npz, meta = save_plan(plan, target)
    return SavedPlan(plan, npz, meta)
