"""The whole-body QP: its solution checked against the equations it must satisfy.

The dynamics, contact and cone checks recompute every term with Pinocchio here, independently of
the QP's assembly, so a wrong sign, frame or row in the assembly shows up as a residual.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manway.control import WBCConfig, WBCStatus, WholeBodyQP
from manway.control.qp import SOLVERS, QpConfig, make_backend
from manway.errors import CommandError, ConfigError
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS
from manway.types import RobotState

G = 9.81
STANCE = np.array([True, True, True, True, False])
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def wbc(robot: RobotModel) -> WholeBodyQP:
    return WholeBodyQP(robot)


def _standing(robot: RobotModel) -> RobotState:
    return RobotState(q=robot.standing_q.copy(), v=np.zeros(robot.nv), t=0.0)


def _moving_state(robot: RobotModel, seed: int) -> RobotState:
    """Near the standing pose with random joint and base velocities."""
    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, robot.standing_q, 0.03 * rng.standard_normal(robot.nv))
    return RobotState(q=q, v=0.3 * rng.standard_normal(robot.nv), t=0.0)


def _frames(robot: RobotModel) -> list[int]:
    return list(robot.foot_frames) + [robot.roller_frames[0]]


def _dynamics_residual(robot: RobotModel, state: RobotState, result) -> np.ndarray:
    """M qdd + h - S^T tau - sum_i J_i^T F_i, all terms recomputed here."""
    model, data = robot.model, robot.model.createData()
    q, v = state.q, state.v
    lhs = pin.crba(model, data, q) @ result.qdd + pin.nonLinearEffects(model, data, q, v)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rhs = np.zeros(robot.nv)
    rhs[robot.actuated_v_index] = result.tau
    for frame, force in zip(_frames(robot), result.forces_world, strict=True):
        rhs += pin.getFrameJacobian(model, data, frame, LWA)[:3].T @ force
    return lhs - rhs


def _contact_accelerations(robot: RobotModel, state: RobotState, qdd: np.ndarray) -> np.ndarray:
    """Classical (world-frame) accelerations of the five contact points, (5, 3)."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, state.q, state.v, qdd)
    pin.updateFramePlacements(model, data)
    return np.array(
        [pin.getFrameClassicalAcceleration(model, data, f, LWA).linear for f in _frames(robot)]
    )


def _check_cone(forces: np.ndarray, mask: np.ndarray, config: WBCConfig) -> None:
    """Every stance foot force inside the inscribed pyramid (hence the cone), swing ones zero."""
    mu_face = config.mu * np.cos(np.pi / config.cone_sides)
    for force, active in zip(forces[:4], mask[:4], strict=True):
        if not active:
            np.testing.assert_allclose(force, 0.0, atol=1e-6)
            continue
        normal, tangent = force[2], force[:2]
        assert config.f_min_n - 1e-6 <= normal <= config.f_max_n + 1e-6
        angles = 2 * np.pi * np.arange(config.cone_sides) / config.cone_sides
        faces = np.stack((np.cos(angles), np.sin(angles)), axis=1)
        assert np.all(faces @ tangent <= mu_face * normal + 1e-6)
        assert np.linalg.norm(tangent) <= config.mu * normal + 1e-6


# ----------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("w_tau", 0.0),
        ("w_qdd_leg", -1.0),
        ("kp_leg", float("nan")),
        ("kd_base_linear", -0.1),
        ("mu", 0.0),
        ("cone_sides", 3),
        ("cone_sides", 4.0),
        ("f_min_n", -1.0),
        ("f_max_n", 0.0),
        ("torque_limit_scale", 1.5),
        ("torque_limit_scale", 0.0),
        ("foot_normal_world", (0.0, 0.0, 0.0)),
        ("roller_normal_world", (0.0, 1.0)),
        ("solver", "cvxopt"),
        ("max_iter", 0),
        ("eps_abs", 0.0),
        ("polish", 1),
        ("mu", True),
        ("kp_leg", True),
        ("cone_sides", True),
        ("max_iter", False),
        ("eps_abs", True),
        ("f_max_n", float("nan")),
        ("w_force_tangential", float("inf")),
        ("foot_normal_world", (0.0, float("nan"), 1.0)),
        ("solver", True),
        ("joint_friction", 1),
        ("friction_velocity_radps", 0.0),
        ("friction_velocity_radps", float("inf")),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"wbc\.{field}"):
        WBCConfig(**{field: value})


