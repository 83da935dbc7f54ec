"""What the overlays draw, computed from a replay: outlines (manway, ellipses), footholds
(planned, re-planned, actual) and each frame's caption. Plain arrays, no drawing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.sim.run_log import Replay

__all__ = [
    "OUTLINE_COLOURS",
    "Footholds",
    "actual_touchdowns",
    "captions",
    "footholds",
    "outlines",
]

#: A contact point carries weight above this normal force, N: a touchdown is its first frame.
_LOADED_N = 5.0
#: Outlines are drawn this far above their tray, m, so they are not hidden by it.
_LIFT_M = 0.004
#: Foothold marks (screen-facing discs 2 cm across) are drawn this far above where they are,
#: m, so the tray does not hide their lower half.
_MARK_LIFT_M = 0.012

#: Outline colours (RGB 0-255): the manway, the paper's h_path, the enforced one, h_gait.
OUTLINE_COLOURS = {
    "manway": (230, 180, 0),
    "h_path": (30, 90, 220),
    "h_path_enforced": (20, 160, 60),
    "h_gait": (220, 40, 40),
}


def outlines(replay: Replay) -> dict[str, np.ndarray]:
    """Closed polylines (n, 3), world, m, by name: the top tray's manway and the saved
    ellipses' zero level sets (h_path, h_path_enforced, h_gait), on the top tray."""
    column = replay.column()
    out: dict[str, np.ndarray] = {}
    manway = column.trays[0].manway
    z = column.tray_top_z(0) + _LIFT_M
    if manway is not None:
        corners = manway.vertices()
        out["manway"] = np.column_stack([np.vstack([corners, corners[:1]]), np.full(5, z)])
    for name, barrier in replay.ellipses().items():
        ring = barrier.boundary(120)
        out[name] = np.column_stack([ring, np.full(len(ring), z)])
    return out


def actual_touchdowns(replay: Replay) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where and when each foot landed, from the logged contact forces: (times (n,) s,
    foot indices (n,) in FEET order, positions (n, 3) world m), the frames on which a foot's
    normal load first exceeds 5 N after a frame without."""
    force = replay.frames["contact_force_world_N"][:, : len(replay.meta["feet"])]
    position = replay.frames["contact_position_world_m"]
    loaded = force[:, :, 2] > _LOADED_N
    new = loaded[1:] & ~loaded[:-1]
    frame, foot = np.nonzero(new)
    frame = frame + 1
    return replay.t_s[frame], foot, position[frame, foot]


@dataclass(frozen=True)
class Footholds:
    """Points (n, 3), world, m, of each kind of foothold, as drawn (1.2 cm above the tray):
    ``planned`` (the gaits'), ``replanned_from`` / ``replanned_to`` (a re-planned one: where it
    was planned and where the re-planner moved it, row by row) and ``actual`` (where the feet
    landed)."""

    planned: np.ndarray
    replanned_from: np.ndarray
    replanned_to: np.ndarray
    actual: np.ndarray


def _on_tray(xy: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([xy, np.full(len(xy), z)]) if len(xy) else np.zeros((0, 3))


def footholds(replay: Replay) -> Footholds:
    """The run's footholds. Planned ones come from the touchdown records; re-planned ones
    from the re-planner's records that moved a foothold, or else from the touchdown records
    whose safe foothold differs from the planned one."""
    r = replay.records
    z = replay.column().tray_top_z(0) + _MARK_LIFT_M
    statuses = replay.names("replan_status", r["replan_status"])
    moved = np.array([s not in ("outside", "invalid_input") for s in statuses], dtype=bool)
    if moved.any():
        start, end = r["replan_planned_xy_m"][moved], r["replan_safe_xy_m"][moved]
    else:
        differ = np.any(r["touchdown_planned_xy_m"] != r["touchdown_safe_xy_m"], axis=1)
        start, end = r["touchdown_planned_xy_m"][differ], r["touchdown_safe_xy_m"][differ]
    return Footholds(
        planned=_on_tray(r["touchdown_planned_xy_m"], z),
        replanned_from=_on_tray(start, z),
        replanned_to=_on_tray(end, z),
        actual=actual_touchdowns(replay)[2] + np.array([0.0, 0.0, _MARK_LIFT_M]),
    )


def captions(replay: Replay) -> list[str]:
    """One line per frame: time, stage, gait and phase (what the run was doing)."""
    t = replay.t_s
    gaits = replay.names("gait", replay.frames["gait"])
    phases = replay.names("phase", replay.frames["phase"])
    stages = replay.meta["stages"]
    starts = np.array([s[0] for s in stages]) if stages else np.zeros(0)
    out = []
    for k in range(t.size):
        parts = [f"t = {t[k]:.2f} s"]
        i = int(np.searchsorted(starts, t[k] + 1e-9)) - 1
        if i >= 0:
            parts.append(stages[i][1])
        if gaits[k]:
            parts.append(gaits[k])
        if phases[k]:
            parts.append(phases[k])
        out.append(" | ".join(parts))
    return out
