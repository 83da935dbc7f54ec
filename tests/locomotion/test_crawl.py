"""The quasi-static crawl, rolled out kinematically (the robot tracks the reference exactly)."""

import numpy as np
import pinocchio as pin
import pytest

from manway.errors import CommandError, ConfigError
from manway.locomotion import (
    CRAWL_ORDER,
    Command,
    Crawl,
    CrawlConfig,
    GaitReference,
    Locomotion,
    SelectorConfig,
    a1_legs,
    arm_pose_q,
)
from manway.locomotion.crawl import turn_rate_limit_radps
from manway.locomotion.reference import yaw_rotation
from manway.polygon import support_margin
from manway.robot.names import FEET

from .kinematic import STANDING_HEIGHT, rollout, standing_feet, standing_state

DT = 2e-3
CONFIG = CrawlConfig()


def _crawl(replan=None) -> Locomotion:
    return Locomotion(crawl=CONFIG, selector=SelectorConfig(initial_gait="crawl"), replan=replan)


def _com_xy(ref: GaitReference) -> np.ndarray:
    offset = np.array([*CONFIG.com_offset_body_m, 0.0])
    return (ref.base_position_world + yaw_rotation(ref.base_yaw) @ offset)[:2]


@pytest.fixture(scope="module")
def walk():
    """10 s at 0.1 m/s (h_gait < 0 throughout: the selector never leaves the crawl)."""
    loco = _crawl()
    return loco, rollout(loco, Command(height=STANDING_HEIGHT, vx=0.1), -1.0, 10.0, DT)


def test_support_margin():
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert support_margin([0.25, 0.25], tri) == pytest.approx(0.25)
    assert support_margin([0.25, 0.25], tri[::-1]) == pytest.approx(0.25)  # either winding
    assert support_margin([0.5, -0.1], tri) == pytest.approx(-0.1)
    assert support_margin([0.6, 0.6], tri) == pytest.approx(-0.2 / np.sqrt(2))


def test_never_two_feet_in_the_air_and_the_order_is_fl_rr_fr_rl(walk):
    _, refs = walk
    swinging = [r.swing_feet for r in refs]
    assert max(len(s) for s in swinging) == 1
    legs = [s[0] for k, s in enumerate(swinging) if s and (k == 0 or swinging[k - 1] != s)]
    cycles = len(legs) // 4
    assert cycles >= 3
    assert legs[: 4 * cycles] == list(CRAWL_ORDER) * cycles


def test_com_stays_inside_the_support_triangle_with_the_margin_while_a_leg_swings(walk):
    _, refs = walk
    margins = []
    for r in refs:
        if not r.all_in_contact:
            triangle = r.foot_position_world[r.in_contact, :2]
            margins.append(support_margin(_com_xy(r), triangle))
            np.testing.assert_array_equal(r.base_velocity_world, 0.0)  # quasi-static
    assert len(margins) > 1000
    assert min(margins) >= CONFIG.margin_m - 1e-9


def test_mean_velocity_and_stride_follow_the_command(walk):
    _, refs = walk
    t = np.array([r.t for r in refs])
    p = np.array([r.base_position_world for r in refs])
    cycle = CONFIG.cycle_duration_s
    a, b = np.searchsorted(t, cycle - 1e-9), np.searchsorted(t, 4 * cycle - 1e-9)
    np.testing.assert_allclose((p[b] - p[a]) / (t[b] - t[a]), [0.1, 0.0, 0.0], atol=1e-6)
    assert (p[-1, 0] - p[0, 0]) / t[-1] == pytest.approx(0.1, rel=0.05)
    feet_a, feet_b = refs[a].foot_position_world, refs[a + round(cycle / DT)].foot_position_world
    np.testing.assert_allclose(feet_b[:, 0] - feet_a[:, 0], 0.1 * cycle, atol=1e-5)


def test_feet_stay_reachable(walk):
    legs = a1_legs()
    _, refs = walk
    for r in refs[::5]:
        for i, foot in enumerate(FEET):
            p_body = r.base_rotation.T @ (r.foot_position_world[i] - r.base_position_world)
            assert legs[foot].reachable(p_body), (r.t, foot)


