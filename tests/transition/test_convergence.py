"""The optimiser converges for both directions from the default initial guess (about a minute
each: marked slow)."""

import pytest

from manway.transition import TransitionConfig, TransitionProblem, check_solution, solve, to_plan

from .transition_checks import (
    check_collisions,
    check_contact_forces,
    check_dynamics,
    check_limits,
    check_rest_and_knots,
    check_support,
    tray_gap,
)

CFG = TransitionConfig()


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["down", "up"])
def test_converges_and_respects_every_limit(direction, robot):
    problem = TransitionProblem(direction, CFG)
    solution = solve(problem)
    check_solution(solution, CFG)
    assert solution.stats["violation"]["max"] <= 1e-4
    plan = to_plan(problem, solution)
    check_limits(plan, robot)
    check_contact_forces(plan, CFG)
    check_support(plan, robot, CFG.support_margin_m)
    check_rest_and_knots(plan, problem.q_start, problem.q_end, robot.model)
    check_dynamics(plan, robot)
    check_collisions(plan, every=10)
    gap, pair, sample = tray_gap(plan, every=5)
    assert gap >= 0.25 * CFG.env_clearance_m, (pair, sample)
