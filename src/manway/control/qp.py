r"""QP backends behind one interface, set up once and updated in place every tick.

See docs/control.md (Solvers) for the backends and the measurements that chose the default.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import daqp
import numpy as np
import osqp
import piqp
import proxsuite
import scipy.sparse as sp

from manway.errors import ConfigError, ManwayError, SolveError
from manway.validation import boolean, choice, integer, nonnegative, positive

__all__ = ["QpBackend", "QpConfig", "QpSolution", "SOLVERS", "make_backend"]

#: A solution that breaks a bound by more than this, relative to 1 + |bound|, is not solved
#: (every backend's own tolerance is orders of magnitude tighter).
_RESIDUAL_TOLERANCE = 1e-3
_WARM_START = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_COLD_START = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
_PROXQP_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
#: DAQP's constraint types: an equality is an active constraint that may not leave the set.
_DAQP_INEQUALITY, _DAQP_EQUALITY = 0, 5
_DAQP_OPTIMAL = 1
_DAQP_EXITFLAGS = {
    1: "optimal",
    2: "soft optimal",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
}


@dataclass(frozen=True)
class QpConfig:
    """Solver tolerances shared by the backends (validated at construction).

    eps_abs, eps_rel: absolute and relative residual tolerances (each backend's own residual
    definitions; eps_rel = 0 makes them purely absolute; DAQP has no relative one); eps_abs
    None takes the backend's default (``default_eps_abs``); max_iter: iteration cap per solve
    (a solve that hits it counts as failed); polish: OSQP's solution polishing, an active-set
    refinement that makes the result exact to rounding when it identifies the active set.
    """

    eps_abs: float | None = None
    eps_rel: float = 0.0
    max_iter: int = 4000
    polish: bool = True

    def __post_init__(self) -> None:
        if self.eps_abs is not None:
            positive("qp.eps_abs", self.eps_abs)
        nonnegative("qp.eps_rel", self.eps_rel)
        integer("qp.max_iter", self.max_iter, minimum=1)
        boolean("qp.polish", self.polish)


@dataclass(frozen=True)
class QpSolution:
    """x: primal solution (NaN-free only when ``solved``); status: the backend's own word."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int


def _finite(x: np.ndarray) -> bool:
    """No NaN or infinity in ``x``, with one dot product (both propagate into it)."""
    flat = x.ravel()
    return math.isfinite(flat @ flat)


