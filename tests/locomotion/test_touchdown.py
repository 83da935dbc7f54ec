"""The gaits on detected contact, rolled out kinematically on ground that is lower or higher
under one foot: a late foot searches down, an early one goes to stance, and a detection that
agrees with the schedule changes nothing."""

import dataclasses

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.locomotion import (
    Command,
    CrawlConfig,
    LegGeometry,
    Locomotion,
    SelectorConfig,
    TouchdownConfig,
    TrotConfig,
    search_down,
)
from manway.locomotion.touchdown import early_touchdown
from manway.robot.names import FEET

from .kinematic import (
    STANDING_HEIGHT,
    rollout_on_ground,
    standing_feet,
    standing_state,
    tracked_state,
)

DT = 1e-3
RADIUS = LegGeometry().foot_radius_m
TOUCHDOWN = TouchdownConfig()
TOLERANCE = 1e-3  # rollout_on_ground's detection tolerance
TROT = Command(STANDING_HEIGHT, vx=0.3)
CRAWL = Command(STANDING_HEIGHT, vx=0.1)


def _trot() -> Locomotion:
    return Locomotion(trot=TrotConfig(), selector=SelectorConfig(initial_gait="trot"))


def _crawl() -> Locomotion:
    return Locomotion(crawl=CrawlConfig(), selector=SelectorConfig(initial_gait="crawl"))


def _offset(foot: str, dz: float) -> np.ndarray:
    offset = np.zeros(4)
    offset[FEET.index(foot)] = dz
    return offset


def _first_touchdown(loco: Locomotion, foot: str):
    return next(r for r in loco.touchdowns if r.foot == foot)


def test_search_down_is_bounded_in_speed_and_depth():
    assert search_down(TOUCHDOWN, 0.0) == (0.0, -TOUCHDOWN.search_speed_mps)
    depth, vz = search_down(TOUCHDOWN, 0.01)
    assert depth == pytest.approx(0.01 * TOUCHDOWN.search_speed_mps)
    assert vz == -TOUCHDOWN.search_speed_mps
    assert search_down(TOUCHDOWN, 10.0) == (TOUCHDOWN.search_depth_m, 0.0)


def test_trot_late_foot_stays_in_swing_and_searches_down():
    loco = _trot()
    refs, measured, _ = rollout_on_ground(loco, TROT, 0.6, _offset("FR", -0.02), dt=DT)
    i = FEET.index("FR")
    first = _first_touchdown(loco, "FR")
    # Past the curve's end (the tick at it, within rounding, still evaluates the curve).
    after = [k for k, r in enumerate(refs) if r.t > first.t_touchdown + 1e-9]
    found = next(k for k in after if refs[k].in_contact[i])
    searching = range(after[0], found)
    # 2 cm at the search speed, within the tolerance of the detection and a tick.
    expected_s = (0.02 - TOLERANCE) / TOUCHDOWN.search_speed_mps
    assert (found - after[0]) * DT == pytest.approx(expected_s, abs=2.5 * DT)
    z = np.array([refs[k].foot_position_world[i, 2] for k in searching])
    np.testing.assert_allclose(np.diff(z), -TOUCHDOWN.search_speed_mps * DT, atol=1e-12)
    assert z[0] == pytest.approx(RADIUS, abs=TOUCHDOWN.search_speed_mps * DT)
    for k in searching:
        assert refs[k].foot_velocity_world[i, 2] == -TOUCHDOWN.search_speed_mps
        assert "FR" in refs[k].touchdown_world
    # Latched where it was found: on the lower ground, and held there through the stance.
    landed = measured[found, i]
    assert RADIUS - 0.02 <= landed[2] <= RADIUS - 0.02 + TOLERANCE
    liftoff = next(k for k in range(found, len(refs)) if not refs[k].in_contact[i])
    for k in range(found, liftoff):
        np.testing.assert_array_equal(refs[k].foot_position_world[i], landed)
    # Its pair mate, on the flat ground, lands with the schedule (a tick early at most).
    j = FEET.index("RL")
    assert all(refs[k].in_contact[j] for k in after[:50])