def test_turning_and_sideways_crawl_keeps_the_margin_and_the_yaw_rate():
    refs = rollout(_crawl(), Command(height=0.25, vx=0.05, vy=0.03, wz=0.15), -1.0, 7.2, 4e-3)
    for r in refs:
        if not r.all_in_contact:
            triangle = r.foot_position_world[r.in_contact, :2]
            assert support_margin(_com_xy(r), triangle) >= CONFIG.margin_m - 1e-9
    cycle = CONFIG.cycle_duration_s
    t = np.array([r.t for r in refs])
    a, b = np.searchsorted(t, cycle - 1e-9), np.searchsorted(t, 3 * cycle - 1e-9)
    assert (refs[b].base_yaw - refs[a].base_yaw) / (t[b] - t[a]) == pytest.approx(0.15)
    assert refs[-1].base_position_world[2] == pytest.approx(0.25)


def test_speed_is_limited_to_the_longest_stride():
    refs = rollout(_crawl(), Command(height=STANDING_HEIGHT, vx=1.0), -1.0, 3 * 2.4, 4e-3)
    cycle = CONFIG.cycle_duration_s
    t = np.array([r.t for r in refs])
    a, b = np.searchsorted(t, cycle - 1e-9), np.searchsorted(t, 3 * cycle - 1e-9)
    dx = refs[b].base_position_world[0] - refs[a].base_position_world[0]
    assert dx / (t[b] - t[a]) == pytest.approx(CONFIG.max_speed_mps, rel=1e-4)


def test_sideways_speed_is_limited_and_no_foot_steps_under_the_body():
    """A sideways command beyond every limit: the crawl walks it at the sideways limit, and no
    foot ever comes nearer the body's middle than its neutral point less half the longest
    sideways stride and the sway (the thigh strikes the trunk past about 0.13 m)."""
    geometry = a1_legs()["FL"].geometry
    refs = rollout(_crawl(), Command(height=STANDING_HEIGHT, vy=-1.0), -1.0, 5 * 2.4, 4e-3)
    cycle = CONFIG.cycle_duration_s
    t = np.array([r.t for r in refs])
    a, b = np.searchsorted(t, 2 * cycle - 1e-9), np.searchsorted(t, 4 * cycle - 1e-9)
    dy = refs[b].base_position_world[1] - refs[a].base_position_world[1]
    assert dy / (t[b] - t[a]) == pytest.approx(-CONFIG.max_lateral_speed_mps, rel=1e-4)
    assert CONFIG.max_lateral_speed_mps < CONFIG.max_speed_mps / 2
    # Half the stride, and the sway of the base into each support triangle on top.
    assert _deepest_inward_m(refs, geometry) <= CONFIG.max_lateral_stride_m / 2 + 0.05


def _deepest_inward_m(refs, geometry) -> float:
    """How far any foot comes nearer the body's middle than its neutral point, m."""
    inward = []
    for r in refs:
        for i, foot in enumerate(FEET):
            y_body = (r.base_rotation.T @ (r.foot_position_world[i] - r.base_position_world))[1]
            neutral_y = geometry.neutral_xy_trunk(foot)[1]
            inward.append(abs(neutral_y) - np.sign(neutral_y) * y_body)
    return max(inward)


def test_a_turn_in_place_is_limited_to_the_sideways_sweep_and_keeps_the_feet_out():
    """A turn commanded beyond every limit: the crawl turns at the rate that sweeps its feet
    round the base at the sideways speed limit, and no foot steps further under the body than
    half the longest sideways stride and the sway (at the old 0.3 rad/s: 0.16 m)."""
    geometry = a1_legs()["FL"].geometry
    limit = turn_rate_limit_radps(CONFIG, geometry)
    lever = np.hypot(*geometry.neutral_xy_trunk("FL"))
    assert limit == pytest.approx(CONFIG.max_lateral_speed_mps / lever)
    assert limit < CONFIG.max_yaw_rate_radps
    refs = rollout(_crawl(), Command(height=STANDING_HEIGHT, wz=-1.0), -1.0, 5 * 2.4, 4e-3)
    cycle = CONFIG.cycle_duration_s
    t = np.array([r.t for r in refs])
    a, b = np.searchsorted(t, 2 * cycle - 1e-9), np.searchsorted(t, 4 * cycle - 1e-9)
    rate = (refs[b].base_yaw - refs[a].base_yaw) / (t[b] - t[a])
    assert rate == pytest.approx(-limit, rel=1e-4)
    assert _deepest_inward_m(refs, geometry) <= CONFIG.max_lateral_stride_m / 2 + 0.05


