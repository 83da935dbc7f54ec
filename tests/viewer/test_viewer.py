"""The viewer without a browser: the scene's poses and overlays from a replay, the export read
back, campaign runs, and the command's bad input."""

from __future__ import annotations

import json
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.geometry import Manway
from manway.robot.conventions import q_pin_to_mj
from manway.safety.barrier import paper_barriers
from manway.sim.plant import MuJoCoPlant
from manway.sim.run_log import REPLAY_FILE, RunLog, load_replay
from manway.viewer import export_replay, open_replay, read_export, run_directory
from manway.viewer.geometry import body_poses, robot_meshes, static_meshes
from manway.viewer.overlays import actual_touchdowns, captions, footholds, outlines
from manway.world import build_scene, manway_column


def test_body_poses_are_the_logged_q(walk_run):
    """Forward kinematics of frame k puts the trunk at q's base position and orientation."""
    replay = load_replay(walk_run.directory)
    model = build_scene(replay.column())
    q = replay.frames["q"]
    poses = body_poses(model, q)
    trunk = model.body("trunk").id
    np.testing.assert_allclose(poses.position[:, trunk], q[:, :3], atol=1e-12)
    quat = np.array([q_pin_to_mj(row)[3:7] for row in q])
    np.testing.assert_allclose(poses.wxyz[:, trunk], quat, atol=1e-12)
    assert poses.valid.all()
    ghost = body_poses(model, replay.frames["q_ref"])
    assert not ghost.valid.any()


def test_meshes_come_from_the_model():
    """Every robot geom is drawn in its body (the feet's spheres of the MJCF's radius), and the
    column's plates are one mesh per tray."""
    model = build_scene(manway_column(Manway()))
    robot = robot_meshes(model)
    bodies = {model.body(g.body).name for g in robot}
    assert {"trunk", "FR_foot", "roller", "arm_extender"} <= bodies
    foot = next(g for g in robot if g.group == "FR_foot")
    radius = model.geom_size[model.geom("FR_foot").id][0]
    centre = model.geom_pos[model.geom("FR_foot").id]
    np.testing.assert_allclose(np.linalg.norm(foot.vertices - centre, axis=1), radius, rtol=1e-6)
    parts = {m.group for m in static_meshes(model)}
    assert parts == {"tray0", "tray1"}


def _approach_like(tmp_path, replans=()):
    """A few frames of a standing robot by a manway, saved with its ellipses and records."""
    column = manway_column(Manway(center=(0.6, 0.0)))
    plant = MuJoCoPlant(column=column)
    plant.reset()
    log = RunLog(plant, 100)
    for tick in range(3):
        log.before_step(tick, None, None, plant)
        mujoco.mj_step(plant.model, plant.data, nstep=160)  # 20 ms: a frame is due each time
    h_path, h_gait = paper_barriers(column.trays[0].manway)
    log.save(tmp_path, barriers={"h_path": h_path, "h_gait": h_gait}, replans=replans)
    return load_replay(tmp_path)


def test_overlays_of_an_approach(tmp_path):
    moved = SimpleNamespace(
        t_s=0.5,
        foot="FR",
        planned_xy=np.array([0.5, 0.0]),
        safe_xy=np.array([0.3, 0.0]),
        status="moved",
    )
    untouched = SimpleNamespace(
        t_s=0.7,
        foot="FL",
        planned_xy=np.array([0.0, 0.2]),
        safe_xy=np.array([0.0, 0.2]),
        status="outside",
    )
    replay = _approach_like(tmp_path, (moved, untouched))
    assert replay.n_frames == 3
    lines = outlines(replay)
    assert set(lines) == {"manway", "h_path", "h_gait"}
    manway = Manway(center=(0.6, 0.0))
    np.testing.assert_allclose(lines["manway"][:4, :2], manway.vertices())
    h_path = replay.ellipses()["h_path"]
    np.testing.assert_allclose(h_path.h(lines["h_path"][:, :2]), 0.0, atol=1e-9)
    marks = footholds(replay)
    np.testing.assert_allclose(marks.replanned_from[:, :2], [[0.5, 0.0]])
    np.testing.assert_allclose(marks.replanned_to[:, :2], [[0.3, 0.0]])
    # Standing from the first frame: no foot lands during the replay.
    assert marks.actual.shape == (0, 3)
    assert captions(replay)[1].startswith("t = 0.02 s")