def test_trot_search_holds_at_its_depth_until_the_other_pair_lifts_off():
    """Over a hole: the search goes 1 cm down (a shallow depth, reached within the double
    support), holds, and ends when the other pair lifts off, the foot in stance as planned
    where the search got to: never more than one pair planned in the air."""
    depth = 0.01
    touchdown = TouchdownConfig(search_depth_m=depth)
    loco = Locomotion(
        trot=TrotConfig(touchdown=touchdown), selector=SelectorConfig(initial_gait="trot")
    )
    refs, measured, _ = rollout_on_ground(loco, TROT, 0.7, _offset("FR", -0.10), dt=DT)
    i, j = FEET.index("FR"), FEET.index("FL")
    first = _first_touchdown(loco, "FR")
    other = next(r for r in loco.touchdowns if r.foot == "FL" and r.t_liftoff > first.t_liftoff)
    window = [k for k, r in enumerate(refs) if first.t_touchdown <= r.t < other.t_liftoff]
    assert len(window) == pytest.approx(TrotConfig().double_support_s / DT, abs=1)
    assert not any(refs[k].in_contact[i] for k in window)
    z = np.array([refs[k].foot_position_world[i, 2] for k in window])
    assert z.min() == pytest.approx(RADIUS - depth, abs=1e-12)
    assert z[-1] == z.min()
    k = window[-1] + 1
    assert not refs[k].in_contact[j] and refs[k].in_contact[i]
    np.testing.assert_allclose(refs[k].foot_position_world[i, :2], measured[k, i, :2])
    assert refs[k].foot_position_world[i, 2] == pytest.approx(RADIUS - depth, abs=1e-12)
    assert max(int((~ref.in_contact).sum()) for ref in refs) == 2


def _crawl_requested_during_second_fr_swing(touchdown: TouchdownConfig, ground_dz: float):
    """A trot at 0.3 m/s whose FR foot finds ground ``ground_dz`` lower from its second swing
    on, the crawl requested (h_gait < 0 past a base x) in the middle of that swing."""
    plain = Locomotion(trot=TrotConfig(touchdown=touchdown))
    plain_refs, _, _ = rollout_on_ground(plain, TROT, 1.0, np.zeros(4), dt=DT)
    second = [r for r in plain.touchdowns if r.foot == "FR"][1]
    mid = 0.5 * (second.t_liftoff + second.t_touchdown)
    x_request = next(r for r in plain_refs if r.t >= mid).base_position_world[0]
    loco = Locomotion(trot=TrotConfig(touchdown=touchdown))
    refs, measured, _ = rollout_on_ground(
        loco,
        TROT,
        1.2,
        _offset("FR", ground_dz),
        h_gait=lambda p: -1.0 if p[0] >= x_request else 1.0,
        dt=DT,
        offset_from_s=second.t_liftoff,
    )
    return loco, refs, measured, second


