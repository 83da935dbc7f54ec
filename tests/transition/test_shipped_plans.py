"""The shipped transition plans: current model, converged, physically consistent (fast)."""

import numpy as np
import pytest

from manway.robot.description import MJCF_PATH
from manway.transition import (
    StalePlanError,
    TransitionConfig,
    TransitionGeometry,
    default_plan_path,
    load_default_plan,
    load_plan,
    mjcf_sha256,
    transition_poses,
)
from manway.transition.poses import PoseConfig

from .transition_checks import (
    check_collisions,
    check_contact_forces,
    check_dynamics,
    check_held_contacts,
    check_limits,
    check_rest_and_knots,
    check_support,
    tray_gap,
)

CFG = TransitionConfig()


@pytest.fixture(scope="module", params=["down", "up"])
def plan(request):
    return load_default_plan(request.param)


def test_plan_is_for_the_current_model(plan):
    assert plan.metadata["model"]["mjcf_sha256"] == mjcf_sha256(MJCF_PATH)


def test_a_changed_model_makes_it_stale(plan, tmp_path):
    other = tmp_path / "robot.xml"
    other.write_text(MJCF_PATH.read_text().replace("<mujoco", "<!-- changed -->\n<mujoco", 1))
    with pytest.raises(StalePlanError, match="regenerate"):
        load_plan(default_plan_path(plan.direction), mjcf_path=other)


def test_solver_converged_within_tolerance(plan):
    solver = plan.metadata["solver"]
    assert solver["success"]
    assert solver["violation"]["max"] <= CFG.solver.accept_violation


def test_sampling_and_phases(plan):
    assert plan.dt == pytest.approx(0.001)
    assert plan.t.size == 8001 and plan.t[-1] == pytest.approx(8.0)
    assert plan.knot_t.size == 81
    names = [p["name"] for p in plan.metadata["phases"]]
    assert names == (
        ["a", "r", "a", "f", "a"] if plan.direction == "down" else ["a", "f", "a", "r", "a"]
    )


def test_limits(plan, robot):
    check_limits(plan, robot)


def test_contact_forces(plan):
    check_contact_forces(plan, CFG)


def test_com_in_support_polygon_at_knots(plan, robot):
    check_support(plan, robot, CFG.support_margin_m)


def test_starts_and_ends_at_the_poses_at_rest(plan, robot):
    geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
    q_start, q_end = transition_poses(plan.direction, robot, geometry, PoseConfig())
    check_rest_and_knots(plan, q_start, q_end, robot.model)


def test_dynamics_agree_with_pinocchio(plan, robot):
    check_dynamics(plan, robot)


def test_held_contacts_stay_put(plan, robot):
    check_held_contacts(plan, robot)


def test_no_collision_in_mujoco(plan):
    check_collisions(plan, every=10)


def test_links_keep_clear_of_the_trays_between_knots(plan):
    # The knots keep env_clearance_m between the body's proxies and the trays; a quarter of it
    # is left on every 5th 1 ms sample in MuJoCo's own geometry (a link cutting past an edge
    # between two knots where it is tangent to it is not).
    gap, pair, sample = tray_gap(plan, every=5)
    assert gap >= 0.25 * CFG.env_clearance_m, (pair, sample)


def test_the_roller_carries_weight_while_two_feet_are_up(plan):
    two_feet = plan.knot_active[:, :4].sum(axis=1) == 2
    roller = plan.knot_forces[two_feet, 4, 2]
    assert np.all(roller > 0.0) and roller.max() > 0.3 * 15.24 * 9.81
