"""manway.robot.conventions: yaw and roll-pitch of the base against Pinocchio's Z-Y-X angles."""

import math

import numpy as np
import pinocchio as pin
import pytest

from manway.robot.conventions import (
    base_rotation,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    roll_pitch,
    yaw_of,
)


def _q_of(rotation: np.ndarray) -> np.ndarray:
    """A Pinocchio free-flyer configuration (no joints) with base rotation ``rotation``."""
    quat = pin.Quaternion(rotation)
    return np.array([0.1, -0.2, 0.3, quat.x, quat.y, quat.z, quat.w])


def test_angles_match_pinocchio_at_random_orientations():
    rng = np.random.default_rng(5)
    for _ in range(200):
        rpy = rng.uniform([-math.pi, -0.49 * math.pi, -math.pi], [math.pi, 0.49 * math.pi, math.pi])
        rotation = pin.rpy.rpyToMatrix(*rpy)
        q = _q_of(rotation)
        roll, pitch, yaw = pin.rpy.matrixToRpy(rotation)
        assert np.allclose(base_rotation(q), rotation, atol=1e-12)
        assert yaw_of(q) == pytest.approx(yaw, abs=1e-9)
        assert roll_pitch(q) == pytest.approx((roll, pitch), abs=1e-9)


def test_a_scaled_quaternion_gives_the_same_angles():
    q = _q_of(pin.rpy.rpyToMatrix(0.2, -0.3, 1.1))
    scaled = q.copy()
    scaled[3:7] *= 2.5
    assert np.allclose(base_rotation(scaled), base_rotation(q), atol=1e-12)
    assert roll_pitch(scaled) == pytest.approx(roll_pitch(q), abs=1e-12)


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_yaw_wraps_at_pi(side):
    """Just past +-pi the heading comes back on the other side, within (-pi, pi]."""
    for offset in (1e-6, 1e-3):
        yaw = yaw_of(_q_of(pin.rpy.rpyToMatrix(0.0, 0.0, side * (math.pi + offset))))
        assert yaw == pytest.approx(-side * (math.pi - offset), abs=1e-9)
    at_pi = yaw_of(_q_of(pin.rpy.rpyToMatrix(0.0, 0.0, math.pi)))
    assert abs(at_pi) == pytest.approx(math.pi, abs=1e-12)
    # q and -q are the same rotation: the heading must not depend on the quaternion's sign.
    q = _q_of(pin.rpy.rpyToMatrix(0.0, 0.0, 3.0))
    q[3:7] *= -1.0
    assert yaw_of(q) == pytest.approx(3.0, abs=1e-12)


def test_pitch_at_the_gimbal_lock_is_clipped_not_nan():
    """At pitch = pi/2, rounding puts |R[2, 0]| a hair above 1 for many quaternions."""
    rng = np.random.default_rng(6)
    for _ in range(200):
        sign = rng.choice([-1.0, 1.0])
        rotation = pin.rpy.rpyToMatrix(rng.uniform(-3, 3), sign * math.pi / 2, rng.uniform(-3, 3))
        roll, pitch = roll_pitch(_q_of(rotation))
        assert math.isfinite(roll) and pitch == pytest.approx(sign * math.pi / 2, abs=1e-6)


def test_quaternion_orders_round_trip_and_agree_with_pinocchio():
    """MuJoCo's w-first and Pinocchio's w-last orders, one quaternion and a batch: each
    reorder inverts the other, and the rotation of the reordered one is Pinocchio's."""
    rng = np.random.default_rng(3)
    batch = rng.normal(size=(6, 4))
    batch /= np.linalg.norm(batch, axis=1, keepdims=True)
    np.testing.assert_array_equal(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(batch)), batch)
    for wxyz in batch:
        xyzw = quat_wxyz_to_xyzw(wxyz)
        assert xyzw[3] == wxyz[0] and (xyzw[:3] == wxyz[1:]).all()
        q = np.zeros(7)
        q[3:7] = xyzw
        expected = pin.Quaternion(*wxyz).toRotationMatrix()  # Eigen's constructor: w first
        np.testing.assert_allclose(base_rotation(q), expected, atol=1e-12)