@pytest.mark.parametrize(
    ("ground_dz", "found"),
    [(-0.03, True), (-0.10, False)],
    ids=["found-after-the-double-support", "never-found"],
)
def test_a_pending_crawl_holds_the_trot_down_until_a_late_foot_lands(ground_dz, found):
    """FR lands late, past the double support (a 0.3 m/s search, 3 cm lower; or a hole):
    while the crawl is pending the other pair does not lift off, so the crawl takes over from
    four feet down: when FR is found, or at the search's timeout, FR in stance where the
    search got to. On the schedule alone FR would be handed over in the air."""
    touchdown = TouchdownConfig(search_speed_mps=0.3)
    loco, refs, measured, second = _crawl_requested_during_second_fr_swing(touchdown, ground_dz)
    (request,) = [d for d in loco.log if d.event == "request"]
    (switch,) = loco.selector.switches
    assert second.t_liftoff < request.t < second.t_touchdown
    assert (switch.from_gait, switch.to_gait) == ("trot", "crawl")
    fr, fl, rr = (FEET.index(f) for f in ("FR", "FL", "RR"))
    t = np.array([r.t for r in refs])
    held = np.flatnonzero((t >= second.t_touchdown) & (t < switch.t))
    held_s = len(held) * DT
    double_support = TrotConfig().double_support_s
    if found:
        expected = (-ground_dz - TOLERANCE) / touchdown.search_speed_mps
        assert held_s == pytest.approx(expected, abs=2.5 * DT)
    else:
        assert held_s == pytest.approx(touchdown.search_timeout_s, abs=1.5 * DT)
    assert held_s > double_support + 5 * DT  # past the schedule's lift-off of FL and RR
    for k in held:
        assert not refs[k].in_contact[fr]
        assert refs[k].in_contact[fl] and refs[k].in_contact[rr]
    k = int(np.searchsorted(t, switch.t - 1e-9))
    assert refs[k].gait == "crawl" and refs[k].all_in_contact
    stance = refs[k].foot_position_world[fr]
    np.testing.assert_allclose(stance[:2], measured[k - 1, fr, :2], atol=1e-9)
    if found:
        assert stance[2] == pytest.approx(RADIUS + ground_dz, abs=TOLERANCE)
    else:
        assert stance[2] == pytest.approx(RADIUS - touchdown.search_depth_m, abs=1e-9)
    assert max(int((~r.in_contact).sum()) for r in refs) == 2


def test_trot_early_foot_goes_to_stance_on_the_higher_ground():
    loco = _trot()
    refs, measured, _ = rollout_on_ground(loco, TROT, 0.6, _offset("FR", 0.02), dt=DT)
    i = FEET.index("FR")
    first = _first_touchdown(loco, "FR")
    landed = next(k for k, r in enumerate(refs) if r.t > first.t_liftoff + 0.01 and r.in_contact[i])
    duration = first.t_touchdown - first.t_liftoff
    t = refs[landed].t
    assert first.t_liftoff + TOUCHDOWN.early_fraction * duration <= t < first.t_touchdown - 0.01
    assert RADIUS + 0.02 <= measured[landed, i, 2] <= RADIUS + 0.02 + TOLERANCE
    # Latched at the measured (x, y), pressing on the higher ground (z at the planned touchdown).
    latched = [*measured[landed, i, :2], RADIUS]
    liftoff = next(k for k in range(landed, len(refs)) if not refs[k].in_contact[i])
    for k in range(landed, liftoff):
        np.testing.assert_array_equal(refs[k].foot_position_world[i], latched)


def test_crawl_late_foot_holds_the_next_step_back():
    loco = _crawl()
    refs, measured, _ = rollout_on_ground(loco, CRAWL, 1.2, _offset("FL", -0.02), h_gait=-1.0)
    i = FEET.index("FL")
    first = _first_touchdown(loco, "FL")
    # Past the curve's end (the tick at it, within rounding, still evaluates the curve).
    after = [k for k, r in enumerate(refs) if r.t > first.t_touchdown + 1e-9]
    found = next(k for k in after if refs[k].in_contact[i])
    expected_s = (0.02 - TOLERANCE) / TOUCHDOWN.search_speed_mps
    assert (found - after[0]) * DT == pytest.approx(expected_s, abs=2.5 * DT)
    for k in range(after[0], found):
        assert refs[k].phase == "swing_FL"
        # (the first tick may still be the curve's own end, at rest, by rounding)
        if k > after[0]:
            assert refs[k].foot_velocity_world[i, 2] == -TOUCHDOWN.search_speed_mps
        np.testing.assert_array_equal(refs[k].base_velocity_world, 0.0)
    assert refs[found].phase == "shift_RR"
    assert RADIUS - 0.02 <= measured[found, i, 2] <= RADIUS - 0.02 + TOLERANCE
    np.testing.assert_array_equal(refs[-1].foot_position_world[i], measured[found, i])


