"""The reachability-aware re-planner: the paper's (1 + eps) push, the grid and "stay" fallbacks,
the keep-out and the reach box."""

import math

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.geometry import Manway
from manway.locomotion import a1_legs
from manway.robot.names import FEET
from manway.safety import (
    ReachableReplanner,
    ReachableReplannerConfig,
    ReplanContext,
)

MANWAY = Manway()  # centre (0.5, 0), 0.381 m along x, 0.56 m along y
HEIGHT_M = 0.2686


@pytest.fixture(scope="module")
def legs():
    return a1_legs()


def context(base, yaw=0.0, velocity=(0.0, 0.0), feet=None, t_s=1.5):
    feet = np.full((4, 2), -5.0) if feet is None else feet
    return ReplanContext(t_s, np.array(base, float), yaw, np.array(velocity, float), HEIGHT_M, feet)


def test_a_foothold_in_the_keepout_goes_out_by_one_plus_eps_to_the_nearer_edge(legs):
    config = ReachableReplannerConfig(eps=0.25, margin_m=0.01, clearance_m=0.05)
    replanner = ReachableReplanner(MANWAY, legs, config)
    edge_x = 0.5 - MANWAY.size_x / 2 - 0.05  # the keep-out's -x edge
    # FL's neutral point at (edge_x + 0.02, 0): the planned foothold 6 cm inside that edge and
    # 33 cm from the y edges; its projection, 7.5 cm back, is well within the leg's reach.
    neutral = legs["FL"].geometry.neutral_xy_trunk("FL")
    ctx = context(np.array([edge_x + 0.02, 0.0]) - neutral)
    planned = np.array([edge_x + 0.06, 0.0])
    safe, record = replanner("FL", planned, ctx)
    projection = np.array([edge_x, 0.0])
    np.testing.assert_allclose(safe, planned + 1.25 * (projection - planned), atol=1e-12)
    assert record.status == "moved" and record.moved
    assert (record.t_s, record.foot) == (1.5, "FL")
    np.testing.assert_array_equal(record.planned_xy, planned)
    np.testing.assert_array_equal(record.safe_xy, safe)
    assert replanner.records == [record]
    # Within 4 cm of the edge eps d < margin_m: the push is the margin instead.
    safe, _ = replanner("FL", np.array([edge_x + 0.02, 0.0]), ctx)
    np.testing.assert_allclose(safe, [edge_x - 0.01, 0.0], atol=1e-12)


def test_a_foothold_outside_is_untouched_and_not_recorded(legs):
    replanner = ReachableReplanner(MANWAY, legs)
    planned = np.array([-0.2, 0.4])
    safe, record = replanner("RL", planned, context([0.0, 0.3]))
    np.testing.assert_array_equal(safe, planned)
    assert record.status == "outside" and not record.moved and replanner.records == []


def test_unreachable_edges_give_the_nearest_reachable_free_grid_point(legs):
    replanner = ReachableReplanner(MANWAY, legs)
    keepout_lo = 0.5 - MANWAY.size_x / 2 - 0.05
    # FL's neutral point at (0.40, 0) inside the keep-out: the nearer edge's target is 17.6 cm
    # behind it (beyond reach_x_m = 16 cm), the other edge's 41 cm aside (beyond reach_y_m).
    neutral = legs["FL"].geometry.neutral_xy_trunk("FL")
    base = np.array([0.40, 0.0]) - neutral
    ctx = context(base)
    planned = np.array([0.40, 0.0])
    safe, record = replanner("FL", planned, ctx)
    assert record.status == "nearest_reachable"
    # The grid's x offsets step by 2 cm from -16 cm: only the -16 cm column (x = 0.24) is
    # outside the keep-out (x < 0.2595); its point nearest the planned foothold is on y = 0.
    np.testing.assert_allclose(safe, [0.24, 0.0], atol=1e-12)
    assert safe[0] < keepout_lo and not replanner.projection().contains(safe)
    assert replanner.reachable("FL", safe, ctx)


def test_nothing_reachable_means_stay_where_the_foot_stands(legs):
    big = Manway(center=(0.0, 0.0), size_x=2.0, size_y=2.0, yaw=0.3)
    replanner = ReachableReplanner(big, legs)
    feet = np.array([[1.3, 0.2], [1.3, 0.5], [-1.4, 0.0], [-1.4, 0.3]])
    ctx = context([0.1, -0.05], yaw=0.3, velocity=(0.2, 0.0), feet=feet)
    for i, foot in enumerate(FEET):
        safe, record = replanner(foot, np.array([0.05, 0.05]), ctx)
        assert record.status == "stay"
        np.testing.assert_array_equal(safe, feet[i])
    assert [r.foot for r in replanner.records] == list(FEET)


