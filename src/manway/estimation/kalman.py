r"""The contact-aided state estimator: the MIT Cheetah's linear Kalman filter on base position,
velocity and foot positions (world), with the attitude from :mod:`.attitude` and leg kinematics
from the measured joint angles (docs/estimation.md, "The filter")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from manway.errors import ConfigError, SolveError
from manway.estimation.attitude import AttitudeConfig, AttitudeFilter
from manway.robot import FOOT_RADIUS_M, RobotModel
from manway.robot.conventions import base_rotation
from manway.robot.names import FEET
from manway.sim.sensors import LowState
from manway.types import RobotState
from manway.validation import finite_array, positive

__all__ = ["Estimate", "EstimatorConfig", "StateEstimator"]

_N = 6 + 3 * len(FEET)
_GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])


def _skew(w: np.ndarray) -> np.ndarray:
    """[w]x, with [w]x b = w x b (numpy's cross costs ten times more per call)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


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
        m = 3 * len(FEET) + 3
        # The legs' rows, then room for one ground row per foot (set per tick).
        h = np.zeros((m + len(FEET), _N))
        for i in range(len(FEET)):
            h[3 * i : 3 * i + 3, 0:3] = -np.eye(3)
            h[3 * i : 3 * i + 3, 6 + 3 * i : 9 + 3 * i] = np.eye(3)
        h[3 * len(FEET) : m, 3:6] = np.eye(3)
        self._h = h
        self._y, self._r_diag = np.zeros(m + len(FEET)), np.zeros(m + len(FEET))
        # rho (w x e_z) = w @ this, for a row w (world).
        self._rolling = np.zeros((3, 3))
        self._rolling[1, 0] = FOOT_RADIUS_M
        self._rolling[0, 1] = -FOOT_RADIUS_M
        c = config
        self._q_diag = np.zeros(_N)
        self._q_diag[0:3] = c.position_noise_m_per_rthz**2
        self._q_diag[3:6] = c.accel_noise_mps2_per_rthz**2
        self._swing_q = c.swing_foot_noise_m_per_rthz**2
        self._swing_minus_stance_q = self._swing_q - c.stance_foot_noise_m_per_rthz**2
        self._u = np.zeros(3 + 3 * len(FEET))
        self._dt_s = math.nan
        self._ground_list: list[float] = []
        self.reset(robot.standing_q)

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

    def _transition(self, dt: float) -> None:
        """A = [[I, I dt, 0], [0, I, 0], [0, 0, I]], B = [[I dt^2/2, 0], [I dt, 0], [0, I dt]]
        for a step of ``dt``; kept while the step stays the same."""
        self._dt_s = dt
        self._a = np.eye(_N)
        self._a[0:3, 3:6] = dt * np.eye(3)
        self._at = self._a.T.copy()
        self._b = np.zeros((_N, 3 + 3 * len(FEET)))
        self._b[0:3, 0:3] = 0.5 * dt * dt * np.eye(3)
        self._b[3:6, 0:3] = dt * np.eye(3)
        self._b[6:, 3:] = dt * np.eye(3 * len(FEET))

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
        # A foot ball rolling without slip: its centre moves at rho (omega_foot x e_z) =
        # rho (w_y, -w_x, 0), one product with a constant matrix.
        rolling = ((omega + spin_body) @ rot.T) @ self._rolling
        # The feet's trust, on floats (four entries: numpy's per-call cost is the larger).
        t_s = low.t_s
        settle_s = c.touchdown_settle_s
        was, touchdown = self._touching, self._touchdown_t_s
        trust_list = []
        for i, raw in enumerate(contact_probability.tolist()):
            probability = min(max(raw, 0.0), 1.0)
            touching = probability > 0.5
            if touching and not was[i]:
                touchdown[i] = t_s
            was[i] = touching
            trust_list.append(
                probability * min((t_s - touchdown[i]) / settle_s, 1.0) if touching else probability
            )
        trust = np.array(trust_list)

        x, p = self.x, self.covariance
        if dt == 0.0:
            # Updated in place below: the last Estimate keeps its own.
            x, p = x.copy(), p.copy()
        else:
            if dt != self._dt_s:
                self._transition(dt)
            # x <- A x + B u, u = (a, foot rolling velocities); P <- A P A^T + Q.
            self._u[0:3] = rot @ low.accel_mps2 + _GRAVITY_WORLD
            self._u[3:] = rolling.ravel()
            x = self._a @ x + self._b @ self._u
            p = self._a @ p @ self._at
            self._q_diag[6:] = np.repeat(self._swing_q - self._swing_minus_stance_q * trust, 3)
            p.flat[:: _N + 1] += self._q_diag * dt

        # The four legs' velocity measurements share H = [0, I, 0]: fused exactly into their
        # inverse-variance weighted mean.
        inflation = 1.0 + c.swing_inflation * (1.0 - trust)
        weight = 1.0 / inflation
        weight_sum = float(weight.sum())
        legs = rolling - (r_body @ _skew(omega).T + rdot_body) @ rot.T
        y, r_diag = self._y, self._r_diag
        y[0:12] = (r_body @ rot.T).ravel()
        y[12:15] = weight @ legs / weight_sum
        r_diag[0:12] = np.repeat(c.kinematics_noise_m**2 * inflation, 3)
        r_diag[12:15] = c.leg_velocity_noise_mps**2 / weight_sum
        # Each trusted stance foot on its tray (H = e_j, its height): rows after the legs', in
        # the same update (with R block-diagonal, the joint update equals the sequential one).
        m = 15
        if self._ground_list:
            h = self._h
            h[15:].fill(0.0)
            ground_var = c.ground_noise_m**2
            for i, foot_trust in enumerate(trust_list):
                if foot_trust > 0.5:
                    j = 6 + 3 * i + 2
                    height = float(x[j]) - FOOT_RADIUS_M
                    surface = min(self._ground_list, key=lambda z: abs(z - height))
                    h[m, j] = 1.0
                    y[m] = surface + FOOT_RADIUS_M
                    r_diag[m] = ground_var / foot_trust
                    m += 1
        h = self._h[:m]
        hp = h @ p
        s = hp @ h.T
        s.flat[:: m + 1] += r_diag[:m]
        # K^T = S^-1 H P by Cholesky (S is SPD): LAPACK directly, a third of numpy's cost.
        _, gain_t, info = dposv(s, hp)
        if info != 0:
            raise SolveError(f"the innovation covariance is not positive definite ({info})")
        x += (y[:m] - h @ x) @ gain_t
        p -= gain_t.T @ hp
        p += p.T
        p *= 0.5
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
        self._ground_list = heights.tolist()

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
