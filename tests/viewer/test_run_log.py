"""The run log: its frames (rate, time span, fields), what they hold physically, the file round
trip, and the errors a bad file gives."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from manway.errors import ConfigError
from manway.geometry import Manway
from manway.robot import FEET
from manway.safety.barrier import paper_barriers
from manway.sim.loop import simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.run_log import REPLAY_FILE, RunLog, load_replay
from manway.sim.sensing import IdealSensing
from manway.types import MotorCommand
from manway.world import manway_column

from .conftest import RATE_HZ, TICKS


def test_frames_at_the_rate_over_the_whole_run(walk_run):
    a = walk_run.log.arrays()
    assert walk_run.loop.ticks == TICKS and walk_run.loop.stop is None
    assert walk_run.log.frames == int(TICKS * 1e-3 * RATE_HZ) == a["t_s"].size
    np.testing.assert_allclose(np.diff(a["t_s"]), 1.0 / RATE_HZ, atol=1e-9)
    assert a["t_s"][0] == 0.0 and a["t_s"][-1] == pytest.approx(1.0 - 1.0 / RATE_HZ)
    assert walk_run.log.dropped_frames == 0


def test_frames_hold_the_true_state(walk_run):
    """Frame k's q is the simulated robot's at its time: the trot moved the base forward
    (0.3 m/s command) and kept it near its standing height, with a unit quaternion."""
    q = walk_run.log.arrays()["q"]
    assert q.shape == (walk_run.log.frames, walk_run.plant.model.nq)
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(q[0, :2], walk_run.plant.column.start_xy_m, atol=1e-12)
    # IdealSensing: the policy observed the true state.
    np.testing.assert_array_equal(walk_run.log.arrays()["q_observed"], q)
    assert 0.1 < q[-1, 0] - q[0, 0] < 0.45


def test_contact_forces_carry_the_robot_weight(walk_run):
    """Over whole trot cycles the world's vertical force on the feet averages m g (the base
    neither rises nor falls), and it pushes up on every loaded foot."""
    force = walk_run.log.arrays()["contact_force_world_N"]
    weight = walk_run.plant.model.body_subtreemass[1] * 9.81
    assert np.mean(force[:, :, 2].sum(axis=1)) == pytest.approx(weight, rel=0.1)
    loaded = np.linalg.norm(force, axis=2) > 1.0
    assert np.all(force[:, :, 2][loaded] > 0.0)
    position = walk_run.log.arrays()["contact_position_world_m"]
    assert np.all(force[np.isnan(position[..., 0])] == 0.0)  # no contact, no force
    np.testing.assert_allclose(position[loaded][:, 2], 0.0, atol=5e-3)  # on the tray's top


def test_planned_touchdowns_are_the_feet_off_the_ground_in_the_plan(walk_run):
    """A foot has a planned touchdown exactly when the gait plans it off the ground; a trot's
    swing phase names its two swinging feet, FR+RL then FL+RR."""
    a = walk_run.log.arrays()
    replay = load_replay(walk_run.directory)
    seen = set()
    for k, phase in enumerate(replay.names("phase", a["phase"])):
        has_target = np.all(np.isfinite(a["touchdown_target_world_m"][k]), axis=1)
        np.testing.assert_array_equal(has_target, ~a["planned_contact"][k], err_msg=phase)
        if phase.startswith("swing_"):
            swinging = {FEET[i] for i in np.flatnonzero(has_target)}
            assert set(phase.split("_")[1:]) <= swinging, phase
            seen.add(phase)
    assert seen == {"swing_FR_RL", "swing_FL_RR"}
    assert np.all(a["gait"] == 0) and np.all(a["plan_index"] == -1) and np.all(np.isnan(a["q_ref"]))


def test_file_round_trip(walk_run):
    replay = load_replay(walk_run.directory)
    assert replay.path == walk_run.directory / REPLAY_FILE
    for name, array in walk_run.log.arrays().items():
        np.testing.assert_array_equal(replay.frames[name], array, err_msg=name)
    assert replay.n_frames == walk_run.log.frames
    assert replay.meta["experiment"] == "walk" and replay.meta["rate_hz"] == RATE_HZ
    assert replay.names("gait", replay.frames["gait"][:1]) == ["trot"]
    touchdowns = walk_run.controller.locomotion.touchdowns
    assert replay.records["touchdown_t_s"].size == len(touchdowns) > 0
    np.testing.assert_array_equal(
        replay.records["touchdown_safe_xy_m"], [r.safe_xy for r in touchdowns]
    )
    assert replay.column() == walk_run.plant.column


def _still_plant(column=None) -> MuJoCoPlant:
    plant = MuJoCoPlant(column=column) if column is not None else MuJoCoPlant()
    plant.reset()
    return plant


class _Limp:
    """A policy that commands nothing: the robot sags, which is all a budget test needs."""

    planned_contact = None

    def step(self, observation):
        return MotorCommand.torque_only(np.zeros(17)), None


def test_frames_past_the_budget_are_counted_not_recorded():
    plant = _still_plant()
    log = RunLog(plant, max_ticks=100, rate_hz=100.0)
    simulate(plant, _Limp(), IdealSensing(plant), 300, hooks=(log,))
    assert log.capacity == log.frames == 11
    assert log.dropped_frames == 30 - 11
    gaits = log.arrays()["gait"]
    assert np.all(gaits == -1)  # no tick info: no gait


def test_a_tracker_tick_gives_the_ghost_and_a_stage(tmp_path):
    """The transition tracker's info (q_d, index, waiting) fills the reference pose; a stage
    named at its start is saved; the scene's manway and ellipses come back as saved."""
    column = manway_column(Manway(center=(0.6, 0.1), yaw=0.2))
    plant = _still_plant(column)
    log = RunLog(plant, max_ticks=10)
    log.begin_stage("descent")
    q_d = plant.state().q + 0.01
    stance = np.array([False, True, True, True, False])
    info = SimpleNamespace(q_d=q_d, index=7, stance=stance, waiting=("FR",))
    log.before_step(0, None, info, plant)
    a = log.arrays()
    np.testing.assert_array_equal(a["q_ref"][0], q_d)
    assert a["plan_index"][0] == 7
    np.testing.assert_array_equal(a["planned_contact"][0], stance[:4])
    h_path, h_gait = paper_barriers(column.trays[0].manway)
    replay = load_replay(log.save(tmp_path, barriers={"h_path": h_path, "h_gait": h_gait}))
    assert replay.names("gait", a["gait"]) == ["plan"]
    assert replay.names("phase", a["phase"]) == ["waiting for FR"]
    assert replay.meta["stages"] == [[0.0, "descent"]]
    assert replay.column() == column
    ellipses = replay.ellipses()
    p = np.array([[0.6, 0.1], [0.9, 0.4], [0.0, 0.0]])
    np.testing.assert_allclose(ellipses["h_path"].h(p), h_path.h(p))
    np.testing.assert_allclose(ellipses["h_gait"].h(p), h_gait.h(p))


