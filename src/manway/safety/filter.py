"""CBF safety filter of the reduced-order model: argmin ||nu_d - nu||^2 s.t. CBF rows, nu in U.

The paper's filter (its eq. CBF_QP) asks for dh/dt(x_phi, nu) >= -alpha(h(x_phi)). Here h depends
on the base position p only, and the reduced model is one of:

* ``"double_integrator"`` (the paper's eq. 4, the default): x_phi = (p, v) in R^4, nu = dv/dt in
  m/s^2. Then dh/dt = grad h . v does not contain nu (relative degree 2), so the paper's first-order
  inequality cannot be imposed through nu. We use its second-order (exponential / high-order CBF)
  form: with psi_1 = dh/dt + l_1 h, ask dpsi_1/dt + l_2 psi_1 >= 0, i.e.

      d^2h/dt^2 + k_1 dh/dt + k_0 h >= 0,      k_1 = l_1 + l_2,  k_0 = l_1 l_2,  l_1, l_2 > 0,
      d^2h/dt^2 = v^T H v + grad h . nu       (H = d^2h/dp^2, constant: 2 A for the ellipse).

  This is the paper's inequality applied twice with alpha(s) = l s: once to h (giving psi_1) and
  once to psi_1. The set {h >= 0} n {psi_1 >= 0} is forward invariant; a state is *recoverable*
  when it starts there (h >= 0 and grad h . v + l_1 h >= 0).
* ``"single_integrator"``: x_phi = p, nu = dp/dt in m/s (a velocity command for the gait). The
  paper's inequality then is exactly grad h . nu >= -alpha h with alpha(s) = alpha s.

Each barrier gives one linear row g . nu >= r. The rows also carry a sampled-data correction for
a zero-order hold of period T (``sample_time_s``): see :func:`cbf_constraint` and
``docs/safety.md``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import numpy as np
import osqp
import scipy.sparse as sp

from manway.errors import ConfigError
from manway.safety.barrier import Barrier
from manway.validation import boolean, choice, finite_array, positive

__all__ = [
    "FilterInfo",
    "SafetyFilter",
    "SafetyFilterConfig",
    "braking_command",
    "cbf_constraint",
    "project_halfspace_box",
]

MODELS = ("double_integrator", "single_integrator")
#: A float, or an array for batched evaluation.
_Num = float | np.ndarray
#: A barrier row counts as satisfied (and as active) within this residual, in the row's units.
_FEAS_TOL = 1e-9


def _per_axis(key: str, value: object) -> tuple[float, float]:
    """One positive number for both axes, or two, as a 2-tuple; ConfigError naming ``key``."""
    if isinstance(value, tuple | list | np.ndarray):
        axes = finite_array(key, value, (2,))
        return positive(f"{key}[0]", axes[0]), positive(f"{key}[1]", axes[1])
    bound = positive(key, value)
    return bound, bound


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Parameters of :class:`SafetyFilter`, validated on construction (``ConfigError``).

    Attributes:
        model: ``"double_integrator"`` (nu in m/s^2) or ``"single_integrator"`` (nu in m/s).
        accel_bound_mps2: u_max per axis of the box U = {|nu_i| <= u_max_i} of the double
            integrator, m/s^2: two numbers, or one for both axes (stored as a 2-tuple). 2 m/s^2
            is about 0.2 g, well inside what a trotting A1 base follows.
        speed_bound_mps: the same box for the velocity-commanded single integrator, m/s.
        poles_per_s: (l_1, l_2), 1/s, of the double integrator's HOCBF; k_1 = l_1 + l_2,
            k_0 = l_1 l_2.
        alpha: 1/s, slope of the linear class-K function of the single integrator.
        sample_time_s: T, the zero-order-hold period the command is held for (1 kHz loop).
        brake_time_s: time constant of the braking fallback nu = -v / brake_time_s (scaled
            into U).
        h_tolerance: states with some h < -h_tolerance are "outside_safe_set" (fallback); a small
            tolerance keeps round-off from switching the filter off at the boundary.
        osqp_eps: absolute and relative tolerance of OSQP (the solution is also polished).
        closed_form: try the exact closed form before OSQP (False: always OSQP, to compare the
            two or time them).
    """

    model: str = "double_integrator"
    accel_bound_mps2: tuple[float, float] | float = 2.0
    speed_bound_mps: tuple[float, float] | float = 0.5
    poles_per_s: tuple[float, float] = (3.0, 3.0)
    alpha: float = 2.0
    sample_time_s: float = 1e-3
    brake_time_s: float = 0.1
    h_tolerance: float = 1e-6
    osqp_eps: float = 1e-9
    closed_form: bool = True

    def __post_init__(self) -> None:
        choice("safety_filter.model", self.model, MODELS)
        for name in ("accel_bound_mps2", "speed_bound_mps"):
            object.__setattr__(self, name, _per_axis(f"safety_filter.{name}", getattr(self, name)))
        if not isinstance(self.poles_per_s, tuple | list) or len(self.poles_per_s) != 2:
            raise ConfigError(
                f"safety_filter.poles_per_s must be two numbers (l1, l2). Got {self.poles_per_s!r}"
            )
        object.__setattr__(
            self, "poles_per_s", _per_axis("safety_filter.poles_per_s", self.poles_per_s)
        )
        boolean("safety_filter.closed_form", self.closed_form)
        for name in ("alpha", "sample_time_s", "brake_time_s", "h_tolerance", "osqp_eps"):
            object.__setattr__(self, name, positive(f"safety_filter.{name}", getattr(self, name)))
        # The discrete-time arguments of docs/safety.md need the rates well below 1/T.
        fastest = max(self.poles_per_s) if self.model == "double_integrator" else self.alpha
        if fastest * self.sample_time_s >= 1.0:
            raise ConfigError(
                "safety_filter: the CBF rate times sample_time_s must be < 1 "
                f"(got {fastest!r} 1/s x {self.sample_time_s!r} s)"
            )

    @cached_property
    def bound(self) -> np.ndarray:
        """u_max of the model's box U as a read-only (2,) array (m/s^2 or m/s)."""
        raw = self.accel_bound_mps2 if self.model == "double_integrator" else self.speed_bound_mps
        bound = np.array(raw)
        bound.setflags(write=False)
        return bound

    @property
    def k1(self) -> float:
        """k_1 = l_1 + l_2, 1/s."""
        return self.poles_per_s[0] + self.poles_per_s[1]

    @property
    def k0(self) -> float:
        """k_0 = l_1 l_2, 1/s^2."""
        return self.poles_per_s[0] * self.poles_per_s[1]

    @property
    def max_approach_speed_mps(self) -> float:
        """min_i u_max_i / l_1, m/s: the braking-feasibility speed of the double integrator.

        For a convex barrier (the ellipse: v^T H v >= 0) and a state with h >= 0 and
        psi_1 = grad h . v + l_1 h >= 0 whose speed towards the barrier is at most this, the
        row g . nu >= r has a solution in U: r / |grad h| <= k_1 s - k_0 h / |grad h| <= l_1 s
        (s the approach speed, s <= l_1 h / |grad h| by psi_1 >= 0), and U holds nu with
        grad h . nu >= min_i u_max_i |grad h|. The desired controller's speed limit should not
        exceed it (``docs/safety.md``).
        """
        return float(np.min(self.accel_bound_mps2)) / self.poles_per_s[0]

    @property
    def state_dim(self) -> int:
        """4 for (p, v) of the double integrator, 2 for p of the single integrator."""
        return 4 if self.model == "double_integrator" else 2