def test_config_defaults_are_valid() -> None:
    config = WBCConfig()
    assert config.solver == "daqp"
    assert config.cone_sides >= 4


# ---------------------------------------------------------------------------- static stand
def test_standing_still_carries_the_weight(robot: RobotModel, wbc: WholeBodyQP) -> None:
    state = _standing(robot)
    result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert result.status is WBCStatus.SOLVED and result.ok, result.reason
    weight = robot.total_mass * G
    assert result.forces_world[:4, 2].sum() == pytest.approx(weight, rel=1e-3)
    np.testing.assert_allclose(result.forces_world[4], 0.0, atol=1e-6)
    # The reference is the state: the robot should (nearly) not accelerate.
    assert np.abs(result.qdd).max() < 1e-2


def test_solution_satisfies_the_dynamics(robot: RobotModel, wbc: WholeBodyQP) -> None:
    for state in (_standing(robot), _moving_state(robot, 0), _moving_state(robot, 1)):
        result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
        assert result.ok, result.reason
        np.testing.assert_allclose(_dynamics_residual(robot, state, result), 0.0, atol=1e-6)


@pytest.mark.parametrize("switched", [False, True])
@pytest.mark.parametrize("compensated", [True, False])
def test_the_free_limbs_friction_is_made_up_at_the_reference_velocity(
    robot: RobotModel, compensated: bool, switched: bool
) -> None:
    """M qdd + h + d v^d + f tanh(v^d / v_f) = S^T tau + J^T F on the joints of the limbs off
    the stance (here FL, RR and the arm), with the MJCF's damping d and friction f; the stance
    legs' joints and, without the compensation, every joint follow the plain dynamics. The
    same when the QP's switch is set after construction (as the gather does)."""
    config = WBCConfig(joint_friction=compensated != switched)
    wbc = WholeBodyQP(robot, config)
    if switched:
        wbc.joint_friction = compensated
    state = _moving_state(robot, 4)
    v_d = 0.5 * np.random.default_rng(5).standard_normal(robot.nv)
    stance = np.array([True, False, False, True, False])  # FR and RL, CONTACT_POINTS order
    assert CONTACT_POINTS[:4] == ("FR", "FL", "RR", "RL")
    result = wbc.solve(state, robot.standing_q, v_d, stance)
    assert result.ok, result.reason
    joints = v_d[6:]
    losses = robot.model.damping[6:] * joints + robot.model.friction[6:] * np.tanh(
        joints / config.friction_velocity_radps
    )
    assert np.abs(losses).min() > 1e-3
    free = np.ones(len(joints), dtype=bool)
    free[0:3] = free[9:12] = False  # FR's and RL's joints: legs in FEET order, then the arm
    expected = np.zeros(robot.nv)
    if compensated:
        expected[6:][free] = -losses[free]
    np.testing.assert_allclose(_dynamics_residual(robot, state, result), expected, atol=1e-6)


def test_stance_points_do_not_accelerate(robot: RobotModel, wbc: WholeBodyQP) -> None:
    """J_c qdd + Jdot_c qdot = 0 with the classical acceleration, at a moving state."""
    state = _moving_state(robot, 2)
    result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert result.ok, result.reason
    accelerations = _contact_accelerations(robot, state, result.qdd)
    np.testing.assert_allclose(accelerations[:4], 0.0, atol=1e-6)