def test_replan_hook_is_applied_and_recorded():
    def replan(foot, xy):
        return xy + [0.02, 0.0]

    loco = _crawl(replan)
    refs = rollout(loco, Command(height=STANDING_HEIGHT, vx=0.1), -1.0, 5.0, DT)
    records = loco.touchdowns
    assert [r.foot for r in records[:8]] == list(CRAWL_ORDER) * 2
    t = np.array([r.t for r in refs])
    for rec in records:
        np.testing.assert_allclose(rec.safe_xy, rec.planned_xy + [0.02, 0.0])
        if rec.t_touchdown < t[-1]:
            k = int(np.searchsorted(t, rec.t_touchdown + 1e-9))
            got = refs[k].foot_position_world[FEET.index(rec.foot), :2]
            np.testing.assert_allclose(got, rec.safe_xy, atol=1e-5)


def _walk_then_stop(replan=None, stop_s: float = 3.0, duration_s: float = 9.0):
    loco = _crawl(replan)

    def command(t: float) -> Command:
        return Command(height=STANDING_HEIGHT, vx=0.1 if t < stop_s else 0.0)

    return loco, rollout(loco, command, -1.0, duration_s, DT)


def test_at_a_zero_command_the_crawl_settles_its_feet_then_stands_at_rest_on_the_nominal_base():
    loco, refs = _walk_then_stop()
    crawl = loco.gaits["crawl"]
    phases = [r.phase for r in refs]
    first = phases.index("stand")
    # Each leg steps once more after the stop (to the nominal base's hip points), then none.
    assert refs[first].t > 3.0 + CONFIG.step_duration_s
    assert all(p == "stand" for p in phases[first:])
    assert all(r.all_in_contact for r in refs[first:])
    # Before it, the shift to the stand's point: the base moves, so the crawl is not yet
    # standing, although its base reference starts that shift at rest (end of a swing).
    shifting = [k for k, p in enumerate(phases) if p == "shift_stand"]
    assert shifting and shifting[-1] == first - 1 and phases[shifting[0] - 1].startswith("swing_")
    np.testing.assert_array_equal(refs[shifting[0]].base_velocity_world, np.zeros(3))
    assert max(np.linalg.norm(refs[k].base_velocity_world) for k in shifting) > 1e-3
    settled = refs[first]
    np.testing.assert_array_equal(settled.base_velocity_world, np.zeros(3))
    # At rest the base is the nominal one (no sway into a triangle) and stays there.
    np.testing.assert_allclose(settled.base_position_world[:2], crawl._nominal_xy, atol=1e-9)
    np.testing.assert_allclose(refs[-1].base_position_world, settled.base_position_world)
    assert support_margin(_com_xy(settled), settled.foot_position_world[[0, 1, 3, 2], :2]) > 0.05


def _continue(loco, t0: float, feet: np.ndarray, command: Command, duration_s: float):
    refs = []
    state = standing_state()
    for k in range(1, int(round(duration_s / DT)) + 1):
        refs.append(loco.step(t0 + k * DT, command, state, feet, -1.0))
        feet = refs[-1].foot_position_world.copy()
    return refs


def test_a_new_replan_hook_or_a_command_makes_the_standing_crawl_step_again():
    loco, refs = _walk_then_stop()
    assert refs[-1].phase == "stand"
    t, feet = refs[-1].t, refs[-1].foot_position_world.copy()
    # A new hook may place the feet elsewhere: every leg steps once, then the crawl stands.
    loco.set_replan(lambda foot, xy: xy + [0.03, 0.0])
    after = _continue(loco, t, feet, Command(height=STANDING_HEIGHT), 4.0)
    assert {foot for r in after for foot in r.swing_feet} == set(FEET)
    assert after[-1].phase == "stand"
    # (Before, a leg within stand_tolerance_m of its foothold did not step.)
    np.testing.assert_allclose(
        after[-1].foot_position_world[:, :2],
        feet[:, :2] + [0.03, 0.0],
        atol=CONFIG.stand_tolerance_m,
    )
    # A command: stepping again within one step.
    t, feet = after[-1].t, after[-1].foot_position_world.copy()
    moving = _continue(loco, t, feet, Command(height=STANDING_HEIGHT, vx=0.05), 1.2)
    assert any(r.swing_feet for r in moving)


