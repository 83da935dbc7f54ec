r"""QP backends behind one interface, set up once and updated in place every tick.

Every backend solves

.. math::

    \min_x \tfrac12 x^\top P x + g^\top x \quad \text{s.t.} \quad
    b_l \le K x \le b_u, \qquad b_{l,i} = b_{u,i} \text{ for the first } n_{eq}
    \text{ rows,}

with a constant P (the whole-body QP's weights never change) and g, K, b_l, b_u updated each
tick. K is handed over as a dense array whose structurally non-zero entries (``pattern``) are
fixed at set-up, so the OSQP backend keeps one CSC sparsity pattern and only refreshes its
values (one gather through a precomputed index array); the ProxSuite backend uses the dense
``proxqp.dense.QP``, initialised once and updated after. Both warm-start from the previous
tick's solution. Infinite bounds are passed as +-1e20.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import osqp
import proxsuite
import scipy.sparse as sp

__all__ = ["QpBackend", "QpSettings", "QpSolution", "SOLVERS", "make_backend"]

#: Bound magnitude that the backends treat as infinite.
_INFINITY = 1e20
_WARM_START = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_COLD_START = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
_PROXQP_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


@dataclass(frozen=True)
class QpSettings:
    """Solver tolerances shared by the backends.

    eps_abs, eps_rel: absolute and relative residual tolerances (each backend's own residual
    definitions; eps_rel = 0 makes both purely absolute); eps_abs None takes the backend's
    default (``default_eps_abs``); max_iter: iteration cap per solve (a solve that hits it
    counts as failed); polish: OSQP's solution polishing, an active-set refinement that makes
    the result exact to rounding when it identifies the active set.
    """

    eps_abs: float | None = None
    eps_rel: float = 0.0
    max_iter: int = 4000
    polish: bool = True


@dataclass(frozen=True)
class QpSolution:
    """x: primal solution (NaN-free only when ``solved``); status: the backend's own word."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int


class QpBackend(ABC):
    """A QP of fixed size and sparsity pattern, initialised with a representative instance.

    Args:
        P: (n, n) constant symmetric positive semi-definite cost matrix.
        g, K, lower, upper: the first instance (also fixes the solvers' scaling).
        n_eq: number of leading rows of K that are equalities (``lower == upper`` there).
        pattern: (m, n) bool, True where K may be non-zero; entries outside it must stay zero.
        settings: tolerances.
    """

    #: Absolute tolerance when the settings leave it to the backend.
    default_eps_abs: ClassVar[float]

    def __init__(
        self,
        P: np.ndarray,
        g: np.ndarray,
        K: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        n_eq: int,
        pattern: np.ndarray,
        settings: QpSettings,
    ) -> None:
        self.n = P.shape[0]
        self.m = K.shape[0]
        self.n_eq = n_eq
        self.settings = settings
        self.eps_abs = self.default_eps_abs if settings.eps_abs is None else settings.eps_abs
        self._lower = np.empty(self.m)
        self._upper = np.empty(self.m)
        self._setup(P, g, K, lower, upper, pattern)

    def _clipped(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds with infinities replaced by +-_INFINITY (into reused buffers)."""
        np.maximum(lower, -_INFINITY, out=self._lower)
        np.minimum(upper, _INFINITY, out=self._upper)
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
    def solve(
        self, g: np.ndarray, K: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> QpSolution:
        """Update the instance in place and solve it, warm-started from the last solution."""


class _OsqpBackend(QpBackend):
    """OSQP with a fixed CSC pattern.

    Two settings differ from OSQP's defaults, chosen on closed-loop standing data: no Ruiz
    equilibration (``scaling=0``; the whole-body QP is already well scaled, its updates are
    2.5x cheaper without it, and polishing then recovers the exact solution: with scaling, the
    polish step's regularisation is large against the small input weights and leaves torque
    errors ~1e-3 N m), and a termination check every 5 iterations instead of 25 (warm-started
    ticks converge in about 10). The default tolerance is loose because polishing, not the
    ADMM iterations, makes the solution accurate.
    """

    default_eps_abs = 1e-5

    def _setup(self, P, g, K, lower, upper, pattern) -> None:
        # Column-major (CSC) order of the pattern's entries: nonzero of the transpose.
        cols, rows = np.nonzero(pattern.T)
        self._flat_index = rows * self.n + cols
        indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=self.n))))
        self._values = np.empty(rows.size)
        np.take(K, self._flat_index, out=self._values)
        # Explicit zeros are kept: the pattern, not the first instance's values, is the structure.
        K_csc = sp.csc_matrix((self._values.copy(), rows, indptr), shape=(self.m, self.n))
        wrapper = osqp.OSQP()
        wrapper.setup(
            sp.triu(sp.csc_matrix(P), format="csc"),
            g,
            K_csc,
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

    def solve(self, g, K, lower, upper) -> QpSolution:
        np.take(K, self._flat_index, out=self._values)
        solver = self._solver
        solver.update_data_vec(g, *self._clipped(lower, upper))
        solver.update_data_mat(None, None, self._values, None)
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
    """ProxQP's dense solver: equalities and inequalities given separately, K split at n_eq.

    A warm start far from the tick's solution (a jump in the state) can trip ProxQP's
    infeasibility test on a feasible problem; a failed warm-started solve is retried once from
    scratch before it is reported. The default tolerance is tight: the interior directions
    of the whole-body QP (internal contact forces) are weakly penalised, and a residual of
    eps leaves force errors of about eps / w_F; the solve time barely depends on it.
    """

    default_eps_abs = 1e-9

    def _setup(self, P, g, K, lower, upper, pattern) -> None:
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

    def solve(self, g, K, lower, upper) -> QpSolution:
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


#: Backends by name.
SOLVERS: dict[str, type[QpBackend]] = {"osqp": _OsqpBackend, "proxsuite": _ProxsuiteBackend}


def make_backend(
    name: str,
    P: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    n_eq: int,
    pattern: np.ndarray,
    settings: QpSettings,
) -> QpBackend:
    """The backend ``name`` (a key of :data:`SOLVERS`) set up with a first instance."""
    return SOLVERS[name](P, g, K, lower, upper, n_eq, pattern, settings)