def test_crawl_early_foot_starts_the_next_step_early():
    loco = _crawl()
    refs, measured, _ = rollout_on_ground(loco, CRAWL, 1.2, _offset("FL", 0.02), h_gait=-1.0)
    i = FEET.index("FL")
    first = _first_touchdown(loco, "FL")
    landed = next(k for k, r in enumerate(refs) if r.t > first.t_liftoff and r.in_contact[i])
    assert refs[landed].t < first.t_touchdown - 0.01
    assert refs[landed].phase == "shift_RR"
    assert refs[landed - 1].phase == "swing_FL"
    assert RADIUS + 0.02 <= measured[landed, i, 2] <= RADIUS + 0.02 + TOLERANCE
    latched = [*measured[landed, i, :2], RADIUS]
    np.testing.assert_array_equal(refs[-1].foot_position_world[i], latched)


@pytest.mark.parametrize(
    ("make", "command", "h_gait"),
    [(_trot, TROT, 1.0), (_crawl, CRAWL, -1.0)],
    ids=["trot", "crawl"],
)
def test_a_detection_that_agrees_with_the_schedule_changes_nothing(make, command, h_gait):
    """Contacts detected exactly as planned (from the first stance tick on) give the same
    references, to the bit, as no detection at all."""
    runs = []
    for scripted in (False, True):
        loco = make()
        state, feet = standing_state(), standing_feet()
        refs = []
        for k in range(2500):
            # The unscripted run's own contact plan: what a detector that agrees with it sees.
            contact = np.array(runs[0][k].in_contact) if scripted else None
            ref = loco.step(k * 2e-3, command, state, feet, h_gait, contact)
            refs.append(ref)
            # The measured feet lag and hover a few mm, so a latch at the wrong place shows.
            state, feet = tracked_state(ref), ref.foot_position_world + [0.003, -0.002, 0.004]
        runs.append(refs)
    assert len(runs[0]) == len(runs[1])
    for a, b in zip(*runs, strict=True):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, dict):
                assert x.keys() == y.keys()
                for key in x:
                    np.testing.assert_array_equal(x[key], y[key])
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"{field.name} at t = {a.t}")


def test_bad_contact_input_raises():
    loco = _trot()
    state, feet = standing_state(), standing_feet()
    with pytest.raises(CommandError, match="contact"):
        loco.step(0.0, TROT, state, feet, 1.0, np.ones(5, dtype=bool))
    with pytest.raises(CommandError, match="contact"):
        loco.step(0.0, TROT, state, feet, 1.0, np.ones(4))


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("search_speed_mps", 0.0),
        ("search_speed_mps", True),
        ("search_depth_m", -0.01),
        ("search_depth_m", float("nan")),
        ("early_fraction", 0.0),
        ("early_fraction", 1.5),
        ("early_max_height_m", -0.01),
    ],
)
def test_bad_touchdown_config_names_the_key(key, value):
    with pytest.raises(ConfigError, match=f"TouchdownConfig.{key}"):
        TouchdownConfig(**{key: value})


def test_a_detection_high_in_the_air_or_early_in_the_swing_is_not_a_touchdown():
    """A detector stuck on "contact": the foot still swings until both gates pass, the swing's
    fraction and the height above the planned touchdown."""
    loco = _trot()
    state, feet = standing_state(), standing_feet()
    always = np.ones(4, dtype=bool)
    refs = []
    for k in range(400):
        refs.append(loco.step(k * DT, TROT, state, feet, 1.0, always))
        state, feet = tracked_state(refs[-1]), refs[-1].foot_position_world.copy()
    first = _first_touchdown(loco, "FR")
    i = FEET.index("FR")
    landed = next(k for k, r in enumerate(refs) if r.t > first.t_liftoff and r.in_contact[i])
    duration = first.t_touchdown - first.t_liftoff
    assert refs[landed].t >= first.t_liftoff + TOUCHDOWN.early_fraction * duration
    height = refs[landed - 1].foot_position_world[i, 2] - RADIUS  # the foot measured then
    assert height <= TOUCHDOWN.early_max_height_m
    assert height > TOUCHDOWN.early_max_height_m - 0.01  # so it was the height gate that held


