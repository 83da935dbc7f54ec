"""The detector's compiled reaction forces recover the forces that made a residual torque
(J^T f = tau_ID - tau), on the robot's own Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from manway.errors import SolveError
from manway.estimation import ContactDetector
from manway.estimation.reaction_forces import reaction_forces
from manway.robot.names import FEET
from manway.sim.sensors import LowState


def _jacobians(robot, q):
    model, data = robot.model, robot.model.createData()
    pin.computeJointJacobians(model, data, q)
    frames = tuple(robot.foot_frames) + (robot.roller_frames[0],)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return np.array([pin.getFrameJacobian(model, data, f, frame)[0:3] for f in frames])


@pytest.mark.parametrize("seed", range(3))
def test_the_forces_behind_a_residual_are_recovered(robot, standing_q, seed):
    rng = np.random.default_rng(seed)
    q = standing_q.copy()
    q[robot.actuated_q_index] += rng.normal(scale=0.1, size=robot.actuated_q_index.size)
    jacobians = _jacobians(robot, q)
    vi = robot.actuated_v_index
    legs = np.array([vi[3 * i : 3 * i + 3] for i in range(len(FEET))])
    arm = vi[3 * len(FEET) :]
    forces = rng.normal(scale=30.0, size=(len(FEET) + 1, 3))
    residual = np.concatenate(
        [jacobians[i][:, legs[i]].T @ forces[i] for i in range(len(FEET))]
        + [jacobians[-1][:, arm].T @ forces[-1]]
    )
    got = reaction_forces(residual, jacobians, legs, arm, 1e-15)
    np.testing.assert_allclose(got[:-1], forces[:-1, 2], atol=1e-8)
    assert got[-1] == pytest.approx(np.linalg.norm(forces[-1]), abs=1e-8)


def test_a_leg_stretched_straight_is_a_solve_error(robot):
    # pin.neutral: every joint at zero, the legs straight down, their Jacobians singular.
    detector = ContactDetector(robot)
    n = robot.actuated_q_index.size
    low = LowState(
        t_s=0.0,
        gyro_radps=np.zeros(3),
        accel_mps2=np.array([0.0, 0.0, 9.81]),
        q_rad=np.zeros(n),
        dq_radps=np.zeros(n),
        tau_est_nm=np.zeros(n),
        foot_force_n=np.zeros(len(FEET)),
    )
    with pytest.raises(SolveError, match="singular"):
        detector.update(low, np.eye(3))
