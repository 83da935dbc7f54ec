"""Transition plans for tray spacings other than the shipped one, and for trays below the
column's top, solved once and cached on disk; those of the column mission's default are
shipped in the package under their key.

A plan is keyed by the SHA-256 of the robot's MJCF and of the whole problem it solves (its
formulation, the direction and every field of its :class:`TransitionConfig`), so a changed
model or problem is a cache miss, never a stale plan. Writes are atomic: the archive and then
its header are moved into place, and a plan is read only once its header exists.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

from manway.geometry import TRAY_SPACING_M, Manway
from manway.robot.description import ARM_LOW_Q
from manway.transition.config import TransitionConfig
from manway.transition.plan_file import (
    PlanFileError,
    TransitionPlan,
    load_default_plan,
    load_plan,
    mjcf_sha256,
    save_plan,
)
from manway.transition.poses import PoseConfig
from manway.transition.problem import FORMULATION
from manway.transition.solve import ProgressFn, plan_transition
from manway.validation import boolean, choice, positive
from manway.world import ColumnConfig, TrayConfig

__all__ = [
    "default_cache_dir",
    "plan_for_spacing",
    "plan_key",
    "shipped_plans_dir",
    "transition_config",
]

#: A spacing within this of the shipped one is the shipped one (its plan is the package's), m.
_SAME_SPACING_M = 1e-9


def default_cache_dir() -> Path:
    """``$MANWAY_PLAN_CACHE``, else ``~/.cache/manway/plans``."""
    env = os.environ.get("MANWAY_PLAN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "manway" / "plans"


def shipped_plans_dir() -> Path:
    """The package's plans (``manway/data``): the shipped spacing's at the column's top, and,
    under their keys, those below the top, so that a fresh install need not solve the column
    mission's; a changed model or problem misses them and solves its own."""
    return Path(str(resources.files("manway") / "data"))


def plan_key(direction: str, config: TransitionConfig) -> str:
    """SHA-256 (hex) of the MJCF's hash, the problem's formulation, the direction and every
    field of ``config`` but the MJCF's path (its content is the hash: the same model installed
    elsewhere is the same plan)."""
    problem = dataclasses.asdict(config)
    del problem["mjcf_path"]
    text = json.dumps(
        {
            "mjcf_sha256": mjcf_sha256(config.mjcf_path),
            "formulation": FORMULATION,
            "direction": direction,
            "problem": problem,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def transition_config(spacing_m: float, tray_above: bool = False) -> TransitionConfig:
    """The problem of a transition between trays ``spacing_m`` apart through the default manway:
    at the column's top (the shipped plans' problem at the shipped spacing), or, with
    ``tray_above``, below another tray, with the arm in its low pose at both ends (the stowed
    arm does not fit under the tray above). The placement moves it to any manway of that size
    on any tray (:func:`~manway.transition.placement.place_plan`)."""
    spacing_m = positive("spacing_m", spacing_m)
    if not boolean("tray_above", tray_above):
        return TransitionConfig(column=ColumnConfig(spacing_m=spacing_m))
    trays = (TrayConfig(manway=None), TrayConfig(manway=Manway()), TrayConfig(manway=None))
    return TransitionConfig(
        column=ColumnConfig(trays=trays, spacing_m=spacing_m),
        tray=1,
        poses=PoseConfig(upper_arm_q=ARM_LOW_Q),
    )


def plan_for_spacing(
    direction: str,
    spacing_m: float,
    cache_dir: Path | None = None,
    progress: ProgressFn | None = None,
    tray_above: bool = False,
) -> TransitionPlan:
    """The ``direction`` plan of :func:`transition_config` (trays ``spacing_m`` apart, m; with
    ``tray_above``, below the column's top): the shipped plan at the shipped spacing and the
    column's top, or one shipped under this model's and problem's key
    (:func:`shipped_plans_dir`); else the cached plan of that key, solved and cached first if
    there is none (``plan_transition``, 1-2 min).

    Raises:
        ConfigError: a direction other than down/up, or a spacing that is not > 0.
        TransitionSolveError: the solve failed (nothing is cached).
    """
    choice("direction", direction, ("down", "up"))
    config = transition_config(spacing_m, tray_above)
    if not tray_above and abs(spacing_m - TRAY_SPACING_M) <= _SAME_SPACING_M:
        return load_default_plan(direction)
    name = f"transition_{direction}_{plan_key(direction, config)[:20]}"
    shipped = shipped_plans_dir() / name
    if shipped.with_suffix(".json").is_file():
        return load_plan(shipped, config.mjcf_path)
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    stem = cache_dir / name
    if stem.with_suffix(".json").is_file():
        try:
            return load_plan(stem, config.mjcf_path)
        except PlanFileError:
            # A damaged entry (a disk error, an edit by hand) is solved again and replaced.
            pass
    plan = plan_transition(direction, config, progress=progress)
    _store(plan, stem)
    return plan


def _store(plan: TransitionPlan, stem: Path) -> None:
    """Write the plan beside ``stem`` in a temporary directory, then move the archive and, last,
    its header into place (each ``os.replace`` is atomic)."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=stem.parent, prefix=f".{stem.name}."))
    try:
        npz, meta = save_plan(plan, tmp / stem.name)
        os.replace(npz, stem.with_suffix(".npz"))
        os.replace(meta, stem.with_suffix(".json"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
