"""The initial guess of the transition problem: waypoints, keyframes, knot targets, static poses.

Every knot gets a statically balanced pose (v = a = 0) meeting that knot's rows near soft
targets: the trunk pose and the free contact points interpolated between keyframes, the
keyframes placed by the waypoint table :data:`DOWN_WAYPOINTS`. The poses are also the posture
reference qbar of the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin

from manway.robot.names import CONTACT_POINTS, ROLLER
from manway.transition.problem import MAX_EDGES, NC, TransitionProblem

__all__ = [
    "DOWN_WAYPOINTS",
    "InitialGuess",
    "Keyframe",
    "Offset",
    "PointTarget",
    "Waypoint",
    "initial_guess",
    "keyframes",
    "knot_targets",
]

#: Knots over which the initial guess pulls the arm to an end pose's arm.
_ARM_BLEND_KNOTS = 6
#: Weight of that pull on the end's knot (it fades linearly to 0 over _ARM_BLEND_KNOTS).
_ARM_WEIGHT = 20.0
#: Weight of a free contact point's target (m^-2), against 10 on the trunk's.
_POINT_WEIGHT = 20.0


class Offset(NamedTuple):
    """A manway-frame coordinate ``reference + offset_m``. References: ``start`` / ``end``, the
    trunk's x in the upper / lower pose; ``near`` / ``far``, the manway's edges (x);
    ``upper`` / ``lower``, the trunk's height in the upper / lower pose; ``tray``, the upper
    tray's top (z = 0)."""

    reference: str
    offset_m: float


class PointTarget(NamedTuple):
    """A soft target (x, z) for ``part``: ``front`` / ``rear`` (both feet of the pair) or
    ``roller``."""

    part: str
    x: Offset
    z_m: float


class Waypoint(NamedTuple):
    """One row of the waypoint table, going ``down``: at ``fraction`` of phase ``phase`` the trunk
    is near (x, z) with ``pitch_rad``, and ``point`` (if any) near its target."""

    phase: int
    fraction: float
    x: Offset
    z: Offset
    pitch_rad: float
    point: PointTarget | None = None


#: The way around the plate, going down (run backwards, phase by phase, going up): the front
#: feet lifted over the near edge before they move down, the trunk pitched into the hole, the
#: rear feet lifted and swung under the plate, then the roller lifted past the far edge.
DOWN_WAYPOINTS: tuple[Waypoint, ...] = (
    Waypoint(1, 0.0, Offset("start", -0.03), Offset("upper", -0.01), 0.05),
    Waypoint(
        1,
        0.33,
        Offset("near", -0.08),
        Offset("tray", 0.19),
        0.35,
        PointTarget("front", Offset("near", 0.02), 0.08),
    ),
    Waypoint(
        1,
        0.67,
        Offset("near", 0.0),
        Offset("tray", 0.10),
        0.7,
        PointTarget("front", Offset("near", 0.08), -0.2),
    ),
    Waypoint(2, 0.0, Offset("near", 0.10), Offset("tray", -0.03), 1.0),
    Waypoint(3, 0.0, Offset("near", 0.13), Offset("tray", -0.08), 1.1),
    Waypoint(
        3,
        0.15,
        Offset("near", 0.16),
        Offset("tray", -0.10),
        1.0,
        PointTarget("rear", Offset("near", -0.12), 0.10),
    ),
    Waypoint(
        3,
        0.33,
        Offset("near", 0.19),
        Offset("tray", -0.13),
        0.8,
        PointTarget("rear", Offset("near", 0.10), -0.02),
    ),
    Waypoint(
        3,
        0.67,
        Offset("near", 0.26),
        Offset("tray", -0.21),
        0.5,
        PointTarget("rear", Offset("near", 0.08), -0.30),
    ),
    Waypoint(
        3,
        0.85,
        Offset("near", 0.10),
        Offset("tray", -0.21),
        0.2,
        PointTarget("rear", Offset("near", -0.05), -0.40),
    ),
    Waypoint(4, 0.0, Offset("end", 0.0), Offset("lower", 0.0), 0.05),
    Waypoint(
        4,
        0.3,
        Offset("end", 0.0),
        Offset("lower", 0.0),
        0.0,
        PointTarget("roller", Offset("far", -0.10), 0.10),
    ),
    Waypoint(
        4,
        0.6,
        Offset("end", 0.0),
        Offset("lower", 0.0),
        0.0,
        PointTarget("roller", Offset("far", -0.08), -0.15),
    ),
)


