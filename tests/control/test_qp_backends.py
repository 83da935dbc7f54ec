"""The QP backends' contract: every member of ``SOLVERS`` passes the same tests.

The random QPs are built from their solution: pick x*, an active set and multipliers y* of
the right signs, then g = -P x* - K^T y*. The KKT conditions then hold at x*, and P > 0 makes
it the unique minimiser, so the reference needs no solver.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manway.control import WBCConfig, WholeBodyQP
from manway.control.qp import SOLVERS, QpConfig, make_backend
from manway.errors import ConfigError, ManwayError, SolveError
from manway.robot import RobotModel
from manway.types import RobotState

N, N_EQ, N_GENERAL, N_BOX = 12, 3, 10, 5
M = N_EQ + N_GENERAL + N_BOX
BACKENDS = sorted(SOLVERS)


def _structure(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """P > 0 and the pattern of K: dense general rows, then unit rows boxing N_BOX variables."""
    R = rng.standard_normal((N, N))
    P = R @ R.T / N + 0.1 * np.eye(N)
    pattern = np.zeros((M, N), dtype=bool)
    pattern[: N_EQ + N_GENERAL] = True
    pattern[N_EQ + N_GENERAL + np.arange(N_BOX), np.arange(N_BOX)] = True
    return P, pattern


def _instance(
    rng: np.random.Generator, P: np.ndarray, pattern: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x*, g, K, lower, upper) with x* the optimum by construction (see the module docstring)."""
    K = np.where(pattern, rng.standard_normal((M, N)), 0.0)
    K[N_EQ + N_GENERAL :][pattern[N_EQ + N_GENERAL :]] = 1.0
    x = rng.standard_normal(N)
    Kx = K @ x
    # Each inequality: active at its lower bound, at its upper bound, or inactive.
    state = rng.integers(-1, 2, M - N_EQ)
    y = np.zeros(M)
    y[:N_EQ] = rng.standard_normal(N_EQ)
    y[N_EQ:] = state * rng.uniform(0.1, 1.0, M - N_EQ)
    slack = rng.uniform(0.1, 1.0, (2, M))
    lower, upper = Kx - slack[0], Kx + slack[1]
    lower[:N_EQ] = upper[:N_EQ] = Kx[:N_EQ]
    ineq = np.arange(N_EQ, M)
    lower[ineq[state == -1]] = Kx[ineq[state == -1]]
    upper[ineq[state == 1]] = Kx[ineq[state == 1]]
    # Some one-sided rows: the inactive side at infinity.
    one_sided = rng.random(M - N_EQ) < 0.3
    lower[ineq[one_sided & (state >= 0)]] = -np.inf
    upper[ineq[one_sided & (state <= 0)]] = np.inf
    g = -P @ x - K.T @ y
    return x, g, K, lower, upper


def _atol(backend) -> float:
    """Agreement expected with the optimum: ADMM (OSQP) is accurate to about its tolerance
    when polishing misses the active set; the others to well below it."""
    return 1e-6 + 10.0 * backend.eps_abs