def test_nothing_to_save_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="no frame was recorded"):
        RunLog(_still_plant(), max_ticks=10).save(tmp_path)


def test_bad_files_give_clear_errors(tmp_path, walk_run):
    with pytest.raises(ConfigError, match=r"replay\.npz does not exist"):
        load_replay(tmp_path)
    garbage = tmp_path / "garbage" / REPLAY_FILE
    garbage.parent.mkdir()
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ConfigError, match="is not a replay file"):
        load_replay(garbage)
    other = tmp_path / "other.npz"
    np.savez_compressed(other, t_s=np.zeros(3))
    with pytest.raises(ConfigError, match="no 'meta' entry"):
        load_replay(other)
    arrays = dict(np.load(walk_run.directory / REPLAY_FILE))
    short = tmp_path / "short.npz"
    arrays["q"] = arrays["q"][:-1]
    np.savez_compressed(short, **arrays)
    with pytest.raises(ConfigError, match=r"q has \d+ frames, t_s has \d+"):
        load_replay(short)
    del arrays["phase"]
    np.savez_compressed(short, **arrays)
    with pytest.raises(ConfigError, match="no 'phase' array"):
        load_replay(short)
    arrays = dict(np.load(walk_run.directory / REPLAY_FILE))
    arrays["meta"] = np.array(str(arrays["meta"]).replace('"version": 1', '"version": 99'))
    np.savez_compressed(short, **arrays)
    with pytest.raises(ConfigError, match="format version 99"):
        load_replay(short)