def test_actual_touchdowns_of_a_trot(walk_run):
    """In a 1 s trot at 0.5 s a cycle each pair lands about once a cycle, on the tray's top,
    near where the gait planned it."""
    replay = load_replay(walk_run.directory)
    t, feet, points = actual_touchdowns(replay)
    assert 4 <= t.size <= 10
    assert set(feet.tolist()) == {0, 1, 2, 3}
    np.testing.assert_allclose(points[:, 2], 0.0, atol=5e-3)
    planned = replay.records["touchdown_safe_xy_m"]
    for foot, point in zip(feet, points, strict=True):
        mine = planned[replay.records["touchdown_foot"] == foot]
        assert np.min(np.linalg.norm(mine - point[:2], axis=1)) < 0.05


@pytest.mark.parametrize("suffix", [".html", ".viser"])
def test_export_holds_the_whole_run(walk_run, tmp_path, suffix):
    replay = load_replay(walk_run.directory)
    out = tmp_path / f"run{suffix}"
    written = export_replay(replay, out)
    again = read_export(out)
    assert written == again
    assert again.frames == replay.n_frames
    assert again.duration_s == pytest.approx(replay.t_s[-1] - replay.t_s[0])
    if suffix == ".html":
        assert out.read_text().lstrip().lower().startswith("<!doctype html>")


def test_export_refuses_what_it_cannot_write(walk_run, tmp_path):
    replay = load_replay(walk_run.directory)
    with pytest.raises(ConfigError, match=r"must end in \.html or \.viser"):
        export_replay(replay, tmp_path / "run.mp4")
    page = tmp_path / "page.html"
    page.write_text("<html>no recording</html>")
    with pytest.raises(ConfigError, match="holds no embedded recording"):
        read_export(page)


def test_campaign_runs(tmp_path, walk_run):
    (tmp_path / "runs" / "0").mkdir(parents=True)
    (tmp_path / "runs" / "2").mkdir()
    (tmp_path / "runs" / "2" / REPLAY_FILE).write_bytes(
        (walk_run.directory / REPLAY_FILE).read_bytes()
    )
    assert run_directory(tmp_path, 2) == tmp_path / "runs" / "2"
    assert open_replay(tmp_path, 2).n_frames == walk_run.log.frames
    with pytest.raises(ConfigError, match=r"--run 5: .* no such run \(runs: 0\.\.2\)"):
        run_directory(tmp_path, 5)
    with pytest.raises(ConfigError, match=r"--run -1"):
        run_directory(tmp_path, -1)
    with pytest.raises(ConfigError, match="replay.npz does not exist"):
        open_replay(tmp_path, 0)
    with pytest.raises(ConfigError, match="not a campaign directory"):
        run_directory(walk_run.directory, 0)
    with pytest.raises(
        ConfigError, match=r"is a campaign: choose a run with --run K \(runs: 0\.\.2\)"
    ):
        open_replay(tmp_path)


def test_the_command_exits_2_on_bad_input(tmp_path, capsys, walk_run):
    assert main(["view", str(tmp_path)]) == 2
    assert "replay.npz does not exist" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert main(["view", str(walk_run.directory), "--run", "3"]) == 2
    assert "not a campaign directory" in capsys.readouterr().err
    (tmp_path / REPLAY_FILE).write_text(json.dumps({"not": "a replay"}))
    assert main(["view", str(tmp_path)]) == 2
    assert "is not a replay file" in capsys.readouterr().err


def test_the_command_exports(tmp_path, capsys, walk_run):
    out = tmp_path / "share" / "run.html"
    assert main(["view", str(walk_run.directory), "--export", str(out)]) == 0
    assert f"wrote {out}: {walk_run.log.frames} frames" in capsys.readouterr().out
    assert read_export(out).frames == walk_run.log.frames
