r"""The A1's low-level sensors as a model: what ``LowState`` would report, with noise and delay.

Every figure, its unit and its source is in :class:`SensorConfig` and docs/estimation.md. This
module, a sensor model, is the one place on the robot's side of the loop that reads the plant's
MuJoCo data; the estimator sees only :class:`LowState`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from manway.robot.names import ACTUATED_JOINTS, FEET
from manway.sim.plant import MuJoCoPlant
from manway.validation import finite, in_range, integer, nonnegative

__all__ = ["A1Sensors", "LowState", "SensorConfig"]

#: The longest LowState latency modelled, control ticks.
MAX_DELAY_TICKS = 5


@dataclass(frozen=True)
class SensorConfig:
    r"""Noise figures of the simulated A1 (sources: docs/estimation.md, "Sensor model").

    White noise is given as a density :math:`\sigma_c`; sampled once per control tick
    :math:`\Delta t` it has standard deviation :math:`\sigma_c / \sqrt{\Delta t}`. A bias random
    walk with density :math:`\sigma_b` grows by :math:`\sigma_b \sqrt{\Delta t}\, \mathcal N(0,
    1)` per tick, so its variance grows as :math:`\sigma_b^2 t`.

    gyro_noise_radps_per_rthz: gyro white noise, rad/s/sqrt(Hz) (MEMS class, 0.014 deg/s/sqrt(Hz)).
    gyro_bias_walk_radps2_per_rthz: gyro bias random walk, rad/s^2/sqrt(Hz).
    accel_noise_mps2_per_rthz: accelerometer white noise, m/s^2/sqrt(Hz) (175 ug/sqrt(Hz)).
    accel_bias_walk_mps3_per_rthz: accelerometer bias random walk, m/s^3/sqrt(Hz).
    encoder_step_rad: motor encoder quantum at the joint, rad (m for the arm's extender).
    dq_noise_radps: joint velocity white noise per sample, rad/s (m/s for the extender).
    tau_noise_nm: tauEst white noise per sample, N m (N for the extender).
    foot_force_noise_n: footForce white noise per sample, N.
    foot_force_offset_n: footForce constant offset (an unloaded foot reads it), N.
    delay_ticks: LowState latency, control ticks (0..5).
    seed: seed of the noise generator: the same seed gives the same readings.
    """

    gyro_noise_radps_per_rthz: float = math.radians(0.014)
    gyro_bias_walk_radps2_per_rthz: float = 2.0e-5
    accel_noise_mps2_per_rthz: float = 175e-6 * 9.81
    accel_bias_walk_mps3_per_rthz: float = 3.0e-3
    encoder_step_rad: float = 2.0 * math.pi / (2**15 * 9.1)
    dq_noise_radps: float = 0.05
    tau_noise_nm: float = 0.2
    foot_force_noise_n: float = 3.0
    foot_force_offset_n: float = 5.0
    delay_ticks: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in (
            "gyro_noise_radps_per_rthz",
            "gyro_bias_walk_radps2_per_rthz",
            "accel_noise_mps2_per_rthz",
            "accel_bias_walk_mps3_per_rthz",
            "encoder_step_rad",
            "dq_noise_radps",
            "tau_noise_nm",
            "foot_force_noise_n",
        ):
            object.__setattr__(self, name, nonnegative(f"sensors.{name}", getattr(self, name)))
        offset = finite("sensors.foot_force_offset_n", self.foot_force_offset_n)
        object.__setattr__(self, "foot_force_offset_n", offset)
        delay = integer("sensors.delay_ticks", self.delay_ticks, minimum=0)
        in_range("sensors.delay_ticks", delay, 0, MAX_DELAY_TICKS, "ticks")
        object.__setattr__(self, "delay_ticks", delay)
        object.__setattr__(self, "seed", integer("sensors.seed", self.seed, minimum=0))


@dataclass(frozen=True)
class LowState:
    """One reading, the shape of the A1's LowState (no onboard attitude estimate: the
    estimator runs its own attitude filter on the gyro and accelerometer).

    t_s: time the reading was taken, s (a delayed reading keeps its own time).
    gyro_radps: (3,) angular velocity, body frame, rad/s.
    accel_mps2: (3,) specific force a - g, body frame, m/s^2 (standing still: +9.81 up).
    q_rad, dq_radps, tau_est_nm: (17,) motor position, velocity and torque, ACTUATED_JOINTS
        order (the arm's extender in m, m/s and N).
    foot_force_n: (4,) foot contact force sensors, FEET order, N.
    """

    t_s: float
    gyro_radps: np.ndarray
    accel_mps2: np.ndarray
    q_rad: np.ndarray
    dq_radps: np.ndarray
    tau_est_nm: np.ndarray
    foot_force_n: np.ndarray


class A1Sensors:
    """Reads a :class:`LowState` from the plant once per control tick (call :meth:`read` once
    per tick: each call draws the tick's noise and advances the biases and the delay line).

    The IMU sits at the trunk origin (the MJCF's ``imu_link``), axes the trunk's.
    """

    def __init__(self, plant: MuJoCoPlant, config: SensorConfig = SensorConfig()) -> None:
        self.config = config
        m = plant.model
        self._dt_s = plant.config.control_dt_s
        self._qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in ACTUATED_JOINTS])
        self._qvel = np.array([m.jnt_dofadr[m.joint(n).id] for n in ACTUATED_JOINTS])
        self._actuators = plant.actuator_ids
        self._trunk = m.body("trunk").id
        self._feet = {m.body(f"{leg}_foot").id: i for i, leg in enumerate(FEET)}
        self._gravity = m.opt.gravity.copy()
        self._wrench = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        """Restart the noise generator from the seed, the biases at zero (calibrated at
        standstill) and the delay line empty."""
        self._rng = np.random.default_rng(self.config.seed)
        self.gyro_bias_radps = np.zeros(3)
        self.accel_bias_mps2 = np.zeros(3)
        self._line: deque[LowState] = deque(maxlen=self.config.delay_ticks + 1)

    def read(self, plant: MuJoCoPlant) -> LowState:
        """The reading the controller receives now: the one taken ``delay_ticks`` ago (the
        oldest one available while the line fills)."""
        self._line.append(self._measure(plant))
        return self._line[0]

    def _measure(self, plant: MuJoCoPlant) -> LowState:
        c, rng, dt = self.config, self._rng, self._dt_s
        d = plant.data
        white, walk = 1.0 / math.sqrt(dt), math.sqrt(dt)
        n, feet = len(ACTUATED_JOINTS), len(FEET)
        # One call for the tick's draws: the generator's stream is the same as drawing the
        # IMU's 12, the joint velocities' n, the torques' n and the feet's 4 one by one.
        draw = rng.standard_normal(12 + 2 * n + feet)
        self.gyro_bias_radps += c.gyro_bias_walk_radps2_per_rthz * walk * draw[0:3]
        self.accel_bias_mps2 += c.accel_bias_walk_mps3_per_rthz * walk * draw[3:6]
        r = d.xmat[self._trunk].reshape(3, 3)
        # The free joint's qvel[3:6] is the body-frame angular velocity; qacc[0:3] the world
        # acceleration of the trunk origin, where the IMU sits.
        gyro = d.qvel[3:6] + self.gyro_bias_radps + c.gyro_noise_radps_per_rthz * white * draw[6:9]
        specific = r.T @ (d.qacc[0:3] - self._gravity)
        accel = specific + self.accel_bias_mps2 + c.accel_noise_mps2_per_rthz * white * draw[9:12]
        q = d.qpos[self._qpos]
        step = c.encoder_step_rad
        q = np.round(q / step) * step if step > 0.0 else q.copy()
        dq = d.qvel[self._qvel] + c.dq_noise_radps * draw[12 : 12 + n]
        tau = d.actuator_force[self._actuators] + c.tau_noise_nm * draw[12 + n : 12 + 2 * n]
        force = self._foot_normal_forces(plant)
        force += c.foot_force_offset_n + c.foot_force_noise_n * draw[12 + 2 * n :]
        return LowState(
            t_s=float(d.time),
            gyro_radps=gyro,
            accel_mps2=accel,
            q_rad=q,
            dq_radps=dq,
            tau_est_nm=tau,
            foot_force_n=force,
        )

    def _foot_normal_forces(self, plant: MuJoCoPlant) -> np.ndarray:
        """(4,) normal force each foot receives from the world, N (what a foot's pressure
        sensor measures)."""
        m, d = plant.model, plant.data
        out = np.zeros(len(FEET))
        for i in range(d.ncon):
            con = d.contact[i]
            b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
            foot = self._feet.get(b2) if b1 == 0 else self._feet.get(b1) if b2 == 0 else None
            if foot is None:
                continue
            mujoco.mj_contactForce(m, d, i, self._wrench)
            out[foot] += self._wrench[0]
        return out
