"""The gait's input (Command) and output (GaitReference), and joint targets from a reference."""

import math

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.locomotion import (
    Command,
    GaitReference,
    LegGeometry,
    Locomotion,
    SelectorConfig,
    a1_legs,
    arm_pose_q,
    joint_targets,
)
from manway.locomotion.reference import as_foot_positions, measured_base
from manway.robot.description import ARM_LOW_Q, STANDING_ARM_Q
from manway.robot.names import FEET
from manway.types import RobotState

from .kinematic import rollout, standing_feet


@pytest.mark.parametrize(
    "kwargs",
    [
        {"height": float("nan")},
        {"height": 0.27, "vx": float("inf")},
        {"height": 0.27, "vy": "fast"},
        {"height": 0.27, "wz": True},
        {"height": 0.0},
        {"height": -0.27},
    ],
)
def test_bad_commands_raise_command_error(kwargs):
    with pytest.raises(CommandError):
        Command(**kwargs)


@pytest.mark.parametrize("key", ["height", "vx", "vy", "wz"])
def test_a_bool_in_a_command_names_the_field(key):
    with pytest.raises(CommandError, match=f"Command.{key} must be a number"):
        Command(**{"height": 0.27, key: True})


def test_command_limits_keep_the_direction():
    cmd = Command(height=0.5, vx=0.6, vy=0.8, wz=-3.0).limited(0.5, 1.0, (0.2, 0.3))
    assert (cmd.height, cmd.wz) == (0.3, -1.0)
    np.testing.assert_allclose(cmd.velocity_body, [0.3, 0.4])
    slow = Command(height=0.25, vx=0.1)
    assert slow.limited(0.5, 1.0, (0.2, 0.3)) == slow


def test_command_limits_with_a_sideways_limit_scale_into_the_ellipse():
    cmd = Command(height=0.25, vx=0.3, vy=0.4).limited(0.2, 1.0, (0.2, 0.3), 0.05)
    assert (cmd.vx / 0.2) ** 2 + (cmd.vy / 0.05) ** 2 == pytest.approx(1.0)
    assert cmd.vy / cmd.vx == pytest.approx(0.4 / 0.3)  # the direction kept
    forward = Command(height=0.25, vx=0.2)
    assert forward.limited(0.2, 1.0, (0.2, 0.3), 0.05) == forward
    sideways = Command(height=0.25, vy=0.2).limited(0.2, 1.0, (0.2, 0.3), 0.05)
    assert (sideways.vx, sideways.vy) == (0.0, pytest.approx(0.05))


def test_reference_arrays_are_checked_and_read_only():
    ref = GaitReference.standing(0.0, "trot", np.array([0, 0, 0.27]), 0.3, standing_feet())
    assert ref.all_in_contact and ref.swing_feet == ()
    with pytest.raises(ValueError):
        ref.foot_position_world[0, 0] = 1.0
    np.testing.assert_allclose(ref.base_quaternion_xyzw, [0, 0, math.sin(0.15), math.cos(0.15)])
    with pytest.raises(CommandError, match="foot_position_world"):
        GaitReference.standing(0.0, "trot", np.zeros(3), 0.0, np.zeros((3, 3)))
    with pytest.raises(CommandError, match="foot_positions_world"):
        as_foot_positions(np.full((4, 3), np.nan))


def test_measured_base_turns_body_velocities_into_world_ones():
    yaw = 0.8
    q = np.zeros(24)
    q[0:3], q[3:7] = [1.0, 2.0, 0.27], [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)]
    v = np.zeros(23)
    v[0:3], v[5] = [0.3, 0.0, 0.0], 0.5
    position, got_yaw, velocity, yaw_rate = measured_base(RobotState(q=q, v=v, t=0.0))
    np.testing.assert_allclose(position, [1.0, 2.0, 0.27])
    assert got_yaw == pytest.approx(yaw) and yaw_rate == pytest.approx(0.5)
    np.testing.assert_allclose(velocity, [0.3 * math.cos(yaw), 0.3 * math.sin(yaw), 0.0])


def _turning_trot_references() -> list[GaitReference]:
    loco = Locomotion(selector=SelectorConfig(initial_gait="trot"))
    return rollout(loco, Command(height=0.26, vx=0.3, vy=0.05, wz=0.4), 1.0, 1.5)


def test_joint_targets_reproduce_the_reference_feet_through_pinocchio(robot):
    legs = a1_legs()
    refs = _turning_trot_references()
    swinging = [r for r in refs if not r.all_in_contact and r.t > 1.0]
    for ref in swinging[::7]:
        q_d, qd_d = joint_targets(ref, robot, legs)
        assert q_d.shape == (robot.nq,) and qd_d.shape == (robot.nv,)
        np.testing.assert_allclose(robot.foot_positions(q_d), ref.foot_position_world, atol=1e-9)
        np.testing.assert_allclose(q_d[robot.actuated_q_index[12:]], STANDING_ARM_Q)
        np.testing.assert_allclose(qd_d[robot.actuated_v_index[12:]], 0.0)
        for i in range(len(FEET)):
            jac = robot.frame_jacobian(q_d, robot.foot_frames[i])[:3]
            np.testing.assert_allclose(jac @ qd_d, ref.foot_velocity_world[i], atol=1e-9)


def test_joint_targets_stay_in_range_for_an_unreachable_foot(robot):
    feet = standing_feet()
    feet[0] = [0.8, -0.13, 0.02]  # FR far ahead of its hip
    ref = GaitReference.standing(0.0, "trot", np.array([0, 0, 0.27]), 0.0, feet)
    q_d, _ = joint_targets(ref, robot)
    g = LegGeometry()
    fr = q_d[robot.actuated_q_index[:3]]
    assert np.all(fr >= g.ranges[:, 0]) and np.all(fr <= g.ranges[:, 1])


def test_joint_targets_hold_the_arm_in_the_pose_they_are_given(robot):
    ref = _turning_trot_references()[-1]
    q_stowed, _ = joint_targets(ref, robot)
    q_low, qd_low = joint_targets(ref, robot, arm_q=arm_pose_q("low"))
    arm = robot.actuated_q_index[12:]
    np.testing.assert_array_equal(q_low[arm], ARM_LOW_Q)
    np.testing.assert_array_equal(qd_low[robot.actuated_v_index[12:]], 0.0)
    legs_and_base = np.setdiff1d(np.arange(robot.nq), arm)
    np.testing.assert_array_equal(q_low[legs_and_base], q_stowed[legs_and_base])
    assert arm_pose_q("stowed") == STANDING_ARM_Q


def test_an_unknown_arm_pose_is_a_config_error():
    with pytest.raises(ConfigError, match="arm_pose"):
        arm_pose_q("high")
    with pytest.raises(ConfigError, match="arm_pose"):
        Locomotion(arm_pose="up")