class QpBackend(ABC):
    r"""A QP of fixed size and sparsity pattern, initialised with a representative instance:

    .. math::

        \min_x \tfrac12 x^\top P x + g^\top x \quad \text{s.t.} \quad
        b_l \le K x \le b_u, \qquad b_{l,i} = b_{u,i} \text{ for } i < n_{eq},

    with P constant and g, K, b_l, b_u new every :meth:`solve`, warm-started from the previous
    solution where the solver can be. Infinite bounds are allowed.

    Args:
        P: (n, n) constant symmetric positive definite cost matrix.
        g, K, lower, upper: the first instance (also fixes the solvers' scaling).
        n_eq: number of leading rows of K that are equalities (``lower == upper`` there).
        pattern: (m, n) bool, True where K may be non-zero; entries outside it must stay zero.
        settings: tolerances.

    Raises:
        ConfigError: an array of the wrong shape, or n_eq out of range.
        SolveError: the backend refused the set-up.
    """

    #: Absolute tolerance when the settings leave it to the backend.
    default_eps_abs: ClassVar[float]
    #: Bound magnitude the solver treats as infinite; larger bounds are clipped to it.
    infinity: ClassVar[float] = 1e20

    def __init__(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        n_eq: int,
        pattern: np.ndarray,
        settings: QpConfig,
    ) -> None:
        # Sizes from the vectors, so a wrong matrix is the one named.
        self.n = n = np.shape(g)[0] if np.ndim(g) == 1 else -1
        self.m = m = np.shape(lower)[0] if np.ndim(lower) == 1 else -1
        for key, value, shape in (
            ("P", P, (n, n)),
            ("g", g, (n,)),
            ("K", K, (m, n)),
            ("lower", lower, (m,)),
            ("upper", upper, (m,)),
            ("pattern", pattern, (m, n)),
        ):
            if np.shape(value) != shape or n < 1:
                raise ConfigError(
                    f"QP set-up: {key} must have shape {shape}. Got {np.shape(value)}"
                )
        self.n_eq = integer("qp.n_eq", n_eq, minimum=0)
        if n_eq > m:
            raise ConfigError(f"QP set-up: n_eq must be <= {m} rows. Got {n_eq}")
        self.settings = settings
        self.eps_abs = self.default_eps_abs if settings.eps_abs is None else settings.eps_abs
        self._lower = np.empty(self.m)
        self._upper = np.empty(self.m)
        try:
            self._setup(P, g, K, lower, upper, pattern)
        except ManwayError:
            raise
        except Exception as exc:
            raise SolveError(f"{type(self).__name__} set-up failed: {exc}") from exc

    def solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        """Update the instance in place and solve it, warm-started from the last solution.

        Never raises for the data: NaN in g, K or the bounds, a lower bound above its upper
        one, data the backend refuses, a non-finite result, or an exception inside the backend
        give a failed solution (``solved`` False, the cause in ``status``); the backend is not
        called with NaN data or inverted bounds, so its warm start survives.
        """
        # lower <= upper fails on a NaN bound as on an inverted pair: one test for the usual
        # case, the two causes told apart only when it fails.
        if not ((lower <= upper).all() and _finite(g) and _finite(K)):
            if not (_finite(g) and _finite(K)) or np.isnan(lower).any() or np.isnan(upper).any():
                return QpSolution(np.full(self.n, np.nan), False, "input not finite", 0)
            # Some backends (ProxQP, DAQP) report an inverted bound pair as solved.
            return QpSolution(np.full(self.n, np.nan), False, "infeasible: lower > upper", 0)
        try:
            solution = self._solve(g, K, lower, upper)
        except Exception as exc:
            return QpSolution(np.full(self.n, np.nan), False, f"backend error: {exc}", 0)
        if solution.solved and not _finite(solution.x):
            return QpSolution(solution.x, False, "solution not finite", solution.iterations)
        if solution.solved:
            # A backend that calls an ill-conditioned problem solved can still break a bound by
            # a wide margin (DAQP: torques 27 % over their limit on a non-unit quaternion's
            # dynamics); far past every backend's tolerance, that is a failed solve. The slack
            # is at least the tolerance itself, so the per-row slack is only needed beyond it.
            row = K @ solution.x
            excess = np.maximum(lower - row, row - upper)
            if excess.max() > _RESIDUAL_TOLERANCE:
                slack = _RESIDUAL_TOLERANCE * (1.0 + np.minimum(np.abs(lower), np.abs(upper)))
                if np.any(excess > slack):
                    return QpSolution(solution.x, False, "bounds violated", solution.iterations)
        return solution

    def _clipped(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds with infinities replaced by +-``infinity`` (into reused buffers)."""
        np.maximum(lower, -self.infinity, out=self._lower)
        np.minimum(upper, self.infinity, out=self._upper)
        return self._lower, self._upper

    @abstractmethod
    def _setup(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray,
    ) -> None: ...

    @abstractmethod
    def _solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        """One update and solve on finite data."""


class _CscGather:
    """K's values in a fixed CSC pattern, refreshed by one gather through an index array."""

    def __init__(self, pattern: np.ndarray, K: np.ndarray) -> None:
        m, n = pattern.shape
        # Column-major (CSC) order of the pattern's entries: nonzero of the transpose.
        cols, rows = np.nonzero(pattern.T)
        #: Row of each value.
        self.rows = rows
        self._flat_index = rows * n + cols
        indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=n))))
        self.values = np.empty(rows.size)
        np.take(K, self._flat_index, out=self.values)
        # Explicit zeros are kept: the pattern, not the first instance's values, is the structure.
        self.matrix = sp.csc_matrix((self.values.copy(), rows, indptr), shape=(m, n))
        self.matrix.data = self.values

    def gather(self, K: np.ndarray) -> np.ndarray:
        """The values of K in the pattern's CSC order (``matrix`` sees them too)."""
        np.take(K, self._flat_index, out=self.values)
        return self.values


