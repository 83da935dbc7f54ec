"""The trunk-load estimator recovers a payload from the torques that hold it statically, on the
robot's own model: the load is what the nominal model's base balance lacks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manway.control.trunk_load import TrunkLoad, TrunkLoadEstimator, loaded_inertia
from manway.errors import ConfigError, SolveError
from manway.robot import RobotModel
from manway.robot.names import FEET

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _loaded(robot: RobotModel, mass_kg: float, position_m) -> pin.Model:
    """The robot's model with a point mass on the trunk (trunk frame)."""
    model = pin.Model(robot.model)
    model.inertias[1] = model.inertias[1] + pin.Inertia(
        mass_kg, np.asarray(position_m, dtype=float), np.zeros((3, 3))
    )
    return model


def _holding_torques(robot: RobotModel, model: pin.Model, q: np.ndarray, rng) -> np.ndarray:
    """Applied torques that hold ``model`` still at q on its four feet: any contact forces
    that balance the base (the least-norm one plus a random internal force), then the
    joints' rows."""
    data = model.createData()
    gravity = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    jacobians = [pin.getFrameJacobian(model, data, f, LWA)[0:3] for f in robot.foot_frames]
    base = np.hstack([j[:, 0:6].T for j in jacobians])  # (6, 12)
    forces = np.linalg.lstsq(base, gravity[0:6], rcond=None)[0]
    null = np.linalg.svd(base)[2][6:]
    forces = forces + null.T @ rng.normal(scale=5.0, size=null.shape[0])
    tau = gravity[robot.actuated_v_index].copy()
    for i, j in enumerate(jacobians):
        tau -= (j.T @ forces[3 * i : 3 * i + 3])[robot.actuated_v_index]
    return tau


@pytest.mark.parametrize(
    "mass_kg, position_m",
    [(2.1, (-0.036, 0.025, 0.0)), (-0.8, (0.1, -0.05, 0.0)), (0.0, (0, 0, 0))],
)
def test_a_payload_is_recovered_from_the_torques_that_hold_it(
    robot, standing_q, mass_kg, position_m
):
    rng = np.random.default_rng(1)
    true = _loaded(robot, mass_kg, position_m)
    estimator = TrunkLoadEstimator(robot)
    stance = np.array([True, True, True, True, False])
    for _ in range(5):
        q = standing_q.copy()
        q[robot.actuated_q_index[: 3 * len(FEET)]] += rng.normal(scale=0.05, size=3 * len(FEET))
        estimator.add(q, _holding_torques(robot, true, q, rng), stance)
    load = estimator.estimate()
    assert load.samples == 5
    assert load.mass_kg == pytest.approx(mass_kg, abs=1e-8)
    np.testing.assert_allclose(
        load.first_moment_kgm, [mass_kg * position_m[0], mass_kg * position_m[1], 0.0], atol=1e-8
    )
    # The nominal model with the load added balances as the loaded one does.
    inertia = loaded_inertia(robot.model.inertias[1], load)
    assert inertia.mass == pytest.approx(true.inertias[1].mass, abs=1e-8)
    np.testing.assert_allclose(
        inertia.mass * inertia.lever[:2],
        true.inertias[1].mass * true.inertias[1].lever[:2],
        atol=1e-8,
    )


def test_a_payload_at_a_height_leaves_the_level_balance_unchanged(robot, standing_q):
    rng = np.random.default_rng(2)
    true = _loaded(robot, 1.5, (0.02, 0.0, 0.05))
    estimator = TrunkLoadEstimator(robot)
    estimator.add(
        standing_q, _holding_torques(robot, true, standing_q, rng), np.array([True] * 4 + [False])
    )
    load = estimator.estimate()
    assert load.mass_kg == pytest.approx(1.5, abs=1e-6)
    assert load.first_moment_kgm[0] == pytest.approx(0.03, abs=1e-6)


def test_no_sample_is_no_load(robot):
    load = TrunkLoadEstimator(robot).estimate()
    assert load.mass_kg == 0.0 and load.samples == 0
    assert not load.first_moment_kgm.any()


def test_bad_input_is_a_config_error(robot, standing_q):
    estimator = TrunkLoadEstimator(robot)
    tau = np.zeros(len(robot.actuated_joints))
    with pytest.raises(ConfigError, match="three feet"):
        estimator.add(standing_q, tau, np.array([True, True, False, False, False]))
    with pytest.raises(ConfigError):
        estimator.add(standing_q, np.full(tau.size, np.nan), np.array([True] * 5))
    with pytest.raises(ConfigError, match="no mass"):
        loaded_inertia(robot.model.inertias[1], TrunkLoad(-1e3, np.zeros(3), 1))


def test_a_straight_leg_is_a_solve_error_and_adds_nothing(robot):
    # pin.neutral: the legs straight down, their Jacobians singular.
    estimator = TrunkLoadEstimator(robot)
    q = pin.neutral(robot.model)
    with pytest.raises(SolveError, match="singular"):
        estimator.add(q, np.zeros(len(robot.actuated_joints)), np.array([True] * 4 + [False]))
    assert estimator.samples == 0 and estimator.estimate().samples == 0


@pytest.mark.parametrize("seed", range(3))
def test_the_written_out_base_columns_are_pinocchios_regressor(robot, standing_q, seed):
    rng = np.random.default_rng(seed)
    q = standing_q.copy()
    q[3:7] = pin.Quaternion(pin.exp3(rng.normal(scale=0.4, size=3))).coeffs()
    zero = np.zeros(robot.model.nv)
    regressor = pin.computeJointTorqueRegressor(
        robot.model, robot.model.createData(), q, zero, zero
    )
    first = 10 * (robot.trunk_joint - 1)
    np.testing.assert_allclose(
        TrunkLoadEstimator(robot).base_columns(q), regressor[0:6, first : first + 3], atol=1e-12
    )