def _margin_scale(barrier: Barrier, config: SafetyFilterConfig) -> float:
    """mu |u_max|^2 with mu = max(0, -lambda_min(H)): an upper bound of -nu^T H nu over U (zero
    for a convex h such as the ellipse, 2 |u_max|^2 / R^2 for the circle)."""
    mu = max(0.0, -float(np.linalg.eigvalsh(barrier.hessian)[0]))
    return mu * float(config.bound @ config.bound)


def cbf_constraint(
    barrier: Barrier, x: np.ndarray, config: SafetyFilterConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The barrier's row g . nu >= r at state x (shape (n,) or a batch (N, n)), and h.

    Double integrator (x = (p, v), T = sample_time_s, H = Hessian of h, mu = max(0, -lambda_min H)):

        g = grad h(p) + (3/2) T H v
        r = -v^T H v - k_1 grad h . v - k_0 h + (T^2 / 2) mu |u_max|^2

    Single integrator (x = p): g = grad h(p), r = -alpha h + (T / 2) mu |u_max|^2.

    Without the T terms these are the continuous-time conditions of the module docstring. With
    nu held for T, the (3/2) T H v term makes g . nu + v^T H v the mean of d^2h/dt^2 over the
    step (up to (T^2 / 2) nu^T H nu), so the condition holds on average over the step rather than
    only at its start; the mu terms bound the nu^T H nu parts a concave h (the circle) loses.
    Returns (g (..., 2), r (...), h (...)).
    """
    x = np.asarray(x, dtype=float)
    p = x[..., :2]
    h = barrier.h(p)
    grad = barrier.grad(p)
    vx: _Num = 0.0
    vy: _Num = 0.0
    if config.model == "double_integrator":
        vx, vy = x[..., 2], x[..., 3]
    H = _hessian_entries(barrier)
    gx, gy, r = _row(
        h, grad[..., 0], grad[..., 1], vx, vy, H, config, _margin_scale(barrier, config)
    )
    return np.stack([gx, gy], axis=-1), np.asarray(r), np.asarray(h)


def _hessian_entries(barrier: Barrier) -> tuple[float, float, float]:
    H = np.asarray(barrier.hessian, dtype=float)
    return float(H[0, 0]), float(H[0, 1]), float(H[1, 1])


def _row(
    h: _Num,
    gx: _Num,
    gy: _Num,
    vx: _Num,
    vy: _Num,
    H: tuple[float, float, float],
    config: SafetyFilterConfig,
    margin_scale: float,
) -> tuple[_Num, _Num, _Num]:
    """The row of :func:`cbf_constraint` from components; works on floats and on arrays alike,
    so the per-call filter (floats, fast) and the batched rollouts (arrays) share one formula."""
    T = config.sample_time_s
    if config.model == "single_integrator":
        return gx, gy, -config.alpha * h + 0.5 * T * margin_scale
    h00, h01, h11 = H
    hvx = h00 * vx + h01 * vy
    hvy = h01 * vx + h11 * vy
    r = (
        -(vx * hvx + vy * hvy)
        - config.k1 * (gx * vx + gy * vy)
        - config.k0 * h
        + 0.5 * T * T * margin_scale
    )
    return gx + 1.5 * T * hvx, gy + 1.5 * T * hvy, r


def braking_command(v: np.ndarray, config: SafetyFilterConfig) -> np.ndarray:
    """The double integrator's fallback nu = -v / brake_time_s, scaled uniformly (not clipped per
    axis, so that the base stops along a straight line) into U; v (..., 2) m/s -> m/s^2.

    Finite for every finite v: where -v / brake_time_s overflows, nu = -v / max_i(|v_i| / u_max_i)
    (the strongest braking in U) is computed from v / max_i |v_i|, which cannot overflow.
    """
    v = np.asarray(v, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        nu = -v / config.brake_time_s
        over = np.max(np.abs(nu) / config.bound, axis=-1, keepdims=True)
        braking = nu / np.maximum(over, 1.0)
        overflow = ~np.all(np.isfinite(braking), axis=-1, keepdims=True)
        if np.any(overflow & np.all(np.isfinite(v), axis=-1, keepdims=True)):
            largest = np.max(np.abs(v), axis=-1, keepdims=True)
            unit = v / np.where(largest > 0.0, largest, 1.0)
            strongest = -unit / np.max(np.abs(unit) / config.bound, axis=-1, keepdims=True)
            braking = np.where(overflow, strongest, braking)
    return braking


def project_halfspace_box(
    nu_d: np.ndarray, g: np.ndarray, r: np.ndarray, bound: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact argmin ||nu - nu_d||^2 s.t. g . nu >= r and |nu_i| <= bound_i, batched over (N, 2).

    One barrier and the box in closed form: if clip(nu_d) satisfies the row it is the answer;
    otherwise the row is active at the optimum (convexity), and the optimum is the projection of
    nu_d onto the line g . nu = r, clamped to the segment of that line inside the box. Returns
    (nu (N, 2), feasible (N,)); where infeasible, nu is clip(nu_d) (the caller decides).
    """
    nu_d = np.atleast_2d(nu_d)
    g = np.atleast_2d(g)
    r = np.atleast_1d(r)
    ux, uy = bound[0], bound[1]
    cx, cy = np.clip(nu_d[:, 0], -ux, ux), np.clip(nu_d[:, 1], -uy, uy)
    gx, gy = g[:, 0], g[:, 1]
    clip_ok = gx * cx + gy * cy >= r
    norm = np.hypot(gx, gy)
    safe_norm = np.where(norm > 0.0, norm, 1.0)
    nx, ny = gx / safe_norm, gy / safe_norm
    # The line: base + t d with base the point of the line nearest the origin, d along the line.
    base_x, base_y = nx * r / safe_norm, ny * r / safe_norm
    dx, dy = -ny, nx
    t0 = (nu_d[:, 0] - base_x) * dx + (nu_d[:, 1] - base_y) * dy
    lo = np.full_like(t0, -np.inf)
    hi = np.full_like(t0, np.inf)
    axis_ok = np.ones_like(clip_ok)
    for base, d, u in ((base_x, dx, ux), (base_y, dy, uy)):
        moving = np.abs(d) > 1e-12
        d_safe = np.where(moving, d, 1.0)
        t1, t2 = (-u - base) / d_safe, (u - base) / d_safe
        lo = np.where(moving, np.maximum(lo, np.minimum(t1, t2)), lo)
        hi = np.where(moving, np.minimum(hi, np.maximum(t1, t2)), hi)
        axis_ok &= moving | (np.abs(base) <= u)
    line_ok = (norm > 0.0) & axis_ok & (lo <= hi)
    t = np.clip(t0, lo, hi)
    on_line = ~clip_ok & line_ok
    nu = np.stack(
        [np.where(on_line, base_x + t * dx, cx), np.where(on_line, base_y + t * dy, cy)], axis=-1
    )
    return nu, clip_ok | line_ok


