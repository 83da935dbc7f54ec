"""A plan moved to another manway placement is the same motion in the new manway's frame, and
still a physical one (dynamics, contact forces, MuJoCo collisions in the moved column)."""

import math

import numpy as np
import pytest

from manway.errors import GeometryError
from manway.experiments.transition import column_for
from manway.geometry import Manway
from manway.transition import TransitionConfig, TransitionGeometry, load_default_plan
from manway.transition.placement import place_plan

from .transition_checks import check_collisions, check_contact_forces, check_dynamics

MOVED = Manway(center=(0.8, -0.1), yaw=math.pi)
CFG = TransitionConfig()


@pytest.fixture(scope="module", params=["down", "up"])
def plans(request):
    plan = load_default_plan(request.param)
    return plan, place_plan(plan, MOVED)


def _contact_points_in_manway_frame(robot, plan, samples):
    geometry = TransitionGeometry.from_dict(plan.metadata["geometry"])
    frames = tuple(robot.foot_frames) + tuple(robot.roller_frames)
    out = []
    for i in samples:
        robot.forward(plan.q[i])
        out.append([geometry.to_local(robot.data.oMf[f].translation) for f in frames])
    return np.array(out)


def test_same_motion_in_the_new_manway_frame(robot, plans):
    plan, moved = plans
    samples = range(0, plan.t.size, 250)
    np.testing.assert_allclose(
        _contact_points_in_manway_frame(robot, moved, samples),
        _contact_points_in_manway_frame(robot, plan, samples),
        atol=1e-12,
    )
    # Joints, base-frame velocities and accelerations, torques: untouched.
    np.testing.assert_array_equal(moved.q[:, 7:], plan.q[:, 7:])
    for name in ("v", "a", "tau", "active", "knot_v", "knot_tau"):
        np.testing.assert_array_equal(getattr(moved, name), getattr(plan, name))
    # Forces turn with the manway: vertical parts equal, horizontal parts reversed by yaw pi.
    np.testing.assert_allclose(moved.forces[..., 2], plan.forces[..., 2])
    np.testing.assert_allclose(moved.forces[..., :2], -plan.forces[..., :2], atol=1e-12)
    assert moved.metadata["geometry"]["manway_center_m"] == [0.8, -0.1]
    assert moved.metadata["placed_from"]["yaw_change_rad"] == pytest.approx(math.pi)


def test_moved_plan_is_still_physical(robot, plans):
    _, moved = plans
    check_dynamics(moved, robot)
    check_contact_forces(moved, CFG)
    check_collisions(moved, every=10, column=column_for(moved))


def test_moving_there_and_back_is_the_identity(plans):
    plan, moved = plans
    back = place_plan(moved, TransitionGeometry.from_dict(plan.metadata["geometry"]).manway)
    np.testing.assert_allclose(back.q, plan.q, atol=1e-12)
    np.testing.assert_allclose(back.forces, plan.forces, atol=1e-12)
    same = place_plan(plan, TransitionGeometry.from_dict(plan.metadata["geometry"]).manway)
    np.testing.assert_allclose(same.q, plan.q, atol=1e-14)


def test_a_manway_of_another_size_needs_a_new_plan(plans):
    plan, _ = plans
    with pytest.raises(GeometryError, match="new plan"):
        place_plan(plan, Manway(size_x=0.45))
