"""The controller's side of the loop never reads the simulator: a static check of imports."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import manway

_SRC = Path(manway.__file__).parent
_FORBIDDEN = ("mujoco", "manway.sim.ground_truth")
_CONTROLLER_SIDE = (
    "control",
    "locomotion",
    "safety",
    "controller.py",
    "transition/tracking.py",
    "estimation/attitude.py",
    "estimation/kalman.py",
    "estimation/kalman_step.py",
    "estimation/contact.py",
    "estimation/reaction_forces.py",
    "experiments/approach.py",
)


def _modules(entry: str) -> list[Path]:
    path = _SRC / entry
    return sorted(path.rglob("*.py")) if path.is_dir() else [path]


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _forbidden(path: Path) -> list[str]:
    return sorted(
        n for n in _imports(path) if any(n == f or n.startswith(f + ".") for f in _FORBIDDEN)
    )


@pytest.mark.parametrize(
    "path",
    [p for e in _CONTROLLER_SIDE for p in _modules(e)],
    ids=lambda p: str(p.relative_to(_SRC)),
)
def test_controller_side_does_not_import_the_simulator(path):
    assert _forbidden(path) == []


def test_the_check_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from manway.sim import ground_truth\nimport mujoco.viewer\n")
    assert _forbidden(bad) == ["manway.sim.ground_truth", "mujoco.viewer"]
