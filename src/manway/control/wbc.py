r"""The whole-body QP of Sec. III-E: joint accelerations and inputs from the full rigid-body model.

Decision variables :math:`x = (\ddot q, u)`, :math:`u = (\tau, F_c)`, with
:math:`\ddot q \in \mathbb{R}^{n_v}` (Pinocchio's tangent space: base linear and angular
acceleration in the base frame, then joints), :math:`\tau \in \mathbb{R}^{17}` (legs then arm,
N m / N) and :math:`F_c` the contact forces (world frame, N): three per foot, one normal
magnitude for the frictionless roller. The problem, solved every control tick:

.. math::

    \min_{\ddot q, u}\; (\ddot q^d - \ddot q)^\top W_{\ddot q} (\ddot q^d - \ddot q)
        + u^\top W_u u

    \text{s.t.}\quad M(q) \ddot q + h(q, \dot q) = S^\top \tau + J_c(q)^\top F_c
        \qquad \text{(rigid-body dynamics, } D, H \text{ in the paper)}

    J_c \ddot q + \dot J_c \dot q = 0 \qquad \text{(stance contacts do not accelerate)}

    F_c \in \mathcal{FC}, \quad |\tau| \le \tau_{max}

    \ddot q^d = K_p (q^d \ominus q) + K_d (\dot q^d - \dot q) + \ddot q_{ff}

The modelling choices (contact points at the spheres' centres, classical :math:`\dot J_c \dot q`,
the inscribed friction pyramid, the frictionless roller, swing points pinned through their
bounds) and the fallback chain (previous, gravity compensation, zero) are in docs/control.md
and docs/reliability.md; :meth:`WholeBodyQP.solve` never raises for its data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import pinocchio as pin

from manway.control.qp import SOLVERS, QpConfig, make_backend
from manway.errors import CommandError, ConfigError
from manway.robot import RobotModel
from manway.robot.description import LEAST_FOOT_FRICTION
from manway.robot.names import ACTUATED_JOINTS, CONTACT_POINTS, FEET, LEG_JOINTS
from manway.types import RobotState
from manway.validation import (
    boolean,
    choice,
    finite,
    finite_array,
    in_range,
    integer,
    nonnegative,
    positive,
)

__all__ = [
    "WBCConfig",
    "WBCResult",
    "WBCStatus",
    "WholeBodyQP",
]

_N_FEET = len(FEET)
_N_LEG_JOINTS = len(LEG_JOINTS)
_N_ACT = len(ACTUATED_JOINTS)
#: Contact variables: three world-frame force components per foot, the roller's normal force.
_N_C = 3 * _N_FEET + 1
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: The largest desired-acceleration gains a 1 kHz loop realises (see WBCConfig), 1/s^2 and 1/s.
_KP_MAX = 0.1 / 1e-3**2
_KD_MAX = 1.0 / 1e-3


@dataclass(frozen=True)
class WBCConfig:
    r"""Weights, gains and limits of the whole-body QP (validated at construction).

    Diagonal :math:`W_{\ddot q}` (dimensionless) by group: base linear, base angular, leg
    joints, arm joints. :math:`W_u` is :math:`w_\tau I` on the torques and, on each contact
    force, :math:`w_{F,n} n n^\top + w_{F,t} (I - n n^\top)`: a heavier tangential weight keeps
    forces near the cone's axis, away from slipping.
    :math:`K_p` (1/s^2) and :math:`K_d` (1/s) of the desired acceleration, same groups.
    mu: friction coefficient of the feet, the least the QP plans for (default
    LEAST_FOOT_FRICTION: any tray at least this grippy); cone_sides: faces of the friction
    pyramid (>= 4).
    f_min_n, f_max_n: normal-force bounds of a stance contact, N (f_min_n > 0: a stance foot
    the QP may unload entirely drifts off the ground under its joint targets).
    foot_normal_world, roller_normal_world: contact normals (world frame, normalised on use).
    torque_limit_scale: fraction of the motors' effort limits the QP may use, in (0, 1].
    joint_friction: compensate the Coulomb friction and viscous damping (the model's
    ``friction`` and ``damping``, read from the MJCF) of the limbs off the stance (a swinging
    leg, the arm while the roller is up) in the dynamics rows, evaluated at the reference
    velocity: :math:`h_j \mathrel{+}= d_j \dot q^d_j + f_j \tanh(\dot q^d_j / v_f)`, with
    ``friction_velocity_radps`` as :math:`v_f` (rad/s, m/s for the extender). Off by default
    (the walking controller, tuned without it); the transition tracker turns it on
    (docs/control.md).
    solver: a backend name of :data:`manway.control.qp.SOLVERS` (``daqp``, the default, chosen
    by its p99 and worst-case solve time on recorded walks and transitions: docs/control.md;
    ``proxsuite``, ``piqp``, ``piqp_sparse``, ``osqp``, the paper's); eps_abs (None: the
    backend's default), eps_rel, max_iter, polish: its tolerances (see
    :class:`manway.control.qp.QpConfig`).
    """

    w_qdd_base_linear: float = 10.0
    w_qdd_base_angular: float = 10.0
    w_qdd_leg: float = 1.0
    w_qdd_arm: float = 1.0
    w_tau: float = 1e-4
    w_force_normal: float = 1e-5
    w_force_tangential: float = 1e-3
    kp_base_linear: float = 400.0
    kd_base_linear: float = 40.0
    kp_base_angular: float = 400.0
    kd_base_angular: float = 40.0
    kp_leg: float = 100.0
    kd_leg: float = 20.0
    kp_arm: float = 400.0
    kd_arm: float = 40.0
    mu: float = LEAST_FOOT_FRICTION
    cone_sides: int = 4
    f_min_n: float = 5.0
    f_max_n: float = 250.0
    foot_normal_world: tuple[float, float, float] = (0.0, 0.0, 1.0)
    roller_normal_world: tuple[float, float, float] = (0.0, 0.0, 1.0)
    torque_limit_scale: float = 1.0
    joint_friction: bool = False
    friction_velocity_radps: float = 0.1
    solver: str = "daqp"
    eps_abs: float | None = None
    eps_rel: float = 0.0
    max_iter: int = 4000
    polish: bool = True

    def __post_init__(self) -> None:
        for name in (
            "w_qdd_base_linear",
            "w_qdd_base_angular",
            "w_qdd_leg",
            "w_qdd_arm",
            "w_tau",
            "w_force_normal",
            "w_force_tangential",
            "mu",
        ):
            positive(f"wbc.{name}", getattr(self, name))
        # The gains a 1 kHz loop realises: with T = 1 ms, K_p T^2 <= 0.1 and K_d T <= 1 keep the
        # sampled tracking error dynamics stable with margin (explicit Euler needs
        # K_d T < 2 and K_p T^2 < 4 - 2 K_d T).
        for group in ("base_linear", "base_angular", "leg", "arm"):
            in_range(f"wbc.kp_{group}", getattr(self, f"kp_{group}"), 0.0, _KP_MAX, "1/s^2")
            in_range(f"wbc.kd_{group}", getattr(self, f"kd_{group}"), 0.0, _KD_MAX, "1/s")
        for name in ("f_min_n", "eps_rel"):
            nonnegative(f"wbc.{name}", getattr(self, name))
        if not finite("wbc.f_max_n", self.f_max_n) > self.f_min_n:
            raise ConfigError(
                f"wbc.f_max_n must be > f_min_n={self.f_min_n!r}. Got {self.f_max_n!r}"
            )
        if positive("wbc.torque_limit_scale", self.torque_limit_scale) > 1.0:
            raise ConfigError(
                f"wbc.torque_limit_scale must be in (0, 1]. Got {self.torque_limit_scale!r}"
            )
        boolean("wbc.joint_friction", self.joint_friction)
        positive("wbc.friction_velocity_radps", self.friction_velocity_radps)
        integer("wbc.cone_sides", self.cone_sides, minimum=4)
        integer("wbc.max_iter", self.max_iter, minimum=1)
        for name in ("foot_normal_world", "roller_normal_world"):
            if not finite_array(f"wbc.{name}", getattr(self, name), (3,)).any():
                raise ConfigError(f"wbc.{name} must not be all zero. Got {getattr(self, name)!r}")
        if self.eps_abs is not None:
            positive("wbc.eps_abs", self.eps_abs)
        choice("wbc.solver", self.solver, sorted(SOLVERS))
        boolean("wbc.polish", self.polish)


class WBCStatus(StrEnum):
    """How a :class:`WBCResult` was obtained."""

    SOLVED = "solved"
    FALLBACK_PREVIOUS = "fallback_previous"
    FALLBACK_GRAVITY = "fallback_gravity"
    FALLBACK_ZERO = "fallback_zero"


@dataclass(frozen=True)
class WBCResult:
    r"""One tick's output.

    tau: :math:`\tau^\star`, (17,) N m / N, legs then arm. qdd: :math:`\ddot q^\star`, (nv,)
    Pinocchio tangent space (zero in a fallback). forces_world: :math:`F_c` per contact point,
    (5, 3) world frame, N, CONTACT_POINTS order (zero rows for inactive points and in a
    fallback). reason: why a fallback was taken (empty when solved). iterations: solver's.
    """

    tau: np.ndarray
    qdd: np.ndarray
    forces_world: np.ndarray
    status: WBCStatus
    reason: str
    iterations: int

    @property
    def ok(self) -> bool:
        return self.status is WBCStatus.SOLVED


def _tangent_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``normal`` to a right-handed orthonormal frame."""
    axis = np.eye(3)[int(np.argmin(np.abs(normal)))]
    t1 = np.cross(normal, axis)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(normal, t1)