class _OsqpBackend(QpBackend):
    """OSQP (ADMM) with a fixed CSC pattern, the paper's solver.

    Two settings differ from OSQP's defaults, chosen on closed-loop standing data: no Ruiz
    equilibration (``scaling=0``; the whole-body QP is already well scaled, its updates are
    2.5x cheaper without it, and polishing then recovers the exact solution: with scaling, the
    polish step's regularisation is large against the small input weights and leaves torque
    errors ~1e-3 N m), and a termination check every 5 iterations instead of 25 (warm-started
    ticks converge in about 10). The default tolerance is loose because polishing, not the
    ADMM iterations, makes the solution accurate.
    """

    default_eps_abs = 1e-5

    def _setup(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray,
    ) -> None:
        self._K = _CscGather(pattern, K)
        wrapper = osqp.OSQP()
        wrapper.setup(
            sp.triu(sp.csc_matrix(P), format="csc"),
            g,
            self._K.matrix.copy(),
            *self._clipped(lower, upper),
            eps_abs=self.eps_abs,
            eps_rel=self.settings.eps_rel,
            max_iter=self.settings.max_iter,
            polishing=self.settings.polish,
            scaling=0,
            check_termination=5,
            warm_starting=True,
            verbose=False,
        )
        # The compiled solver behind the Python wrapper: its update/solve calls are the same
        # but skip the wrapper's per-call bookkeeping (~45 us a tick, a tenth of the budget).
        self._solver = wrapper._solver
        self._last_good: tuple[np.ndarray, np.ndarray] | None = None
        self._cold_x = np.zeros(P.shape[0])
        self._cold_y = np.zeros(K.shape[0])

    def _solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        values = self._K.gather(K)
        solver = self._solver
        # A non-zero exit flag is data OSQP refused (lower > upper after clipping): it kept the
        # previous instance, whose solution must not be reported for this one.
        if solver.update_data_vec(g, *self._clipped(lower, upper)) or solver.update_data_mat(
            None, None, values, None
        ):
            return QpSolution(np.full(self.n, np.nan), False, "update rejected the data", 0)
        solver.solve()
        info = solver.info
        if info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            # A warm start far from this tick's solution (a contact switch) can stall ADMM at
            # its iteration cap: retry once from a cold start before reporting a failure.
            solver.warm_start(np.zeros_like(self._cold_x), np.zeros_like(self._cold_y))
            solver.solve()
            info = solver.info
        solution = solver.solution
        solved = info.status_val == osqp.SolverStatus.OSQP_SOLVED
        if solved:
            self._last_good = (solution.x, solution.y)
        elif self._last_good is not None:
            # An infeasibility certificate is a poor start for the next tick.
            solver.warm_start(*self._last_good)
        return QpSolution(x=solution.x, solved=solved, status=info.status, iterations=info.iter)


class _ProxsuiteBackend(QpBackend):
    """ProxQP's dense solver (proximal augmented Lagrangian): K split at n_eq.

    A warm start far from the tick's solution (a jump in the state) can trip ProxQP's
    infeasibility test on a feasible problem; a failed warm-started solve is retried once from
    scratch before it is reported. The default tolerance is tight: the interior directions
    of the whole-body QP (internal contact forces) are weakly penalised, and a residual of
    eps leaves force errors of about eps / w_F; the solve time barely depends on it.
    """

    default_eps_abs = 1e-9

    def _setup(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray,
    ) -> None:
        n_in = self.m - self.n_eq
        self._qp = proxsuite.proxqp.dense.QP(self.n, self.n_eq, n_in)
        s = self._qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.settings.eps_rel
        s.max_iter = self.settings.max_iter
        s.verbose = False
        s.initial_guess = _WARM_START
        e = self.n_eq
        low, up = self._clipped(lower, upper)
        self._qp.init(P, g, K[:e], lower[:e], K[e:], low[e:], up[e:])

    def _solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        e = self.n_eq
        low, up = self._clipped(lower, upper)
        qp = self._qp
        qp.update(g=g, A=K[:e], b=lower[:e], C=K[e:], l=low[e:], u=up[e:])
        qp.solve()
        if qp.results.info.status != _PROXQP_SOLVED:
            qp.settings.initial_guess = _COLD_START
            qp.solve()
            qp.settings.initial_guess = _WARM_START
        info = qp.results.info
        return QpSolution(
            x=qp.results.x.copy(),
            solved=info.status == _PROXQP_SOLVED,
            status=info.status.name,
            iterations=int(info.iter),
        )


class _DaqpBackend(QpBackend):
    """DAQP, a dual active-set solver on the Cholesky factor of P: one workspace, updated.

    The equalities are constraints that never leave the working set. An update that does not
    pass the constraint types keeps the previous solve's working set, which is the warm start;
    a failed solve is retried once from the equalities alone (cold), and the next tick starts
    from there. The result is exact to rounding once the active set is found; ``eps_abs`` is
    the primal feasibility tolerance that decides which constraints are violated.
    """

    default_eps_abs = 1e-6
    #: DAQP's own infinity: rows bounded beyond it are skipped (an inf bound gives a NaN x).
    infinity = 1e30

    def _setup(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray,
    ) -> None:
        self._sense = np.full(self.m, _DAQP_INEQUALITY, dtype=np.int32)
        self._sense[: self.n_eq] = _DAQP_EQUALITY
        self._model = daqp.Model()
        self._model.settings = {
            "primal_tol": self.eps_abs,
            "iter_limit": self.settings.max_iter,
        }
        low, up = self._clipped(lower, upper)
        flag, _ = self._model.setup(P, g, K, up, low, self._sense)
        if flag < 0:
            raise SolveError(f"DAQP set-up: {_DAQP_EXITFLAGS.get(flag, flag)}")

    def _solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        model = self._model
        low, up = self._clipped(lower, upper)
        model.update(f=g, A=K, bupper=up, blower=low)
        x, _, flag, info = model.solve()
        iterations = int(info["iterations"])
        if flag != _DAQP_OPTIMAL:
            model.update(sense=self._sense)
            x, _, flag, info = model.solve()
            iterations += int(info["iterations"])
            if flag != _DAQP_OPTIMAL:
                model.update(sense=self._sense)
        return QpSolution(
            x=x,
            solved=flag == _DAQP_OPTIMAL,
            status=_DAQP_EXITFLAGS.get(flag, str(flag)),
            iterations=iterations,
        )


