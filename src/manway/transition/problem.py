"""The transition NLP (paper Sec. III-A): its CasADi functions, bounds, cost and evaluation."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from manway.errors import ConfigError
from manway.polygon import convex_hull_ccw
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, ROLLER
from manway.transition.clearance import BodyModel, clearance_rows, swept_rows
from manway.transition.compiled import compiled
from manway.transition.config import TransitionConfig
from manway.transition.phases import PhaseSchedule, transition_schedule
from manway.transition.poses import TransitionGeometry, contact_radii, transition_poses
from manway.transition.symbolic import SymbolicRobot

__all__ = ["FORMULATION", "MAX_EDGES", "NC", "TransitionProblem"]

#: The problem's formulation: raised whenever its rows or variables change, so that a cached
#: plan of an older formulation is never taken for one of this (see :func:`~.library.plan_key`).
FORMULATION = 2

#: Contact points (the four feet, then the roller: CONTACT_POINTS' order).
NC = len(CONTACT_POINTS)
#: Edges of the largest support polygon (every contact point a vertex).
MAX_EDGES = NC


class TransitionProblem:
    """The NLP of one transition (``direction`` = ``"down"`` or ``"up"``), built once and solved
    by :func:`~manway.transition.solve.solve`.

    Decision variables w, on knots t_k = k dt, k = 0..N (N = T / dt = 80 by default), one block
    of :attr:`n_block` per knot:

    - q_k (nq = 24, Pinocchio order, free flyer on SE(3)) and v_k (nv = 23) on every knot;
    - F_k, the contact forces on interval k (five 3-vectors in the manway frame: FR, FL, RR, RL,
      roller), scaled by the robot's weight m g; a contact not active on interval k is fixed to
      0, the roller's tangential components always are (it is frictionless);
    - tau_k, the joint torques on interval k (17), scaled by the effort limits.

    The accelerations are a_k = (v_{k+1} - v_k) / dt, so the paper's ``x(t) = [q, qdot, qddot,
    u]`` is (q, v, a(v), tau, F). Constraints g, on every interval k = 0..N-1 and knot k
    (:attr:`row_blocks`):

    - dynamics: q_{k+1} = q_k (+) v_{k+1} dt (semi-implicit Euler on the Lie group) and
      RNEA(q_k, v_k, a_k) - sum_c J_c^T F_c = [0; tau_k];
    - holonomic contacts psi_c = 0: every contact point held at its target (:attr:`targets`)
      on each knot of its stance (feet in 3D, the roller in height only), its velocity zero at
      touch-down;
    - friction cones: a 4-facet pyramid inscribed in the cone of ``mu_plan``, f_z >=
      ``min_foot_force_n``; the roller a normal force >= ``min_roller_force_n`` only;
    - CoM in S_c: the horizontal CoM at least ``support_margin_m`` inside every edge of the
      support polygon of the phase's contacts (the roller included; its vertex moves with it);
    - psi_inq >= 0: collision avoidance, see :mod:`manway.transition.clearance`, on every
      knot, and its distances to the plates and their edges again half-way along every
      interval (``midpoint``);
    - limits q in Q, v in V, tau in U (variable bounds), the roller past the far edge, and
      q_0, v_0 = 0, q_N, v_N = 0 fixed: the poses of :mod:`~manway.transition.poses`.
    """

    def __init__(self, direction: str, config: TransitionConfig = TransitionConfig()) -> None:
        self.direction = direction
        self.config = config
        self.schedule: PhaseSchedule = transition_schedule(direction, config.durations, config.dt_s)
        self.geometry = TransitionGeometry.from_column(config.column, config.tray)
        self.robot = RobotModel(config.mjcf_path)
        self.sym = SymbolicRobot(self.robot.model)
        self.foot_radius, self.roller_radius = contact_radii(config.mjcf_path)
        extend_max = float(self.robot.limits.q_upper[-1])
        self.body = BodyModel.default(self.foot_radius, self.roller_radius, extend_max)
        self.q_start, self.q_end = transition_poses(
            direction, self.robot, self.geometry, config.poses
        )
        self.weight_n = self.robot.total_mass * float(np.linalg.norm(self.sym.gravity))
        self.N = self.schedule.n_intervals
        self._contact_frames = tuple(self.robot.foot_frames) + tuple(self.robot.roller_frames)
        self.targets = self._contact_targets()
        self._build_functions()
        self._build_nlp()

    # ------------------------------------------------------------------ problem data
    def _contact_targets(self) -> np.ndarray:
        """(N+1, 5, 3) manway-frame target of each contact point on each knot (NaN: free)."""
        geo, N = self.geometry, self.N
        targets = np.full((N + 1, NC, 3), np.nan)
        start = self.contact_points_local(self.q_start)
        end = self.contact_points_local(self.q_end)
        for j, name in enumerate(CONTACT_POINTS):
            for k0, k1 in self.schedule.stance_segments(name):
                if name == ROLLER:
                    target = np.array(
                        [geo.far_x + self.config.roller_touch_gap_m, 0.0, self.roller_radius]
                    )
                elif k0 == 0:
                    target = start[j]
                elif k1 == N:
                    target = end[j]
                else:
                    raise ConfigError(
                        f"contact {name} has a stance ({k0}..{k1}) touching neither "
                        f"end of the transition: no target for it"
                    )
                targets[k0 : k1 + 1, j] = target
        return targets

    def contact_points_local(self, q: np.ndarray) -> np.ndarray:
        self.robot.forward(q)
        return self.geometry.to_local(
            np.array([self.robot.data.oMf[f].translation for f in self._contact_frames])
        )

    def _polygon_edges(self, phase: int) -> list[tuple[int, int]]:
        contacts = self.schedule.phases[phase].contacts
        idx = [CONTACT_POINTS.index(c) for c in contacts]
        k0 = self.schedule.phase_start_knots()[phase]
        pts = self.targets[k0, idx, :2]
        hull = convex_hull_ccw(pts)
        return [(idx[hull[i]], idx[hull[(i + 1) % len(hull)]]) for i in range(len(hull))]

    # ------------------------------------------------------------------ symbolic functions
    def _build_functions(self) -> None:
        sym, robot, geo, cfg = self.sym, self.robot, self.geometry, self.config
        nq, nv = sym.nq, sym.nv
        q = ca.SX.sym("q", nq)
        v = ca.SX.sym("v", nv)
        a = ca.SX.sym("a", nv)
        f_scaled = ca.SX.sym("F", 3 * NC)
        r_w = ca.DM(geo.world_rotation())
        o_w = ca.DM(geo.world_origin())
        placements = sym.joint_placements(q)
        sites = [sym.frame_position(placements, f) for f in self._contact_frames]
        sites_local = ca.horzcat(*[r_w.T @ (p - o_w) for p in sites])
        # Forces act at the contact points: one radius below the site (horizontal trays).
        radii = [self.foot_radius] * 4 + [self.roller_radius]
        points = [p - ca.DM([0.0, 0.0, r]) for p, r in zip(sites, radii, strict=True)]
        forces_world = [r_w @ (self.weight_n * f_scaled[3 * j : 3 * j + 3]) for j in range(NC)]
        tau = sym.rnea(q, v, a, self._contact_frames, forces_world, points)
        com_local = r_w.T @ (sym.center_of_mass(placements) - o_w)
        s = ca.SX.sym("s")
        moved = sym.joint_placements(sym.integrate(q, s * v))
        site_vel = ca.substitute(
            ca.jacobian(
                ca.vertcat(*[r_w.T @ sym.frame_position(moved, f) for f in self._contact_frames]), s
            ),
            s,
            0,
        )
        clear, self.clearance_info = clearance_rows(
            sym, robot, self.body, geo, q, cfg.env_clearance_m, cfg.self_clearance_m
        )
        self.n_clear = clear.shape[0]
        # Rows kept half-way along each interval too, with their own gap: the distances to the
        # plates and their edges, which a link can cut past between two knots where it is
        # tangent to them, where it crosses the plate's plane, and to the tray above.
        mid, mid_info = clearance_rows(
            sym, robot, self.body, geo, q, cfg.midpoint_clearance_m, cfg.self_clearance_m
        )
        self.midpoint_rows = [
            i for i, row in enumerate(mid_info) if row.kind in ("slab", "edge", "cross", "ceiling")
        ]
        self.f_clear_mid = ca.Function("clear_mid", [q], [mid[self.midpoint_rows]])
        self.f_dyn = ca.Function("dyn", [q, v, a, f_scaled], [tau])
        self.f_sites = ca.Function("sites", [q], [sites_local])
        self.f_com = ca.Function("com", [q], [com_local])
        self.f_site_vel = ca.Function("site_vel", [q, v], [ca.reshape(site_vel, 3, NC)])
        self.f_clear = ca.Function("clear", [q], [clear])
        q_next = ca.SX.sym("q_next", nq)
        swept, swept_info = swept_rows(sym, robot, self.body, geo, q, q_next, cfg.env_clearance_m)
        self.f_swept = ca.Function("swept", [q, q_next], [swept])
        self.clearance_info = self.clearance_info + swept_info
        self.n_clear += swept.shape[0]
        dq = ca.SX.sym("dq", nv)
        self.f_int = ca.Function("int", [q, dq], [sym.integrate(q, dq)])

    def knot_function(self) -> ca.Function:
        """All rows of interval k as a function of its local variables x_loc = (q_k, v_k, F_k,
        tau_k, q_{k+1}, v_{k+1}) (a contiguous slice of w) and its support-polygon selectors."""
        nq, nv, dt = self.sym.nq, self.sym.nv, self.config.dt_s
        nb = self.n_block
        x = ca.SX.sym("x", nb + nq + nv)
        q0, v0 = x[0:nq], x[nq : nq + nv]
        f = x[nq + nv : nq + nv + 3 * NC]
        tau_n = x[nq + nv + 3 * NC : nb]
        q1, v1 = x[nb : nb + nq], x[nb + nq : nb + nq + nv]
        sel_a = ca.SX.sym("sel_a", MAX_EDGES, NC)
        sel_b = ca.SX.sym("sel_b", MAX_EDGES, NC)
        a = (v1 - v0) / dt
        g_int = q1 - self.f_int(q0, v1 * dt)
        tau = self.f_dyn(q0, v0, a, f)
        g_dyn = ca.vertcat(
            tau[0:6] / self.weight_n, tau[6:] / ca.DM(self.robot.limits.effort) - tau_n
        )
        mu = self.config.mu_plan / math.sqrt(2.0)
        cones = []
        for j in range(4):
            fx, fy, fz = f[3 * j], f[3 * j + 1], f[3 * j + 2]
            cones += [mu * fz - fx, mu * fz + fx, mu * fz - fy, mu * fz + fy]
        sites = self.f_sites(q0)
        com = self.f_com(q0)
        pa = sel_a @ sites[0:2, :].T
        pb = sel_b @ sites[0:2, :].T
        edge = pb - pa
        rel = ca.repmat(com[0:2].T, MAX_EDGES, 1) - pa
        length = ca.sqrt(edge[:, 0] ** 2 + edge[:, 1] ** 2 + 1e-12)
        poly = (edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]) / length
        cpos = ca.reshape(sites, 3 * NC, 1)
        clear = ca.vertcat(self.f_clear(q0), self.f_swept(q0, q1))
        # Half-way along the interval's geodesic (q_k (+) v_{k+1} dt / 2, within a few mm of the
        # 1 ms spline there): an arm swung past an edge it touched on both knots cut 2 cm into it.
        mid = self.f_clear_mid(self.f_int(q0, 0.5 * dt * v1))
        g = ca.vertcat(g_int, g_dyn, ca.vertcat(*cones), poly, cpos, clear, mid)
        self.row_blocks = {}
        offset = 0
        for name, n in (
            ("integration", nq),
            ("dynamics", nv),
            ("cone", 16),
            ("support", MAX_EDGES),
            ("contact", 3 * NC),
            ("clearance", self.n_clear),
            ("midpoint", len(self.midpoint_rows)),
        ):
            self.row_blocks[name] = (offset, offset + n)
            offset += n
        self.n_rows = offset
        return ca.Function("knot", [x, sel_a, sel_b], [g])

    def _touchdown_function(self) -> ca.Function:
        """Velocity of every contact point (manway frame) at the first knot of interval k."""
        nq, nv = self.sym.nq, self.sym.nv
        x = ca.SX.sym("x", self.n_block + nq + nv)
        return ca.Function(
            "touchdown", [x], [ca.reshape(self.f_site_vel(x[0:nq], x[nq : nq + nv]), 3 * NC, 1)]
        )

    # ------------------------------------------------------------------ NLP
    def _build_nlp(self) -> None:
        """IPOPT's functions. The Jacobian and the Lagrangian's Hessian are assembled from
        per-interval derivatives (interval k only touches knots k and k+1), which keeps both
        their construction and their evaluation linear in N."""
        cfg, N, nq, nv = self.config, self.N, self.sym.nq, self.sym.nv
        nb = self.n_block = nq + nv + 3 * NC + (nv - 6)
        n_loc = nb + nq + nv
        self.n_w = (N + 1) * nb
        knot = self.knot_function()
        x = ca.SX.sym("x", n_loc)
        sel_a = ca.SX.sym("sel_a", MAX_EDGES, NC)
        sel_b = ca.SX.sym("sel_b", MAX_EDGES, NC)
        lam = ca.SX.sym("lam", self.n_rows)
        g_sx = knot(x, sel_a, sel_b)
        knot_jac = ca.Function("knot_jac", [x, sel_a, sel_b], [g_sx, ca.jacobian(g_sx, x)])
        knot_hess = ca.Function(
            "knot_hess", [x, sel_a, sel_b, lam], [ca.triu(ca.hessian(ca.dot(lam, g_sx), x)[0])]
        )
        self._touchdown_knots = sorted(
            {
                seg[0]
                for name in CONTACT_POINTS
                for seg in self.schedule.stance_segments(name)
                if seg[0] > 0
            }
        )
        n_td = len(self._touchdown_knots)
        td = self._touchdown_function()
        g_td_sx = td(x)
        lam_td = ca.SX.sym("lam_td", 3 * NC)
        td_jac = ca.Function("td_jac", [x], [g_td_sx, ca.jacobian(g_td_sx, x)])
        td_hess = ca.Function(
            "td_hess", [x, lam_td], [ca.triu(ca.hessian(ca.dot(lam_td, g_td_sx), x)[0])]
        )
        # The NLP's own g (differentiated by CasADi where IPOPT's interface needs it) stays in
        # the virtual machine; the derivatives IPOPT calls every iteration may be compiled.
        knot_jac, knot_hess, td_jac, td_hess = compiled(
            [knot_jac, knot_hess, td_jac, td_hess], cfg.solver.compile
        )
        mode = "serial" if cfg.solver.threads <= 1 else "thread"
        extra = [] if mode == "serial" else [cfg.solver.threads]
        self._map_g = knot.map(N, mode, *extra)
        self._map_jac = knot_jac.map(N, mode, *extra)
        self._map_hess = knot_hess.map(N, mode, *extra)

        w = ca.MX.sym("w", self.n_w)
        n_sel = 2 * MAX_EDGES * NC * N
        p = ca.MX.sym("p", n_sel + nq * (N + 1))
        sa = ca.reshape(p[0 : n_sel // 2], MAX_EDGES, NC * N)
        sb = ca.reshape(p[n_sel // 2 : n_sel], MAX_EDGES, NC * N)
        blocks = ca.reshape(w, nb, N + 1)
        x_loc = ca.vertcat(blocks[:, 0:N], blocks[0 : nq + nv, 1 : N + 1])
        x_td = x_loc[:, self._touchdown_knots]
        g_td = ca.vec(td.map(n_td)(x_td))
        g = ca.vertcat(ca.vec(self._map_g(x_loc, sa, sb)), g_td)
        g_all, j_all = self._map_jac(x_loc, sa, sb)
        g_td2, j_td = td_jac.map(n_td)(x_td)
        rows = []

        def row(block, k, n):
            left = k * nb
            return ca.horzcat(ca.MX(n, left), block, ca.MX(n, self.n_w - left - n_loc))

        for k, jk in enumerate(ca.horzsplit(j_all, n_loc)):
            rows.append(row(jk, k, self.n_rows))
        for k, jk in zip(self._touchdown_knots, ca.horzsplit(j_td, n_loc), strict=True):
            rows.append(row(jk, k, 3 * NC))
        jac = ca.vertcat(*rows)
        lam_f = ca.MX.sym("lam_f")
        n_main = self.n_rows * N
        lam_g = ca.MX.sym("lam_g", n_main + 3 * NC * n_td)
        h_blocks = ca.horzsplit(
            self._map_hess(x_loc, sa, sb, ca.reshape(lam_g[0:n_main], self.n_rows, N)), n_loc
        )
        h_td = ca.horzsplit(
            td_hess.map(n_td)(x_td, ca.reshape(lam_g[n_main:], 3 * NC, n_td)), n_loc
        )
        td_parts = []
        at = 0
        for k, hk in zip(self._touchdown_knots, h_td, strict=True):
            if k * nb > at:
                td_parts.append(ca.MX(k * nb - at, k * nb - at))
            td_parts.append(hk)
            at = k * nb + n_loc
        if self.n_w > at:
            td_parts.append(ca.MX(self.n_w - at, self.n_w - at))
        halves = []
        for parity in (0, 1):
            parts = [ca.MX(parity * nb, parity * nb)] if parity else []
            for k in range(parity, N, 2):
                parts.append(h_blocks[k])
                gap = min(2 * nb - n_loc, self.n_w - (k * nb + n_loc))
                if gap > 0:
                    parts.append(ca.MX(gap, gap))
            half = ca.diagcat(*parts)
            pad = self.n_w - half.shape[0]
            halves.append(ca.diagcat(half, ca.MX(pad, pad)) if pad > 0 else half)
        # Cost: quadratic in w, built in SX.
        w_sx = ca.SX.sym("w", self.n_w)
        qbar = ca.SX.sym("qbar", nq, N + 1)
        cost = self._cost(w_sx, qbar)
        qbar_mx = ca.reshape(p[n_sel:], nq, N + 1)
        cost_fn = ca.Function("cost", [w_sx, qbar], [cost, ca.gradient(cost, w_sx)])
        hess_cost = ca.Function("cost_hess", [w_sx], [ca.triu(ca.hessian(cost, w_sx)[0])])
        h_cost = ca.DM(hess_cost(np.zeros(self.n_w)))
        f, grad = cost_fn(w, qbar_mx)
        hess = lam_f * ca.MX(h_cost) + halves[0] + halves[1] + ca.diagcat(*td_parts)
        self.nlp = {"x": w, "p": p, "f": f, "g": g}
        self.nlp_functions = {
            "grad_f": ca.Function("nlp_grad_f", [w, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function(
                "nlp_jac_g",
                [w, p],
                [ca.vertcat(ca.vec(g_all), ca.vec(g_td2)), jac],
                ["x", "p"],
                ["g", "jac_g_x"],
            ),
            "hess_lag": ca.Function(
                "nlp_hess_l",
                [w, p, lam_f, lam_g],
                [hess],
                ["x", "p", "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            ),
        }
        self._g_fn = ca.Function("g", [w, p], [g])
        self._set_bounds()

    def _cost(self, w: ca.SX, qbar: ca.SX) -> ca.SX:
        """sum_k dt [w_tau |tau_k / effort|^2 + w_acc |W a_k|^2 + w_vel |v_k|^2
        + w_posture |q_k - qbar_k|^2_joints] + sum_k [w_dtau |(tau_{k+1} - tau_k) / effort|^2
        + w_dforce |F_{k+1} - F_k|^2 / (m g)^2] / dt, W = diag(max(1, 1 / v_limit)) and qbar
        the initial guess (:mod:`~manway.transition.initial_guess`)."""
        cfg, N, nq, nv = self.config, self.N, self.sym.nq, self.sym.nv
        wts, dt = cfg.weights, cfg.dt_s
        blocks = ca.reshape(w, self.n_block, N + 1)
        Q = blocks[0:nq, :]
        V = blocks[nq : nq + nv, :]
        Fv = blocks[nq + nv : nq + nv + 3 * NC, 0:N]
        T = blocks[nq + nv + 3 * NC :, 0:N]
        # Accelerations weighted by (1 / velocity limit)^2, at least 1: a slow joint (the lead
        # screw) moves smoothly instead of bang-bang, which the cubic spline would overshoot.
        acc_w = np.ones(nv)
        acc_w[self.robot.actuated_v_index] = np.maximum(1.0, self.robot.limits.velocity**-2.0)
        acc = ca.diag(ca.DM(np.sqrt(acc_w))) @ (V[:, 1:] - V[:, 0:N]) / dt
        cost = dt * (
            wts.tau * ca.sumsqr(T)
            + wts.acc * ca.sumsqr(acc)
            + wts.vel * ca.sumsqr(V)
            + wts.posture * ca.sumsqr(Q[7:, :] - qbar[7:, :])
        )
        cost += (
            wts.dtau * ca.sumsqr(T[:, 1:] - T[:, 0 : N - 1])
            + wts.dforce * ca.sumsqr(Fv[:, 1:] - Fv[:, 0 : N - 1])
        ) / dt
        return cost

    def _set_bounds(self) -> None:
        cfg, N, nq, nv, geo = self.config, self.N, self.sym.nq, self.sym.nv, self.geometry
        lim = self.robot.limits
        inf = np.inf
        nb = self.n_block
        lbw = np.full(((N + 1), nb), -inf)
        ubw = np.full(((N + 1), nb), inf)
        span = lim.q_upper - lim.q_lower
        qi = self.robot.actuated_q_index
        vi = self.robot.actuated_v_index
        # The margin is a reserve for the tracking controller; on the two knots at each end it
        # yields where the start or end pose (fixed by the geometry) sits inside it.
        lbw[:, qi] = lim.q_lower + cfg.limit_margin * span
        ubw[:, qi] = lim.q_upper - cfg.limit_margin * span
        for ks, q_end in (((0, 1), self.q_start), ((N - 1, N), self.q_end)):
            for k in ks:
                lbw[k, qi] = np.minimum(lbw[k, qi], q_end[qi])
                ubw[k, qi] = np.maximum(ubw[k, qi], q_end[qi])
        # Knot velocities are secants; the cubic spline through the knots can exceed them by
        # up to 4/3 (starting from rest into a saturated interval), hence the reserve.
        v_max = (1 - cfg.limit_margin) * lim.velocity / cfg.spline_velocity_reserve
        lbw[:, nq + vi] = -v_max
        ubw[:, nq + vi] = v_max
        f0 = nq + nv
        t0 = f0 + 3 * NC
        lbw[:N, t0:] = -(1 - cfg.limit_margin)
        ubw[:N, t0:] = 1 - cfg.limit_margin
        lbw[N, t0:] = 0.0
        ubw[N, t0:] = 0.0
        min_force = [cfg.min_foot_force_n] * 4 + [cfg.min_roller_force_n]
        for k in range(N + 1):
            active = self.schedule.active(min(k, N - 1))
            for j in range(NC):
                sl = slice(f0 + 3 * j, f0 + 3 * j + 3)
                if not active[j] or k == N:
                    lbw[k, sl] = 0.0
                    ubw[k, sl] = 0.0
                elif CONTACT_POINTS[j] == ROLLER:
                    lbw[k, sl] = [0.0, 0.0, min_force[j] / self.weight_n]
                    ubw[k, sl] = [0.0, 0.0, inf]
                else:
                    lbw[k, f0 + 3 * j + 2] = min_force[j] / self.weight_n
        for k, qk in ((0, self.q_start), (N, self.q_end)):
            lbw[k, 0:nq] = qk
            ubw[k, 0:nq] = qk
            lbw[k, nq : nq + nv] = 0.0
            ubw[k, nq : nq + nv] = 0.0
        self.lbw, self.ubw = lbw.ravel(), ubw.ravel()
        self._check_fixed_ends()

        lbg = np.full((N, self.n_rows), -inf)
        ubg = np.full((N, self.n_rows), inf)
        b = self.row_blocks
        for name in ("integration", "dynamics"):
            lbg[:, slice(*b[name])] = 0.0
            ubg[:, slice(*b[name])] = 0.0
        sel_a = np.zeros((N, MAX_EDGES, NC))
        sel_b = np.zeros((N, MAX_EDGES, NC))
        edges_of_phase = {i: self._polygon_edges(i) for i in range(len(self.schedule.phases))}
        c0 = b["cone"][0]
        s0 = b["support"][0]
        p0 = b["contact"][0]
        k0c = b["clearance"][0]
        k0m = b["midpoint"][0]
        lbg_td = np.full((len(self._touchdown_knots), 3 * NC), -inf)
        ubg_td = np.full((len(self._touchdown_knots), 3 * NC), inf)
        for i, k in enumerate(self._touchdown_knots):
            for j, name in enumerate(CONTACT_POINTS):
                if any(seg[0] == k for seg in self.schedule.stance_segments(name)):
                    first = 3 * j + 2 if name == ROLLER else 3 * j
                    rows = slice(first, 3 * j + 3)
                    lbg_td[i, rows] = 0.0
                    ubg_td[i, rows] = 0.0
        for k in range(N):
            active = self.schedule.active(k)
            for j in range(4):
                if active[j]:
                    lbg[k, c0 + 4 * j : c0 + 4 * j + 4] = 0.0
            for e, (i, jj) in enumerate(edges_of_phase[self.schedule.phase_of_interval(k)]):
                sel_a[k, e, i] = 1.0
                sel_b[k, e, jj] = 1.0
                lbg[k, s0 + e] = cfg.support_margin_m
            for j, name in enumerate(CONTACT_POINTS):
                target = self.targets[k, j]
                if np.isnan(target[0]):
                    continue
                rows = slice(p0 + 3 * j, p0 + 3 * j + 3)
                if name == ROLLER:
                    lbg[k, rows] = [
                        geo.far_x + cfg.roller_edge_gap_m,
                        -0.5 * geo.d_h + 0.15,
                        target[2],
                    ]
                    ubg[k, rows] = [inf, 0.5 * geo.d_h - 0.15, target[2]]
                else:
                    lbg[k, rows] = target
                    ubg[k, rows] = target
            in_stance = self._held(k)
            for r, row in enumerate(self.clearance_info):
                if row.contact is None or row.contact not in in_stance:
                    lbg[k, k0c + r] = 0.0
            # A contact held at either end of the interval is near its own surface in between.
            held = in_stance | self._held(k + 1)
            for r, i in enumerate(self.midpoint_rows):
                contact = self.clearance_info[i].contact
                if contact is None or contact not in held:
                    lbg[k, k0m + r] = 0.0
        self.selectors = (sel_a, sel_b)
        self.lbg_knots, self.ubg_knots = lbg, ubg
        self.lbg = np.r_[lbg.ravel(), lbg_td.ravel()]
        self.ubg = np.r_[ubg.ravel(), ubg_td.ravel()]
        # The first stage of a cold solve (see solve.solve): the midpoint rows relaxed.
        knots_only = lbg.copy()
        knots_only[:, slice(*b["midpoint"])] = -inf
        self.lbg_knots_only = np.r_[knots_only.ravel(), lbg_td.ravel()]

    def _held(self, k: int) -> set[str]:
        """The contact points held at a target on knot ``k``."""
        return {c for j, c in enumerate(CONTACT_POINTS) if not np.isnan(self.targets[k, j, 0])}

    def _check_fixed_ends(self) -> None:
        """The start and end poses must satisfy their own knot's constraints."""
        for name, q in (("start", self.q_start), ("end", self.q_end)):
            values = np.r_[np.array(self.f_clear(q)).ravel(), np.array(self.f_swept(q, q)).ravel()]
            k = 0 if name == "start" else self.N
            stance = self._held(k)
            bad = [
                (float(v), r)
                for v, r in zip(values, self.clearance_info, strict=True)
                if v < -1e-9 and (r.contact is None or r.contact not in stance)
            ]
            if bad:
                value, row = min(bad, key=lambda x: x[0])
                raise ConfigError(
                    f"the {name} pose collides: {row.kind} {row.part} vs "
                    f"{row.obstacle} by {-value:.4f} m; change the PoseConfig"
                )

    # ------------------------------------------------------------------ evaluation
    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Q (N+1, nq), V (N+1, nv), F (N+1, 5, 3) in N in the manway frame, tau (N+1, 17) in
        N m) of a variable vector."""
        nq, nv = self.sym.nq, self.sym.nv
        blocks = np.asarray(w, dtype=float).reshape(self.N + 1, self.n_block)
        f0, t0 = nq + nv, nq + nv + 3 * NC
        forces = blocks[:, f0:t0].reshape(self.N + 1, NC, 3) * self.weight_n
        tau = blocks[:, t0:] * self.robot.limits.effort
        return blocks[:, :nq].copy(), blocks[:, nq:f0].copy(), forces, tau

    def pack(self, q: np.ndarray, v: np.ndarray, forces: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`unpack`."""
        f = np.asarray(forces, dtype=float).reshape(self.N + 1, 3 * NC) / self.weight_n
        t = np.asarray(tau, dtype=float) / self.robot.limits.effort
        return np.hstack([q, v, f, t]).ravel()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """tau_k (N+1, 17) that the rows of interval k ask for, given Q, V and F (manway frame,
        N); tau_N = 0."""
        N, dt = self.N, self.config.dt_s
        tau = np.zeros((N + 1, self.sym.nv - 6))
        for k in range(N):
            a = (v[k + 1] - v[k]) / dt
            full = np.array(self.f_dyn(q[k], v[k], a, forces[k].ravel() / self.weight_n)).ravel()
            tau[k] = full[6:]
        return tau

    def parameters(self, qbar: np.ndarray) -> np.ndarray:
        sel_a, sel_b = self.selectors
        pa = np.concatenate([sel_a[k] for k in range(self.N)], axis=1)
        pb = np.concatenate([sel_b[k] for k in range(self.N)], axis=1)
        return np.concatenate(
            [pa.ravel(order="F"), pb.ravel(order="F"), np.asarray(qbar).T.ravel(order="F")]
        )

    def violation(self, w: np.ndarray, p: np.ndarray) -> dict:
        """Largest violation of each constraint block and of the variable bounds, in physical
        units: m, m/s, N (dynamics base rows), N m (joint rows, bounds on tau), rad (joints)."""
        g = np.array(self._g_fn(w, p)).ravel()
        over_all = np.maximum(self.lbg - g, 0.0) + np.maximum(g - self.ubg, 0.0)
        n_main = self.N * self.n_rows
        over = over_all[:n_main].reshape(self.N, self.n_rows)
        report = {name: float(over[:, a:b].max()) for name, (a, b) in self.row_blocks.items()}
        report["touchdown"] = float(over_all[n_main:].max(initial=0.0))
        d0 = self.row_blocks["dynamics"][0]
        report["dynamics"] = float(
            max(
                over[:, d0 : d0 + 6].max() * self.weight_n,
                (over[:, d0 + 6 : d0 + self.sym.nv] * self.robot.limits.effort).max(),
            )
        )
        scale = np.ones(self.n_block)
        nq, nv = self.sym.nq, self.sym.nv
        scale[nq + nv : nq + nv + 3 * NC] = self.weight_n
        scale[nq + nv + 3 * NC :] = self.robot.limits.effort
        bound = (np.maximum(self.lbw - w, 0.0) + np.maximum(w - self.ubw, 0.0)).reshape(
            self.N + 1, self.n_block
        ) * scale
        report["bounds"] = float(bound.max())
        report["max"] = max(report.values())
        return report

    # ------------------------------------------------------------------ initial guess