def _unit(vector: Sequence[float] | np.ndarray) -> np.ndarray:
    v = np.asarray(vector, dtype=float)
    return v / np.linalg.norm(v)


class WholeBodyQP:
    """The QP above, set up once for a robot and solved per tick with :meth:`solve`.

    Variables are laid out as ``x = (qdd (nv), tau (17), c (13))`` with ``c`` the contact
    variables (F_FR, F_FL, F_RR, F_RL in world frame, then the roller's normal magnitude), and
    constraint rows as dynamics (nv), contact accelerations (13) | normal bounds (5), pyramid
    faces (4 n_s), torque limits (17). Everything that does not change between ticks (S, cone,
    weights, bounds) is written once; a tick writes M, h, J_c, Jdot_c qdot and the cost's
    linear term into preallocated arrays.

    Args:
        robot: the controller's model (the QP keeps its own Pinocchio data as workspace).
        config: weights, gains, limits, backend.

    Attributes:
        failures: number of fallbacks taken since construction or :meth:`reset`.
        consecutive_failures: fallbacks since the last solved tick.
        effort_limit: the torque bound used, (17,) N m / N.
        joint_friction: whether the free limbs' joint friction and damping are made up; starts
            at ``config.joint_friction``, and a stage may switch it (the descent's gather).
    """

    def __init__(self, robot: RobotModel, config: WBCConfig = WBCConfig()) -> None:
        self.robot = robot
        self.config = config
        self._model = robot.model
        self._data = robot.model.createData()
        nv = self.nv = robot.nv
        if nv - 6 != _N_ACT or len(robot.actuated_joints) != _N_ACT:
            raise ConfigError(
                f"WholeBodyQP expects {_N_ACT} actuated joints after the free flyer. "
                f"Got nv={nv}, {len(robot.actuated_joints)} actuated joints"
            )
        self._foot_frames = tuple(robot.foot_frames)
        if len(self._foot_frames) != _N_FEET or len(robot.roller_frames) < 1:
            raise ConfigError(
                f"WholeBodyQP expects {_N_FEET} foot frames and a roller frame. Got "
                f"{robot.foot_frames} and {robot.roller_frames}"
            )
        self._roller_frame = robot.roller_frames[0]
        n = self.n = nv + _N_ACT + _N_C
        self._tau = slice(nv, nv + _N_ACT)
        self._c = slice(nv + _N_ACT, n)
        n_s = config.cone_sides
        self._n_eq = nv + _N_C
        self._row_normal = self._n_eq
        self._row_pyramid = self._row_normal + len(CONTACT_POINTS)
        self._row_tau = self._row_pyramid + _N_FEET * n_s
        m = self._row_tau + _N_ACT
        self._K = np.zeros((m, n))
        self._lower = np.zeros(m)
        self._upper = np.zeros(m)
        self._g = np.zeros(n)
        self._zero_v = np.zeros(nv)
        # Views of K written every tick, and buffers of the contact kinematics.
        self._K_mass = self._K[:nv, :nv]
        self._K_force = self._K[:nv, self._c]
        self._K_acc = self._K[nv : self._n_eq, :nv]
        self._J_c = np.zeros((_N_C, nv))
        self._jdot_v = np.zeros(_N_C)
        self._minus_active = np.zeros(_N_C)
        self._active = np.zeros(_N_C)
        self._mask_key = b""
        self._sizes = (robot.nq, nv, robot.nq, nv, len(CONTACT_POINTS))

        w_qdd, self._kp, self._kd = self._group_vectors()
        self._minus_2w_qdd = -2.0 * w_qdd
        self.effort_limit = config.torque_limit_scale * np.asarray(robot.limits.effort, float)
        self._roller_normal = _unit(config.roller_normal_world)
        # The joints' losses the drivers must make up, by actuated dof (zero: not compensated),
        # and the contact point whose limb each joint moves (the arm's: the roller).
        self.joint_friction = config.joint_friction
        self._friction = robot.model.friction[6:].copy()
        self._damping = robot.model.damping[6:].copy()
        self._free_friction = np.zeros(_N_ACT)
        self._free_damping = np.zeros(_N_ACT)
        self._limb = np.array(
            [FEET.index(j.split("_")[0]) if j in LEG_JOINTS else _N_FEET for j in ACTUATED_JOINTS]
        )
        self._inverse_friction_velocity = 1.0 / config.friction_velocity_radps
        # (15, 13): contact variables -> world forces of the five points.
        self._force_map = np.zeros((3 * len(CONTACT_POINTS), _N_C))
        self._force_map[: 3 * _N_FEET, : 3 * _N_FEET] = np.eye(3 * _N_FEET)
        self._force_map[3 * _N_FEET :, -1] = self._roller_normal
        self._fill_constant_rows()
        pattern = self._pattern()

        self.failures = 0
        self.consecutive_failures = 0
        self._previous_tau: np.ndarray | None = None
        stance = np.array([True] * _N_FEET + [False])
        self._assemble(
            np.asarray(robot.standing_q, dtype=float),
            self._zero_v,
            self._zero_v,
            self._zero_v,
            stance,
            self._roller_normal,
        )
        self._backend = make_backend(
            config.solver,
            2.0 * self._weights(w_qdd),
            self._g,
            self._K,
            self._lower,
            self._upper,
            self._n_eq,
            pattern,
            QpConfig(config.eps_abs, config.eps_rel, config.max_iter, config.polish),
        )

    # ----------------------------------------------------------------------------- set-up
    def _group_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """W_qdd, K_p, K_d as (nv,) vectors from the per-group scalars."""
        c, nv = self.config, self.nv
        arm = np.zeros(nv, dtype=bool)
        arm[self.robot.actuated_v_index[_N_LEG_JOINTS:]] = True
        out = []
        for base_lin, base_ang, leg, arm_value in (
            (c.w_qdd_base_linear, c.w_qdd_base_angular, c.w_qdd_leg, c.w_qdd_arm),
            (c.kp_base_linear, c.kp_base_angular, c.kp_leg, c.kp_arm),
            (c.kd_base_linear, c.kd_base_angular, c.kd_leg, c.kd_arm),
        ):
            vec = np.where(arm, arm_value, leg)
            vec[0:3], vec[3:6] = base_lin, base_ang
            out.append(vec)
        return out[0], out[1], out[2]

    def _foot_columns(self, i: int) -> slice:
        start = self._c.start + 3 * i
        return slice(start, start + 3)

    def _weights(self, w_qdd: np.ndarray) -> np.ndarray:
        """The cost's block-diagonal weight: W_qdd, then W_u (see :class:`WBCConfig`)."""
        c = self.config
        W = np.diag(np.concatenate((w_qdd, np.full(_N_ACT, c.w_tau), np.zeros(_N_C))))
        n_f = _unit(c.foot_normal_world)
        normal_part = np.outer(n_f, n_f)
        block = c.w_force_normal * normal_part + c.w_force_tangential * (np.eye(3) - normal_part)
        for i in range(_N_FEET):
            W[self._foot_columns(i), self._foot_columns(i)] = block
        W[-1, -1] = c.w_force_normal
        return W

    def _fill_constant_rows(self) -> None:
        """Entries of K and bounds that never change: -S^T, cone, normal and torque rows."""
        c, K = self.config, self._K
        tau_columns = self._tau.start + np.arange(_N_ACT)
        K[self.robot.actuated_v_index, tau_columns] = -1.0
        n_f = _unit(c.foot_normal_world)
        t1, t2 = _tangent_basis(n_f)
        n_s = c.cone_sides
        angles = 2.0 * np.pi * np.arange(n_s) / n_s
        faces = np.outer(np.cos(angles), t1) + np.outer(np.sin(angles), t2)
        faces -= c.mu * np.cos(np.pi / n_s) * n_f
        for i in range(_N_FEET):
            K[self._row_normal + i, self._foot_columns(i)] = n_f
            rows = slice(self._row_pyramid + n_s * i, self._row_pyramid + n_s * (i + 1))
            K[rows, self._foot_columns(i)] = faces
        K[self._row_normal + _N_FEET, -1] = 1.0
        rows_tau = self._row_tau + np.arange(_N_ACT)
        K[rows_tau, tau_columns] = 1.0
        self._lower[rows_tau] = -self.effort_limit
        self._upper[rows_tau] = self.effort_limit

    def _pattern(self) -> np.ndarray:
        """Structural non-zeros of K: M from the kinematic tree, J_c from each frame's support."""
        model, nv = self._model, self.nv
        dofs = [np.arange(j.idx_v, j.idx_v + j.nv) for j in model.joints]
        support = [
            np.concatenate([dofs[k] for k in model.supports[j] if k > 0] or [[]]).astype(int)
            for j in range(model.njoints)
        ]
        pattern = self._K != 0.0
        for j in range(1, model.njoints):
            pattern[np.ix_(dofs[j], support[j])] = True
            pattern[np.ix_(support[j], dofs[j])] = True
        frames = self._foot_frames + (self._roller_frame,)
        for i, frame in enumerate(frames):
            cols = support[model.frames[frame].parentJoint]
            rows = np.arange(3 * i, min(3 * i + 3, _N_C))
            pattern[np.ix_(nv + rows, cols)] = True
            pattern[np.ix_(cols, self._c.start + rows)] = True
        return pattern

    # ------------------------------------------------------------------------------ tick
    def desired_acceleration(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        qdd_ff: np.ndarray | None = None,
    ) -> np.ndarray:
        r""":math:`\ddot q^d = K_p (q^d \ominus q) + K_d (\dot q^d - \dot q) + \ddot q_{ff}`,
        (nv,), with :math:`\ominus` Pinocchio's ``difference`` (the free flyer's on SE(3), base
        frame)."""
        qdd_d = self._kp * pin.difference(self._model, q, q_d) + self._kd * (v_d - v)
        if qdd_ff is not None:
            qdd_d += qdd_ff
        return qdd_d

    def solve(
        self,
        state: RobotState,
        q_d: np.ndarray,
        v_d: np.ndarray,
        contacts: Sequence[bool] | np.ndarray,
        qdd_ff: np.ndarray | None = None,
        roller_normal_world: np.ndarray | None = None,
    ) -> WBCResult:
        r"""Solve one tick.

        Args:
            state: measured q (nq,), v (nv,) in Pinocchio's order.
            q_d: desired configuration :math:`q^d` (nq,); v_d: desired velocity
                :math:`\dot q^d` (nv,), base part in the base frame.
            contacts: 5 booleans (bool dtype, not numbers), CONTACT_POINTS order: which points
                are in stance.
            qdd_ff: optional feed-forward acceleration :math:`\ddot q_{ff}` (nv,).
            roller_normal_world: this tick's roller contact normal (default: the config's).

        Returns:
            The solution, or a fallback (see the module docstring); never raises for
            non-finite or too large values.

        Raises:
            CommandError: an argument has the wrong shape or is not numbers, or the contact
                flags are not booleans (a programming error).
        """
        q, v = state.q, state.v
        mask = self._mask(contacts)
        named = [("state.q", q, self._sizes[0]), ("state.v", v, self.nv)]
        named += [("q_d", q_d, self._sizes[0]), ("v_d", v_d, self.nv)]
        if qdd_ff is not None:
            named.append(("qdd_ff", qdd_ff, self.nv))
        if roller_normal_world is not None:
            named.append(("roller_normal_world", roller_normal_world, 3))
        for name, value, size in named:
            if np.shape(value) != (size,):
                raise CommandError(
                    f"WholeBodyQP.solve: {name} must have shape ({size},). Got {np.shape(value)}"
                )
        try:
            arrays = [np.asarray(value, dtype=float) for _, value, _ in named]
        except (TypeError, ValueError):
            raise CommandError(
                "WholeBodyQP.solve: the state and references must be numbers"
            ) from None
        q, v = arrays[0], arrays[1]
        if not _within(arrays):
            name, value = next(
                (n, a) for (n, _, _), a in zip(named, arrays, strict=True) if not _within([a])
            )
            return self._fallback(q, mask, f"invalid input: {name} {_what(value)}")
        for name, config in (("state.q", q), ("q_d", arrays[2])):
            # On floats: np.linalg.norm costs more than the sum of four squares.
            x, y, z, w = config[3:7].tolist()
            norm = math.sqrt(x * x + y * y + z * z + w * w)
            # Pinocchio reads the free flyer's quaternion as a rotation only when it is unit.
            if abs(norm - 1.0) > _QUATERNION_TOLERANCE:
                reason = f"invalid input: {name}'s base quaternion has norm {norm:.6g}, not 1"
                return self._fallback(q, mask, reason)
        normal = self._roller_normal
        if roller_normal_world is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                normal = _unit(roller_normal_world)
            if not np.isfinite(normal).all():
                return self._fallback(q, mask, "invalid input: roller_normal_world is zero")
        self._force_map[3 * _N_FEET :, -1] = normal

        qdd_d = self.desired_acceleration(q, v, q_d, v_d, qdd_ff)
        self._assemble(q, v, arrays[3], qdd_d, mask, normal)
        solution = self._backend.solve(self._g, self._K, self._lower, self._upper)
        if not solution.solved:
            return self._fallback(q, mask, f"solver: {solution.status}", solution.iterations)
        x = solution.x
        if not _all_finite([x]):
            return self._fallback(q, mask, "solver: solution not finite", solution.iterations)
        tau = x[self._tau]
        self._previous_tau = tau
        self.consecutive_failures = 0
        forces = (self._force_map @ x[self._c]).reshape(len(CONTACT_POINTS), 3)
        return WBCResult(
            tau=tau,
            qdd=x[: self.nv],
            forces_world=forces,
            status=WBCStatus.SOLVED,
            reason="",
            iterations=solution.iterations,
        )

    def _mask(self, contacts: Sequence[bool] | np.ndarray) -> np.ndarray:
        """The contact flags as a (5,) bool array; CommandError unless they are 5 booleans."""
        try:
            mask = np.asarray(contacts)
        except (TypeError, ValueError):
            mask = np.asarray(None)
        if mask.dtype != bool:
            raise CommandError(f"WholeBodyQP.solve: contacts must be booleans. Got {contacts!r}")
        if mask.shape != (self._sizes[4],):
            raise CommandError(
                f"WholeBodyQP.solve: contacts must have shape ({self._sizes[4]},). Got {mask.shape}"
            )
        return mask

    def set_base_inertia(self, inertia: pin.Inertia) -> None:
        """Use ``inertia`` (trunk frame) for the trunk in this QP's model from now on (an
        identified load, :mod:`manway.control.trunk_load`). The QP works on its own copy of the
        model from then: the robot's model, which others share, is left as it is."""
        if self._model is self.robot.model:
            self._model = pin.Model(self.robot.model)
            self._data = self._model.createData()
        self._model.inertias[self.robot.trunk_joint] = inertia

    def reset(self) -> None:
        """Forget the previous solution (the fallback's first choice) and zero the counters."""
        self._previous_tau = None
        self.failures = 0
        self.consecutive_failures = 0

    def _assemble(
        self,
        q: np.ndarray,
        v: np.ndarray,
        v_d: np.ndarray,
        qdd_d: np.ndarray,
        mask: np.ndarray,
        roller_normal: np.ndarray,
    ) -> None:
        """Write this tick's model terms into K, bounds and g (in place)."""
        model, data, nv = self._model, self._data, self.nv
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        pin.computeJointJacobians(model, data)
        pin.updateFramePlacements(model, data)
        J_c, jdot_v = self._J_c, self._jdot_v
        for i, frame in enumerate(self._foot_frames):
            J_c[3 * i : 3 * i + 3] = pin.getFrameJacobian(model, data, frame, _LWA)[:3]
            jdot_v[3 * i : 3 * i + 3] = pin.getFrameClassicalAcceleration(
                model, data, frame, _LWA
            ).linear
        J_c[-1] = roller_normal @ pin.getFrameJacobian(model, data, self._roller_frame, _LWA)[:3]
        jdot_v[-1] = (
            roller_normal
            @ pin.getFrameClassicalAcceleration(model, data, self._roller_frame, _LWA).linear
        )
        # Kinematics first: crba and nonLinearEffects overwrite the joint accelerations.
        self._K_mass[:] = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)

        if mask.tobytes() != self._mask_key:
            self._set_mask(mask)
        np.negative(J_c.T, out=self._K_force)
        np.multiply(J_c, self._active[:, None], out=self._K_acc)
        lower, n_eq = self._lower, self._n_eq
        np.negative(h, out=lower[:nv])
        # The free limbs' friction at the reference velocity, not the measured one: on a
        # noisy dq its sign would flip from tick to tick on a joint at rest.
        if self.joint_friction:
            v_joints = v_d[6:]
            lower[6:nv] -= self._free_damping * v_joints + self._free_friction * np.tanh(
                v_joints * self._inverse_friction_velocity
            )
        np.multiply(jdot_v, self._minus_active, out=lower[nv:n_eq])
        self._upper[:n_eq] = lower[:n_eq]
        np.multiply(self._minus_2w_qdd, qdd_d, out=self._g[:nv])

    def _set_mask(self, mask: np.ndarray) -> None:
        """Bounds and row scales that depend only on which points are in stance."""
        self._mask_key = mask.tobytes()
        self._active[:] = np.append(np.repeat(mask[:_N_FEET], 3), mask[_N_FEET])
        self._minus_active[:] = -self._active
        # A stance limb's joints turn with the base through its contact, whose forces already
        # balance their friction: made up there at the plan's velocity, it pushed the base
        # off the plan wherever the base did not move as planned (a descent's hip 4.2 mm
        # from the edge, 11.6 without).
        free = ~mask[self._limb]
        np.multiply(self._friction, free, out=self._free_friction)
        np.multiply(self._damping, free, out=self._free_damping)
        rows = slice(self._row_normal, self._row_pyramid)
        self._lower[rows] = np.where(mask, self.config.f_min_n, 0.0)
        self._upper[rows] = np.where(mask, self.config.f_max_n, 0.0)
        # A swing foot's force is pinned to zero by three independent rows (its normal row and
        # two faces as equalities, the other faces free), not by all faces at once: a
        # degenerate active set makes OSQP's polishing fail.
        n_s = self.config.cone_sides
        for i, active in enumerate(mask[:_N_FEET]):
            faces = slice(self._row_pyramid + n_s * i, self._row_pyramid + n_s * (i + 1))
            self._lower[faces] = -np.inf if active else np.r_[0.0, 0.0, np.full(n_s - 2, -np.inf)]
            self._upper[faces] = 0.0 if active else np.r_[0.0, 0.0, np.full(n_s - 2, np.inf)]

    # -------------------------------------------------------------------------- fallback
    def _fallback(
        self, q: np.ndarray, mask: np.ndarray, reason: str, iterations: int = 0
    ) -> WBCResult:
        self.failures += 1
        self.consecutive_failures += 1
        tau, status = np.zeros(_N_ACT), WBCStatus.FALLBACK_ZERO
        if self._previous_tau is not None:
            tau, status = self._previous_tau.copy(), WBCStatus.FALLBACK_PREVIOUS
        elif _within([q]):
            gravity = self._gravity_compensation(q, mask)
            # A degenerate q (a zero quaternion) can still make the least squares non-finite.
            if np.isfinite(gravity).all():
                tau, status = gravity, WBCStatus.FALLBACK_GRAVITY
        return WBCResult(
            tau=tau,
            qdd=np.zeros(self.nv),
            forces_world=np.zeros((len(CONTACT_POINTS), 3)),
            status=status,
            reason=reason,
            iterations=iterations,
        )

    def _gravity_compensation(self, q: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Minimum-norm tau of S^T tau + J_c^T F_c = g(q) over the stance points, clipped."""
        model, data, nv = self._model, self._data, self.nv
        gravity = pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        columns = [np.zeros((nv, _N_ACT))]
        columns[0][self.robot.actuated_v_index, np.arange(_N_ACT)] = 1.0
        for i in np.flatnonzero(mask):
            frame = self._foot_frames[i] if i < _N_FEET else self._roller_frame
            j = pin.getFrameJacobian(model, data, frame, _LWA)[:3]
            columns.append(j.T if i < _N_FEET else (self._roller_normal @ j)[:, None])
        u = np.linalg.lstsq(np.hstack(columns), gravity, rcond=None)[0]
        return np.clip(u[:_N_ACT], -self.effort_limit, self.effort_limit)


#: How far from 1 a configuration's quaternion norm may be (an integrated state drifts by
#: round-off only).
_QUATERNION_TOLERANCE = 1e-6
#: Bound on every input entry (m, rad, m/s, rad/s, rad/s^2), far beyond any physical state;
#: squared in h(q, v) and in Jdot_c v it stays well inside the solvers' 1e20 infinity.
_INPUT_BOUND = 1e6


def _within(arrays: list[np.ndarray]) -> bool:
    """True iff every entry is finite and at most :data:`_INPUT_BOUND` in magnitude (NaN fails
    the comparison)."""
    x = np.concatenate(arrays) if len(arrays) > 1 else arrays[0]
    return bool(np.abs(x).max() <= _INPUT_BOUND)


def _what(value: np.ndarray) -> str:
    """Why ``value`` fails :func:`_within`, naming its first bad entry."""
    i = int(np.flatnonzero(~(np.abs(value) <= _INPUT_BOUND))[0])
    if not np.isfinite(value[i]):
        return f"is not finite: [{i}] = {float(value[i])}"
    return f"is too large: [{i}] = {value[i]:.3g}, beyond {_INPUT_BOUND:.0e}"


def _all_finite(arrays: list[np.ndarray]) -> bool:
    """True iff no entry is NaN or infinite, with one dot product (NaN and inf propagate into
    it; entries above ~1e154, whose squares overflow, count as not finite too)."""
    x = np.concatenate(arrays) if len(arrays) > 1 else arrays[0]
    return math.isfinite(x @ x)
