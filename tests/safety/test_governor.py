"""The reference governor: the approach's reduced-order arithmetic, forward invariance, the
speed limit, the tracking pull, validation."""

import math

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.safety import (
    EllipseBarrier,
    GovernorConfig,
    ReferenceGovernor,
    SafetyFilter,
    SafetyFilterConfig,
    SaturatedPD,
    TangentialTieBreak,
)

DT_S = 1e-3
#: The approach's filter barrier: h_path (0.19, 0.31) grown by the margin (0.25, 0.14).
BARRIER = EllipseBarrier([0.5, 0.0], 0.44, 0.45)
H_GAIT = EllipseBarrier([0.5, 0.0], 0.49, 0.88)
CRAWL_MPS, TROT_MPS = 0.08, 0.25


class InlineApproach:
    """The approach phase as the mission computed it inline, kept here as the oracle."""

    def __init__(self, config: GovernorConfig, start: np.ndarray) -> None:
        self.config = config
        self.filter = SafetyFilter(
            [BARRIER],
            SafetyFilterConfig(
                accel_bound_mps2=config.accel_bound_mps2,
                poles_per_s=config.poles_per_s,
                sample_time_s=DT_S,
            ),
        )
        self.desired = SaturatedPD(
            kp=config.kp,
            kd=config.kd,
            v_max_mps=config.speed_mps,
            nu_max_mps2=config.accel_bound_mps2,
        )
        self.tie_break = TangentialTieBreak([BARRIER]) if config.tie_break else None
        self.p_ref = start.copy()
        self.p_lp = start.copy()
        self.v_ref = np.zeros(2)
        self.filter_modified = 0
        self.filter_fallbacks = 0

    def command(self, p: np.ndarray, goal: np.ndarray, limit: float) -> np.ndarray:
        c, dt = self.config, DT_S
        self.p_lp = self.p_lp + (p - self.p_lp) * min(1.0, dt / c.track_filter_s)
        x = np.concatenate([self.p_ref, self.v_ref])
        nu = self.desired(x, goal)
        if self.tie_break is not None:
            nu = self.tie_break(x, nu)
        if c.filter:
            nu, info = self.filter(x, nu)
            self.filter_modified += int(info.modified)
            self.filter_fallbacks += int(info.solver == "fallback")
        self.p_ref = self.p_ref + self.v_ref * dt + 0.5 * nu * dt**2
        self.v_ref = self.v_ref + nu * dt
        speed = float(np.linalg.norm(self.v_ref))
        if speed > limit:
            self.v_ref = self.v_ref * (limit / speed)
        pull = c.track_gain * (self.p_ref - self.p_lp)
        norm = float(np.linalg.norm(pull))
        pull = pull if norm <= c.track_speed_mps else pull * (c.track_speed_mps / norm)
        return self.v_ref + pull


