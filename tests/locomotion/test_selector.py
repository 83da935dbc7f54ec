"""Gait selection by h_gait: hysteresis, safe switching instants, continuity across switches."""

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.locomotion import Command, GaitSelector, Locomotion, SelectorConfig

from .kinematic import STANDING_HEIGHT, rollout, standing_feet, standing_state

DT = 1e-3


def test_paper_law_with_hysteresis_and_dwell():
    selector = GaitSelector(SelectorConfig(delta=0.1, dwell_s=0.5))
    assert selector.update(0.0, 0.3) == "trot"
    assert selector.update(0.1, -0.01) == "crawl"  # h < 0: crawl at once
    selector.switch(0.12, -0.01)
    assert selector.update(0.2, 0.05) == "crawl"  # 0 <= h < delta: stay
    assert selector.update(0.3, 0.2) == "crawl"  # h >= delta, not yet for dwell_s
    assert selector.update(0.7, 0.2) == "crawl"
    assert selector.update(0.75, 0.09) == "crawl"  # dropped below delta: the dwell restarts
    assert selector.update(0.8, 0.2) == "crawl"
    assert selector.update(1.29, 0.2) == "crawl"
    assert selector.update(1.3, 0.2) == "trot"
    assert selector.gait == "crawl"  # requested, not switched yet
    assert selector.update(1.31, -0.5) == "crawl"  # back to crawl before the switch: cancelled
    events = [(d.t, d.from_gait, d.to_gait, d.h_gait, d.event) for d in selector.log]
    assert events == [
        (0.1, "trot", "crawl", -0.01, "request"),
        (0.12, "trot", "crawl", -0.01, "switch"),
        (1.3, "crawl", "trot", 0.2, "request"),
        (1.31, "trot", "crawl", -0.5, "cancel"),
    ]
    assert [d.t for d in selector.switches] == [0.12]


def test_hysteresis_prevents_chattering_on_a_noisy_h_gait():
    rng = np.random.default_rng(0)
    noise = rng.uniform(-0.05, 0.05, size=12001)
    loco = Locomotion(selector=SelectorConfig(delta=0.1, dwell_s=0.5))
    refs = rollout(loco, Command(STANDING_HEIGHT, 0.1), lambda t: noise[round(t / DT)], 12.0, DT)
    switches = loco.selector.switches
    assert [(d.from_gait, d.to_gait) for d in switches] == [("trot", "crawl")]
    assert refs[-1].gait == "crawl"
    # Without the hysteresis the paper's law alone would flip thousands of times.
    assert np.count_nonzero(np.diff(np.sign(noise)) != 0) > 1000


def _sequence():
    """Trot at 0.3 m/s, into the crawl region (h < 0) from 2 s to 6 s, then out again."""
    loco = Locomotion(selector=SelectorConfig(delta=0.1, dwell_s=0.5))
    refs = rollout(
        loco,
        lambda t: Command(STANDING_HEIGHT, 0.3 if t < 2.0 or t > 7.0 else 0.1),
        lambda t: 0.5 if t < 2.0 or t > 6.0 else -0.5,
        9.0,
        DT,
    )
    return loco, refs


@pytest.fixture(scope="module")
def sequence():
    return _sequence()


def test_switches_happen_only_with_all_feet_down(sequence):
    loco, refs = sequence
    switches = loco.selector.switches
    assert [(d.from_gait, d.to_gait) for d in switches] == [("trot", "crawl"), ("crawl", "trot")]
    t = np.array([r.t for r in refs])
    for d in switches:
        k = int(np.searchsorted(t, d.t - 1e-9))
        assert refs[k - 1].gait == d.from_gait and refs[k].gait == d.to_gait
        assert refs[k].all_in_contact and refs[k + 1].all_in_contact  # the new gait starts down
        if d.to_gait == "trot":
            # From a crawl at rest, never in the middle of a body shift.
            assert not np.any(refs[k - 1].base_velocity_world) and refs[k - 1].base_yaw_rate == 0
            assert not np.any(refs[k].base_velocity_world)
    # trot -> crawl right away (next double support); crawl -> trot after the 0.5 s dwell.
    assert 2.0 <= switches[0].t < 2.0 + 0.5 * loco.gaits["trot"].config.period_s
    assert switches[1].t >= 6.5
    requests = [d for d in loco.log if d.event == "request"]
    assert [d.t for d in requests] == [pytest.approx(2.0), pytest.approx(6.5, abs=2 * DT)]
    assert all(d.h_gait == (-0.5 if d.to_gait == "crawl" else 0.5) for d in loco.log)


def test_references_are_continuous_across_the_switches(sequence):
    _, refs = sequence
    base = np.array([r.base_position_world for r in refs])
    yaw = np.array([r.base_yaw for r in refs])
    velocity = np.array([r.base_velocity_world for r in refs])
    feet = np.array([r.foot_position_world for r in refs])
    assert np.abs(np.diff(base, axis=0)).max() < 1e-3  # 1 ms ticks: < 1 m/s
    assert np.abs(np.diff(yaw)).max() < 1e-9
    assert np.linalg.norm(np.diff(feet, axis=0), axis=2).max() < 5e-3  # swing feet < 5 m/s
    assert np.abs(np.diff(velocity, axis=0)).max() < 5e-3  # accelerations < 5 m/s^2
    gaits = [r.gait for r in refs]
    assert "crawl" in gaits and gaits[0] == gaits[-1] == "trot"


def test_h_gait_may_be_a_function_of_the_base_position():
    seen = []

    def h(p):
        seen.append(p.copy())
        return -1.0

    loco = Locomotion()
    loco.step(0.0, Command(STANDING_HEIGHT), standing_state(), standing_feet(), h)
    np.testing.assert_allclose(seen[0], [0.0, 0.0])
    assert loco.gait == "crawl"  # a standing start is all feet down: switched at once
    with pytest.raises(CommandError, match="h_gait must be finite"):
        loco.step(0.001, Command(STANDING_HEIGHT), standing_state(), standing_feet(), np.nan)


def test_bad_selector_values():
    with pytest.raises(ConfigError, match="dwell_s"):
        SelectorConfig(dwell_s=-1.0)
    with pytest.raises(ConfigError, match="initial_gait"):
        SelectorConfig(initial_gait="gallop")


@pytest.mark.parametrize(
    ("key", "value"),
    [("delta", True), ("delta", float("nan")), ("dwell_s", -0.5), ("initial_gait", True)],
)
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ConfigError, match=f"SelectorConfig.{key}"):
        SelectorConfig(**{key: value})