def test_stance_velocity_is_constant_by_finite_differences(
    robot: RobotModel, wbc: WholeBodyQP, finite_difference
) -> None:
    """Integrating (v, qdd*) over a short dt leaves the stance points' world velocity unchanged:
    checks the classical (not spatial) acceleration without Pinocchio's accelerations."""
    state = _moving_state(robot, 3)
    result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    model, data = robot.model, robot.model.createData()

    def point_velocities(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        return np.array(
            [pin.getFrameVelocity(model, data, f, LWA).linear for f in robot.foot_frames]
        )

    def along_the_motion(t: np.ndarray) -> np.ndarray:
        """Stance velocities after t[0] s at the constant acceleration qdd*."""
        q = pin.integrate(model, state.q, t[0] * state.v + 0.5 * t[0] ** 2 * result.qdd)
        return point_velocities(q, state.v + t[0] * result.qdd)

    derivative = finite_difference(along_the_motion, np.zeros(1))
    np.testing.assert_allclose(derivative, 0.0, atol=1e-4)


def test_torque_limits_and_friction_cone(robot: RobotModel) -> None:
    """A hard reference (a large base acceleration) pushes the solution onto its bounds."""
    config = WBCConfig(torque_limit_scale=0.3, mu=0.3)
    wbc = WholeBodyQP(robot, config)
    state = _standing(robot)
    q_d = pin.integrate(robot.model, robot.standing_q, np.r_[0.2, 0.2, 0.05, np.zeros(20)])
    result = wbc.solve(state, q_d, np.zeros(robot.nv), STANCE)
    assert result.ok, result.reason
    limit = 0.3 * robot.limits.effort
    assert np.all(np.abs(result.tau) <= limit + 1e-6)
    assert np.isclose(np.abs(result.tau), limit, atol=1e-4).any()
    _check_cone(result.forces_world, STANCE, config)
    loaded = result.forces_world[:4][result.forces_world[:4, 2] > 1.0]
    slack = config.mu * np.cos(np.pi / 4) * loaded[:, 2:] - np.abs(loaded[:, :2])
    assert np.isclose(slack, 0.0, atol=1e-5).any()  # the cone binds on a loaded foot
    np.testing.assert_allclose(_dynamics_residual(robot, state, result), 0.0, atol=1e-6)


def test_swing_foot_and_roller_contact(robot: RobotModel) -> None:
    """A lifted foot carries no force; the roller pushes along its normal only, and its
    normal acceleration is zero (its tangential one is free)."""
    wbc = WholeBodyQP(robot)
    mask = np.array([True, False, True, True, True])
    normal = np.array([0.0, 0.6, 0.8])
    state = _moving_state(robot, 4)
    result = wbc.solve(
        state, robot.standing_q, np.zeros(robot.nv), mask, roller_normal_world=normal
    )
    assert result.ok, result.reason
    _check_cone(result.forces_world, mask, wbc.config)
    roller = result.forces_world[4]
    np.testing.assert_allclose(np.cross(roller, normal), 0.0, atol=1e-6)
    assert roller @ normal >= -1e-6
    accelerations = _contact_accelerations(robot, state, result.qdd)
    np.testing.assert_allclose(accelerations[[0, 2, 3]], 0.0, atol=1e-6)
    assert accelerations[4] @ normal == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(_dynamics_residual(robot, state, result), 0.0, atol=1e-6)


def test_desired_acceleration_uses_the_free_flyer_difference(
    robot: RobotModel, wbc: WholeBodyQP
) -> None:
    """A world-frame base offset of a yawed robot appears in the base frame, times K_p."""
    yaw = 0.7
    q = robot.standing_q.copy()
    q[3:7] = (0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2))
    q_d = q.copy()
    q_d[0] += 0.01
    qdd_d = wbc.desired_acceleration(q, np.zeros(robot.nv), q_d, np.zeros(robot.nv))
    expected_body = 0.01 * np.array([np.cos(yaw), -np.sin(yaw), 0.0])
    np.testing.assert_allclose(qdd_d[:3], wbc.config.kp_base_linear * expected_body, atol=1e-9)
    np.testing.assert_allclose(qdd_d[3:], 0.0, atol=1e-9)