class _PiqpBackend(QpBackend):
    """PIQP, a proximal interior-point solver, dense (``piqp.DenseSolver``) or sparse.

    Interior-point iterations start from their own central point, so there is no warm start:
    an update reuses the set-up (and the sparse factorisation's symbolic analysis), and every
    solve takes its ~10 iterations whatever the previous tick was. K is split at n_eq. An
    inequality row free on both sides (a swing foot's unused cone faces) is passed as the zero
    row in [-1, 1]: PIQP zeroes such rows itself but prints a warning on every update.
    """

    default_eps_abs = 1e-8
    _dense: ClassVar[bool]

    def _setup(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        pattern: np.ndarray,
    ) -> None:
        e = self.n_eq
        s = self._solver = piqp.DenseSolver() if self._dense else piqp.SparseSolver()
        s.settings.verbose = False
        s.settings.eps_abs = self.eps_abs
        s.settings.eps_rel = self.settings.eps_rel
        s.settings.max_iter = self.settings.max_iter
        self._h_l = np.empty(self.m - e)
        self._h_u = np.empty(self.m - e)
        # Dense: K's blocks in place; sparse: their values in a fixed CSC pattern.
        if self._dense:
            self._A = np.asfortranarray(K[:e])
            self._G = np.asfortranarray(K[e:])
        else:
            self._A_csc = _CscGather(pattern[:e], K[:e])
            self._G_csc = _CscGather(pattern[e:], K[e:])
        A, b, G, h_l, h_u = self._data(K, lower, upper)
        s.setup(sp.csc_matrix(P) if not self._dense else P, g, A, b, G, h_l, h_u)

    def _data(self, K: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple:
        """A, b, G, h_l, h_u of this instance, free inequality rows zeroed in [-1, 1]."""
        e = self.n_eq
        np.copyto(self._h_l, lower[e:])
        np.copyto(self._h_u, upper[e:])
        free = np.isinf(self._h_l) & np.isinf(self._h_u)
        if self._dense:
            self._A[:] = K[:e]
            self._G[:] = K[e:]
            self._G[free] = 0.0
            A, G = self._A, self._G
        else:
            self._A_csc.gather(K[:e])
            self._G_csc.gather(K[e:])[free[self._G_csc.rows]] = 0.0
            A, G = self._A_csc.matrix, self._G_csc.matrix
        self._h_l[free], self._h_u[free] = -1.0, 1.0
        return A, lower[:e], G, self._h_l, self._h_u

    def _solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        A, b, G, h_l, h_u = self._data(K, lower, upper)
        s = self._solver
        s.update(c=g, A=A, b=b, G=G, h_l=h_l, h_u=h_u)
        status = s.solve()
        return QpSolution(
            x=s.result.x.copy(),
            solved=status == piqp.PIQP_SOLVED,
            status=status.name,
            iterations=int(s.result.info.iter),
        )


class _PiqpDenseBackend(_PiqpBackend):
    _dense = True


class _PiqpSparseBackend(_PiqpBackend):
    _dense = False


#: Backends by name.
SOLVERS: dict[str, type[QpBackend]] = {
    "osqp": _OsqpBackend,
    "proxsuite": _ProxsuiteBackend,
    "daqp": _DaqpBackend,
    "piqp": _PiqpDenseBackend,
    "piqp_sparse": _PiqpSparseBackend,
}


def make_backend(
    name: str,
    P: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    n_eq: int,
    pattern: np.ndarray,
    settings: QpConfig,
) -> QpBackend:
    """The backend ``name`` (a key of :data:`SOLVERS`) set up with a first instance.

    Raises:
        ConfigError: ``name`` is not a backend.
        SolveError: the backend refused the set-up.
    """
    choice("qp.solver", name, SOLVERS)
    return SOLVERS[name](P, g, K, lower, upper, n_eq, pattern, settings)
