"""Values that pass a type check but mean nothing, and outputs that must tell the truth."""

import json
import math
from pathlib import Path

import pytest

from manway.cli import main
from manway.errors import ConfigError
from manway.experiments import EXPERIMENTS, ExperimentKind, RunResult, load_experiment, run
from manway.experiments.result import write_json

FILES = Path(__file__).resolve().parents[2] / "experiments"
APPROACH = FILES / "approach.toml"
DESCENT = FILES / "descent.toml"


@pytest.mark.parametrize(
    ("path", "override", "message"),
    [
        (APPROACH, "mission.timeout_s=0.0004", r"mission\.timeout_s must be in \[0\.001"),
        (APPROACH, "output.fps=0", r"output\.fps"),
        (APPROACH, "output.fps=-1", r"output\.fps"),
        (APPROACH, "gait.height_m=5.0", r"gait\.height_m must be in \[0\.2, 0\.3\] m"),
        (APPROACH, "gait.trot_speed_mps=3.0", r"gait\.trot_speed_mps"),
        (APPROACH, "gait.crawl_lateral_speed_mps=0.1", r"gait\.crawl_lateral_speed_mps must be"),
        (APPROACH, "governor.speed_mps=5.0", r"governor\.speed_mps must be in \[0, 0\.25\]"),
        (APPROACH, "mission.hold_s=-5", r"mission\.hold_s must be > 0"),
        (APPROACH, "manway.center_m=[100,0]", r"start\.position_m=\(0\.0, 0\.0\) with manway"),
        (APPROACH, "start.position_m=[0.3,0.0]", r"FR foot over the manway"),
        (DESCENT, "descent.output.video=false", r"descent\.output is the approach's"),
        (DESCENT, "gather.timeout_s=0.0004", r"gather\.timeout_s must be in \[0\.001"),
        (FILES / "transition_down.toml", "hold_s=0.0004", r"hold_s must be in \[0\.001"),
        (APPROACH, "controller.wbc.kp_leg=1e9", r"wbc\.kp_leg must be in \[0, 100000\] 1/s\^2"),
        (APPROACH, "controller.wbc.kd_arm=5000.0", r"wbc\.kd_arm must be in \[0, 1000\] 1/s"),
        (DESCENT, "ascent.output.fps=10", r"ascent\.output is the approach's"),
    ],
)
def test_meaningless_values_are_refused_before_anything_runs(path, override, message):
    with pytest.raises(ConfigError, match=message):
        load_experiment(path, [override])


@pytest.mark.parametrize(
    "args",
    [
        ["walk", "--seconds", "0.0001", "--no-video"],
        ["walk", "--vx", "1e308", "--no-video"],
        ["walk", "--vx", "10000", "--seconds", "0.2", "--no-video"],
        ["walk", "--wz", "nan", "--no-video"],
        ["walk", "--gait", "crawl", "--vy", "0.1", "--no-video"],
        ["walk", "--gait", "crawl", "--vx", "0.1", "--vy", "0.03", "--no-video"],
        # Within the crawl's 0.3 rad/s, beyond the turn its strides allow (0.19 rad/s).
        ["walk", "--gait", "crawl", "--wz", "0.25", "--no-video"],
    ],
)
def test_walk_commands_outside_the_gaits_range_exit_2(args, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("manway: error: walk.")
    assert not (tmp_path / "w").exists()


def test_an_out_that_is_a_file_or_under_one_exits_2(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out in (a_file, a_file / "sub"):
        assert main(["walk", "--seconds", "0.01", "--no-video", "--out", str(out)]) == 2
        assert "manway: error: --out" in capsys.readouterr().err
    assert a_file.read_text() == "x"


def test_a_non_empty_directory_of_someone_else_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["walk", "--seconds", "0.01", "--no-video", "--out", str(tmp_path)]) == 2
    assert "holds no earlier run" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def _walk(seconds: float = 0.01):
    return load_experiment(FILES / "walk.toml", [f"duration_s={seconds}", "output.video=false"])


def test_a_crash_after_a_success_leaves_no_stale_verdict(tmp_path, monkeypatch):
    run(_walk(), tmp_path)
    first = json.loads((tmp_path / "metrics.json").read_text())
    assert first["status"] == "done" and (tmp_path / "walk.png").exists()

    def crash(config, out_dir, progress):
        raise RuntimeError("the plant broke")

    monkeypatch.setitem(EXPERIMENTS, "walk", ExperimentKind(EXPERIMENTS["walk"].schema, crash))
    with pytest.raises(RuntimeError):
        run(_walk(), tmp_path)
    record = json.loads((tmp_path / "metrics.json").read_text())
    assert record["status"] == "crashed" and "the plant broke" in record["error"]
    assert "success" not in record
    # The first run's figure is gone: nothing in the directory is older than this run.
    assert not (tmp_path / "walk.png").exists()


def test_an_internal_error_exits_3_with_one_line_naming_the_log(tmp_path, monkeypatch, capsys):
    def crash(config, out_dir, progress):
        raise RuntimeError("the plant broke")

    monkeypatch.setitem(EXPERIMENTS, "walk", ExperimentKind(EXPERIMENTS["walk"].schema, crash))
    assert main(["walk", "--seconds", "0.01", "--no-video", "--out", str(tmp_path / "w")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error (RuntimeError)" in err[0]
    log = Path(err[0].rsplit(" ", 1)[-1])
    assert "the plant broke" in log.read_text()


def test_a_failed_run_exits_1(tmp_path, monkeypatch):
    def fail(config, out_dir, progress):
        return RunResult("walk", False, {"fell": True}, failure_reason="fell: tilt")

    monkeypatch.setitem(EXPERIMENTS, "walk", ExperimentKind(EXPERIMENTS["walk"].schema, fail))
    assert main(["walk", "--seconds", "0.01", "--no-video", "--out", str(tmp_path / "w")]) == 1
    record = json.loads((tmp_path / "w" / "metrics.json").read_text())
    assert record["status"] == "done" and record["success"] is False
    assert record["failure_reason"] == {"code": "failed", "detail": "fell: tilt"}


def test_metrics_are_strict_json(tmp_path):
    write_json(tmp_path / "m.json", {"a": math.nan, "b": [math.inf, 1.0], "c": {"d": -math.inf}})
    text = (tmp_path / "m.json").read_text()
    assert json.loads(text) == {"a": None, "b": [None, 1.0], "c": {"d": None}}
    assert "NaN" not in text and "Infinity" not in text


def test_a_key_the_descent_would_override_is_refused():
    with pytest.raises(ConfigError, match=r"descent\.tracking\.settle_s is the gather's"):
        load_experiment(DESCENT, ["descent.tracking.settle_s=0.5"])


def test_an_unwritable_plan_path_is_refused_before_the_solve(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    args = ["transition", "plan", "--direction", "down", "--out", str(a_file / "plan.npz")]
    assert main([*args, "--quiet"]) == 2
    assert "manway: error: --out" in capsys.readouterr().err


def test_clipped_torques_are_counted_in_the_metrics(tmp_path):
    result = run(_walk(0.05), tmp_path)
    assert result.metrics["torque_clipped_ticks"] == {"plant": 0, "integrator": 0}