@dataclass(frozen=True)
class Keyframe:
    """Soft targets at ``knot``: the trunk (manway-frame x, z, pitch), free contact points
    (``front``/``rear`` feet, a contact point's name or ``roller`` -> (x, z)) and the arm
    joints, pulled with ``arm_weight``."""

    knot: int
    base: tuple[float, float, float]
    feet: dict = field(default_factory=dict)
    arm: tuple[float, ...] | None = None
    arm_weight: float = 1.0


@dataclass(frozen=True)
class InitialGuess:
    """w (the problem's variable vector, within its bounds), qbar (N+1, nq) the static poses,
    and each static solve's report (knot, status, iterations, violation)."""

    w: np.ndarray
    qbar: np.ndarray
    static_poses: tuple[dict, ...]

    def summary(self) -> dict:
        """The static solves in numbers (recorded with the plan)."""
        report = self.static_poses
        return {
            "static_poses": len(report),
            "not_converged_knots": [r["knot"] for r in report if r["status"] != "Solve_Succeeded"],
            "max_violation": max((r["violation"] for r in report), default=0.0),
            "iterations": sum(r["iterations"] for r in report),
        }


def _references(problem: TransitionProblem) -> dict[str, float]:
    geo, pc = problem.geometry, problem.config.poses
    near, low = geo.near_x, geo.lower_z
    return {
        "start": near - pc.front_gap_m - 0.5 * pc.upper_stance_m,
        "end": near + pc.lower_front_m - 0.5 * pc.lower_stance_m,
        "near": near,
        "far": geo.far_x,
        "upper": pc.upper_height_m,
        "lower": low + pc.lower_height_m,
        "tray": 0.0,
    }


def keyframes(problem: TransitionProblem) -> list[Keyframe]:
    """The waypoints of :data:`DOWN_WAYPOINTS` as keyframes of ``problem`` (reversed, phase by
    phase, going up); a waypoint's knot is its phase's start + round(fraction x its knots)."""
    ref = _references(problem)
    starts = problem.schedule.phase_start_knots()
    n_int = problem.schedule.phase_intervals()
    last = len(n_int) - 1
    rows = [(w.phase, w.fraction, w) for w in DOWN_WAYPOINTS]
    if problem.direction == "up":
        rows = [(last - phase, 1.0 - frac, w) for phase, frac, w in reversed(rows)]
    frames = []
    for phase, frac, w in rows:
        knot = starts[phase] + int(round(frac * n_int[phase]))
        base = (ref[w.x.reference] + w.x.offset_m, ref[w.z.reference] + w.z.offset_m, w.pitch_rad)
        feet = {}
        if w.point is not None:
            feet[w.point.part] = (ref[w.point.x.reference] + w.point.x.offset_m, w.point.z_m)
        frames.append(Keyframe(knot, base, feet))
    return frames


def _static_solver(
    problem: TransitionProblem,
) -> tuple[tuple[ca.Function, ca.Function], np.ndarray]:
    """One parametric IPOPT problem for every keyframe: a statically balanced pose (v = a =
    0) meeting a knot's rows, near soft targets."""
    nq, nv = problem.sym.nq, problem.sym.nv
    q = ca.SX.sym("q", nq)
    f = ca.SX.sym("F", 3 * NC)
    tau_n = ca.SX.sym("tau", nv - 6)
    sel_a = ca.SX.sym("sel_a", MAX_EDGES, NC)
    sel_b = ca.SX.sym("sel_b", MAX_EDGES, NC)
    base_t = ca.SX.sym("base_t", 7)
    feet_t = ca.SX.sym("feet_t", 3, NC)
    feet_w = ca.SX.sym("feet_w", NC)
    arm_t = ca.SX.sym("arm_t", 5)
    arm_w = ca.SX.sym("arm_w")
    q_prev = ca.SX.sym("q_prev", nq)
    zero = ca.DM.zeros(nv)
    g_all = problem.knot_function()(ca.vertcat(q, zero, f, tau_n, q, zero), sel_a, sel_b)
    b = problem.row_blocks
    # At rest the midpoint rows repeat the knot's with a smaller gap: redundant, and IPOPT
    # stalls on their degenerate multipliers.
    mid = range(*b["midpoint"])
    keep = [i for i in range(b["dynamics"][0], problem.n_rows) if i not in mid]
    sites = problem.f_sites(q)
    arm_idx = problem.robot.actuated_q_index[12:]
    cost = (
        10.0 * ca.sumsqr(q[0:3] - base_t[0:3])
        + 10.0 * (1.0 - ca.dot(q[3:7], base_t[3:7]) ** 2)
        + ca.dot(feet_w, ca.sum1((sites - feet_t) ** 2).T)
        + arm_w * ca.sumsqr(q[arm_idx.tolist()] - arm_t)
        + 0.05 * ca.sumsqr(q[7:] - q_prev[7:])
        + 0.1 * ca.sumsqr(f)
    )
    params = ca.vertcat(
        ca.vec(sel_a), ca.vec(sel_b), base_t, ca.vec(feet_t), feet_w, arm_t, arm_w, q_prev
    )
    g = ca.vertcat(g_all[keep], ca.sumsqr(q[3:7]) - 1.0)
    nlp = {"x": ca.vertcat(q, f, tau_n), "f": cost, "g": g, "p": params}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.max_iter": 150,
        "ipopt.tol": 1e-6,
        "ipopt.sb": "yes",
    }
    # Each pose starts from its neighbour's primal-dual solution (a small change).
    warm = {
        **opts,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-4,
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
    }
    return (
        ca.nlpsol("static", "ipopt", nlp, opts),
        ca.nlpsol("static_warm", "ipopt", nlp, warm),
    ), np.array(keep)


