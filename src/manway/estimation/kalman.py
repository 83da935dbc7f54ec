r"""The contact-aided state estimator: the MIT Cheetah's linear Kalman filter on base position,
velocity and foot positions (world), with the attitude from :mod:`.attitude` and leg kinematics
from the measured joint angles (docs/estimation.md, "The filter")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from manway.errors import ConfigError, SolveError
from manway.estimation.attitude import AttitudeConfig, AttitudeFilter
from manway.estimation.kalman_step import NOISE_FIELDS, kalman_step
from manway.robot import FOOT_RADIUS_M, RobotModel
from manway.robot.conventions import base_rotation
from manway.robot.names import FEET
from manway.sim.sensors import LowState
from manway.types import RobotState
from manway.validation import finite_array, positive

__all__ = ["Estimate", "EstimatorConfig", "StateEstimator"]


def _largest_eigenvalue(a: list[list[float]]) -> float:
    """The largest eigenvalue of a symmetric 3 x 3 matrix, in closed form (the trigonometric
    solution of its characteristic cubic: within 1e-12 relative of LAPACK's eigvalsh on
    covariances, nearly isotropic ones included, at a small fraction of its cost here)."""
    off = a[0][1] ** 2 + a[0][2] ** 2 + a[1][2] ** 2
    if off == 0.0:
        return max(a[0][0], a[1][1], a[2][2])
    mean = (a[0][0] + a[1][1] + a[2][2]) / 3.0
    d0, d1, d2 = a[0][0] - mean, a[1][1] - mean, a[2][2] - mean
    scale = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
    # det((A - mean I) / scale) / 2, clamped to [-1, 1] against rounding.
    b01, b02, b12 = a[0][1], a[0][2], a[1][2]
    det = d0 * (d1 * d2 - b12 * b12) - b01 * (b01 * d2 - b12 * b02) + b02 * (b01 * b12 - d1 * b02)
    half_det = min(max(det / (2.0 * scale**3), -1.0), 1.0)
    return mean + 2.0 * scale * math.cos(math.acos(half_det) / 3.0)


@dataclass(frozen=True)
class EstimatorConfig:
    r"""Noise model of the filter (densities are per sqrt(Hz); the filter samples them each
    tick :math:`\Delta t`).

    accel_noise_mps2_per_rthz: process noise on the base velocity (accelerometer noise and
        the attitude error's share of gravity), m/s^2/sqrt(Hz).
    position_noise_m_per_rthz: process noise on the base position, m/sqrt(Hz).
    stance_foot_noise_m_per_rthz: a stance foot's drift (rolling, slip), m/sqrt(Hz).
    swing_foot_noise_m_per_rthz: a swing foot's drift: large, the kinematics carry it, m/sqrt(Hz).
    kinematics_noise_m: foot position relative to the base from the legs' kinematics, m.
    leg_velocity_noise_mps: base velocity from one stance leg's kinematics, m/s.
    swing_inflation: a measurement of a foot in swing has its variance multiplied by
        1 + swing_inflation (1 - c), c the foot's trust: its contact probability, ramped up
        linearly over touchdown_settle_s after it passes 1/2 (the impact's transient), s.
    initial_velocity_std_mps, initial_foot_std_m: the initial uncertainty (the start pose is
        known exactly), m/s and m.
    ground_noise_m: a trusted stance foot's centre is one foot radius above the nearest of the
        map's tray surfaces (:meth:`StateEstimator.set_ground`), within this (the trays'
        flatness, the foot's compression), m. Without it nothing observes the height: the
        legs' kinematics give it relative to the feet, whose heights random-walk.
    attitude: the attitude filter.
    """

    accel_noise_mps2_per_rthz: float = 0.06
    position_noise_m_per_rthz: float = 0.01
    stance_foot_noise_m_per_rthz: float = 5.0e-3
    swing_foot_noise_m_per_rthz: float = 1.0
    kinematics_noise_m: float = 2.0e-3
    leg_velocity_noise_mps: float = 0.012
    swing_inflation: float = 1.0e4
    touchdown_settle_s: float = 0.02
    initial_velocity_std_mps: float = 0.05
    initial_foot_std_m: float = 0.01
    ground_noise_m: float = 3.0e-3
    attitude: AttitudeConfig = field(default_factory=AttitudeConfig)

    def __post_init__(self) -> None:
        for name in (
            "accel_noise_mps2_per_rthz",
            "position_noise_m_per_rthz",
            "stance_foot_noise_m_per_rthz",
            "swing_foot_noise_m_per_rthz",
            "kinematics_noise_m",
            "leg_velocity_noise_mps",
            "swing_inflation",
            "touchdown_settle_s",
            "initial_velocity_std_mps",
            "initial_foot_std_m",
            "ground_noise_m",
        ):
            object.__setattr__(self, name, positive(f"estimator.{name}", getattr(self, name)))


@dataclass(frozen=True)
class Estimate:
    """The filter's output for one tick.

    state: the estimated RobotState (Pinocchio conventions; joints as measured).
    covariance: (18, 18) covariance of [p (3), v (3), feet (4 x 3)], world frame, SI units.
    feet_world_m: (4, 3) estimated foot-sphere centres, FEET order, m.
    yaw_variance_rad2: the heading's variance, rad^2.
    """

    state: RobotState
    covariance: np.ndarray
    feet_world_m: np.ndarray
    yaw_variance_rad2: float

    @property
    def position_covariance_m2(self) -> np.ndarray:
        """(3, 3) covariance of the base position, m^2."""
        return self.covariance[0:3, 0:3]

    @property
    def velocity_covariance_m2ps2(self) -> np.ndarray:
        """(3, 3) covariance of the base velocity (world), (m/s)^2."""
        return self.covariance[3:6, 3:6]


class StateEstimator:
    r"""Linear Kalman filter over :math:`x = [p, v, p_1 .. p_4]` (world), one step per LowState.

    Predict with the accelerometer rotated by the attitude filter's R,
    :math:`a = R f + g`: :math:`p \leftarrow p + v \Delta t + a \Delta t^2/2`,
    :math:`v \leftarrow v + a \Delta t`, feet constant. Measure, per foot i, from the legs'
    kinematics at the measured joints (base fixed at the origin: :math:`r_i`, :math:`\dot r_i
    = J_i \dot q`):

    .. math::
        p_i - p = R r_i, \qquad v = \rho\, \omega_i \times e_z - R (\omega \times r_i + J_i
        \dot q)\ \text{(stance)},

    each with its variance multiplied by :math:`1 + \text{swing\_inflation}(1 - c_i)` for the
    foot's trust :math:`c_i` (its contact probability, ramped after a touchdown), and the
    foot's process noise blended between stance and swing by :math:`c_i`. A stance foot's
    ball (radius :math:`\rho`, world angular velocity :math:`\omega_i`) rolls: its centre
    moves at :math:`\rho\, \omega_i \times e_z`, the feet's predicted motion.
    :math:`H` is constant; only the noise changes per tick.
    """

    def __init__(self, robot: RobotModel, config: EstimatorConfig = EstimatorConfig()) -> None:
        self.robot = robot
        self.config = config
        self.attitude = AttitudeFilter(config.attitude)
        self._model = robot.model
        self._data = self._model.createData()
        self._q_fixed = pin.neutral(self._model)
        self._v_fixed = np.zeros(self._model.nv)
        self._qi, self._vi = robot.actuated_q_index, robot.actuated_v_index
        c = config
        noise = {
            "position_q": c.position_noise_m_per_rthz**2,
            "velocity_q": c.accel_noise_mps2_per_rthz**2,
            "swing_foot_q": c.swing_foot_noise_m_per_rthz**2,
            "swing_minus_stance_q": c.swing_foot_noise_m_per_rthz**2
            - c.stance_foot_noise_m_per_rthz**2,
            "kinematics_r": c.kinematics_noise_m**2,
            "leg_velocity_r": c.leg_velocity_noise_mps**2,
            "ground_r": c.ground_noise_m**2,
            "swing_inflation": c.swing_inflation,
            "foot_radius_m": FOOT_RADIUS_M,
            "gravity_z_mps2": float(self._model.gravity.linear[2]),
        }
        self._noise = np.array([noise[name] for name in NOISE_FIELDS])
        self._ground = np.zeros(0)
        self.reset(robot.standing_q)
        # The step is compiled on its first call (or loaded from numba's cache, 0.1-0.3 s):
        # here, not on the first tick of a run.
        feet = np.zeros((len(FEET), 3))
        kalman_step(
            self.x.copy(),
            self.covariance.copy(),
            0.0,
            np.eye(3),
            np.zeros(3),
            np.zeros(3),
            feet,
            feet,
            feet,
            np.ones(len(FEET)),
            self._ground,
            self._noise,
        )

    def reset(self, q: np.ndarray) -> None:
        """Start at the base pose and joints of the Pinocchio configuration ``q`` (the known
        start pose), at rest."""
        q = finite_array("estimator.initial_q", q, (self._model.nq,))
        c = self.config
        rotation = base_rotation(q)
        self.attitude.reset(rotation)
        feet_body = self._leg_kinematics(q[self._qi], np.zeros(len(self._vi)))[0]
        self.x = np.concatenate([q[0:3], np.zeros(3), (q[0:3] + feet_body @ rotation.T).ravel()])
        self.covariance = np.diag(
            np.r_[
                np.full(3, 1e-12),
                np.full(3, c.initial_velocity_std_mps**2),
                np.full(3 * len(FEET), c.initial_foot_std_m**2),
            ]
        )
        self._t_s: float | None = None
        self._touching = [True] * len(FEET)
        self._touchdown_t_s = [-math.inf] * len(FEET)
        self._last = RobotState(q=q.copy(), v=np.zeros(self._model.nv), t=0.0)

    def _leg_kinematics(
        self, joints: np.ndarray, joint_velocity: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(4, 3) foot positions r_i, velocities J_i dq and angular velocities (relative to the
        base) in the base frame."""
        model, data = self._model, self._data
        self._q_fixed[self._qi] = joints
        self._v_fixed[self._vi] = joint_velocity
        pin.forwardKinematics(model, data, self._q_fixed, self._v_fixed)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        positions = np.empty((len(FEET), 3))
        velocities = np.empty((len(FEET), 3))
        rates = np.empty((len(FEET), 3))
        for i, f in enumerate(self.robot.foot_frames):
            positions[i] = pin.updateFramePlacement(model, data, f).translation
            motion = pin.getFrameVelocity(model, data, f, frame)
            velocities[i] = motion.linear
            rates[i] = motion.angular
        return positions, velocities, rates

    def update(self, low: LowState, contact_probability: np.ndarray) -> Estimate:
        """One filter step with a LowState and the feet's contact probabilities (4,)."""
        c = self.config
        dt = 0.0 if self._t_s is None else low.t_s - self._t_s
        if dt < 0.0:
            raise ConfigError(f"LowState time went back from {self._t_s} s to {low.t_s} s")
        self._t_s = low.t_s
        att = self.attitude
        if dt > 0.0:
            att.step(low.gyro_radps, low.accel_mps2, dt)
        rot = att.rotation
        omega = att.omega_radps
        r_body, rdot_body, spin_body = self._leg_kinematics(low.q_rad, low.dq_radps)
        # The feet's trust, on floats (four entries: numpy's per-call cost is the larger).
        t_s = low.t_s
        settle_s = c.touchdown_settle_s
        was, touchdown = self._touching, self._touchdown_t_s
        trust = []
        for i, raw in enumerate(contact_probability.tolist()):
            probability = min(max(raw, 0.0), 1.0)
            touching = probability > 0.5
            if touching and not was[i]:
                touchdown[i] = t_s
            was[i] = touching
            trust.append(
                probability * min((t_s - touchdown[i]) / settle_s, 1.0) if touching else probability
            )
        # The step works in place: the last Estimate keeps its own x and P.
        x, p = self.x.copy(), self.covariance.copy()
        try:
            kalman_step(
                x,
                p,
                dt,
                rot,
                low.accel_mps2,
                omega,
                r_body,
                rdot_body,
                spin_body,
                np.array(trust),
                self._ground,
                self._noise,
            )
        except np.linalg.LinAlgError as error:
            raise SolveError(
                f"the innovation covariance is not positive definite: {error}"
            ) from error
        self.covariance = p
        self.x = x

        nq = self._model.nq
        q = np.empty(nq)
        q[0:3] = x[0:3]
        q[3:7] = pin.Quaternion(rot).coeffs()
        q[7:] = low.q_rad
        v = np.empty(self._model.nv)
        v[0:3] = rot.T @ x[3:6]
        v[3:6] = omega
        v[6:] = low.dq_radps
        self._last = RobotState(q=q, v=v, t=t_s)
        return Estimate(
            state=self._last,
            covariance=p,
            feet_world_m=x[6:].reshape(len(FEET), 3).copy(),
            yaw_variance_rad2=att.yaw_variance_rad2,
        )

    @property
    def state(self) -> RobotState:
        """The last estimated state."""
        return self._last

    def fuse_position(self, position_world_m: np.ndarray, variance_m2: float) -> None:
        r"""A base-position measurement (world) with isotropic variance :math:`\sigma^2`:
        the Kalman update with :math:`H = [I_3, 0]`."""
        p = self.covariance
        s = p[0:3, 0:3] + variance_m2 * np.eye(3)
        gain = np.linalg.solve(s, p[0:3, :]).T
        self.x = self.x + gain @ (np.asarray(position_world_m, dtype=float) - self.x[0:3])
        p = p - gain @ p[0:3, :]
        self.covariance = 0.5 * (p + p.T)

    def set_ground(self, heights_m: np.ndarray | tuple[float, ...]) -> None:
        """The map's tray surfaces (world z, m) the feet stand on (empty: none known)."""
        heights = np.asarray(heights_m, dtype=float).reshape(-1)
        if not np.all(np.isfinite(heights)):
            raise ConfigError(f"estimator ground heights must be finite. Got {heights_m!r}")
        self._ground = heights.copy()

    @property
    def yaw_rad(self) -> float:
        """The estimated heading, rad."""
        return self.attitude.yaw_rad

    def fuse_yaw(self, yaw_rad: float, variance_rad2: float) -> None:
        """A heading measurement, fused by :meth:`AttitudeFilter.fuse_yaw`."""
        self.attitude.fuse_yaw(yaw_rad, variance_rad2)

    @property
    def position_std_m(self) -> float:
        """The largest standard deviation of the base position, m (for the safety margin)."""
        return math.sqrt(max(_largest_eigenvalue(self.covariance[0:3, 0:3].tolist()), 0.0))
