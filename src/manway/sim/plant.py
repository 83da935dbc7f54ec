r"""MuJoCo as the plant: it takes a MotorCommand and returns a RobotState, nothing else.

The motor drivers' law ``tau + kp (q - q_meas) + kd (dq - dq_meas)``, saturated at each motor's
limit, is evaluated by MuJoCo itself at every physics step: each actuator is a ``general``
actuator with gain 1 and affine bias, so with ``ctrl = tau + kp q + kd dq``,
``biasprm = (0, -kp, -kd)`` its force is exactly that law, and ``forcerange`` clamps it. The
implicit-in-velocity integrator also treats the kd term implicitly, as a stiff driver needs.

Clips keep every command physical before it reaches MuJoCo, which zeroes *all* controls (the
robot goes limp) when one ``|ctrl|`` exceeds ``mjMAXVAL`` = 1e10: ``tau`` is clipped to the
effort limits L, the gains to :math:`10^6` and ``ctrl`` to :math:`\pm 10^9`. With such gains,
joints within their range and speeds within their limits, the bias ``kp q_meas + kd dq_meas``
stays below :math:`10^8`, so a clipped ``ctrl`` still drives the law far beyond L with its sign:
the driver saturates exactly as the unclipped law would. ``clipped_ticks`` counts the ticks on
which a clip acted.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.robot import ACTUATED_JOINTS
from manway.robot.conventions import q_mj_to_pin, q_pin_to_mj, v_mj_to_pin, v_pin_to_mj
from manway.types import Contact, MotorCommand, RobotState
from manway.validation import integer, positive
from manway.world import ColumnConfig, build_scene

__all__ = ["MuJoCoPlant", "PlantConfig"]

#: Gain bound (N m/rad, N m s/rad; N/m, N s/m), far stiffer than any motor driver.
_GAIN_MAX = 1e6
#: |ctrl| bound, a decade below MuJoCo's mjMAXVAL (1e10), beyond which it zeroes every control.
_CTRL_MAX = 1e9


@dataclass(frozen=True)
class PlantConfig:
    """control_dt_s: period of MotorCommands (1 kHz); substeps: physics steps per command
    (8 -> 8 kHz, the drivers' rate); the model's own timestep is set to control_dt / substeps."""

    control_dt_s: float = 0.001
    substeps: int = 8

    def __post_init__(self) -> None:
        object.__setattr__(self, "control_dt_s", positive("plant.control_dt_s", self.control_dt_s))
        object.__setattr__(self, "substeps", integer("plant.substeps", self.substeps, minimum=1))


class MuJoCoPlant:
    """The simulated robot in its column.

    Args:
        model: a compiled scene (default: :func:`manway.world.build_scene` of ``column``).
        column: the column the default scene is built from; also gives the start pose.
        config: rates.

    Attributes:
        clipped_ticks: ticks since the last :meth:`reset` on which a torque, a gain or ``ctrl``
            was clipped.
    """

    def __init__(
        self,
        model: mujoco.MjModel | None = None,
        column: ColumnConfig = ColumnConfig(),
        config: PlantConfig = PlantConfig(),
    ) -> None:
        self.column = column
        self.config = config
        self.model = build_scene(column) if model is None else model
        self.model.opt.timestep = config.control_dt_s / config.substeps
        self.data = mujoco.MjData(self.model)
        self.actuator_ids = np.array([self.model.actuator(n).id for n in ACTUATED_JOINTS])
        self.effort_limit = self.model.actuator_forcerange[self.actuator_ids, 1].copy()
        self.nu = len(ACTUATED_JOINTS)
        # The actuators' rows as a slice when they are contiguous (the robot's MJCF): a slice
        # writes without numpy's fancy-index machinery.
        ids = self.actuator_ids
        first = int(ids[0])
        contiguous = bool(np.array_equal(ids, np.arange(first, first + ids.size)))
        self._rows: slice | np.ndarray = slice(first, first + ids.size) if contiguous else ids
        self._command = np.empty((5, self.nu))
        # Names by id, for contacts(): MuJoCo's named accessors cost a wrapper object each.
        m = self.model
        self._geom_names = [m.geom(g).name for g in range(m.ngeom)]
        self._geom_body_names = [m.body(m.geom_bodyid[g]).name or "world" for g in range(m.ngeom)]
        self._contacts: list[Contact] = []
        self._contacts_time = -1.0
        self._state_key: tuple[float, bytes, bytes] | None = None
        self._state_q = self._state_v = np.empty(0)
        self.reset()

    def reset(self, keyframe: str = "standing", q: np.ndarray | None = None) -> RobotState:
        """Start from a keyframe placed at the column's start pose, or from a Pinocchio q;
        ``clipped_ticks`` restarts at zero."""
        self.clipped_ticks = 0
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(keyframe).id)
        if q is None:
            x, y = self.column.start_xy_m
            yaw = self.column.start_yaw_rad
            self.data.qpos[0:2] = (x, y)
            self.data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        else:
            self.data.qpos[:] = q_pin_to_mj(np.asarray(q, dtype=float))
        self.data.qvel[:] = 0.0
        self.hold_current_pose()
        mujoco.mj_forward(self.model, self.data)
        self._contacts_time = -1.0
        return self.state()

    def hold_current_pose(self) -> None:
        """Zero all gains and feed-forward (the drivers' state after a reset)."""
        self.model.actuator_biasprm[self.actuator_ids, :3] = 0.0
        self.data.ctrl[:] = 0.0

    def state(self) -> RobotState:
        """The measured state, in Pinocchio's conventions (its own arrays on every call)."""
        d = self.data
        # The loop's scorers read the state several times a tick: it is converted once per
        # state. The key is the raw state itself, so any write to qpos or qvel (a push) is seen.
        key = (d.time, d.qpos.tobytes(), d.qvel.tobytes())
        if key != self._state_key:
            q = q_mj_to_pin(d.qpos)
            self._state_q, self._state_v, self._state_key = q, v_mj_to_pin(q, d.qvel), key
        return RobotState(q=self._state_q.copy(), v=self._state_v.copy(), t=float(d.time))

    def set_state(self, state: RobotState) -> None:
        """Teleport the simulation to a state (tests, initialisation from a plan)."""
        self.data.qpos[:] = q_pin_to_mj(state.q)
        self.data.qvel[:] = v_pin_to_mj(state.q, state.v)
        self.data.time = state.t
        mujoco.mj_forward(self.model, self.data)
        self._contacts_time = -1.0

    def step(self, command: MotorCommand) -> RobotState:
        """Apply one MotorCommand for control_dt_s (``substeps`` physics steps) and measure.

        ``tau``, the gains and ``ctrl`` are clipped as in the module docstring; a tick on which
        a clip acts counts in ``clipped_ticks``.

        Raises:
            CommandError: the command has a wrong shape, a non-finite entry or a negative gain;
                nothing reaches MuJoCo then.
        """
        if not self._apply_plain(command):
            self._apply_checked(command)
        mujoco.mj_step(self.model, self.data, nstep=self.config.substeps)
        return self.state()

    def _apply_plain(self, command: MotorCommand) -> bool:
        """The usual command, applied with as few numpy calls as it needs: float (nu,) fields,
        finite and far below overflow, gains in [0, 1e6], torques within L and ``ctrl`` within
        its bound, so that no clip acts. False (nothing applied) for any other command."""
        n, buf = self.nu, self._command
        fields = (command.q, command.dq, command.kp, command.kd, command.tau)
        for k, value in enumerate(fields):
            if not (
                isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (n,)
            ):
                return False
            buf[k] = value
        magnitude = np.abs(buf)
        # Finite and below 1e100 (NaN fails the comparison): kp q and kd dq cannot overflow.
        if not magnitude.max() < 1e100:
            return False
        gains = buf[2:4]
        if not (gains.min() >= 0.0 and gains.max() <= _GAIN_MAX):
            return False
        if not (magnitude[4] <= self.effort_limit).all():
            return False
        q, dq, kp, kd, tau = fields
        ctrl = tau + kp * q + kd * dq
        if not np.abs(ctrl).max() <= _CTRL_MAX:
            return False
        bias = self.model.actuator_biasprm
        rows = self._rows
        bias[rows, 1] = -kp
        bias[rows, 2] = -kd
        self.data.ctrl[rows] = ctrl
        return True

    def _apply_checked(self, command: MotorCommand) -> None:
        """Any command: checked field by field, clipped as the module docstring says (a tick
        on which a clip acts counts in ``clipped_ticks``)."""
        cmd = command.validated(self.nu)
        ids = self.actuator_ids
        tau = np.clip(cmd.tau, -self.effort_limit, self.effort_limit)
        kp = np.minimum(cmd.kp, _GAIN_MAX)
        kd = np.minimum(cmd.kd, _GAIN_MAX)
        self.model.actuator_biasprm[ids, 1] = -kp
        self.model.actuator_biasprm[ids, 2] = -kd
        with np.errstate(over="ignore", invalid="ignore"):
            raw = tau + kp * cmd.q + kd * cmd.dq
        # An overflow to inf (or inf - inf) is clipped like any too-large value.
        ctrl = np.clip(np.nan_to_num(raw, nan=0.0), -_CTRL_MAX, _CTRL_MAX)
        if not (
            np.array_equal(tau, cmd.tau)
            and np.array_equal(kp, cmd.kp)
            and np.array_equal(kd, cmd.kd)
            and np.array_equal(ctrl, raw)
        ):
            self.clipped_ticks += 1
        self.data.ctrl[ids] = ctrl

    @property
    def actuator_force(self) -> np.ndarray:
        """Torques (N m) / forces (N) the drivers applied at the last physics step, after
        saturation, in ACTUATED_JOINTS order."""
        return self.data.actuator_force[self.actuator_ids].copy()

    def contacts(self) -> list[Contact]:
        """Active contacts, with the force that geom1's body exerts on geom2's body.

        Computed once per simulation step and cached: callers in one tick share the list.
        """
        if self._contacts_time == self.data.time:
            return self._contacts
        out: list[Contact] = []
        m, d = self.model, self.data
        n = d.ncon
        if n:
            # The contact list's fields as arrays, copied once: indexing d.contact[i] builds a
            # wrapper per contact.
            con = d.contact
            frames = con.frame.reshape(n, 3, 3).copy()
            positions = con.pos.copy()
            bodies, names = self._geom_body_names, self._geom_names
            wrench = np.zeros(6)
            for i, (g1, g2) in enumerate(zip(con.geom1.tolist(), con.geom2.tolist(), strict=True)):
                mujoco.mj_contactForce(m, d, i, wrench)
                # wrench[:3] is in the contact frame, whose first row is the normal (geom1 ->
                # geom2).
                frame = frames[i]
                out.append(
                    Contact(
                        body1=bodies[g1],
                        body2=bodies[g2],
                        geom1=names[g1],
                        geom2=names[g2],
                        position_world=positions[i],
                        normal_world=frame[0],
                        force_world=frame.T @ wrench[:3],
                    )
                )
        self._contacts, self._contacts_time = out, self.data.time
        return out
