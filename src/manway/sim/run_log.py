"""The per-run replay log: a loop hook that fills arrays preallocated for the run, and the one
compressed file (``replay.npz``) it is saved to and loaded from. The format is docs/viewer.md's.

Ground truth (the simulated robot's q and contact forces) is recorded here because the log is
for display and scoring, never for a policy.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from manway.errors import ConfigError, GeometryError
from manway.geometry import Manway
from manway.robot.names import CONTACT_POINTS, FEET, ROLLER
from manway.safety.barrier import EllipseBarrier
from manway.sim.loop import Stop
from manway.sim.plant import MuJoCoPlant
from manway.types import Observation
from manway.validation import integer, positive
from manway.world import ColumnConfig, TrayConfig, WeirConfig

__all__ = ["REPLAY_FILE", "Replay", "RunLog", "load_replay"]

#: The replay's file name in a run directory.
REPLAY_FILE = "replay.npz"
#: What ``meta["format"]`` says, and the version of the layout below.
_FORMAT = "manway-replay"
_VERSION = 1
#: Per-frame arrays: name -> (shape after the frame axis, as symbols; dtype).
_FRAME_FIELDS: dict[str, tuple[tuple[str, ...], str]] = {
    "t_s": ((), "f8"),
    "q": (("nq",), "f8"),
    "q_observed": (("nq",), "f8"),
    "contact_force_world_N": (("contacts", "3"), "f8"),
    "contact_position_world_m": (("contacts", "3"), "f8"),
    "gait": ((), "i2"),
    "phase": ((), "i2"),
    "planned_contact": (("feet",), "?"),
    "touchdown_target_world_m": (("feet", "3"), "f8"),
    "q_ref": (("nq",), "f8"),
    "plan_index": ((), "i4"),
}
#: Arrays of the run's footholds, one row per record, taken at save time.
_RECORD_FIELDS = (
    "touchdown_foot",
    "touchdown_t_liftoff_s",
    "touchdown_t_s",
    "touchdown_planned_xy_m",
    "touchdown_safe_xy_m",
    "replan_t_s",
    "replan_foot",
    "replan_planned_xy_m",
    "replan_safe_xy_m",
    "replan_status",
)


class RunLog:
    """Records the run at ``rate_hz`` of simulated time into arrays sized for ``max_ticks``.

    Attach it to :func:`manway.sim.loop.simulate` as a hook (it never stops the run); a run of
    several ``simulate`` calls on one plant (a mission's stages) shares one log sized for their
    summed budgets, with :meth:`begin_stage` naming each. A frame holds, at the tick's start:
    the true q (Pinocchio order) and the one the policy observed, the force the world exerts on
    each contact point (summed over its contacts) and where, and from the policy's tick info
    when it has them (duck-typed): the gait, its phase, the feet planned in contact and the
    others' planned touchdowns (``info.reference``, a
    :class:`~manway.locomotion.GaitReference`), or the plan's reference pose ``info.q_d``, its
    sample ``info.index``, its stance and the contacts it waits for (a transition's tracker,
    :class:`~manway.transition.tracking.TrackerTick`). Frames past the budget are counted in
    :attr:`dropped_frames`, not recorded.

    Args:
        plant: the plant the run steps (its model sizes q; its column is saved as the scene).
        max_ticks: the run's tick budget, summed over its ``simulate`` calls.
        rate_hz: frames per second of simulated time (at most the control rate).
    """

    def __init__(self, plant: MuJoCoPlant, max_ticks: int, rate_hz: float = 50.0) -> None:
        max_ticks = integer("run_log.max_ticks", max_ticks, minimum=1)
        dt_s = plant.config.control_dt_s
        self.rate_hz = min(positive("run_log.rate_hz", rate_hz), 1.0 / dt_s)
        self.period_s = 1.0 / self.rate_hz
        self.plant = plant
        self.capacity = int(math.floor(max_ticks * dt_s * self.rate_hz)) + 1
        nq = plant.model.nq
        sizes = {"nq": nq, "contacts": len(CONTACT_POINTS), "feet": len(FEET), "3": 3}
        self._arrays = {
            name: np.empty((self.capacity, *(sizes[s] for s in shape)), dtype=dtype)
            for name, (shape, dtype) in _FRAME_FIELDS.items()
        }
        self.frames = 0
        self.dropped_frames = 0
        self._next_t = -math.inf
        self._names: dict[str, dict[str, int]] = {"gait": {}, "phase": {}}
        self._stages: list[tuple[float, str]] = []
        # The contact points' bodies: the feet's are "<leg>_foot", the roller's its own name.
        self._point_of_body = {
            (name if name == ROLLER else f"{name}_foot"): i for i, name in enumerate(CONTACT_POINTS)
        }

    def begin_stage(self, name: str) -> None:
        """Name the stage that starts now (a mission's approach, gather, descent...)."""
        self._stages.append((float(self.plant.data.time), str(name)))

    def before_step(
        self, tick: int, observation: Observation | None, info: Any, plant: MuJoCoPlant
    ) -> None:
        t = float(plant.data.time)
        if t + 1e-9 < self._next_t:
            return
        self._next_t = (math.floor((t + 1e-9) / self.period_s) + 1) * self.period_s
        if self.frames >= self.capacity:
            self.dropped_frames += 1
            return
        k, a = self.frames, self._arrays
        a["t_s"][k] = t
        a["q"][k] = plant.state().q
        a["q_observed"][k] = observation.state.q if observation is not None else np.nan
        self._record_contacts(k, plant)
        reference = getattr(info, "reference", None)
        a["touchdown_target_world_m"][k] = np.nan
        a["planned_contact"][k] = False
        if reference is not None:
            a["planned_contact"][k] = reference.in_contact
            a["gait"][k] = self._code("gait", reference.gait)
            a["phase"][k] = self._code("phase", reference.phase)
            for foot, target in reference.touchdown_world.items():
                a["touchdown_target_world_m"][k, FEET.index(foot)] = target
        q_d = getattr(info, "q_d", None)
        if q_d is not None:
            a["q_ref"][k] = q_d
            a["plan_index"][k] = int(getattr(info, "index", -1))
            if reference is None:
                stance = getattr(info, "stance", None)
                if stance is not None:
                    a["planned_contact"][k] = stance[: len(FEET)]
                waiting = tuple(getattr(info, "waiting", ()))
                a["gait"][k] = self._code("gait", "plan")
                phase = "waiting for " + ", ".join(waiting) if waiting else "tracking"
                a["phase"][k] = self._code("phase", phase)
        else:
            a["q_ref"][k] = np.nan
            a["plan_index"][k] = -1
        if reference is None and q_d is None:
            a["gait"][k] = a["phase"][k] = -1
        self.frames += 1

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        return None

    def _code(self, kind: str, name: str) -> int:
        names = self._names[kind]
        return names.setdefault(name, len(names))

    def _record_contacts(self, k: int, plant: MuJoCoPlant) -> None:
        """Force (N, world) the world exerts on each contact point, and the mean position of
        its contacts (m, world; NaN without one)."""
        force = self._arrays["contact_force_world_N"][k]
        position = self._arrays["contact_position_world_m"][k]
        force[:] = 0.0
        position[:] = 0.0
        count = np.zeros(len(CONTACT_POINTS))
        for c in plant.contacts():
            # force_world is what body1 exerts on body2.
            if c.body1 == "world" and c.body2 in self._point_of_body:
                i, sign = self._point_of_body[c.body2], 1.0
            elif c.body2 == "world" and c.body1 in self._point_of_body:
                i, sign = self._point_of_body[c.body1], -1.0
            else:
                continue
            force[i] += sign * c.force_world
            position[i] += c.position_world
            count[i] += 1
        position[count == 0] = np.nan
        position[count > 0] /= count[count > 0, None]

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded frames (views of the preallocated arrays, ``frames`` rows each)."""
        return {name: array[: self.frames] for name, array in self._arrays.items()}

    def save(
        self,
        out_dir: Path | str,
        *,
        barriers: Mapping[str, EllipseBarrier] | None = None,
        touchdowns: Sequence[Any] = (),
        replans: Sequence[Any] = (),
        column: ColumnConfig | None = None,
        experiment: str = "",
    ) -> Path:
        """Write ``out_dir``/replay.npz (numpy's compressed npz) and return its path.

        Args:
            barriers: the ellipses to draw, by name: ``h_path`` (the paper's),
                ``h_path_enforced`` (the filter's) and ``h_gait`` for an approach.
            touchdowns: the locomotion's ``TouchdownRecord``s (planned and safe footholds).
            replans: the re-planner's ``ReplanRecord``s.
            column: the scene (default: the plant's column).
            experiment: the experiment's kind, shown by the viewer.
        """
        if self.frames == 0:
            raise ConfigError("run_log: no frame was recorded: nothing to save")
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        statuses: dict[str, int] = {}
        records = {
            "touchdown_foot": np.array([FEET.index(r.foot) for r in touchdowns], dtype="i1"),
            "touchdown_t_liftoff_s": np.array([r.t_liftoff for r in touchdowns], dtype="f8"),
            "touchdown_t_s": np.array([r.t_touchdown for r in touchdowns], dtype="f8"),
            "touchdown_planned_xy_m": _xy([r.planned_xy for r in touchdowns]),
            "touchdown_safe_xy_m": _xy([r.safe_xy for r in touchdowns]),
            "replan_t_s": np.array([r.t_s for r in replans], dtype="f8"),
            "replan_foot": np.array([FEET.index(r.foot) for r in replans], dtype="i1"),
            "replan_planned_xy_m": _xy([r.planned_xy for r in replans]),
            "replan_safe_xy_m": _xy([r.safe_xy for r in replans]),
            "replan_status": np.array(
                [statuses.setdefault(r.status, len(statuses)) for r in replans], dtype="i1"
            ),
        }
        meta = {
            "format": _FORMAT,
            "version": _VERSION,
            "experiment": experiment,
            "rate_hz": self.rate_hz,
            "frames": self.frames,
            "dropped_frames": self.dropped_frames,
            "contact_points": list(CONTACT_POINTS),
            "feet": list(FEET),
            "names": {
                "gait": list(self._names["gait"]),
                "phase": list(self._names["phase"]),
                "replan_status": list(statuses),
            },
            "stages": [[t, name] for t, name in self._stages],
            "column": asdict(column if column is not None else self.plant.column),
            "ellipses": {
                name: {
                    "center_m": [float(x) for x in b.center],
                    "a_m": b.a,
                    "b_m": b.b,
                    "theta_rad": b.theta,
                }
                for name, b in (barriers or {}).items()
            },
        }
        path = out / REPLAY_FILE
        payload = {"meta": np.array(json.dumps(meta)), **self.arrays(), **records}
        np.savez_compressed(path, allow_pickle=False, **payload)
        return path


def _xy(rows: list[Any]) -> np.ndarray:
    return np.array(rows, dtype="f8").reshape(len(rows), 2)


@dataclass(frozen=True)
class Replay:
    """A loaded replay file: ``frames`` holds the per-frame arrays (docs/viewer.md), ``records``
    the footholds, ``meta`` the JSON metadata."""

    path: Path
    frames: dict[str, np.ndarray]
    records: dict[str, np.ndarray]
    meta: dict[str, Any]

    @property
    def t_s(self) -> np.ndarray:
        """(F,) time of each frame, s."""
        return self.frames["t_s"]

    @property
    def n_frames(self) -> int:
        return int(self.t_s.size)

    def names(self, kind: str, codes: np.ndarray) -> list[str]:
        """The names (``gait``, ``phase``, ``replan_status``) of integer codes; "" for -1."""
        table = self.meta["names"][kind]
        return [table[c] if c >= 0 else "" for c in np.asarray(codes).tolist()]

    def column(self) -> ColumnConfig:
        """The scene's column, rebuilt from the metadata."""
        c: dict[str, Any] = dict(self.meta["column"])
        try:
            trays = tuple(
                TrayConfig(
                    manway=_manway(tray["manway"]),
                    weir=WeirConfig(**tray["weir"]) if tray["weir"] else None,
                )
                for tray in c.pop("trays")
            )
            fields: dict[str, Any] = {
                key: tuple(value) if isinstance(value, list) else value for key, value in c.items()
            }
            return ColumnConfig(trays=trays, **fields)
        except (TypeError, KeyError, GeometryError) as exc:
            raise ConfigError(f"{self.path}: its column metadata is not a column: {exc}") from None

    def ellipses(self) -> dict[str, EllipseBarrier]:
        """The saved ellipses (h_path, h_path_enforced, h_gait), by name."""
        return {
            name: EllipseBarrier(np.array(e["center_m"]), e["a_m"], e["b_m"], e["theta_rad"])
            for name, e in self.meta["ellipses"].items()
        }


def _manway(record: dict[str, Any] | None) -> Manway | None:
    if record is None:
        return None
    return Manway(
        center=tuple(record["center"]),
        size_x=record["size_x"],
        size_y=record["size_y"],
        yaw=record["yaw"],
    )


def load_replay(path: Path | str) -> Replay:
    """Read a replay file (or a run directory's replay.npz).

    Raises:
        ConfigError: no such file, not a replay file, or a field missing or of the wrong
            length (the message names it).
    """
    path = Path(path)
    if path.is_dir():
        path = path / REPLAY_FILE
    if not path.is_file():
        raise ConfigError(f"{path} does not exist: a run directory holds its {REPLAY_FILE}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    except KeyError:
        raise ConfigError(f"{path} is not a replay file: it has no 'meta' entry") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ConfigError(f"{path} is not a replay file ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
        raise ConfigError(f"{path} is not a replay file: meta.format is not {_FORMAT!r}")
    if meta.get("version") != _VERSION:
        raise ConfigError(
            f"{path}: replay format version {meta.get('version')!r}; this viewer reads {_VERSION}"
        )
    for name in (*_FRAME_FIELDS, *_RECORD_FIELDS):
        if name not in arrays:
            raise ConfigError(f"{path} is not a complete replay file: it has no {name!r} array")
    frames = {name: arrays[name] for name in _FRAME_FIELDS}
    n = frames["t_s"].shape[0]
    if n == 0:
        raise ConfigError(f"{path} holds no frame")
    for name, array in frames.items():
        if array.shape[:1] != (n,):
            raise ConfigError(f"{path}: {name} has {array.shape[0]} frames, t_s has {n}")
    return Replay(path, frames, {name: arrays[name] for name in _RECORD_FIELDS}, meta)