def _rollout_undetected(locomotion: Locomotion, command: Command, duration_s: float):
    """Flat ground, and a detector that never reports a contact: the feet track their
    references but stop on the ground. Returns the references and the measured feet."""
    state, feet = standing_state(), standing_feet()
    refs, measured = [], []
    blind = np.zeros(4, dtype=bool)
    for k in range(int(round(duration_s / DT)) + 1):
        feet[:, 2] = np.maximum(feet[:, 2], RADIUS)
        ref = locomotion.step(k * DT, command, state, feet, 1.0, blind)
        refs.append(ref)
        measured.append(feet.copy())
        state, feet = tracked_state(ref), ref.foot_position_world.copy()
    return refs, np.array(measured)


@pytest.mark.parametrize("gait", ["trot", "crawl"])
def test_a_foot_stopped_by_the_ground_is_found_though_not_detected(gait):
    """A foot resting lightly on the tray may not pass the force cues: the search finds it by
    its kinematics (it stops going down while its reference goes on) within blocked_s, long
    before the search's depth, and latches it on the ground."""
    loco = _trot() if gait == "trot" else _crawl()
    command = TROT if gait == "trot" else CRAWL
    refs, _ = _rollout_undetected(loco, command, 1.5 if gait == "trot" else 3.0)
    first = next(r for r in loco.touchdowns if r.t_touchdown < refs[-1].t - 0.1)
    i = FEET.index(first.foot)
    after = [r for r in refs if r.t >= first.t_touchdown]
    landed = next(k for k, r in enumerate(after) if r.in_contact[i])
    assert landed * DT <= TOUCHDOWN.blocked_s + 0.005
    deepest = min(r.foot_position_world[i, 2] for r in after[: landed + 1])
    assert deepest >= RADIUS - TOUCHDOWN.search_speed_mps * (TOUCHDOWN.blocked_s + 0.005)
    assert after[landed].foot_position_world[i, 2] == pytest.approx(RADIUS)


def test_the_crawl_does_not_search_for_ever():
    """FR over a hole deeper than the search: after search_timeout_s it is put in stance as
    on the schedule, and the crawl steps on with the other legs."""
    loco = _crawl()
    refs, _, _ = rollout_on_ground(loco, CRAWL, 4.0, _offset("FR", -0.10), dt=DT)
    fr = _first_touchdown(loco, "FR")
    i = FEET.index("FR")
    give_up = fr.t_touchdown + TOUCHDOWN.search_timeout_s
    in_stance = [r.in_contact[i] for r in refs if give_up + 0.01 <= r.t <= give_up + 0.05]
    assert in_stance and all(in_stance)
    later = {r.foot for r in loco.touchdowns if r.t_liftoff > give_up}
    assert later - {"FR"}, "the crawl stopped stepping"


def test_an_early_contact_short_of_the_target_is_not_a_touchdown():
    swing = (0.0, 0.2)
    target = np.array([0.30, 0.10, RADIUS])
    near = target + np.array([0.01, -0.01, 0.01])
    short = target + np.array([-TOUCHDOWN.early_max_offset_m - 0.01, 0.0, 0.0])
    assert early_touchdown(TOUCHDOWN, 0.19, *swing, near, target)
    assert not early_touchdown(TOUCHDOWN, 0.19, *swing, short, target)
    assert not early_touchdown(TOUCHDOWN, 0.05, *swing, near, target)  # too soon in the swing