# ---------------------------------------------------------------------------------- backends
def test_osqp_and_proxsuite_agree_standing(robot: RobotModel) -> None:
    state = _standing(robot)
    results = [
        WholeBodyQP(robot, WBCConfig(solver=s)).solve(
            state, robot.standing_q, np.zeros(robot.nv), STANCE
        )
        for s in ("osqp", "proxsuite")
    ]
    assert all(r.ok for r in results)
    np.testing.assert_allclose(results[0].tau, results[1].tau, atol=1e-5)
    np.testing.assert_allclose(results[0].forces_world, results[1].forces_world, atol=1e-5)
    np.testing.assert_allclose(results[0].qdd, results[1].qdd, atol=1e-5)


@pytest.mark.parametrize(
    "mask",
    [
        STANCE,
        np.array([True, False, False, True, False]),
        np.array([True, True, True, False, True]),
    ],
)
def test_osqp_and_proxsuite_agree_across_states(robot: RobotModel, mask: np.ndarray) -> None:
    """Moving states, swing legs, roller contact: the same problem in both backends (this also
    catches an entry outside OSQP's fixed sparsity pattern, which ProxSuite's dense one has)."""
    solvers = [WholeBodyQP(robot, WBCConfig(solver=s)) for s in ("osqp", "proxsuite")]
    q_d = pin.integrate(robot.model, robot.standing_q, 0.02 * np.ones(robot.nv))
    for seed in range(5):
        state = _moving_state(robot, 10 + seed)
        a, b = (w.solve(state, q_d, np.zeros(robot.nv), mask) for w in solvers)
        assert a.ok and b.ok, (a.reason, b.reason)
        # Both solve to ~1e-5 absolute: forces of tens of newtons agree to ~1e-6 relative.
        np.testing.assert_allclose(a.tau, b.tau, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(a.forces_world, b.forces_world, rtol=1e-6, atol=1e-5)


# ---------------------------------------------------------------------------------- fallback
def test_infeasible_problem_falls_back_to_gravity_compensation(robot: RobotModel) -> None:
    """Torques and normal forces too small to stop the feet from falling: no solution."""
    wbc = WholeBodyQP(robot, WBCConfig(torque_limit_scale=1e-6, f_min_n=0.0, f_max_n=1e-3))
    state = _standing(robot)
    result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert result.status is WBCStatus.FALLBACK_GRAVITY
    assert "infeasible" in result.reason
    assert not result.ok
    assert wbc.failures == 1 and wbc.consecutive_failures == 1
    assert np.all(np.abs(result.tau) <= wbc.effort_limit + 1e-12)
    np.testing.assert_array_equal(result.qdd, 0.0)


def test_gravity_compensation_is_close_to_the_qp_solution(robot: RobotModel) -> None:
    """With a feasible stance, the fallback's static torques are the QP's up to weighting."""
    state = _standing(robot)
    solved = WholeBodyQP(robot).solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    wbc = WholeBodyQP(robot)
    fallback = wbc.solve(
        RobotState(state.q, np.full(robot.nv, np.nan), 0.0),
        robot.standing_q,
        np.zeros(robot.nv),
        STANCE,
    )
    assert fallback.status is WBCStatus.FALLBACK_GRAVITY
    np.testing.assert_allclose(fallback.tau, solved.tau, atol=0.2)


def test_infeasible_after_a_solution_repeats_the_previous_torque(robot: RobotModel) -> None:
    wbc = WholeBodyQP(robot, WBCConfig(torque_limit_scale=1e-6, f_min_n=0.0, f_max_n=1e-3))
    state = _standing(robot)
    airborne = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), np.zeros(5, dtype=bool))
    assert airborne.ok, airborne.reason
    result = wbc.solve(state, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert result.status is WBCStatus.FALLBACK_PREVIOUS
    np.testing.assert_array_equal(result.tau, airborne.tau)
    assert wbc.failures == 1
    assert wbc.solve(state, robot.standing_q, np.zeros(robot.nv), np.zeros(5, bool)).ok
    assert wbc.consecutive_failures == 0 and wbc.failures == 1
    wbc.reset()
    assert wbc.failures == 0


@pytest.mark.parametrize("field", ["q", "v"])
def test_nan_state_falls_back_without_raising(robot: RobotModel, field: str) -> None:
    wbc = WholeBodyQP(robot)
    good = _standing(robot)
    values = {"q": good.q.copy(), "v": good.v.copy()}
    values[field][7] = np.nan
    bad = RobotState(q=values["q"], v=values["v"], t=0.0)
    result = wbc.solve(bad, robot.standing_q, np.zeros(robot.nv), STANCE)
    expected = WBCStatus.FALLBACK_ZERO if field == "q" else WBCStatus.FALLBACK_GRAVITY
    assert result.status is expected
    assert f"state.{field} is not finite" in result.reason
    assert np.isfinite(result.tau).all()
    solved = wbc.solve(good, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert solved.ok
    again = wbc.solve(bad, robot.standing_q, np.zeros(robot.nv), STANCE)
    assert again.status is WBCStatus.FALLBACK_PREVIOUS
    np.testing.assert_array_equal(again.tau, solved.tau)
    assert wbc.failures == 2


def test_nan_reference_falls_back(robot: RobotModel, wbc: WholeBodyQP) -> None:
    qdd_ff = np.zeros(robot.nv)
    qdd_ff[3] = np.inf
    result = wbc.solve(
        _standing(robot), robot.standing_q, np.zeros(robot.nv), STANCE, qdd_ff=qdd_ff
    )
    assert not result.ok and "qdd_ff is not finite" in result.reason


@pytest.mark.parametrize(
    ("argument", "value"),
    [("q_d", np.zeros(23)), ("v_d", np.zeros(24)), ("contacts", np.ones(4, bool))],
)
def test_wrong_shapes_raise(robot: RobotModel, wbc: WholeBodyQP, argument: str, value) -> None:
    kwargs = {"q_d": robot.standing_q, "v_d": np.zeros(robot.nv), "contacts": STANCE}
    kwargs[argument] = value
    with pytest.raises(CommandError, match=argument):
        wbc.solve(_standing(robot), **kwargs)


def test_contact_points_order() -> None:
    assert CONTACT_POINTS == ("FR", "FL", "RR", "RL", "roller")


def test_huge_velocity_on_a_fresh_qp_falls_back_naming_the_velocity(robot: RobotModel) -> None:
    wbc = WholeBodyQP(robot)
    v = np.full(robot.nv, 1e100)  # finite: OSQP refused the update and kept the old instance
    result = wbc.solve(
        RobotState(q=robot.standing_q, v=v, t=0.0), robot.standing_q, np.zeros(robot.nv), STANCE
    )
    assert result.status is WBCStatus.FALLBACK_GRAVITY
    assert "state.v is too large" in result.reason
    assert np.all(np.abs(result.tau) <= wbc.effort_limit)


def test_nan_roller_normal_is_named(robot: RobotModel, wbc: WholeBodyQP) -> None:
    result = wbc.solve(
        _standing(robot),
        robot.standing_q,
        np.zeros(robot.nv),
        STANCE,
        roller_normal_world=np.array([np.nan, 0.0, 1.0]),
    )
    assert not result.ok
    assert "roller_normal_world is not finite" in result.reason


@pytest.mark.parametrize(
    "contacts",
    [[np.nan, True, True, True, False], np.ones(5), [1, 1, 1, 1, 0], ["yes"] * 5],
)
def test_contact_flags_must_be_booleans(robot: RobotModel, wbc: WholeBodyQP, contacts) -> None:
    with pytest.raises(CommandError, match="contacts must be booleans"):
        wbc.solve(_standing(robot), robot.standing_q, np.zeros(robot.nv), contacts)


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_a_backend_never_reports_refused_data_as_solved(solver: str) -> None:
    n = 2
    args = (np.eye(n), np.zeros(n), np.eye(n), -np.ones(n), np.ones(n))
    backend = make_backend(solver, *args, 0, np.ones((n, n), bool), QpConfig())
    assert backend.solve(*args[1:]).solved
    # Bounds no x satisfies; ProxQP and DAQP reported x = 0 as solved, OSQP refused the update
    # and returned the previous instance's solution.
    inverted = backend.solve(np.zeros(n), np.eye(n), np.ones(n), -np.ones(n))
    assert not inverted.solved and np.isnan(inverted.x).all()