def _backend(name: str, rng: np.random.Generator, settings: QpConfig = QpConfig()):
    P, pattern = _structure(rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    return make_backend(name, P, g, K, lower, upper, N_EQ, pattern, settings), P, pattern


@pytest.mark.parametrize("name", BACKENDS)
def test_random_qps_solve_to_their_constructed_optimum(name: str) -> None:
    """One backend, a sequence of instances of one structure (so warm starts are exercised)."""
    rng = np.random.default_rng(0)
    backend, P, pattern = _backend(name, rng)
    for _ in range(20):
        x, g, K, lower, upper = _instance(rng, P, pattern)
        solution = backend.solve(g, K, lower, upper)
        assert solution.solved, solution.status
        np.testing.assert_allclose(solution.x, x, atol=_atol(backend))


@pytest.mark.parametrize("name", BACKENDS)
def test_warm_start_gives_the_same_answer_as_a_cold_one(name: str) -> None:
    """The same instance solved again (warm) and by a fresh backend (cold)."""
    rng = np.random.default_rng(1)
    backend, P, pattern = _backend(name, rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    first = backend.solve(g, K, lower, upper).x.copy()
    again = backend.solve(g, K, lower, upper)
    cold = make_backend(name, P, g, K, lower, upper, N_EQ, pattern, QpConfig())
    fresh = cold.solve(g, K, lower, upper)
    assert again.solved and fresh.solved
    np.testing.assert_allclose(again.x, first, atol=_atol(backend))
    np.testing.assert_allclose(fresh.x, first, atol=_atol(backend))
    np.testing.assert_allclose(first, x, atol=_atol(backend))


@pytest.mark.parametrize("name", BACKENDS)
def test_infeasible_qp_is_failed_and_the_next_one_solves(name: str) -> None:
    """Two box rows on x_0 that cannot both hold; then a feasible instance again."""
    rng = np.random.default_rng(2)
    backend, P, pattern = _backend(name, rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    first_box = N_EQ + N_GENERAL
    bad_lower, bad_upper = lower.copy(), upper.copy()
    bad_lower[first_box], bad_upper[first_box] = x[0] + 1.0, x[0] + 2.0
    K_bad = K.copy()
    K_bad[first_box - 1] = 0.0
    K_bad[first_box - 1, 0] = 1.0
    bad_lower[first_box - 1], bad_upper[first_box - 1] = x[0] - 2.0, x[0] - 1.0
    assert not backend.solve(g, K_bad, bad_lower, bad_upper).solved
    solution = backend.solve(g, K, lower, upper)
    assert solution.solved, solution.status
    np.testing.assert_allclose(solution.x, x, atol=_atol(backend))


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("where", ["g", "K", "lower", "upper"])
def test_nan_in_the_data_is_never_solved(name: str, where: str) -> None:
    rng = np.random.default_rng(3)
    backend, P, pattern = _backend(name, rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    data = {"g": g.copy(), "K": K.copy(), "lower": lower.copy(), "upper": upper.copy()}
    data[where].flat[N_EQ + 1] = np.nan
    assert not backend.solve(**data).solved
    solution = backend.solve(g, K, lower, upper)
    assert solution.solved, solution.status
    np.testing.assert_allclose(solution.x, x, atol=_atol(backend))


@pytest.mark.parametrize("name", BACKENDS)
def test_an_iteration_cap_fails_or_solves_never_a_wrong_answer(name: str) -> None:
    rng = np.random.default_rng(4)
    backend, P, pattern = _backend(name, rng, QpConfig(max_iter=1))
    for _ in range(5):
        x, g, K, lower, upper = _instance(rng, P, pattern)
        solution = backend.solve(g, K, lower, upper)
        if solution.solved:
            np.testing.assert_allclose(solution.x, x, atol=_atol(backend))


@pytest.mark.parametrize("name", BACKENDS)
def test_backend_exceptions_are_wrapped(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """An exception inside the backend: a SolveError at set-up, a failed solution at a tick."""
    rng = np.random.default_rng(5)
    backend, P, pattern = _backend(name, rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)

    def fail(*args: object) -> None:
        raise RuntimeError("backend failure")

    monkeypatch.setattr(SOLVERS[name], "_solve", fail)
    solution = backend.solve(g, K, lower, upper)
    assert not solution.solved and "backend failure" in solution.status
    monkeypatch.setattr(SOLVERS[name], "_setup", fail)
    with pytest.raises(SolveError, match="backend failure"):
        make_backend(name, P, g, K, lower, upper, N_EQ, pattern, QpConfig())


@pytest.mark.parametrize("name", BACKENDS)
def test_set_up_data_of_the_wrong_shape_is_a_config_error(name: str) -> None:
    rng = np.random.default_rng(5)
    P, pattern = _structure(rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    with pytest.raises(ConfigError, match="P must have shape"):
        make_backend(name, P[:-1, :-1], g, K, lower, upper, N_EQ, pattern, QpConfig())
    with pytest.raises(ConfigError, match="upper must have shape"):
        make_backend(name, P, g, K, lower, upper[:-1], N_EQ, pattern, QpConfig())
    with pytest.raises(ConfigError, match="n_eq"):
        make_backend(name, P, g, K, lower, upper, M + 1, pattern, QpConfig())


def test_unknown_backend_and_bad_settings_are_config_errors() -> None:
    rng = np.random.default_rng(6)
    P, pattern = _structure(rng)
    x, g, K, lower, upper = _instance(rng, P, pattern)
    with pytest.raises(ConfigError, match="qp.solver"):
        make_backend("cvxopt", P, g, K, lower, upper, N_EQ, pattern, QpConfig())
    for field, value in (("eps_abs", 0.0), ("eps_rel", -1.0), ("max_iter", 0), ("polish", 1)):
        with pytest.raises(ConfigError, match=field):
            QpConfig(**{field: value})
    assert issubclass(SolveError, ManwayError)


# ------------------------------------------------------------------ the whole-body QP itself
def _moving_state(robot: RobotModel, seed: int) -> RobotState:
    """Near the standing pose with random joint and base velocities."""
    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, robot.standing_q, 0.03 * rng.standard_normal(robot.nv))
    return RobotState(q=q, v=0.3 * rng.standard_normal(robot.nv), t=0.0)


@pytest.mark.parametrize(
    "mask",
    [
        np.array([True, True, True, True, False]),
        np.array([True, False, False, True, False]),
        np.array([True, True, True, False, True]),
    ],
)
def test_every_backend_gives_the_same_whole_body_solution(
    robot: RobotModel, mask: np.ndarray
) -> None:
    """Moving states, swing legs, roller contact: forces and torques agree relative to their
    size across all backends (an entry outside the fixed sparsity pattern would show here)."""
    wbcs = {name: WholeBodyQP(robot, WBCConfig(solver=name)) for name in BACKENDS}
    q_d = pin.integrate(robot.model, robot.standing_q, 0.02 * np.ones(robot.nv))
    for seed in range(5):
        state = _moving_state(robot, 10 + seed)
        results = {
            name: wbc.solve(state, q_d, np.zeros(robot.nv), mask) for name, wbc in wbcs.items()
        }
        assert all(r.ok for r in results.values()), {n: r.reason for n, r in results.items()}
        reference = results["daqp"]
        scale_f = np.linalg.norm(reference.forces_world)
        scale_tau = np.linalg.norm(reference.tau)
        for name, result in results.items():
            force_error = np.linalg.norm(result.forces_world - reference.forces_world)
            tau_error = np.linalg.norm(result.tau - reference.tau)
            # PIQP's sparse KKT solve keeps a regularisation floor that the forces' small cost
            # weights (1e-5) do not dominate: where the friction pyramids bind, its forces end
            # up to 1e-3 off (0.07 N in 85 N) while the other four agree to 1e-8. A pattern
            # error would be off by the size of the entry it drops.
            rel = 1e-3 if name == "piqp_sparse" else 1e-5
            assert force_error <= rel * scale_f, (name, force_error, scale_f)
            assert tau_error <= rel * scale_tau, (name, tau_error, scale_tau)
