"""MuJoCo <-> Pinocchio state conventions: the only module that knows they differ.

Both models come from the same MJCF, so joints appear in the same order; only the free flyer
(the first 7 q / 6 v entries) differs:

==================  ===============================  ==================================
                    MuJoCo (``qpos``, ``qvel``)      Pinocchio (``q``, ``v``)
==================  ===============================  ==================================
base position       world frame                      world frame
base orientation    quaternion w, x, y, z            quaternion x, y, z, w
base linear vel.    world frame                      body (local) frame
base angular vel.   body (local) frame               body (local) frame
==================  ===============================  ==================================

With R the base rotation (body -> world), ``v_mj = T v_pin`` where T = blockdiag(R, I). Because T
changes with time, accelerations also differ by the term ``R (omega x v_lin_local)``, and
generalised forces map with ``tau_pin = T^T tau_mj``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "acc_mj_to_pin",
    "acc_pin_to_mj",
    "base_rotation",
    "force_mj_to_pin",
    "q_mj_to_pin",
    "q_pin_to_mj",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "roll_pitch",
    "v_mj_to_pin",
    "v_pin_to_mj",
    "velocity_map",
    "wrap_angle",
    "yaw_of",
]


# The reorders are one concatenation: np.roll costs several times as much, and the plant
# converts its state every tick.
def quat_wxyz_to_xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternion in Pinocchio's (x, y, z, w) order."""
    q = np.asarray(quat_wxyz, dtype=float)
    return np.concatenate((q[..., 1:], q[..., :1]), axis=-1)


def quat_xyzw_to_wxyz(quat_xyzw: np.ndarray) -> np.ndarray:
    """Pinocchio's (x, y, z, w) quaternion in MuJoCo's (w, x, y, z) order."""
    q = np.asarray(quat_xyzw, dtype=float)
    return np.concatenate((q[..., 3:], q[..., :3]), axis=-1)


def _rotation_from_wxyz(w: float, x: float, y: float, z: float) -> np.ndarray:
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)],
        ]
    )


def base_rotation(q_pin: np.ndarray) -> np.ndarray:
    """Base rotation matrix R (body -> world) from a Pinocchio configuration."""
    # Python floats: arithmetic on numpy scalars costs twice as much.
    x, y, z, w = np.asarray(q_pin[3:7], dtype=float).tolist()
    return _rotation_from_wxyz(w, x, y, z)


def yaw_of(q_pin: np.ndarray) -> float:
    """Heading (rad, about world z) of the base of a Pinocchio configuration: the Z of its
    Z-Y-X (yaw, pitch, roll) angles."""
    x, y, z, w = q_pin[3:7]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_angle(angle: float) -> float:
    """An angle (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def roll_pitch(q_pin: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (rad) of the base of a Pinocchio configuration: the X and Y of its Z-Y-X
    angles."""
    # The rotation's last row alone, on floats (the fall monitor asks every tick).
    x, y, z, w = np.asarray(q_pin[3:7], dtype=float).tolist()
    s = 2.0 / (w * w + x * x + y * y + z * z)
    r20, r21, r22 = s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)
    return math.atan2(r21, r22), -math.asin(min(max(r20, -1.0), 1.0))


def q_mj_to_pin(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo qpos -> Pinocchio q (quaternion reordered)."""
    q = np.array(qpos, dtype=float)
    q[3:7] = quat_wxyz_to_xyzw(qpos[3:7])
    return q


def q_pin_to_mj(q_pin: np.ndarray) -> np.ndarray:
    """Pinocchio q -> MuJoCo qpos (quaternion reordered)."""
    qpos = np.array(q_pin, dtype=float)
    qpos[3:7] = quat_xyzw_to_wxyz(q_pin[3:7])
    return qpos


def v_mj_to_pin(q_pin: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """MuJoCo qvel -> Pinocchio v: base linear velocity from world to body frame."""
    v = np.array(qvel, dtype=float)
    v[0:3] = base_rotation(q_pin).T @ qvel[0:3]
    return v


def v_pin_to_mj(q_pin: np.ndarray, v_pin: np.ndarray) -> np.ndarray:
    """Pinocchio v -> MuJoCo qvel: base linear velocity from body to world frame."""
    qvel = np.array(v_pin, dtype=float)
    qvel[0:3] = base_rotation(q_pin) @ v_pin[0:3]
    return qvel


def acc_pin_to_mj(q_pin: np.ndarray, v_pin: np.ndarray, a_pin: np.ndarray) -> np.ndarray:
    """Pinocchio a (= dv/dt, spatial) -> MuJoCo qacc: qacc_lin = R (a_lin + omega x v_lin)."""
    qacc = np.array(a_pin, dtype=float)
    qacc[0:3] = base_rotation(q_pin) @ (a_pin[0:3] + np.cross(v_pin[3:6], v_pin[0:3]))
    return qacc


def acc_mj_to_pin(q_pin: np.ndarray, v_pin: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """MuJoCo qacc -> Pinocchio a, the inverse of :func:`acc_pin_to_mj`."""
    a = np.array(qacc, dtype=float)
    a[0:3] = base_rotation(q_pin).T @ qacc[0:3] - np.cross(v_pin[3:6], v_pin[0:3])
    return a


def velocity_map(q_pin: np.ndarray, nv: int) -> np.ndarray:
    """T (nv, nv) with ``qvel = T v_pin``: the identity but for R in the base-linear block."""
    t = np.eye(nv)
    t[0:3, 0:3] = base_rotation(q_pin)
    return t


def force_mj_to_pin(q_pin: np.ndarray, f_mj: np.ndarray) -> np.ndarray:
    """Generalised force in MuJoCo's coordinates -> Pinocchio's: ``T^T f`` (power preserved)."""
    f = np.array(f_mj, dtype=float)
    f[0:3] = base_rotation(q_pin).T @ f_mj[0:3]
    return f