@pytest.mark.parametrize(
    "config",
    [
        GovernorConfig(),
        GovernorConfig(filter=False),
        GovernorConfig(tie_break=False, poles_per_s=(3.0, 1.5), accel_bound_mps2=0.5),
    ],
    ids=["approach", "filter_off", "other_gains"],
)
def test_governor_reproduces_the_inline_approach_arithmetic(config):
    # The paper's walk past the manway with a goal straight behind it: the filter binds, the
    # tie-break turns, the gait limit switches between crawl and trot, the measured base lags
    # and sways as the crawl's does.
    start, goal = np.array([0.0, 0.0]), np.array([1.1, -0.05])
    oracle = InlineApproach(config, start)
    governor = ReferenceGovernor(BARRIER, config, DT_S)
    governor.reset(start)
    p_meas = start.copy()
    modified = fallbacks = 0
    limits = set()
    for k in range(6000):
        limit = CRAWL_MPS if H_GAIT.h(p_meas) < 0.0 else TROT_MPS
        limits.add(limit)
        v_cmd = oracle.command(p_meas, goal, limit)
        step = governor.step(goal, p_meas, limit)
        np.testing.assert_allclose(step.p_ref_world, oracle.p_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(step.v_ref_world, oracle.v_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(step.v_command_world, v_cmd, rtol=0, atol=1e-12)
        modified += step.modified
        fallbacks += step.fallback
        sway = 0.03 * np.array([math.sin(2 * math.pi * k * DT_S), 0.0])
        p_meas = p_meas + DT_S * v_cmd * 0.9 + sway * DT_S
    assert (modified, fallbacks) == (oracle.filter_modified, oracle.filter_fallbacks)
    assert limits == {CRAWL_MPS, TROT_MPS}
    if config.filter:
        assert modified > 100
    else:
        assert step.filter_info is None and modified == 0


def recoverable_rest_starts(rng, n):
    """Positions at rest outside the barrier (h >= 0), many close to it: recoverable states."""
    angle = rng.uniform(0, 2 * math.pi, n)
    scale = 1.0 + 0.6 * rng.uniform(0, 1, n) ** 2
    local = np.stack([BARRIER.a * scale * np.cos(angle), BARRIER.b * scale * np.sin(angle)], -1)
    return BARRIER.center + local


def test_the_reference_never_enters_the_barrier_from_many_starts():
    rng = np.random.default_rng(3)
    starts = recoverable_rest_starts(rng, 40)
    h_min = np.inf
    grazing = 0
    for start in starts:
        governor = ReferenceGovernor(BARRIER, GovernorConfig(), DT_S)
        governor.reset(start)
        # The goal on the far side, through the barrier's centre: the filter must hold it off.
        goal = 2 * BARRIER.center - start + rng.normal(scale=0.05, size=2)
        run_min = np.inf
        for k in range(2500):
            limit = CRAWL_MPS if (k // 400) % 2 else TROT_MPS
            step = governor.step(goal, governor.p_ref_world, limit)
            assert not step.fallback
            run_min = min(run_min, float(BARRIER.h(step.p_ref_world)))
        h_min = min(h_min, run_min)
        grazing += run_min < 0.05
    assert h_min >= -1e-6
    assert grazing >= 10  # the test means something: many runs pressed against the barrier


def test_the_speed_limit_only_shortens_v_ref_along_its_direction():
    config = GovernorConfig()
    fast, slow, loose = (ReferenceGovernor(BARRIER, config, DT_S) for _ in range(3))
    for governor in (fast, slow, loose):
        governor.reset(np.array([-0.6, 0.3]))
    goal = np.array([1.2, 0.2])
    for _ in range(1500):
        steps = [g.step(goal, g.p_ref_world, TROT_MPS) for g in (fast, slow, loose)]
    assert np.linalg.norm(steps[0].v_ref_world) > CRAWL_MPS
    unlimited = fast.step(goal, fast.p_ref_world, 10.0)
    limited = slow.step(goal, slow.p_ref_world, CRAWL_MPS)
    # Same position (the limit acts after the step), same direction, shorter: |v| = the limit.
    np.testing.assert_array_equal(limited.p_ref_world, unlimited.p_ref_world)
    assert np.linalg.norm(limited.v_ref_world) == pytest.approx(CRAWL_MPS, rel=1e-12)
    direction = unlimited.v_ref_world / np.linalg.norm(unlimited.v_ref_world)
    np.testing.assert_allclose(limited.v_ref_world, CRAWL_MPS * direction, rtol=1e-12)
    # Any limit above the speed leaves v_ref exactly as integrated.
    above = loose.step(goal, loose.p_ref_world, 1.0)
    np.testing.assert_array_equal(above.v_ref_world, unlimited.v_ref_world)


def test_a_sideways_limit_keeps_v_ref_in_the_heading_ellipse_and_outside_the_barrier():
    """The crawl's limit: forward CRAWL_MPS, sideways a quarter of it, about a turned heading.
    v_ref stays in that ellipse (body frame), is only shortened along its own direction, and
    the reference still never enters the barrier."""
    rng = np.random.default_rng(5)
    lateral = CRAWL_MPS / 4
    h_min, on_the_ellipse = np.inf, 0
    for start in recoverable_rest_starts(rng, 12):
        yaw = float(rng.uniform(-math.pi, math.pi))
        governor = ReferenceGovernor(BARRIER, GovernorConfig(), DT_S)
        free = ReferenceGovernor(BARRIER, GovernorConfig(), DT_S)
        governor.reset(start)
        goal = 2 * BARRIER.center - start
        for _ in range(1500):
            free.reset(governor.p_ref_world)
            free._v_ref = governor.v_ref_world
            unlimited = free.step(goal, governor.p_ref_world, 10.0)
            step = governor.step(goal, governor.p_ref_world, CRAWL_MPS, lateral, yaw)
            c, s_ = math.cos(yaw), math.sin(yaw)
            vx, vy = step.v_ref_world
            body = np.array([c * vx + s_ * vy, c * vy - s_ * vx])
            radius = (body[0] / CRAWL_MPS) ** 2 + (body[1] / lateral) ** 2
            assert radius <= 1.0 + 1e-9
            on_the_ellipse += radius > 1.0 - 1e-9
            # Along the direction the reduced model integrated, never longer.
            cross = unlimited.v_ref_world[0] * vy - unlimited.v_ref_world[1] * vx
            assert abs(cross) <= 1e-12
            assert np.linalg.norm(step.v_ref_world) <= np.linalg.norm(unlimited.v_ref_world) + 1e-15
            h_min = min(h_min, float(BARRIER.h(step.p_ref_world)))
    assert h_min >= -1e-6
    assert on_the_ellipse > 1000  # the limit acted
    with pytest.raises(CommandError, match="lateral_limit_mps"):
        governor.step(goal, governor.p_ref_world, CRAWL_MPS, 0.0, 0.0)
    with pytest.raises(CommandError, match="lateral_limit_mps"):
        governor.step(goal, governor.p_ref_world, CRAWL_MPS, lateral, math.nan)


def test_the_pull_is_the_gain_times_the_lag_saturated_at_track_speed():
    # track_filter_s = one tick: p_lp is the measured position itself.
    config = GovernorConfig(track_gain=0.6, track_speed_mps=0.05, track_filter_s=DT_S)
    governor = ReferenceGovernor(BARRIER, config, DT_S)
    start = np.array([-1.0, 0.0])
    for offset, saturated in (([0.5, 0.0], True), ([0.0, 0.01], False)):
        governor.reset(start)
        measured = start - np.array(offset)
        step = governor.step(start, measured, TROT_MPS)
        np.testing.assert_array_equal(governor.p_filtered_world, measured)
        pull = step.v_command_world - step.v_ref_world
        linear = config.track_gain * (step.p_ref_world - measured)
        if saturated:
            assert np.linalg.norm(linear) > config.track_speed_mps
            assert np.linalg.norm(pull) == pytest.approx(config.track_speed_mps, rel=1e-12)
            np.testing.assert_allclose(pull / np.linalg.norm(pull), [1.0, 0.0], atol=1e-12)
        else:
            np.testing.assert_allclose(pull, linear, rtol=1e-12)


def test_the_pull_sees_the_low_passed_position():
    config = GovernorConfig(track_filter_s=0.5)
    governor = ReferenceGovernor(BARRIER, config, DT_S)
    start = np.array([-1.0, 0.0])
    governor.reset(start)
    measured = start + np.array([0.0, 0.2])
    lp = start.copy()
    for _ in range(100):
        step = governor.step(start, measured, TROT_MPS)
        lp = lp + (measured - lp) * (DT_S / config.track_filter_s)
    np.testing.assert_allclose(governor.p_filtered_world, lp, rtol=0, atol=1e-15)
    # After 0.1 s of a 0.5 s filter the pull has seen about 18 % of the 0.2 m offset.
    assert 0.03 < lp[1] - start[1] < 0.04
    pull = step.v_command_world - step.v_ref_world
    np.testing.assert_allclose(pull, config.track_gain * (step.p_ref_world - lp), rtol=1e-9)


def test_bad_steps_raise_command_error():
    governor = ReferenceGovernor(BARRIER, GovernorConfig(), DT_S)
    with pytest.raises(CommandError, match="reset"):
        governor.step(np.zeros(2), np.zeros(2), TROT_MPS)
    governor.reset(np.array([-1.0, 0.0]))
    with pytest.raises(CommandError, match="goal_world"):
        governor.step(np.array([np.nan, 0.0]), np.zeros(2), TROT_MPS)
    with pytest.raises(CommandError, match="p_measured_world"):
        governor.step(np.zeros(2), np.zeros(3), TROT_MPS)
    with pytest.raises(CommandError, match="speed_limit_mps"):
        governor.step(np.zeros(2), np.zeros(2), 0.0)
    with pytest.raises(CommandError, match="p_world"):
        governor.reset([math.inf, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"filter": 1}, r"governor\.filter.*1"),
        ({"tie_break": "yes"}, r"governor\.tie_break.*yes"),
        ({"poles_per_s": (2.0,)}, r"governor\.poles_per_s"),
        ({"poles_per_s": (2.0, -1.0)}, r"governor\.poles_per_s\[1\].*-1\.0"),
        ({"accel_bound_mps2": 0.0}, r"governor\.accel_bound_mps2.*0\.0"),
        ({"speed_mps": math.nan}, r"governor\.speed_mps.*nan"),
        ({"kp": -1.5}, r"governor\.kp.*-1\.5"),
        ({"kd": True}, r"governor\.kd.*True"),
        ({"track_gain": 0.0}, r"governor\.track_gain"),
        ({"track_speed_mps": math.inf}, r"governor\.track_speed_mps.*inf"),
        ({"track_filter_s": -1.0}, r"governor\.track_filter_s.*-1\.0"),
    ],
)
def test_bad_config_raises_config_error_naming_the_key(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        GovernorConfig(**kwargs)


def test_bad_construction_raises_config_error():
    with pytest.raises(ConfigError, match="dt_s"):
        ReferenceGovernor(BARRIER, GovernorConfig(), 0.0)
    # The poles must stay well below 1 / dt_s, filter on or off.
    with pytest.raises(ConfigError, match="sample_time_s"):
        ReferenceGovernor(BARRIER, GovernorConfig(filter=False, poles_per_s=(2.0, 2.0)), 0.6)
    with pytest.raises(ConfigError, match="barrier"):
        ReferenceGovernor("manway", GovernorConfig(), DT_S)
    with pytest.raises(ConfigError, match="GovernorConfig"):
        ReferenceGovernor(BARRIER, {"kp": 1.0}, DT_S)
