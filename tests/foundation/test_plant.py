"""MuJoCoPlant: the motor-driver law, saturation, command validation, a PD stand."""

import numpy as np
import pytest

from manway.errors import CommandError, ConfigError
from manway.robot import ACTUATED_JOINTS
from manway.robot.conventions import base_rotation
from manway.sim.plant import MuJoCoPlant, PlantConfig
from manway.types import MotorCommand

N = len(ACTUATED_JOINTS)


def _pd(q_des, kp=100.0, kd=2.0):
    z = np.zeros(N)
    return MotorCommand(q=q_des, dq=z, kp=np.full(N, kp), kd=np.full(N, kd), tau=z)


def test_pd_stand_keeps_robot_up_on_feet_only(robot):
    plant = MuJoCoPlant()
    s0 = plant.reset()
    assert np.allclose(s0.q, robot.standing_q)
    q_des = robot.standing_q[7:]
    z_key = robot.standing_q[2]
    z_min = np.inf
    feet = {f"{leg}_foot" for leg in robot.feet}
    for _ in range(5000):
        s = plant.step(_pd(q_des))
        z_min = min(z_min, s.q[2])
        assert abs(s.q[2] - z_key) < 0.02
        for c in plant.contacts():
            assert {c.body1, c.body2} - {"world"} <= feet, (c.body1, c.body2)
    assert s.t == pytest.approx(5.0)
    assert len({c.body2 if c.body1 == "world" else c.body1 for c in plant.contacts()}) == 4
    assert np.all(np.abs(plant.actuator_force) <= plant.effort_limit + 1e-9)


def test_driver_law_is_applied_and_saturated(robot):
    plant = MuJoCoPlant()
    plant.reset()
    q_meas = plant.state().q[7:]
    # Small gains: the driver's force is exactly tau + kp (q - q_meas) + kd (dq - dq_meas).
    rng = np.random.default_rng(3)
    tau = rng.uniform(-1, 1, N)
    kp = rng.uniform(0, 5, N)
    offset = rng.uniform(-0.1, 0.1, N)
    cmd = MotorCommand(q=q_meas + offset, dq=np.zeros(N), kp=kp, kd=np.zeros(N), tau=tau)
    plant.step(cmd)
    expected = tau + kp * (q_meas + offset - plant.state().q[7:])
    assert np.allclose(plant.actuator_force, expected, atol=1e-3)
    # Huge gain on a big error saturates at the motor's limit, with the error's sign.
    big = MotorCommand(
        q=q_meas + 0.5, dq=np.zeros(N), kp=np.full(N, 1e4), kd=np.zeros(N), tau=np.zeros(N)
    )
    plant.step(big)
    force = plant.actuator_force
    assert np.allclose(np.abs(force), plant.effort_limit)
    assert np.all(force > 0)


@pytest.mark.parametrize("field", ["q", "dq", "kp", "kd", "tau"])
def test_nan_command_rejected_before_mujoco(field):
    plant = MuJoCoPlant()
    plant.reset()
    before = plant.data.qpos.copy()
    values = {k: np.zeros(N) for k in ("q", "dq", "kp", "kd", "tau")}
    values[field][4] = np.nan
    with pytest.raises(CommandError, match=rf"MotorCommand\.{field}\[4\]"):
        plant.step(MotorCommand(**values))
    assert np.array_equal(plant.data.qpos, before)
    assert plant.data.time == 0.0


def test_wrong_shape_and_negative_gain_rejected():
    plant = MuJoCoPlant()
    with pytest.raises(CommandError, match=r"shape \(17,\)"):
        plant.step(MotorCommand.torque_only(np.zeros(12)))
    z = np.zeros(N)
    with pytest.raises(CommandError, match="kd"):
        plant.step(MotorCommand(q=z, dq=z, kp=z, kd=-np.ones(N), tau=z))


def test_deterministic_reset(robot):
    plant = MuJoCoPlant()
    runs = []
    for _ in range(2):
        plant.reset()
        for _ in range(200):
            s = plant.step(_pd(robot.standing_q[7:] + 0.05))
        runs.append(s.q.copy())
    assert np.array_equal(runs[0], runs[1])