def _static_pose(
    problem: TransitionProblem,
    solvers: tuple[ca.Function, ca.Function],
    keep: np.ndarray,
    kf: Keyframe,
    q_init: np.ndarray,
    f_init: np.ndarray,
    duals: tuple[np.ndarray, np.ndarray] | None,
    report: list[dict],
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The static pose nearest ``kf``'s soft targets from ``q_init`` (and the previous pose's
    duals), its contact forces (N), its duals; its solver report appended to ``report``."""
    nq, nv = problem.sym.nq, problem.sym.nv
    k = min(kf.knot, problem.N - 1)
    geo = problem.geometry
    lbg = np.r_[problem.lbg_knots[k, keep], 0.0]
    ubg = np.r_[problem.ubg_knots[k, keep], 0.0]
    lbw = problem.lbw.reshape(problem.N + 1, problem.n_block)[k]
    ubw = problem.ubw.reshape(problem.N + 1, problem.n_block)[k]
    lbx = np.r_[lbw[:nq], lbw[nq + nv :]]
    ubx = np.r_[ubw[:nq], ubw[nq + nv :]]
    lbx[:7], ubx[:7] = -np.inf, np.inf
    x, z, pitch = kf.base
    c, s = math.cos(pitch), math.sin(pitch)
    r_pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    base_t = np.r_[
        geo.to_world(np.array([x, 0.0, z])),
        pin.Quaternion(geo.world_rotation() @ r_pitch).coeffs(),
    ]
    feet_t = np.zeros((3, NC))
    feet_w = np.zeros(NC)
    half = problem.config.poses.foot_half_width_m
    groups = {"front": ("FR", "FL"), "rear": ("RR", "RL")} | {c: (c,) for c in CONTACT_POINTS}
    for group, (fx, fz) in kf.feet.items():
        for name in groups[group]:
            j = CONTACT_POINTS.index(name)
            y = 0.0 if name == ROLLER else (-half if name in ("FR", "RR") else half)
            feet_t[:, j] = [fx, y, fz]
            feet_w[j] = _POINT_WEIGHT
    arm_t = np.zeros(5) if kf.arm is None else np.asarray(kf.arm)
    arm_w = 0.0 if kf.arm is None else kf.arm_weight
    sel_a, sel_b = problem.selectors
    p = np.r_[
        sel_a[k].ravel(order="F"),
        sel_b[k].ravel(order="F"),
        base_t,
        feet_t.ravel(order="F"),
        feet_w,
        arm_t,
        arm_w,
        q_init,
    ]
    x0 = np.clip(np.r_[q_init, f_init / problem.weight_n, np.zeros(nv - 6)], lbx, ubx)
    if duals is None:
        solver = solvers[0]
        sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    else:
        solver = solvers[1]
        sol = solver(
            x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=duals[0], lam_g0=duals[1]
        )
    xs = np.array(sol["x"]).ravel()
    q = xs[:nq].copy()
    q[3:7] /= np.linalg.norm(q[3:7])
    gval = np.array(sol["g"]).ravel()
    viol = float(np.max(np.maximum(lbg - gval, 0) + np.maximum(gval - ubg, 0)))
    report.append(
        {
            "knot": kf.knot,
            "status": solver.stats()["return_status"],
            "iterations": solver.stats()["iter_count"],
            "violation": viol,
        }
    )
    duals = (np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel())
    return q, xs[nq : nq + 3 * NC] * problem.weight_n, duals


def knot_targets(problem: TransitionProblem, frames: list[Keyframe]) -> list[Keyframe]:
    """Soft targets on every knot: the trunk pose interpolated between the keyframes (and the
    start/end poses), every free contact point between its anchors (where it last stood or
    will stand, and the keyframes' targets for it)."""
    N = problem.N
    geo = problem.geometry

    def base_of(q):
        x, _, z = geo.to_local(q[0:3])
        r = geo.world_rotation().T @ pin.Quaternion(q[3:7]).toRotationMatrix()
        return (x, z, math.atan2(r[0, 2], r[0, 0]))

    bases = (
        [(0, base_of(problem.q_start))]
        + [(f.knot, f.base) for f in frames]
        + [(N, base_of(problem.q_end))]
    )
    start_pts = problem.contact_points_local(problem.q_start)
    end_pts = problem.contact_points_local(problem.q_end)
    anchors: dict[str, list[tuple[int, tuple[float, float]]]] = {}
    groups = {"FR": "front", "FL": "front", "RR": "rear", "RL": "rear", ROLLER: ROLLER}
    for j, name in enumerate(CONTACT_POINTS):
        pts = [(0, (start_pts[j, 0], start_pts[j, 2])), (N, (end_pts[j, 0], end_pts[j, 2]))]
        for k0, k1 in problem.schedule.stance_segments(name):
            for k in (k0, k1):
                pts.append((k, (problem.targets[k, j, 0], problem.targets[k, j, 2])))
        for f in frames:
            if groups[name] in f.feet:
                pts.append((f.knot, f.feet[groups[name]]))
        anchors[name] = sorted(set(pts))

    def interp(points, k):
        ks = [p[0] for p in points]
        i = max(0, min(np.searchsorted(ks, k, side="right") - 1, len(points) - 2))
        (k0, v0), (k1, v1) = points[i], points[i + 1]
        s = 0.0 if k1 == k0 else min(max((k - k0) / (k1 - k0), 0.0), 1.0)
        return tuple((1 - s) * np.asarray(v0) + s * np.asarray(v1))

    # Near each end the arm is also pulled, in joint space, to the end pose's arm: the
    # roller's position alone leaves the arm free to fold another way.
    arm_idx = problem.robot.actuated_q_index[12:]
    out = []
    for k in range(N + 1):
        feet = {}
        for j, name in enumerate(CONTACT_POINTS):
            if np.isnan(problem.targets[k, j, 0]):
                feet[name] = interp(anchors[name], k)
        arm, weight = None, 1.0
        for k_end, q_end in ((0, problem.q_start), (N, problem.q_end)):
            steps = abs(k - k_end)
            if steps < _ARM_BLEND_KNOTS:
                arm = tuple(q_end[arm_idx])
                weight = _ARM_WEIGHT * (1.0 - steps / _ARM_BLEND_KNOTS)
        out.append(Keyframe(k, interp(bases, k), feet, arm, weight))
    return out


def initial_guess(problem: TransitionProblem) -> InitialGuess:
    """A statically balanced pose on every knot, found by a chain of small static solves (each
    from its neighbour) that follows the soft targets of :func:`knot_targets` from the
    upper-tray end (the start going down, the end going up).

    v_{k+1} = (q_{k+1} (-) q_k) / dt, so the guess meets the integration rows; the forces are
    the static ones, torques from the rows' inverse dynamics.
    """
    report: list[dict] = []
    solver, keep = _static_solver(problem)
    targets = knot_targets(problem, keyframes(problem))
    N, nq, nv = problem.N, problem.sym.nq, problem.sym.nv
    order = range(N + 1) if problem.direction == "down" else range(N, -1, -1)
    first = problem.q_start if problem.direction == "down" else problem.q_end
    Q = np.zeros((N + 1, nq))
    Fw = np.zeros((N + 1, NC, 3))
    q_prev, f_prev, duals = first, np.zeros(3 * NC), None
    for k in order:
        if k in (0, N):
            q = problem.q_start if k == 0 else problem.q_end
            active = np.array(problem.schedule.active(min(k, N - 1)))
            f: np.ndarray = np.zeros((NC, 3))
            f[active, 2] = problem.weight_n / active.sum()
            f = f.ravel()
        else:
            q, f, duals = _static_pose(
                problem, solver, keep, targets[k], q_prev, f_prev, duals, report
            )
        Q[k], Fw[k] = q, f.reshape(NC, 3)
        q_prev, f_prev = q, f
    V = np.zeros((N + 1, nv))
    for k in range(N - 1):
        V[k + 1] = pin.difference(problem.robot.model, Q[k], Q[k + 1]) / problem.config.dt_s
    Fw[N] = 0.0
    tau = problem.inverse_dynamics(Q, V, Fw)
    w0 = np.clip(problem.pack(Q, V, Fw, tau), problem.lbw, problem.ubw)
    return InitialGuess(w=w0, qbar=Q, static_poses=tuple(report))
