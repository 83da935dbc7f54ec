"""The plan tracker's clock, contact guard, probing and corrections, without the simulator: the
robot is fed the plan's own states, and the contact detection is scripted."""

import numpy as np
import pinocchio as pin
import pytest

from manway.errors import CommandError, ConfigError
from manway.robot.names import CONTACT_POINTS
from manway.transition import load_default_plan
from manway.transition.limb_steps import limb_corrections
from manway.transition.tracking import PlanTracker, TrackingConfig
from manway.types import Observation, RobotState


@pytest.fixture(scope="module")
def plan():
    return load_default_plan("down")


def _state(plan, i):
    return RobotState(q=plan.q[i].copy(), v=plan.v[i].copy(), t=float(plan.t[i]))


def _observed(state, contact):
    """What the tracker is given: ``state`` and the (5,) contact detection."""
    return Observation(state=state, contact=np.asarray(contact, dtype=bool))


def _first_touchdown(plan, contact):
    c = CONTACT_POINTS.index(contact)
    return int(np.flatnonzero(plan.active[1:, c] & ~plan.active[:-1, c])[0]) + 1


@pytest.mark.parametrize(
    "field, value",
    [
        ("probe_speed_mps", 0.0),
        ("max_wait_s", -1.0),
        ("release_tau_s", float("nan")),
        ("damping_m", True),
        ("debounce_ticks", 0),
        ("debounce_ticks", 2.5),
        ("settle_s", -0.1),
        ("settle_s", float("inf")),
        ("max_stop_m", 0.0),
        ("max_stop_m", float("nan")),
        ("max_liftoff_error_m", 0.0),
        ("max_liftoff_error_m", float("inf")),
        ("load_window_s", -0.5),
        ("max_load_kg", 0.0),
        ("max_load_moment_kgm", float("inf")),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=field):
        TrackingConfig(**{field: value})


def test_rejects_a_plan_for_another_robot_and_a_bad_detection(robot, plan):
    from dataclasses import replace

    short = replace(plan, q=plan.q[:, :-1])
    with pytest.raises(ConfigError, match="nq"):
        PlanTracker(robot, short)
    tracker = PlanTracker(robot, plan)
    with pytest.raises(CommandError, match="observation.contact"):
        tracker.step(Observation(_state(plan, 0), np.ones(4, dtype=bool)))
    # Contact flags must be booleans, not numbers that look like them.
    with pytest.raises(CommandError, match="observation.contact"):
        tracker.step(Observation(_state(plan, 0), plan.active[0].astype(float)))


def test_clock_runs_one_sample_per_tick_while_contacts_are_as_planned(robot, plan):
    tracker = PlanTracker(robot, plan)
    for i in range(200):
        _, tick = tracker.step(_observed(_state(plan, i), plan.active[i]))
        assert tick.index == i + 1 and not tick.waiting
        np.testing.assert_array_equal(tick.stance, plan.active[i + 1])
        assert tick.wbc.ok


def test_clock_waits_for_an_undetected_touchdown_and_keeps_the_old_supports(robot, plan):
    """The roller is planned down at the end of the first phase, when the front feet lift: if
    MuJoCo does not see it, the clock stops there, the front feet stay in stance and the
    roller's reference moves down at the probe speed; once it is seen, the clock runs on."""
    gate = _first_touchdown(plan, "roller")
    config = TrackingConfig(max_wait_s=0.5)
    tracker = PlanTracker(robot, plan, config)
    roller = CONTACT_POINTS.index("roller")
    for i in range(gate - 1):
        tracker.step(_observed(_state(plan, i), plan.active[i]))
    assert tracker.index == gate - 1
    blind = plan.active[gate - 1].copy()
    heights = []
    for _ in range(200):
        _, tick = tracker.step(_observed(_state(plan, gate - 1), blind))
        assert tick.index == gate - 1 and tick.waiting == ("roller",)
        assert tick.stance[:4].all() and not tick.stance[roller]
        robot.forward(tick.q_d)
        heights.append(robot.data.oMf[robot.roller_frames[0]].translation[2])
    # 199 ticks of probing at 0.05 m/s lower the roller's reference by about 1 cm.
    assert heights[0] - heights[-1] == pytest.approx(199 * 1e-3 * 0.05, rel=0.05)
    assert tracker.waited_s == pytest.approx(0.2)
    seen = blind.copy()
    seen[roller] = True
    for _ in range(config.debounce_ticks):
        _, tick = tracker.step(_observed(_state(plan, gate - 1), seen))
    assert tick.index == gate and not tick.waiting
    np.testing.assert_array_equal(tick.stance, plan.active[gate])


def test_a_wait_the_trunk_slides_out_of_runs_on_as_a_caught_touchdown(robot, plan):
    """The clock waits for the roller, but the measured trunk slides forward at 5 cm/s: once it
    has moved more than max_stop_m the clock runs on, the roller late and probed, the front
    feet (planned to lift there) kept in stance until it lands."""
    gate = _first_touchdown(plan, "roller")
    assert not PlanTracker(robot, plan).caught[gate]
    tracker = PlanTracker(robot, plan)
    roller = CONTACT_POINTS.index("roller")
    for i in range(gate - 1):
        tracker.step(_observed(_state(plan, i), plan.active[i]))
    blind = plan.active[gate - 1]
    ticks = []
    for k in range(400):
        sliding = _state(plan, gate - 1)
        sliding.q[0] += 0.05 * 1e-3 * k
        _, tick = tracker.step(_observed(sliding, blind))
        ticks.append(tick)
        if tick.index >= gate:
            break
    # Waiting while the trunk slid 1 cm (200 ticks at 5 cm/s), then on.
    assert len(ticks) == pytest.approx(202, abs=2) and tracker.run_on == 1
    assert ticks[-2].waiting == ("roller",) and tick.waiting == ()
    assert tick.late == ("roller",) and not tick.stance[roller] and tick.stance[:2].all()
    assert tracker.timed_out == ""


def test_a_probed_roller_is_held_at_its_measured_height_not_pressed_into_the_tray(robot, plan):
    """Seen after 0.2 s of probing, the roller's reference goes to the height it is measured at
    (the probe's 1 cm would otherwise press it into the tray for its whole stance); its x and
    y stay the plan's, since it rolls."""
    gate = _first_touchdown(plan, "roller")
    tracker = PlanTracker(robot, plan)
    roller = CONTACT_POINTS.index("roller")
    frame = robot.roller_frames[0]
    for i in range(gate - 1):
        tracker.step(_observed(_state(plan, i), plan.active[i]))
    blind = plan.active[gate - 1].copy()
    for _ in range(200):
        tracker.step(_observed(_state(plan, gate - 1), blind))
    seen = blind.copy()
    seen[roller] = True
    for _ in range(TrackingConfig().debounce_ticks):
        tracker.step(_observed(_state(plan, gate - 1), seen))
    # Measured with the extender 1 cm out: the roller off the plan's point in x and z.
    for _ in range(3):
        i = tracker.index
        state = _state(plan, i)
        state.q[robot.actuated_q_index[-1]] += 0.01
        _, tick = tracker.step(_observed(state, plan.active[i] | seen))
    robot.forward(state.q)
    measured = robot.data.oMf[frame].translation.copy()
    robot.forward(plan.q[tick.index])
    planned = robot.data.oMf[frame].translation.copy()
    robot.forward(tick.q_d)
    reference = robot.data.oMf[frame].translation
    assert abs(measured - planned).max() > 4e-3
    assert reference[2] == pytest.approx(measured[2], abs=1e-3)
    np.testing.assert_allclose(reference[:2], planned[:2], atol=1e-3)


def test_gives_up_after_max_wait_and_holds_the_pose(robot, plan):
    gate = _first_touchdown(plan, "roller")
    tracker = PlanTracker(robot, plan, TrackingConfig(max_wait_s=0.05))
    for i in range(gate - 1):
        tracker.step(_observed(_state(plan, i), plan.active[i]))
    blind = plan.active[gate - 1]
    for _ in range(80):
        _, tick = tracker.step(_observed(_state(plan, gate - 1), blind))
    assert tracker.timed_out == "roller"
    assert tick.index == gate - 1 and tick.stance[:4].all()
    # Seeing the roller now changes nothing: a timed-out tracker holds its pose.
    seen = blind.copy()
    seen[-1] = True
    for _ in range(5):
        _, tick = tracker.step(_observed(_state(plan, gate - 1), seen))
    assert tick.index == gate - 1


def test_stance_feet_are_latched_where_they_are(robot, plan):
    """A stance foot measured 1 cm off its planned point: the leg's reference is corrected so
    that, under the planned base, the foot is where it actually is."""
    tracker = PlanTracker(robot, plan)
    state = _state(plan, 0)
    q = state.q.copy()
    leg = robot.actuated_q_index[0:3]  # FR
    q[leg] += (0.03, -0.02, 0.02)
    robot.forward(q)
    measured = robot.data.oMf[robot.foot_frames[0]].translation.copy()
    for _ in range(3):
        _, tick = tracker.step(_observed(RobotState(q=q, v=state.v, t=0.0), plan.active[0]))
    robot.forward(tick.q_d)
    reference = robot.data.oMf[robot.foot_frames[0]].translation
    np.testing.assert_allclose(reference, measured, atol=1e-3)


def _mid_swing(plan, contact):
    """A sample half-way through ``contact``'s first swing."""
    c = CONTACT_POINTS.index(contact)
    off = np.flatnonzero(~plan.active[:, c])
    end = off[np.flatnonzero(np.diff(off) > 1)[0]] if (np.diff(off) > 1).any() else off[-1]
    return int((off[0] + end) // 2)


@pytest.mark.parametrize("contact", ["FR", "RL", "roller"])
def test_a_foot_off_the_stance_keeps_its_world_path_under_a_base_off_the_plan(robot, plan, contact):
    """Two trackers with the same history; on the last tick one measures the base on the plan,
    the other 1.3 cm and 0.02 rad off it, with a foot (or the roller) in the air. Under the base
    each measures, the foot's reference is at the same place in the world, where the plan's own
    joints would put it more than a centimetre off. The roller is not held: it moves with the
    base."""
    c = CONTACT_POINTS.index(contact)
    i = _mid_swing(plan, contact)
    frame = (tuple(robot.foot_frames) + (robot.roller_frames[0],))[c]
    trackers = PlanTracker(robot, plan), PlanTracker(robot, plan)
    for tracker in trackers:
        for k in range(i):
            tracker.step(_observed(_state(plan, k), plan.active[k]))
    on_plan = _state(plan, i)
    off_plan = _state(plan, i)
    offset = pin.SE3(pin.rpy.rpyToMatrix(0.01, -0.01, 0.015), np.array([0.01, -0.006, 0.005]))
    off_plan.q[:7] = pin.SE3ToXYZQUAT(offset * pin.XYZQUATToSE3(on_plan.q[:7]))
    points = []
    for tracker, measured in zip(trackers, (on_plan, off_plan), strict=True):
        _, tick = tracker.step(_observed(measured, plan.active[i]))
        assert not tick.stance[c]
        q = tick.q_d.copy()
        q[:7] = measured.q[:7]
        robot.forward(q)
        points.append(robot.data.oMf[frame].translation.copy())
    if contact == "roller":
        assert np.linalg.norm(points[1] - points[0]) > 0.01
        return
    # First order, re-solved every tick: under a millimetre of the 13 mm.
    np.testing.assert_allclose(points[1], points[0], atol=1e-3)
    uncorrected = plan.q[tick.index].copy()
    uncorrected[:7] = off_plan.q[:7]
    robot.forward(uncorrected)
    robot_plan = robot.data.oMf[frame].translation.copy()
    robot.forward(plan.q[tick.index])
    assert np.linalg.norm(robot_plan - robot.data.oMf[frame].translation) > 0.01


def test_limb_corrections_move_the_frame_by_the_displacement(robot, plan):
    q = plan.q[3000].copy()
    frame = robot.foot_frames[2]
    joints = robot.actuated_v_index[6:9]
    robot.forward(q)
    before = robot.data.oMf[frame].translation.copy()
    d = np.array([0.004, -0.003, -0.005])
    jacobian = robot.frame_jacobian(q, frame)[:3]
    (step,) = limb_corrections(jacobian[None], np.array([joints]), d[None], damping_m=1e-4)
    q2 = q.copy()
    q2[robot.actuated_q_index[6:9]] += step
    robot.forward(q2)
    np.testing.assert_allclose(robot.data.oMf[frame].translation - before, d, atol=2e-4)


def test_limb_corrections_are_the_damped_least_squares_step_of_each_limb():
    """Against J^T (J J^T + l^2 I)^-1 d on random Jacobians: limbs of 3 and 5 columns in one
    call (the shorter padded with -1, its padding's steps 0), a Jacobian of rank 1 (a
    stretched limb: only the damping keeps its step bounded), and no rows at all."""
    rng = np.random.default_rng(7)
    nv, damping = 12, 0.01
    jacobians = rng.normal(size=(3, 3, nv))
    jacobians[2] = np.outer(rng.normal(size=3), rng.normal(size=nv))
    columns = np.array([[6, 7, 8, -1, -1], [1, 3, 5, 9, 11], [0, 2, 4, -1, -1]])
    d = rng.normal(scale=0.01, size=(3, 3))
    steps = limb_corrections(jacobians, columns, d, damping)
    for i, cols in enumerate(columns):
        limb = cols[cols >= 0]
        j = jacobians[i][:, limb]
        expected = j.T @ np.linalg.solve(j @ j.T + damping**2 * np.eye(3), d[i])
        np.testing.assert_allclose(steps[i, : limb.size], expected, rtol=1e-10, atol=1e-14)
        assert np.all(steps[i, limb.size :] == 0.0)
    # The stretched limb's step stays below |d| / (2 l), the damped bound.
    assert np.linalg.norm(steps[2]) <= np.linalg.norm(d[2]) / (2 * damping) + 1e-12
    assert limb_corrections(jacobians[:0], columns[:0], d[:0], damping).shape == (0, 5)


def test_a_non_finite_measurement_gives_a_finite_command_and_is_forgotten(robot, plan):
    """NaN on the tick before the front feet lift off: the command stays finite, and the
    lifted legs' references are finite again once the measurements are."""
    gate = _first_touchdown(plan, "roller")
    tracker = PlanTracker(robot, plan)
    for i in range(gate - 1):
        tracker.step(_observed(_state(plan, i), plan.active[i]))
    bad = _state(plan, gate - 1)
    bad.q[8] = np.nan
    motor, tick = tracker.step(_observed(bad, plan.active[gate]))
    assert not tick.wbc.ok
    motor.validated(len(robot.actuated_joints))  # raises on a non-finite field
    for i in range(gate, gate + 20):
        motor, tick = tracker.step(_observed(_state(plan, i), plan.active[i]))
    assert not tick.stance[0] and tick.wbc.ok and np.isfinite(tick.q_d).all()


def test_settle_holds_the_first_sample_then_the_clock_runs(robot, plan):
    tracker = PlanTracker(robot, plan, TrackingConfig(settle_s=0.05))
    for _ in range(50):
        _, tick = tracker.step(_observed(_state(plan, 0), plan.active[0]))
        assert tick.index == 0 and not tick.waiting
    _, tick = tracker.step(_observed(_state(plan, 0), plan.active[0]))
    assert tick.index == 1


def test_settle_blends_from_the_first_measurement_to_the_plan_start(robot, plan):
    tracker = PlanTracker(robot, plan, TrackingConfig(settle_s=0.1))
    start = _state(plan, 0)
    start.q[0] -= 0.03
    bases = []
    for _ in range(101):
        _, tick = tracker.step(_observed(start, plan.active[0]))
        bases.append(tick.q_d[:3].copy())
    np.testing.assert_allclose(bases[0], start.q[:3], atol=1e-12)
    np.testing.assert_allclose(bases[50], plan.q[0, :3] - (0.015, 0, 0), atol=1e-9)
    # The blend ends on the plan's start, and the clock then runs from it.
    assert tick.index == 1
    np.testing.assert_allclose(bases[100], plan.q[1, :3], atol=1e-12)


def _touchdown_of(plan, contacts):
    """The sample where exactly ``contacts`` touch down."""
    wanted = np.isin(CONTACT_POINTS, contacts)
    arrivals = plan.active[1:] & ~plan.active[:-1]
    return int(np.flatnonzero((arrivals == wanted).all(axis=1))[0]) + 1


def test_only_a_touchdown_its_supports_cannot_stop_the_plan_before_is_caught(robot, plan):
    """The down plan's rear feet land while the trunk moves at 0.45 m/s on two stretched front
    legs and the roller: that stop takes centimetres. The roller and the front feet land with
    the trunk nearly still: a stop there takes under a millimetre."""
    tracker = PlanTracker(robot, plan)
    rear = _touchdown_of(plan, ["RR", "RL"])
    assert np.flatnonzero(tracker.caught).tolist() == [rear]
    assert tracker.stop_distance_m[rear] > 0.05
    for contacts in (["roller"], ["FR", "FL"]):
        assert tracker.stop_distance_m[_touchdown_of(plan, contacts)] < 2e-3
    assert np.isnan(tracker.stop_distance_m[rear - 1])
    # A bound above every stop catches none: each touch-down is waited for.
    generous = PlanTracker(robot, plan, TrackingConfig(max_stop_m=1.0))
    assert not generous.caught.any()


def _to_caught_touchdown(robot, plan, config=TrackingConfig()):
    tracker = PlanTracker(robot, plan, config)
    rear = _touchdown_of(plan, ["RR", "RL"])
    while tracker.index < rear - 1:
        # Every earlier touch-down seen as planned (the clock waits out its debounce).
        i = tracker.index
        tracker.step(_observed(_state(plan, i), plan.active[i] | plan.active[i + 1]))
    return tracker, rear


def test_a_late_contact_at_a_caught_touchdown_keeps_the_clock_and_the_supports(robot, plan):
    """The rear feet not seen at their caught touch-down: the clock runs on, the rear feet stay
    out of stance and are probed down, the roller the plan lifts then stays in stance; once
    they are seen they join the stance, and the roller leaves it."""
    tracker, rear = _to_caught_touchdown(robot, plan)
    feet = [CONTACT_POINTS.index(f) for f in ("RR", "RL")]
    roller = CONTACT_POINTS.index("roller")
    blind = plan.active[rear - 1].copy()
    waited = tracker.waited_s
    drop = []
    for i in range(rear - 1, rear + 99):
        _, tick = tracker.step(_observed(_state(plan, i), blind))
        assert tick.index == i + 1 and not tick.waiting and tick.late == ("RR", "RL")
        assert tick.stance[roller] and not tick.stance[feet].any() and tick.stance[:2].all()
        robot.forward(tick.q_d)
        probed = robot.data.oMf[robot.foot_frames[2]].translation[2]
        robot.forward(plan.q[tick.index])
        drop.append(robot.data.oMf[robot.foot_frames[2]].translation[2] - probed)
    # The probe lowers them at its speed, the clock running (100 ticks: 5 mm).
    assert drop[-1] == pytest.approx(100 * 1e-3 * 0.05, rel=0.1)
    assert tracker.late_s == pytest.approx(0.1, abs=1.5e-3) and tracker.waited_s == waited
    assert tracker.planned_contact[feet].all()
    seen = blind.copy()
    seen[feet] = True
    for _ in range(TrackingConfig().debounce_ticks):
        i = tracker.index
        _, tick = tracker.step(_observed(_state(plan, i), seen))
    assert not tick.late
    np.testing.assert_array_equal(tick.stance, plan.active[tick.index])
    assert not tick.stance[roller]


def test_a_late_contact_that_never_lands_times_out_and_holds(robot, plan):
    tracker, rear = _to_caught_touchdown(robot, plan, TrackingConfig(max_wait_s=0.05))
    blind = plan.active[rear - 1]
    for i in range(rear - 1, rear + 60):
        _, tick = tracker.step(_observed(_state(plan, i), blind))
    assert tracker.timed_out == "RR"
    held = tick.index
    for _ in range(5):
        _, tick = tracker.step(_observed(_state(plan, held), blind))
    assert tick.index == held


def _trunk_mass(tracker):
    return tracker.wbc._model.inertias[tracker.robot.trunk_joint].mass


def test_a_known_trunk_load_is_in_the_qp_from_the_first_tick_and_the_robot_is_untouched(
    robot, plan
):
    from manway.control.trunk_load import TrunkLoad

    nominal = robot.model.inertias[robot.trunk_joint].mass
    load = TrunkLoad(1.5, np.array([0.1, 0.0, 0.0]), 10)
    tracker = PlanTracker(robot, plan, load=load)
    assert tracker.load is load
    assert _trunk_mass(tracker) == pytest.approx(nominal + 1.5)
    assert robot.model.inertias[robot.trunk_joint].mass == nominal
    tracker.step(_observed(_state(plan, 0), plan.active[0]))
    tracker.reset()
    assert tracker.load is load and _trunk_mass(tracker) == pytest.approx(nominal + 1.5)


@pytest.mark.parametrize("window_s, bound_kg", [(0.0, 5.0), (0.05, 5.0), (0.05, 1e-9)])
def test_the_settle_identifies_a_load_within_its_bounds(robot, plan, window_s, bound_kg):
    """Fed the plan's standing start, the model's own balance: a load near zero (the torques
    are the QP's for the model as built), identified over the window's ticks and applied
    unless it is beyond the bound."""
    config = TrackingConfig(settle_s=0.1, load_window_s=window_s, max_load_kg=bound_kg)
    tracker = PlanTracker(robot, plan, config)
    for _ in range(101):
        tracker.step(_observed(_state(plan, 0), plan.active[0]))
    if window_s == 0.0:
        assert tracker.identified is None and tracker.load is None
        return
    assert tracker.identified is not None
    # Every tenth of the settle's last 50 ticks.
    assert tracker.identified.samples == 5
    assert abs(tracker.identified.mass_kg) < 0.01
    assert tracker.identified_applied == (bound_kg > 1.0)
    assert (tracker.load is tracker.identified) == (bound_kg > 1.0)


def _liftoff_of(plan, contacts):
    """The sample where exactly ``contacts`` lift off."""
    wanted = np.isin(CONTACT_POINTS, contacts)
    departures = plan.active[:-1] & ~plan.active[1:]
    return int(np.flatnonzero((departures == wanted).all(axis=1))[0]) + 1


def _to_before(tracker, plan, sample):
    """The tracker fed the plan's states, every contact seen as planned, to ``sample`` - 1."""
    while tracker.index < sample - 1:
        i = tracker.index
        tracker.step(_observed(_state(plan, i), plan.active[i] | plan.active[i + 1]))


def test_a_liftoff_is_held_while_the_base_is_off_the_plan(robot, plan):
    """The front feet are due to lift off with the base measured 3 cm off the plan: the clock
    holds, the feet stay in stance and the reference stands still, until the base is back
    within max_liftoff_error_m; then they lift off."""
    lift = _liftoff_of(plan, ["FR", "FL"])
    tracker = PlanTracker(robot, plan)
    assert tracker.holdable[lift]
    _to_before(tracker, plan, lift)
    seen = plan.active[lift - 1] | plan.active[lift]
    front = np.isin(CONTACT_POINTS, ["FR", "FL"])
    for _ in range(150):
        pushed = _state(plan, lift - 1)
        pushed.q[0] += 0.03
        _, tick = tracker.step(_observed(pushed, seen))
        assert tick.index == lift - 1 and set(tick.waiting) == {"FR", "FL"}
        assert tick.stance[front].all()
    assert tracker.held_s == pytest.approx(0.150)
    back = _state(plan, lift - 1)
    back.q[0] += 0.015
    _, tick = tracker.step(_observed(back, seen))
    assert tick.index == lift and not tick.waiting and not tick.stance[front].any()
    assert tracker.held_run_on == 0 and tracker.timed_out == ""


def test_a_hold_that_runs_out_lifts_off(robot, plan):
    """A base that stays off the plan (a load the QP cannot pull back) delays the lift-off by
    max_wait_s, not forever."""
    lift = _liftoff_of(plan, ["FR", "FL"])
    tracker = PlanTracker(robot, plan, TrackingConfig(max_wait_s=0.1))
    _to_before(tracker, plan, lift)
    seen = plan.active[lift - 1] | plan.active[lift]
    ticks = 0
    while tracker.index < lift and ticks < 200:
        off = _state(plan, tracker.index)
        off.q[1] += 0.025
        tracker.step(_observed(off, seen))
        ticks += 1
    assert ticks == pytest.approx(101, abs=1) and tracker.held_run_on == 1
    assert tracker.timed_out == ""


def test_no_liftoff_is_held_on_fewer_than_three_feet(robot, plan):
    """The down plan lifts the roller as the rear feet land, the trunk at 0.45 m/s on the two
    front feet and the roller: a stop there is no safe state, so a base off the plan does not
    hold it (the rear feet seen, the clock runs on)."""
    lift = _liftoff_of(plan, ["roller"])
    tracker = PlanTracker(robot, plan)
    assert tracker.holdable[
        [_liftoff_of(plan, ["FR", "FL"]), _liftoff_of(plan, ["RR", "RL"])]
    ].all()
    assert not tracker.holdable[lift]
    _to_before(tracker, plan, lift)
    off = _state(plan, lift - 1)
    off.q[0] -= 0.03
    seen = plan.active[lift - 1] | plan.active[lift]
    for _ in range(TrackingConfig().debounce_ticks + 1):
        _, tick = tracker.step(_observed(off, seen))
    assert tick.index >= lift and tracker.held_s == 0.0