def test_the_reach_box_moves_with_the_predicted_touchdown_pose(legs):
    config = ReachableReplannerConfig(lookahead_s=0.2, reach_x_m=0.16, reach_y_m=0.10)
    replanner = ReachableReplanner(MANWAY, legs, config)
    yaw = 0.4
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    velocity = np.array([0.25, -0.1])
    base = np.array([-1.0, 0.5])
    ctx = context(base, yaw=yaw, velocity=velocity)
    touchdown = base + 0.2 * velocity
    for foot in FEET:
        neutral = legs[foot].geometry.neutral_xy_trunk(foot)
        for axis, reach in ((0, 0.16), (1, 0.10)):
            for sign in (-1.0, 1.0):
                offset = np.zeros(2)
                offset[axis] = sign * reach
                inside = touchdown + rot @ (neutral + 0.98 * offset)
                outside = touchdown + rot @ (neutral + 1.02 * offset)
                assert not replanner.reachable(foot, outside, ctx)
                # Just inside the box the leg's own kinematics decide (they reach it here).
                p_trunk = np.append(neutral + 0.98 * offset, -(HEIGHT_M - 0.02))
                assert replanner.reachable(foot, inside, ctx) == legs[foot].reachable(p_trunk)
        # Without the lookahead the same point, measured from the base now, is out of the box.
        far = touchdown + rot @ (neutral + np.array([0.155, 0.0]))
        assert replanner.reachable(foot, far, ctx) != replanner.reachable(
            foot, far, context(base, yaw=yaw)
        )


def test_every_returned_foothold_is_outside_the_keepout_and_reachable(legs):
    rng = np.random.default_rng(11)
    manway = Manway(center=(0.3, -0.2), size_x=0.381, size_y=0.56, yaw=0.5)
    replanner = ReachableReplanner(manway, legs)
    statuses = {}
    for _ in range(150):
        yaw = rng.uniform(-math.pi, math.pi)
        base = manway.center_array + rng.uniform(-0.5, 0.5, 2)
        velocity = rng.normal(scale=0.15, size=2)
        feet = np.tile(manway.center_array + [3.0, 0.0], (4, 1))  # standing outside
        ctx = context(base, yaw, velocity, feet)
        for foot in FEET:
            planned = manway.to_world(rng.uniform(-0.3, 0.3, 2) * [1.0, 1.2])
            safe, record = replanner(foot, planned, ctx)
            statuses[record.status] = statuses.get(record.status, 0) + 1
            assert not replanner.projection().contains(safe)
            if record.status == "outside":
                np.testing.assert_array_equal(safe, planned)
            elif record.status != "stay":
                assert replanner.reachable(foot, safe, ctx), record
    # The test means something: every branch was taken.
    assert set(statuses) == {"outside", "moved", "moved_other_edge", "nearest_reachable", "stay"}
    assert len(replanner.records) == sum(v for k, v in statuses.items() if k != "outside")


def test_bad_input_raises(legs):
    replanner = ReachableReplanner(MANWAY, legs)
    with pytest.raises(CommandError, match="foot"):
        replanner("XX", np.zeros(2), context([0.0, 0.0]))
    with pytest.raises(CommandError, match="ReplanContext"):
        replanner("FL", np.zeros(2), {"base": [0, 0]})
    with pytest.raises(CommandError, match="foot_xy_world"):
        ReplanContext(0.0, np.zeros(2), 0.0, np.zeros(2), HEIGHT_M, np.zeros((3, 2)))
    with pytest.raises(CommandError, match="velocity_world"):
        ReplanContext(0.0, np.zeros(2), 0.0, [math.nan, 0.0], HEIGHT_M, np.zeros((4, 2)))
    with pytest.raises(CommandError, match="height_m"):
        ReplanContext(0.0, np.zeros(2), 0.0, np.zeros(2), 0.01, np.zeros((4, 2)))
    with pytest.raises(ConfigError, match="legs"):
        ReachableReplanner(MANWAY, {"FL": legs["FL"]})
    # A non-finite planned foothold comes back unchanged and unrecorded.
    bad = np.array([math.nan, 0.0])
    safe, record = replanner("FL", bad, context([0.0, 0.0]))
    assert record.status == "invalid_input" and np.isnan(safe[0]) and not replanner.records


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"eps": 0.0}, r"replanner\.eps.*0\.0"),
        ({"margin_m": -0.01}, r"replanner\.margin_m.*-0\.01"),
        ({"clearance_m": math.nan}, r"replanner\.clearance_m.*nan"),
        ({"lookahead_s": -0.2}, r"replanner\.lookahead_s.*-0\.2"),
        ({"reach_x_m": 0.0}, r"replanner\.reach_x_m"),
        ({"reach_y_m": "wide"}, r"replanner\.reach_y_m.*wide"),
        ({"grid": (17,)}, r"replanner\.grid"),
        ({"grid": (17, 1)}, r"replanner\.grid\[1\]"),
        ({"grid": (17.0, 9)}, r"replanner\.grid\[0\]"),
    ],
)
def test_bad_config_raises_config_error_naming_the_key(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        ReachableReplannerConfig(**kwargs)
