"""The experiments' registry: every shipped file loads to its kind's schema; renamed keys, bad
files and unknown kinds are refused with one line naming the problem (exit 2 from the CLI)."""

import tomllib
from pathlib import Path

import pytest

from manway.cli import main
from manway.errors import ConfigError, RenamedKeyError
from manway.experiments import EXPERIMENTS, load_experiment

EXPERIMENTS_DIR = Path(__file__).resolve().parents[2] / "experiments"
# A file with a [campaign] table is a campaign over experiments (`manway campaign`), not an
# experiment itself.
SHIPPED = sorted(
    p for p in EXPERIMENTS_DIR.glob("*.toml") if "campaign" not in tomllib.loads(p.read_text())
)
APPROACH = EXPERIMENTS_DIR / "approach.toml"
DESCENT = EXPERIMENTS_DIR / "descent.toml"
WALK = EXPERIMENTS_DIR / "walk.toml"


def test_every_kind_has_a_shipped_file():
    kinds = {tomllib.loads(p.read_text())["experiment"] for p in SHIPPED}
    assert kinds == set(EXPERIMENTS)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_file_loads_to_its_kinds_schema(path):
    kind = tomllib.loads(path.read_text())["experiment"]
    config = load_experiment(path)
    assert type(config) is EXPERIMENTS[kind].schema
    assert config.experiment == kind


@pytest.mark.parametrize(
    ("path", "override", "new_key"),
    [
        (APPROACH, "manway.center=[0.6,0.1]", "manway.center_m"),
        (APPROACH, "safety.filter=false", "governor.filter"),
        (APPROACH, "safety.replan_eps=0.3", "replanner.eps"),
        (APPROACH, "mission.goal=[0.37,0.0]", "mission.goal_m"),
        (APPROACH, "start.position=[0.0,0.0]", "start.position_m"),
        (APPROACH, "gait.height=0.27", "gait.height_m"),
        (DESCENT, "approach.manway.size=[0.381,0.56]", "approach.manway.size_m"),
        (WALK, "vx=0.2", "vx_mps"),
    ],
)
def test_a_renamed_key_names_the_new_one(path, override, new_key, capsys):
    old_key = override.partition("=")[0]
    with pytest.raises(RenamedKeyError, match=rf"{old_key}\b.*renamed to {new_key}$") as info:
        load_experiment(path, [override])
    assert "\n" not in str(info.value)
    assert main(["run", str(path), "--set", override]) == 2
    assert capsys.readouterr().err == f"manway: error: {info.value}\n"


def test_a_renamed_key_in_the_file_names_the_new_one(tmp_path):
    old = tmp_path / "old.toml"
    old.write_text('experiment = "approach"\n[manway]\ncenter = [0.5, 0.0]\n')
    with pytest.raises(RenamedKeyError, match=r"manway\.center_m"):
        load_experiment(old)


def _bad_files(tmp_path: Path) -> dict[str, Path]:
    files = {
        "empty": (tmp_path / "empty.toml", b""),
        "binary": (tmp_path / "binary.toml", b"\x89PNG\r\n\x1a\n\x00\xff\xfe\x01"),
        "unknown-kind": (tmp_path / "unknown.toml", b'experiment = "swim"\n'),
        "no-kind": (tmp_path / "nokind.toml", b"[manway]\ncenter_m = [0.5, 0.0]\n"),
    }
    for path, content in files.values():
        path.write_bytes(content)
    return {name: path for name, (path, _) in files.items()}


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("empty", "is empty"),
        ("binary", "UTF-8"),
        ("unknown-kind", "experiment must be one of approach, column, descent, transition, walk"),
        ("no-kind", "experiment must be one of"),
    ],
)
def test_a_bad_file_is_refused_with_one_line(tmp_path, capsys, name, message):
    path = _bad_files(tmp_path)[name]
    with pytest.raises(ConfigError, match=message) as info:
        load_experiment(path)
    assert not isinstance(info.value, RenamedKeyError)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"manway: error: {info.value}\n"
    assert "Traceback" not in err
    # Refused before anything ran: no output directory.
    assert not out.exists()


def test_a_missing_file_is_refused(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    with pytest.raises(ConfigError, match="not found"):
        load_experiment(missing)
    assert main(["run", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
