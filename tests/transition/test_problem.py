"""Problem construction: validation, structure, the initial guess (fast: no full solve)."""

import numpy as np
import pytest

from manway.errors import ConfigError, ManwayError, SolveError
from manway.robot.description import STANDING_ARM_Q
from manway.robot.names import CONTACT_POINTS
from manway.transition import (
    CostConfig,
    PhaseDurationsConfig,
    PoseConfig,
    SolverConfig,
    TransitionConfig,
    TransitionProblem,
    TransitionSolveError,
    check_solution,
    initial_guess,
    solve,
)
from manway.transition.clearance import mujoco_collisions
from manway.transition.initial_guess import DOWN_WAYPOINTS, keyframes


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mu_plan": 0.9}, "mu_plan"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"support_margin_m": -0.01}, "support_margin_m"),
        ({"limit_margin": 0.6}, "limit_margin"),
        ({"spline_velocity_reserve": 0.5}, "spline_velocity_reserve"),
        ({"roller_touch_gap_m": 0.01}, "roller_touch_gap_m"),
        ({"min_foot_force_n": True}, "min_foot_force_n"),
        ({"min_roller_force_n": -1.0}, "min_roller_force_n"),
        ({"midpoint_clearance_m": float("nan")}, "midpoint_clearance_m"),
    ],
)
def test_bad_config_is_rejected(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        TransitionConfig(**kwargs)


def test_bad_solver_config_and_weights_are_rejected():
    with pytest.raises(ConfigError, match="solver.compile"):
        SolverConfig(compile="O3")
    with pytest.raises(ConfigError, match="solver.max_iter"):
        SolverConfig(max_iter=0)
    with pytest.raises(ConfigError, match="solver.tol"):
        SolverConfig(tol=0.0)
    with pytest.raises(ConfigError, match="weights.tau"):
        CostConfig(tau=-1.0)


def test_colliding_end_pose_is_rejected():
    # The stowed arm under the upper tray: 0.48 m of robot in 0.438 m.
    poses = PoseConfig(lower_arm_q=STANDING_ARM_Q)
    with pytest.raises(ConfigError, match="collides"):
        TransitionProblem("down", TransitionConfig(poses=poses))


@pytest.fixture(scope="module")
def problem():
    # Three iterations: enough to see the progress callback, far from converged.
    solver = SolverConfig(compile="none", max_iter=3)
    return TransitionProblem("down", TransitionConfig(solver=solver))


@pytest.fixture(scope="module")
def guess(problem):
    return initial_guess(problem)


def test_structure(problem):
    assert problem.N == 80
    assert problem.n_w == 81 * (24 + 23 + 15 + 17)
    assert problem.lbg.shape == problem.ubg.shape
    lbw = problem.lbw.reshape(81, -1)
    ubw = problem.ubw.reshape(81, -1)
    np.testing.assert_array_equal(lbw[0, :24], problem.q_start)
    np.testing.assert_array_equal(ubw[-1, 24:47], 0.0)
    f0 = 24 + 23
    roller = f0 + 3 * CONTACT_POINTS.index("roller")
    assert np.all(ubw[:, roller : roller + 2] == 0.0)  # frictionless: no tangential force


def test_keyframes_follow_the_waypoint_table(problem):
    frames = keyframes(problem)
    knots = [f.knot for f in frames]
    assert len(frames) == len(DOWN_WAYPOINTS)
    assert knots == sorted(knots) and 0 < knots[0] and knots[-1] < problem.N
    starts, n_int = problem.schedule.phase_start_knots(), problem.schedule.phase_intervals()
    for w, k in zip(DOWN_WAYPOINTS, knots, strict=True):
        assert starts[w.phase] <= k <= starts[w.phase] + n_int[w.phase]
    # The trunk pitches into the hole and levels out again on the lower tray.
    pitch = [f.base[2] for f in frames]
    assert max(pitch) > 1.0 and pitch[-1] == 0.0


def test_initial_guess_is_static_and_collision_free(problem, guess):
    assert len(guess.static_poses) == problem.N - 1  # every knot but the two fixed ends
    assert all(r["status"] == "Solve_Succeeded" for r in guess.static_poses)
    assert all(r["violation"] < 1e-6 for r in guess.static_poses)
    assert guess.summary()["not_converged_knots"] == []
    assert np.all(guess.w >= problem.lbw) and np.all(guess.w <= problem.ubw)
    q = problem.unpack(guess.w)[0]
    np.testing.assert_array_equal(q, guess.qbar)
    held = np.array([problem.schedule.active(min(k, 79)) for k in range(81)])
    held |= ~np.isnan(problem.targets[:, :, 0])
    assert mujoco_collisions(q, held)["worst_m"] == 0.0


def test_midpoint_rows_are_the_plate_rows_half_way_and_relaxed_in_the_first_stage(problem):
    a, b = problem.row_blocks["midpoint"]
    c0 = problem.row_blocks["clearance"][0]
    rows = [problem.clearance_info[i] for i in problem.midpoint_rows]
    assert {r.kind for r in rows} == {"slab", "edge", "cross"}
    # At rest (v = 0) the half-way pose is the knot's: the distance rows differ by the gaps.
    q = problem.q_start
    x = np.r_[q, np.zeros(problem.n_block - 24), q, np.zeros(23)]
    g = np.array(problem.knot_function()(x, *(s[0] for s in problem.selectors))).ravel()
    gap = problem.config.env_clearance_m - problem.config.midpoint_clearance_m
    for r, (i, row) in enumerate(zip(problem.midpoint_rows, rows, strict=True)):
        if row.kind != "cross" and row.contact is None:
            assert g[a + r] - g[c0 + i] == pytest.approx(gap, abs=1e-12)
    # Bounds: a contact's rows are off on intervals where it is held at either end.
    lbg = problem.lbg_knots[:, a:b]
    held = ~np.isnan(problem.targets[:, :, 0])
    for r, row in enumerate(rows):
        if row.contact is None:
            assert np.all(lbg[:, r] == 0.0)
        else:
            j = CONTACT_POINTS.index(row.contact)
            off = held[:-1, j] | held[1:, j]
            assert np.all(np.isneginf(lbg[off, r])) and np.all(lbg[~off, r] == 0.0)
    # The first stage relaxes exactly the midpoint rows.
    n = problem.lbg_knots.size
    first = problem.lbg_knots_only[:n].reshape(problem.lbg_knots.shape)
    assert np.all(np.isneginf(first[:, a:b]))
    np.testing.assert_array_equal(
        np.delete(first, np.s_[a:b], axis=1), np.delete(problem.lbg_knots, np.s_[a:b], axis=1)
    )
    np.testing.assert_array_equal(problem.lbg_knots_only[n:], problem.lbg[n:])


def test_progress_is_reported_and_an_unconverged_solve_refused(problem):
    calls = []
    solution = solve(problem, progress=calls.append)
    # Two stages (the knots' rows, then all), each reporting its starting point as well as
    # every iteration.
    stages = solution.stats["stages"]
    assert [s["rows"] for s in stages] == ["knots", "all rows"]
    assert solution.stats["iterations"] == sum(s["iterations"] for s in stages)
    expected = [
        (f"transition down ({s['rows']})", i) for s in stages for i in range(1, s["iterations"] + 2)
    ]
    assert [(c.label, c.iteration) for c in calls] == expected
    assert all(c.max_iter == 3 for c in calls)
    assert all(np.isfinite(c.cost) and c.violation >= 0.0 for c in calls)
    assert not solution.stats["success"]
    with pytest.raises(TransitionSolveError, match="Maximum_Iterations_Exceeded") as err:
        check_solution(solution, problem.config)
    assert isinstance(err.value, SolveError) and isinstance(err.value, ManwayError)


def test_warm_start_from_another_grid_is_rejected(problem):
    other = TransitionProblem(
        "down",
        TransitionConfig(
            durations=PhaseDurationsConfig(1.0, 2.0, 1.0, 2.0, 1.0),
            solver=SolverConfig(compile="none"),
        ),
    )
    fake = type("S", (), {"w": np.zeros(other.n_w), "stats": {}, "lam_g": None, "lam_x": None})()
    with pytest.raises(ConfigError, match="warm start"):
        solve(problem, warm_start=fake)
