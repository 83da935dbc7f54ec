r"""Contact detection: per contact point, a probability fusing the foot's force sensor, a
torque-based ground-reaction estimate and the gait's schedule (after Bledt et al., "Contact
Model Fusion for Event-Based Locomotion in Unstructured Terrains", ICRA 2018), and booleans
from it through a hysteresis (docs/estimation.md, "Contact detection")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manway.errors import ConfigError, SolveError
from manway.estimation.reaction_forces import reaction_forces
from manway.robot import RobotModel
from manway.robot.names import CONTACT_POINTS, FEET
from manway.sim.sensors import LowState
from manway.validation import finite_array, in_range, positive

__all__ = ["ContactConfig", "ContactDetector"]

_LOGIT_MAX = 20.0


@dataclass(frozen=True)
class ContactConfig:
    r"""Each cue is a logistic log-likelihood ratio :math:`(f - f_{mid}) / f_{width}`; the
    probability is :math:`\sigma(\text{logit prior} + \sum \text{cues})`.

    foot_force_mid_n, foot_force_width_n: the footForce cue, N.
    grf_mid_n, grf_width_n: the torque-based vertical ground reaction cue, N.
    roller_force_mid_n, roller_force_width_n: the roller's force (from the arm's torques,
        low-passed), N. The arm has no force sensor: its torque residual carries the swinging
        arm's dynamics, up to 14 N in a trot, which the low-pass cuts to below 5 N.
    roller_filter_s: time constant of that low-pass, s.
    prior_confidence: the schedule's prior far from a planned switch (0.5..1).
    prior_time_constant_s: how fast the prior leaves 0.5 after a planned switch, s.
    on_probability, off_probability: the hysteresis: a point is detected once its probability
        exceeds on_probability and released once it falls below off_probability.
    """

    foot_force_mid_n: float = 10.0
    foot_force_width_n: float = 2.0
    grf_mid_n: float = 10.0
    grf_width_n: float = 6.0
    roller_force_mid_n: float = 4.0
    roller_force_width_n: float = 0.5
    roller_filter_s: float = 0.02
    prior_confidence: float = 0.9
    prior_time_constant_s: float = 0.03
    on_probability: float = 0.7
    off_probability: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "foot_force_mid_n",
            "foot_force_width_n",
            "grf_mid_n",
            "grf_width_n",
            "roller_force_mid_n",
            "roller_force_width_n",
            "roller_filter_s",
            "prior_time_constant_s",
        ):
            object.__setattr__(self, name, positive(f"contact.{name}", getattr(self, name)))
        object.__setattr__(
            self,
            "prior_confidence",
            in_range("contact.prior_confidence", self.prior_confidence, 0.5, 0.999),
        )
        off = in_range("contact.off_probability", self.off_probability, 0.0, 1.0)
        on = in_range("contact.on_probability", self.on_probability, off, 1.0)
        object.__setattr__(self, "off_probability", off)
        object.__setattr__(self, "on_probability", on)


class ContactDetector:
    r"""Contact probabilities and booleans, CONTACT_POINTS order (four feet, then the roller).

    Torque-based ground reaction: with :math:`\tau_{ID} = \mathrm{RNEA}(q, v, a)` (the base's
    acceleration from the accelerometer, the joints' taken as zero) and the measured
    :math:`\tau`, the contact's rows of :math:`M a + h = S^T \tau + J^T f` give
    :math:`J_i^T f_i = \tau_{ID,i} - \tau_i` for leg i (3 x 3, solved) and for the arm (5 x 3,
    least squares). The cue is the vertical component for a foot and the norm for the roller.

    Schedule prior: with planned contact :math:`s_i` and :math:`t` since its last switch,
    :math:`p_i = 1/2 \pm (c - 1/2)(1 - e^{-t/\tau})` (+ in planned stance); no plan: 1/2.
    """

    def __init__(self, robot: RobotModel, config: ContactConfig = ContactConfig()) -> None:
        self.robot = robot
        self.config = config
        self._model = robot.model
        self._data = self._model.createData()
        self._vi = robot.actuated_v_index
        self._qi = robot.actuated_q_index
        self._leg_v = [self._vi[3 * i : 3 * i + 3] for i in range(len(FEET))]
        self._arm_v = self._vi[3 * len(FEET) :]
        self._frames = tuple(robot.foot_frames) + (robot.roller_frames[0],)
        self._q = pin.neutral(self._model)
        self._v = np.zeros(self._model.nv)
        self._a = np.zeros(self._model.nv)
        self._gravity = self._model.gravity.linear.copy()
        self._jacobians = np.zeros((len(self._frames), 3, self._model.nv))
        self._leg_columns = np.array(self._leg_v, dtype=np.int64)
        self._arm_columns = np.array(self._arm_v, dtype=np.int64)
        # The arm's least squares drops singular values as numpy's lstsq does (rcond = eps
        # max(m, n)).
        self._lstsq_cond = float(np.finfo(float).eps * max(len(self._arm_v), 3))
        self.reset()
        # The forces are compiled on their first call (or loaded from numba's cache): here,
        # at the standing pose, not on the first tick of a run.
        pin.computeJointJacobians(self._model, self._data, robot.standing_q)
        for i, f in enumerate(self._frames):
            self._jacobians[i] = pin.getFrameJacobian(
                self._model, self._data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )[0:3]
        reaction_forces(
            np.zeros(len(self._vi)),
            self._jacobians,
            self._leg_columns,
            self._arm_columns,
            self._lstsq_cond,
        )

    def reset(self) -> None:
        """Every point released, no plan seen."""
        n = len(CONTACT_POINTS)
        self.contact = np.zeros(n, dtype=bool)
        self.probability = np.full(n, 0.5)
        self.force_n = np.zeros(n)
        self._roller_lp_n = 0.0
        self._last_t_s: float | None = None
        self._planned: list[bool] | None = None
        self._switch_t_s = [0.0] * n

    def prior(self, planned: np.ndarray | None, t_s: float) -> np.ndarray:
        """(5,) the schedule's prior from the planned contact set (None: no plan)."""
        return np.array(self._prior(planned, t_s))

    def _prior(self, planned: np.ndarray | None, t_s: float) -> list[float]:
        """:meth:`prior` on floats (five entries: numpy's per-call cost is the larger)."""
        n = len(CONTACT_POINTS)
        if planned is None:
            return [0.5] * n
        now = [bool(p) for p in planned.tolist()]
        if len(now) != n:
            raise ConfigError(f"contact.planned must have {n} entries. Got {len(now)}")
        switch = self._switch_t_s
        if self._planned is None:
            switch[:] = [-math.inf] * n
        else:
            for i in range(n):
                if now[i] != self._planned[i]:
                    switch[i] = t_s
        self._planned = now
        c = self.config
        half = c.prior_confidence - 0.5
        tau = c.prior_time_constant_s
        return [
            0.5 + (half if now[i] else -half) * (1.0 - math.exp(-(t_s - switch[i]) / tau))
            for i in range(n)
        ]

    def reaction_forces(self, low: LowState, rotation: np.ndarray) -> np.ndarray:
        """(5,) torque-based estimates: each foot's vertical ground reaction (world), the
        roller's force magnitude, N."""
        model, data = self._model, self._data
        self._q[3:7] = pin.Quaternion(rotation).coeffs()
        self._q[self._qi] = low.q_rad
        self._v[3:6] = low.gyro_radps
        self._v[self._vi] = low.dq_radps
        # Body-frame linear acceleration of the base: the specific force plus gravity.
        self._a[0:3] = low.accel_mps2 + rotation.T @ self._gravity
        tau_id = pin.rnea(model, data, self._q, self._v, self._a)
        pin.computeJointJacobians(model, data, self._q)
        residual = tau_id[self._vi] - low.tau_est_nm
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        jacobians = self._jacobians
        for i, f in enumerate(self._frames):
            jacobians[i] = pin.getFrameJacobian(model, data, f, frame)[0:3]
        try:
            return reaction_forces(
                residual, jacobians, self._leg_columns, self._arm_columns, self._lstsq_cond
            )
        except np.linalg.LinAlgError as error:
            raise SolveError(f"the contact points' Jacobians are singular: {error}") from error

    def update(
        self, low: LowState, rotation: np.ndarray, planned: np.ndarray | None = None
    ) -> np.ndarray:
        """(5,) bool detected contacts after one reading; ``rotation`` is the base's estimated
        orientation (body -> world), ``planned`` the schedule's (5,) contact set if known."""
        c = self.config
        if not (
            isinstance(rotation, np.ndarray)
            and rotation.dtype == np.float64
            and rotation.shape == (3, 3)
            and math.isfinite(rotation.sum())
        ):
            rotation = finite_array("contact.rotation", rotation, (3, 3))
        prior = self._prior(None if planned is None else np.asarray(planned), low.t_s)
        self.force_n = self.reaction_forces(low, rotation)
        dt = 0.0 if self._last_t_s is None else max(0.0, low.t_s - self._last_t_s)
        self._last_t_s = low.t_s
        gain = min(1.0, dt / c.roller_filter_s)
        self._roller_lp_n += gain * (float(self.force_n[-1]) - self._roller_lp_n)
        self.force_n[-1] = self._roller_lp_n
        # The logits on floats (five entries: numpy's per-call cost is the larger).
        feet = len(FEET)
        sensed = low.foot_force_n.tolist()
        reaction = self.force_n.tolist()
        probability = []
        for i, p in enumerate(prior):
            logit = math.log(p / (1.0 - p))
            if i < feet:
                logit += (sensed[i] - c.foot_force_mid_n) / c.foot_force_width_n
                logit += (reaction[i] - c.grf_mid_n) / c.grf_width_n
            else:
                logit += (reaction[i] - c.roller_force_mid_n) / c.roller_force_width_n
            logit = min(max(logit, -_LOGIT_MAX), _LOGIT_MAX)
            probability.append(1.0 / (1.0 + math.exp(-logit)))
        contact = [
            not p < c.off_probability if was else p > c.on_probability
            for p, was in zip(probability, self.contact.tolist(), strict=True)
        ]
        self.probability = np.array(probability)
        self.contact = np.array(contact)
        return self.contact.copy()