@dataclass(frozen=True, eq=False)
class FilterInfo:
    """What one filter call did.

    Attributes:
        solver: ``"closed_form"``, ``"osqp"`` or ``"fallback"``.
        status: ``"ok"``, or why the fallback was used: ``"invalid_state"``,
            ``"invalid_command"``, ``"outside_safe_set"`` (some h < 0), ``"inbound_too_fast"``
            (some psi_1 = h_dot + l_1 h < 0: outside the set the HOCBF keeps invariant),
            ``"infeasible"`` (the needed deceleration is beyond the input bound),
            ``"solver_error"``. Only ``"ok"`` carries the CBF's guarantee.
        active: indices of the barriers whose row g . nu >= r is active at nu_safe.
        active_box: axes (0 = x, 1 = y) where nu_safe is at the bound of U.
        h: h_i(x) of each barrier (NaN when the state is invalid).
        modified: whether nu_safe differs from nu_d.
    """

    solver: str
    status: str
    active: tuple[int, ...]
    active_box: tuple[int, ...]
    h: np.ndarray
    modified: bool


class SafetyFilter:
    """nu_safe, info = filter(x, nu_d): the paper's CBF-QP with any number of barriers and a box U.

    argmin_nu ||nu_d - nu||^2  s.t.  g_i . nu >= r_i (one row per barrier, :func:`cbf_constraint`),
    |nu_j| <= u_max_j.

    Solvers: the exact closed form nu = nu_d + max(0, r_i - g_i . nu_d) / |g_i|^2 g_i (or
    clip(nu_d) when no row binds) whenever its result lies in U and satisfies every row; it then
    is the QP's unique optimum, since it solves a relaxation and is feasible. Otherwise OSQP, set up
    once here with a fixed sparsity pattern and updated in place (q, l, Ax) and warm started on
    every call. An empty barrier list is allowed: the filter then only projects nu_d onto U.

    A call never raises. Invalid x or nu_d (shape, NaN, inf), a state with some h < -h_tolerance,
    an infeasible QP or a solver failure returns the fallback: the braking command
    nu = -v / brake_time_s, scaled (not clipped per axis, so it stays along -v) into U, for the
    double integrator; nu = 0 for the single integrator; nu = 0 if the state itself is invalid.
    """

    def __init__(
        self, barriers: Sequence[Barrier], config: SafetyFilterConfig | None = None
    ) -> None:
        """Validate the barriers (``ConfigError``) and set up the OSQP workspace once.

        Args:
            barriers: any number of :class:`~manway.safety.barrier.Barrier` (none: pass-through
                up to the box).
            config: the parameters; ``None`` for :class:`SafetyFilterConfig`'s defaults.
        """
        if config is None:
            config = SafetyFilterConfig()
        if not isinstance(config, SafetyFilterConfig):
            raise ConfigError(f"safety_filter.config must be a SafetyFilterConfig. Got {config!r}")
        self.config = config
        try:
            self.barriers = tuple(barriers)
        except TypeError as exc:
            raise ConfigError(
                f"safety_filter.barriers must be a sequence of barriers. Got {barriers!r}"
            ) from exc
        for i, barrier in enumerate(self.barriers):
            if not isinstance(barrier, Barrier):
                raise ConfigError(
                    f"safety_filter.barriers[{i}] must have h, grad, hessian and boundary. "
                    f"Got {barrier!r}"
                )
        self._bound = config.bound
        self._ux, self._uy = (float(b) for b in self._bound)
        # Per-barrier constants of the rows, fixed for quadratic barriers.
        self._consts = tuple((_hessian_entries(b), _margin_scale(b, config)) for b in self.barriers)
        self._double = config.model == "double_integrator"
        self._setup_osqp()

    def _setup_osqp(self) -> None:
        m = len(self.barriers)
        # Rows 0-1: the box; rows 2..m+1: one per barrier. Column j of the CSC matrix holds the
        # box entry of row j, then entry j of every barrier row: the pattern never changes, only
        # the values (Ax), so OSQP's symbolic factorisation is done once.
        indices = np.concatenate([[0], np.arange(2, m + 2), [1], np.arange(2, m + 2)])
        indptr = np.array([0, m + 1, 2 * m + 2])
        A = sp.csc_matrix((np.ones(2 * m + 2), indices, indptr), shape=(m + 2, 2))
        self._lower = np.concatenate([-self._bound, np.zeros(m)])
        upper = np.concatenate([self._bound, np.full(m, np.inf)])
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.csc_matrix(np.eye(2)),
            np.zeros(2),
            A,
            self._lower,
            upper,
            verbose=False,
            eps_abs=self.config.osqp_eps,
            eps_rel=self.config.osqp_eps,
            polishing=True,
            warm_starting=True,
            max_iter=10_000,
        )
        self._Ax = np.ones(2 * m + 2)
        self._last_nu = np.zeros(2)

    def brake(self, x: np.ndarray) -> np.ndarray:
        """The fallback command at a valid state x: :func:`braking_command` of its velocity for
        the double integrator, 0 for the single integrator."""
        if not self._double:
            return np.zeros(2)
        return braking_command(np.asarray(x, dtype=float)[2:4], self.config)

    def _fallback(
        self, x: np.ndarray | None, status: str, h: list[float]
    ) -> tuple[np.ndarray, FilterInfo]:
        nu = np.zeros(2) if x is None else self.brake(x)
        self._last_nu = nu
        nux, nuy = float(nu[0]), float(nu[1])
        info = FilterInfo("fallback", status, (), self._box_axes(nux, nuy), np.array(h), True)
        return nu, info

    def _box_axes(self, nux: float, nuy: float) -> tuple[int, ...]:
        tol = 1.0 - 1e-9
        return tuple(
            j for j, (n, u) in enumerate(((nux, self._ux), (nuy, self._uy))) if abs(n) >= u * tol
        )

    def __call__(self, x: np.ndarray, nu_d: np.ndarray) -> tuple[np.ndarray, FilterInfo]:
        """Filter the desired command nu_d (2,) at state x ((4,) = (p, v) or (2,) = p).

        Returns nu_safe (2,) in U and a :class:`FilterInfo`. Never raises.
        """
        # Overflow on absurd (finite) inputs must end in the fallback, not in a warning turned
        # into an exception by the caller's numpy error settings.
        with np.errstate(all="ignore"):
            return self._filter(x, nu_d)

    def _filter(self, x: np.ndarray, nu_d: np.ndarray) -> tuple[np.ndarray, FilterInfo]:
        # Scalar Python arithmetic below: for a handful of 2-vectors it is several times faster
        # than numpy's per-call overhead, and this runs at 1 kHz.
        m = len(self.barriers)
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            return self._fallback(None, "invalid_state", [math.nan] * m)
        xs = x.tolist() if x.shape == (self.config.state_dim,) else None
        if xs is None or not all(map(math.isfinite, xs)):
            return self._fallback(None, "invalid_state", [math.nan] * m)
        vx, vy = (xs[2], xs[3]) if self._double else (0.0, 0.0)
        p = x[:2]
        rows: list[tuple[float, float, float]] = []
        h = []
        grads = []
        for barrier, (H, margin) in zip(self.barriers, self._consts, strict=True):
            hi = float(barrier.h(p))
            gx, gy = barrier.grad(p).tolist()
            grads.append((gx, gy))
            # On floats _row returns floats: the casts only tell the type checker.
            g0, g1, r = _row(hi, gx, gy, vx, vy, H, self.config, margin)
            rows.append((cast(float, g0), cast(float, g1), cast(float, r)))
            h.append(hi)
        if not all(map(math.isfinite, itertools.chain.from_iterable(rows))):
            return self._fallback(x, "invalid_state", h)
        try:
            nu_d = np.asarray(nu_d, dtype=float)
        except (TypeError, ValueError):
            return self._fallback(x, "invalid_command", h)
        nd = nu_d.tolist() if nu_d.shape == (2,) else None
        if nd is None or not all(map(math.isfinite, nd)):
            return self._fallback(x, "invalid_command", h)
        if m and not min(h) >= -self.config.h_tolerance:  # also catches a NaN h
            return self._fallback(x, "outside_safe_set", h)
        if self._double and m:
            # psi_1 = h_dot + l_1 h < 0: the state has left C_1 n C_2, the set the HOCBF keeps
            # invariant (moving into the barrier faster than l_1 h allows); no input can then
            # be certified, so the filter brakes and says so.
            l1 = self.config.poles_per_s[0]
            if min(g[0] * vx + g[1] * vy + l1 * hi for g, hi in zip(grads, h, strict=True)) < (
                -self.config.h_tolerance
            ):
                return self._fallback(x, "inbound_too_fast", h)

        solution = self._closed_form(nd[0], nd[1], rows) if self.config.closed_form else None
        solver = "closed_form"
        if solution is None:
            solution, status = self._osqp(nu_d, rows)
            if status != "ok":
                return self._fallback(x, status, h)
            solver = "osqp"
        nux, nuy = solution
        nu = np.array(solution)
        self._last_nu = nu
        active = tuple(
            i for i, (gx, gy, r) in enumerate(rows) if gx * nux + gy * nuy - r <= _tol(r)
        )
        modified = nux != nd[0] or nuy != nd[1]
        info = FilterInfo(solver, "ok", active, self._box_axes(nux, nuy), np.array(h), modified)
        return nu, info

    def _feasible(self, nux: float, nuy: float, rows: list[tuple[float, float, float]]) -> bool:
        return (
            abs(nux) <= self._ux
            and abs(nuy) <= self._uy
            and all(gx * nux + gy * nuy - r >= -_tol(r) for gx, gy, r in rows)
        )

    def _closed_form(
        self, ndx: float, ndy: float, rows: list[tuple[float, float, float]]
    ) -> tuple[float, float] | None:
        """The QP's optimum if a one-row (or box-only) relaxation already gives it, else None."""
        cx = min(max(ndx, -self._ux), self._ux)
        cy = min(max(ndy, -self._uy), self._uy)
        if self._feasible(cx, cy, rows):
            return cx, cy
        for gx, gy, r in rows:
            slack = r - (gx * ndx + gy * ndy)
            gg = gx * gx + gy * gy
            if slack > 0.0 and gg > 0.0:
                candidate = (ndx + slack / gg * gx, ndy + slack / gg * gy)
                if self._feasible(*candidate, rows):
                    return candidate
        return None

    def _osqp(
        self, nu_d: np.ndarray, rows: list[tuple[float, float, float]]
    ) -> tuple[tuple[float, float], str]:
        m = len(rows)
        G = np.array(rows, dtype=float).reshape(m, 3)
        self._Ax[1 : m + 1] = G[:, 0]
        self._Ax[m + 2 :] = G[:, 1]
        self._lower[2:] = G[:, 2]
        self._solver.update(q=-nu_d, l=self._lower, Ax=self._Ax)
        self._solver.warm_start(x=self._last_nu)
        result = self._solver.solve(raise_error=False)
        status = result.info.status_val
        if status in (
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
        ):
            return (0.0, 0.0), "infeasible"
        nux, nuy = (float(c) for c in result.x)
        nux = min(max(nux, -self._ux), self._ux)
        nuy = min(max(nuy, -self._uy), self._uy)
        # "Solved inaccurate" is accepted only if it satisfies every row to 1e-6 (relative).
        solved = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        accurate = all(gx * nux + gy * nuy - r >= -1e3 * _tol(r) for gx, gy, r in rows)
        if not (solved and math.isfinite(nux) and math.isfinite(nuy) and accurate):
            return (0.0, 0.0), "solver_error"
        return (nux, nuy), "ok"


def _tol(r: float) -> float:
    """Feasibility tolerance of a row with right-hand side r (relative above |r| = 1)."""
    return _FEAS_TOL * (1.0 + abs(r))