def test_a_standing_crawl_told_to_stand_over_another_base_steps_there_and_stands_on_it():
    loco, refs = _walk_then_stop()
    crawl = loco.gaits["crawl"]
    settled = refs[-1]
    assert settled.phase == "stand"
    target = settled.base_position_world[:2] + [0.03, -0.02]
    # The same heading a full turn away: the crawl turns the short way (not at all).
    crawl.stand_over(target, settled.base_yaw + 2.0 * np.pi)
    t, feet = settled.t, settled.foot_position_world.copy()
    after = _continue(loco, t, feet, Command(height=STANDING_HEIGHT), 6.0)
    # Its feet follow the new nominal base, then it stands at rest on exactly that base.
    assert {foot for r in after for foot in r.swing_feet} == set(FEET)
    assert after[-1].phase == "stand"
    np.testing.assert_allclose(after[-1].base_position_world[:2], target, atol=1e-9)
    np.testing.assert_array_equal(after[-1].base_velocity_world, np.zeros(3))
    assert max(abs(r.base_yaw - settled.base_yaw) for r in after) < 1e-9
    assert support_margin(_com_xy(after[-1]), after[-1].foot_position_world[[0, 1, 3, 2], :2]) > 0


def test_misuse_raises():
    with pytest.raises(ConfigError, match="shift_duration_s"):
        CrawlConfig(shift_duration_s=0.0)
    with pytest.raises(ConfigError, match="margin_m"):
        CrawlConfig(margin_m=-0.01)
    with pytest.raises(ConfigError, match="com_offset_body_m"):
        CrawlConfig(com_offset_body_m=(0.0, float("nan")))
    crawl = Crawl()
    with pytest.raises(CommandError, match="start it before stand_over"):
        crawl.stand_over(np.zeros(2), 0.0)
    with pytest.raises(CommandError, match="before Crawl.start"):
        crawl.step(0.0, Command(0.27), standing_state(), standing_feet())
    start = GaitReference.standing(0.0, "crawl", np.array([0, 0, 0.27]), 0.0, standing_feet())
    crawl.start(start)
    with pytest.raises(CommandError, match="foot_positions_world"):
        crawl.step(0.0, Command(0.27), standing_state(), standing_feet()[:3])


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("swing_duration_s", True),
        ("max_stride_m", float("nan")),
        ("zmp_margin_m", 0.0),
        ("max_yaw_rate_radps", -0.1),
        ("swing_height_m", False),
        ("height_range_m", (0.3, 0.2)),
        ("height_range_m", (0.2, float("inf"))),
        ("com_offset_body_m", (0.0, 0.0, 0.0)),
    ],
)
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ConfigError, match=f"CrawlConfig.{key}"):
        CrawlConfig(**{key: value})


@pytest.mark.parametrize("arm_pose", ["stowed", "low"])
def test_the_crawl_plans_with_the_robots_com_for_its_arm_pose(robot, arm_pose):
    """The CoM the crawl plans with moves from the stowed robot's by exactly what Pinocchio's
    centre of mass of the standing robot moves when the arm changes pose (to 0.5 mm)."""
    q = robot.standing_q.copy()
    arm = robot.actuated_q_index[12:]
    stowed_com = pin.centerOfMass(robot.model, robot.data, q)[:2]
    q[arm] = arm_pose_q(arm_pose)
    shift = pin.centerOfMass(robot.model, robot.data, q)[:2] - stowed_com
    crawl = Crawl(CONFIG, arm_pose=arm_pose)
    np.testing.assert_allclose(crawl.com_offset_body_m - CONFIG.com_offset_body_m, shift, atol=5e-4)
    if arm_pose == "stowed":
        np.testing.assert_array_equal(crawl.com_offset_body_m, CONFIG.com_offset_body_m)