def test_the_state_follows_every_write_and_each_caller_owns_its_arrays(robot):
    """The plant converts a state once however often it is read: a push written into qvel at
    the same instant, or a teleport, is still what the next read returns, and a caller that
    changes its arrays changes nobody else's."""
    plant = MuJoCoPlant()
    plant.reset()
    for _ in range(20):
        plant.step(_pd(robot.standing_q[7:]))
    first = plant.state()
    first.q[:] = 0.0
    first.v[:] = 0.0
    again = plant.state()
    assert np.array_equal(again.q[7:], plant.data.qpos[7:]) and again.q[6] != 0.0
    plant.data.qvel[0:2] += (0.3, -0.2)  # a push, as manway.sim.physics applies one
    pushed = plant.state()
    assert pushed.t == again.t
    # The base's linear velocity is body frame in Pinocchio's convention.
    assert np.allclose(base_rotation(pushed.q) @ pushed.v[0:3], plant.data.qvel[0:3], atol=1e-12)
    assert not np.allclose(pushed.v[0:3], again.v[0:3])
    plant.data.qpos[7] += 0.1
    assert plant.state().q[7] == pytest.approx(again.q[7] + 0.1)


@pytest.mark.parametrize(
    "bad", [np.ones(N, dtype=bool), ["a"] * N, [[0.0], [0.0, 1.0]], None, np.full(N, 1j)]
)
def test_non_numeric_command_names_the_field(bad):
    z = np.zeros(N)
    with pytest.raises(CommandError, match=r"MotorCommand\.tau must be numbers"):
        MotorCommand(q=z, dq=z, kp=z, kd=z, tau=bad).validated(N)


def test_valid_command_becomes_float_vectors():
    ints = np.arange(N)
    cmd = MotorCommand(q=ints, dq=list(range(N)), kp=ints, kd=ints, tau=ints).validated(N)
    assert all(getattr(cmd, f).dtype == float for f in ("q", "dq", "kp", "kd", "tau"))
    assert np.array_equal(cmd.dq, ints)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"substeps": 0}, "substeps"),
        ({"substeps": 2.0}, "substeps"),
        ({"substeps": True}, "substeps"),
        ({"control_dt_s": float("nan")}, "control_dt_s"),
        ({"control_dt_s": 0.0}, "control_dt_s"),
        ({"control_dt_s": True}, "control_dt_s"),
    ],
)
def test_plant_config_validation(kwargs, field):
    with pytest.raises(ConfigError, match=rf"plant\.{field}"):
        PlantConfig(**kwargs)


def test_plant_step_is_control_dt_over_substeps():
    config = PlantConfig(control_dt_s=0.002, substeps=np.int64(4))
    assert type(config.substeps) is int
    plant = MuJoCoPlant(config=config)
    assert plant.model.opt.timestep == pytest.approx(0.0005)
    assert plant.step(MotorCommand.torque_only(np.zeros(N))).t == pytest.approx(0.002)


def test_huge_torque_is_clipped_and_the_other_actuators_still_apply_theirs():
    plant = MuJoCoPlant()
    plant.reset()
    tau = np.linspace(-1.0, 1.0, N)
    tau[0] = 1e10  # one |ctrl| > 1e10 made MuJoCo zero all 17 controls
    plant.step(MotorCommand.torque_only(tau))
    force = plant.actuator_force
    assert force[0] == pytest.approx(plant.effort_limit[0])
    np.testing.assert_allclose(force[1:], tau[1:], atol=1e-9)
    assert plant.clipped_ticks == 1


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_huge_position_term_saturates_instead_of_going_limp(sign):
    plant = MuJoCoPlant()
    plant.reset()
    q_meas = plant.state().q[7:]
    # kp q ~ 1e13, far beyond MuJoCo's 1e10: the law saturates with the error's sign.
    cmd = MotorCommand(
        q=q_meas + sign * 1e12, dq=np.zeros(N), kp=np.full(N, 10.0), kd=np.zeros(N), tau=np.zeros(N)
    )
    plant.step(cmd)
    np.testing.assert_allclose(plant.actuator_force, sign * plant.effort_limit)
    assert plant.clipped_ticks == 1


def test_huge_gains_are_clipped():
    plant = MuJoCoPlant()
    plant.reset()
    z = np.zeros(N)
    plant.step(MotorCommand(q=plant.state().q[7:], dq=z, kp=np.full(N, 1e300), kd=z, tau=z))
    assert np.all(-plant.model.actuator_biasprm[plant.actuator_ids, 1] == 1e6)
    assert plant.clipped_ticks == 1


def test_ordinary_commands_are_not_clipped(robot):
    plant = MuJoCoPlant()
    plant.reset()
    for _ in range(50):
        plant.step(_pd(robot.standing_q[7:]))
    assert plant.clipped_ticks == 0
    plant.step(MotorCommand.torque_only(np.full(N, 1e3)))
    assert plant.clipped_ticks == 1
    plant.reset()
    assert plant.clipped_ticks == 0
