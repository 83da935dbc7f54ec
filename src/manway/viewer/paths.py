"""Where a run's replay is: a run directory, or scenario K of a campaign directory."""

from __future__ import annotations

from pathlib import Path

from manway.errors import ConfigError
from manway.sim.run_log import REPLAY_FILE, Replay, load_replay

__all__ = ["open_replay", "run_directory"]


def run_directory(directory: Path | str, run: int | None = None) -> Path:
    """``directory`` itself, or with ``run`` the campaign's ``directory``/runs/<run>.

    Raises:
        ConfigError: no such directory, or no such run (the message lists the runs there).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ConfigError(f"{directory} is not a directory")
    if run is None:
        return directory
    runs = directory / "runs"
    if not runs.is_dir():
        raise ConfigError(f"--run {run}: {directory} is not a campaign directory (no runs/)")
    chosen = runs / str(run)
    if run < 0 or not chosen.is_dir():
        raise ConfigError(f"--run {run}: {directory} has no such run (runs: {_runs(runs)})")
    return chosen


def _runs(runs: Path) -> str:
    present = sorted(int(p.name) for p in runs.iterdir() if p.is_dir() and p.name.isdigit())
    return f"{present[0]}..{present[-1]}" if present else "none"


def open_replay(directory: Path | str, run: int | None = None) -> Replay:
    """The replay of a run directory (or of a campaign's run ``run``)."""
    chosen = run_directory(directory, run)
    runs = chosen / "runs"
    if run is None and not (chosen / REPLAY_FILE).exists() and runs.is_dir():
        raise ConfigError(
            f"{chosen} is a campaign: choose a run with --run K (runs: {_runs(runs)})"
        )
    return load_replay(chosen)
