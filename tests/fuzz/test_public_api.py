"""Fuzzing the public API: any input, finite or not, gives a defined result or a ManwayError.

A defined result is finite and within its bounds (commands in the box U, torques within the
effort limits, joint targets within the joint range); never another exception, never NaN out.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from manway.control import ImpedanceIntegrator, WholeBodyQP
from manway.errors import ManwayError
from manway.geometry import Manway
from manway.locomotion.leg_ik import a1_legs
from manway.robot import RobotModel
from manway.robot.names import FEET
from manway.safety import (
    CircleBarrier,
    FootholdReplanner,
    ReachableReplanner,
    ReplanContext,
    SafetyFilter,
    paper_barriers,
)
from manway.sim.plant import MuJoCoPlant
from manway.types import MotorCommand, RobotState

FUZZ = settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
_SPECIAL = [0.0, -0.0, 1e-300, 1e6, -1e6, 1e10, 1e100, -1e300, 1.7e308, np.nan, np.inf, -np.inf]
#: Any float: moderate ones, and the values that break arithmetic.
ANY = st.one_of(
    st.floats(-10.0, 10.0), st.sampled_from(_SPECIAL), st.floats(allow_nan=True, width=64)
)
MODERATE = st.floats(-3.0, 3.0)
#: Inputs that are not numbers at all.
GARBAGE = st.one_of(st.text(max_size=3), st.none(), st.lists(st.text(max_size=2), max_size=3))


def vectors(n: int, elements: st.SearchStrategy = ANY) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, n, elements=elements)


def perturbed(base: np.ndarray) -> st.SearchStrategy[np.ndarray]:
    """``base`` with a few entries replaced by arbitrary floats."""
    n = base.size
    return st.lists(st.tuples(st.integers(0, n - 1), ANY), max_size=3).map(
        lambda changes: _replaced(base, changes)
    )


def _replaced(base: np.ndarray, changes: list[tuple[int, float]]) -> np.ndarray:
    out = np.array(base, dtype=float)
    for i, value in changes:
        out[i] = value
    return out


def _defined(value: np.ndarray) -> bool:
    return bool(np.isfinite(np.asarray(value, dtype=float)).all())


# ------------------------------------------------------------------------------- barriers
BARRIERS = [*paper_barriers(), CircleBarrier(np.array([0.5, 0.0]), 1.4)]


@pytest.mark.parametrize("barrier", BARRIERS, ids=["path", "gait", "wall"])
@FUZZ
@given(p=st.one_of(vectors(2), hnp.arrays(np.float64, (3, 2), elements=ANY)))
def test_barrier_h_and_gradient_are_defined(barrier, p: np.ndarray) -> None:
    with np.errstate(all="ignore"):
        try:
            h, g = barrier.h(p), barrier.grad(p)
        except ManwayError:
            return
    assert np.shape(h) == p.shape[:-1] and np.shape(g) == p.shape
    finite = np.isfinite(p).all(axis=-1)
    # A finite position never gives NaN (a huge one may overflow to +-inf); a non-finite one
    # never gives a finite h that would pass for safe or unsafe.
    assert not np.isnan(h[finite]).any() and not np.isnan(g[finite]).any()
    assert not np.isfinite(h[~finite]).any()


# ---------------------------------------------------------------------------- safety filter
@FUZZ
@given(
    x=st.one_of(vectors(4), vectors(3), vectors(4, MODERATE), GARBAGE),
    nu_d=st.one_of(vectors(2), GARBAGE),
)
def test_safety_filter_returns_a_command_in_the_box(x: np.ndarray, nu_d: np.ndarray) -> None:
    f = SafetyFilter(paper_barriers())
    nu, info = f(x, nu_d)
    assert _defined(nu)
    assert np.all(np.abs(nu) <= np.asarray(f.config.bound) * (1 + 1e-9))
    assert info.status in ("ok", "invalid_state", "invalid_command", "outside_safe_set") or (
        info.solver == "fallback"
    )


# -------------------------------------------------------------------------- re-planners
MANWAY = Manway()


@FUZZ
@given(x_f=st.one_of(vectors(2), vectors(3), vectors(2, MODERATE), vectors(5), GARBAGE))
def test_foothold_replanner_gives_a_foothold_outside_or_flags_the_input(x_f) -> None:
    replanner = FootholdReplanner.from_manway(MANWAY)
    with np.errstate(all="ignore"):
        safe, info = replanner(x_f)
    if info.status == "invalid_input":
        return
    assert _defined(safe) and safe.shape == np.shape(x_f)
    assert not replanner.contains(safe) or not info.inside


@pytest.fixture(scope="module")
def reachable_replanner() -> ReachableReplanner:
    return ReachableReplanner(MANWAY, a1_legs())


@FUZZ
@given(
    foot=st.sampled_from(FEET),
    planned=st.one_of(vectors(2), vectors(2, MODERATE), vectors(3)),
    base=st.one_of(vectors(2, MODERATE), vectors(2)),
    velocity=vectors(2, st.floats(-1.0, 1.0)),
    yaw=ANY,
    height=st.one_of(st.floats(0.2, 0.35), ANY),
)
def test_reachable_replanner_gives_a_finite_foothold(
    reachable_replanner, foot, planned, base, velocity, yaw, height
) -> None:
    try:
        context = ReplanContext(0.0, base, yaw, velocity, height, np.zeros((4, 2)) + base)
    except ManwayError:
        return
    with np.errstate(all="ignore"):
        safe, record = reachable_replanner(foot, planned, context)
    if record.status == "invalid_input":
        return
    assert _defined(safe) and safe.shape == (2,)
    assert record.status == "stay" or not reachable_replanner.projection().contains(safe)


@FUZZ
@given(planned=GARBAGE)
def test_reachable_replanner_refuses_a_foothold_that_is_not_numbers(
    reachable_replanner, planned
) -> None:
    context = ReplanContext(0.0, np.zeros(2), 0.0, np.zeros(2), 0.25, np.zeros((4, 2)))
    try:
        safe, record = reachable_replanner("FR", planned, context)
    except ManwayError:
        return
    assert record.status == "invalid_input"


# ------------------------------------------------------------------------------- WBC
@pytest.fixture(scope="module")
def wbc(robot: RobotModel) -> WholeBodyQP:
    return WholeBodyQP(robot)


def _state_strategy(robot: RobotModel) -> st.SearchStrategy[RobotState]:
    q0 = np.asarray(robot.standing_q, dtype=float)
    return st.builds(
        lambda q, v: RobotState(q=q, v=v, t=0.0),
        perturbed(q0),
        st.one_of(perturbed(np.zeros(robot.nv)), vectors(robot.nv, st.floats(-5.0, 5.0))),
    )


@FUZZ
@given(data=st.data())
def test_wbc_solve_gives_bounded_torques_or_a_named_fallback(robot, wbc, data) -> None:
    state = data.draw(_state_strategy(robot))
    q_d = data.draw(perturbed(np.asarray(robot.standing_q, dtype=float)))
    v_d = data.draw(perturbed(np.zeros(robot.nv)))
    contacts = data.draw(hnp.arrays(bool, 5))
    qdd_ff = data.draw(st.one_of(st.none(), perturbed(np.zeros(robot.nv))))
    normal = data.draw(st.one_of(st.none(), vectors(3)))
    if data.draw(st.booleans()):
        wbc.reset()
    try:
        result = wbc.solve(state, q_d, v_d, contacts, qdd_ff=qdd_ff, roller_normal_world=normal)
    except ManwayError:
        return
    assert _defined(result.tau) and _defined(result.qdd) and _defined(result.forces_world)
    assert np.all(np.abs(result.tau) <= wbc.effort_limit + 1e-3)
    assert result.ok == (result.reason == "")


@FUZZ
@given(contacts=st.one_of(vectors(5), hnp.arrays(np.int64, 5), st.lists(ANY, max_size=6)))
def test_wbc_refuses_contact_flags_that_are_not_booleans(robot, wbc, contacts) -> None:
    state = RobotState(q=robot.standing_q, v=np.zeros(robot.nv), t=0.0)
    with pytest.raises(ManwayError, match="contacts"):
        wbc.solve(state, robot.standing_q, np.zeros(robot.nv), contacts)


# ------------------------------------------------------------------------ integrator
@FUZZ
@given(data=st.data())
def test_integrator_gives_a_valid_bounded_command(robot, data) -> None:
    integrator = ImpedanceIntegrator(robot)
    for _ in range(data.draw(st.integers(1, 3))):
        state = data.draw(_state_strategy(robot))
        qdd = data.draw(st.one_of(vectors(robot.nv), perturbed(np.zeros(robot.nv))))
        tau = data.draw(st.one_of(vectors(17), vectors(17, st.floats(-40.0, 40.0))))
        with np.errstate(all="ignore"):
            command = integrator.step(state, qdd, tau).validated(17)
        assert np.all(np.abs(command.tau) <= integrator.effort_limit)
        assert np.all(command.q >= np.minimum(integrator.q_lower, 0.0))
        assert np.all(command.q <= np.maximum(integrator.q_upper, 0.0))


# ----------------------------------------------------------------------------- plant
@pytest.fixture(scope="module")
def plant() -> MuJoCoPlant:
    return MuJoCoPlant()


def _commands() -> st.SearchStrategy[MotorCommand]:
    gains = st.one_of(st.floats(0.0, 100.0), st.sampled_from([0.0, 1e6, 1e10, 1e300, 1.7e308]))
    return st.builds(
        MotorCommand,
        q=st.one_of(vectors(17, MODERATE), vectors(17)),
        dq=st.one_of(vectors(17, MODERATE), vectors(17)),
        kp=st.one_of(vectors(17, gains), vectors(17)),
        kd=st.one_of(vectors(17, gains), vectors(17)),
        tau=st.one_of(vectors(17, st.floats(-50.0, 50.0)), vectors(17)),
    )


@FUZZ
@given(command=_commands())
def test_plant_applies_a_saturated_law_and_never_zeroes_the_controls(plant, command) -> None:
    plant.reset()
    try:
        state = plant.step(command)
    except ManwayError:
        return
    assert plant.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number == 0
    assert _defined(state.q) and _defined(state.v)
    assert np.all(np.abs(plant.actuator_force) <= plant.effort_limit + 1e-9)


# ----------------------------------------------------------------------- MotorCommand
_FIELD = st.one_of(
    vectors(17),
    vectors(16),
    hnp.arrays(np.int64, 17),
    hnp.arrays(bool, 17),
    st.lists(ANY, max_size=18),
    st.text(max_size=3),
    st.none(),
    ANY,
)


@FUZZ
@given(q=_FIELD, dq=_FIELD, kp=_FIELD, kd=_FIELD, tau=_FIELD)
def test_motor_command_validated_is_finite_or_refused(q, dq, kp, kd, tau) -> None:
    try:
        command = MotorCommand(q=q, dq=dq, kp=kp, kd=kd, tau=tau).validated(17)
    except ManwayError:
        return
    for name in ("q", "dq", "kp", "kd", "tau"):
        value = getattr(command, name)
        assert value.shape == (17,) and value.dtype == float and _defined(value)
    assert np.all(command.kp >= 0.0) and np.all(command.kd >= 0.0)
