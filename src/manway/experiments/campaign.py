"""Randomised campaigns (``manway campaign``): N scenarios of one experiment kind, each drawn
from the campaign's ranges, run as Ray tasks, written as one Parquet row and one metrics.json
per run, and summarised in summary.json and report.png. See docs/campaign.md.

Scenario k is drawn by ``numpy.random.default_rng([seed, k])``: its geometry as ``--set``
overrides on the base experiment file (so its config is an ordinary, validated experiment
config), its physics and pushes as a :class:`~manway.experiments.campaign_run.PlantPerturbation`
of the plant alone. A draw that fails validation is drawn again from the same generator.
"""

from __future__ import annotations

import copy
import functools
import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from manway.config import apply_overrides, from_dict, read_toml, to_dict
from manway.errors import ConfigError
from manway.experiments import EXPERIMENTS, OUTPUTS, RunResult
from manway.experiments.campaign_report import (
    TIMING_KEYS,
    campaign_rows,
    summarize,
    write_parquet,
    write_report,
)
from manway.experiments.campaign_run import (
    KIND_KEYS,
    KINDS,
    PlantPerturbation,
    approach_of,
    run_perturbed,
)
from manway.experiments.result import write_json
from manway.geometry import TRAY_SPACING_M
from manway.robot.description import MJCF_PATH
from manway.sim.physics import PhysicsConfig, Push, apply_physics, robot_links
from manway.sim.sensors import MAX_DELAY_TICKS
from manway.validation import choice, finite, integer, nonnegative

__all__ = [
    "Campaign",
    "CampaignConfig",
    "CampaignSetupConfig",
    "DisturbanceRangesConfig",
    "GeometryRangesConfig",
    "PhysicsRangesConfig",
    "Scenario",
    "SensingRangesConfig",
    "draw_scenario",
    "load_campaign",
    "replay",
    "run_campaign",
]

Range = tuple[float, float]


def _check_ranges(table: str, config: Any, scalars: tuple[str, ...] = ()) -> None:
    """Every field of ``config`` but ``scalars`` is a [low, high] pair of finite numbers with
    low <= high."""
    for name, (low, high) in ((k, v) for k, v in vars(config).items() if k not in scalars):
        key = f"{table}.{name}"
        finite(f"{key}[0]", low)
        finite(f"{key}[1]", high)
        if low > high:
            raise ConfigError(f"{key} = [{low}, {high}]: low must be <= high")


@dataclass(frozen=True)
class CampaignSetupConfig:
    """kind: the experiment kind run (one of KINDS); base: its experiment file (relative to the
    campaign file); runs: scenarios; seed: the campaign's seed (scenario k draws from
    (seed, k)); overrides: ``key=value`` set on the base for every scenario (before the draw's);
    max_redraws: draws a scenario may fail validation before the campaign is refused."""

    kind: str = "approach"
    base: str = "approach.toml"
    runs: int = 24
    seed: int = 0
    overrides: tuple[str, ...] = ()
    max_redraws: int = 50

    def __post_init__(self) -> None:
        choice("campaign.kind", self.kind, KINDS)
        integer("campaign.runs", self.runs, minimum=1)
        integer("campaign.seed", self.seed, minimum=0)
        integer("campaign.max_redraws", self.max_redraws, minimum=0)


@dataclass(frozen=True)
class GeometryRangesConfig:
    """[low, high] of each geometry factor, drawn uniformly and independently: the manway's
    centre (world, m) and yaw (rad), the start's position (world, m) and heading (rad), and the
    tray spacing's offset from the shipped 0.458 m (m). ``tray_spacing_step_m`` (> 0) makes the
    spacing discrete: its offset is a multiple of the step within the range, drawn uniformly,
    as a column's trays come in a few standard spacings; each spacing needs its own transition
    plans (solved once and cached, :mod:`manway.transition.library`). 0 draws it continuously.
    """

    manway_center_x_m: Range = (0.45, 0.55)
    manway_center_y_m: Range = (-0.05, 0.05)
    manway_yaw_rad: Range = (-0.15, 0.15)
    start_x_m: Range = (-0.05, 0.05)
    start_y_m: Range = (-0.05, 0.05)
    start_yaw_rad: Range = (-0.15, 0.15)
    tray_spacing_offset_m: Range = (0.0, 0.0)
    tray_spacing_step_m: float = 0.0

    def __post_init__(self) -> None:
        _check_ranges("geometry", self, scalars=("tray_spacing_step_m",))
        step = nonnegative("geometry.tray_spacing_step_m", self.tray_spacing_step_m)
        object.__setattr__(self, "tray_spacing_step_m", step)
        if step > 0.0 and not self.spacing_offsets_m():
            low, high = self.tray_spacing_offset_m
            raise ConfigError(
                f"geometry.tray_spacing_offset_m = [{low}, {high}] holds no multiple of "
                f"geometry.tray_spacing_step_m = {step}"
            )

    def spacing_offsets_m(self) -> tuple[float, ...]:
        """The spacing offsets a discrete draw chooses from (m): the step's multiples in the
        range (to a micrometre, so a range written in inches keeps its ends)."""
        low, high = self.tray_spacing_offset_m
        step = self.tray_spacing_step_m
        first, last = math.ceil(low / step - 1e-6), math.floor(high / step + 1e-6)
        return tuple(k * step for k in range(first, last + 1))


@dataclass(frozen=True)
class PhysicsRangesConfig:
    """[low, high] of each physics factor (see :class:`~manway.sim.physics.PhysicsConfig`):
    foot friction; payload mass (kg) and its point in the trunk frame (m); each link's mass
    scale; the trunk's CoM offset, each axis (m); motor strength; joint friction and damping
    scales."""

    foot_friction: Range = (0.4, 1.2)
    payload_kg: Range = (-1.0, 3.0)
    payload_x_m: Range = (-0.1, 0.1)
    payload_y_m: Range = (-0.05, 0.05)
    payload_z_m: Range = (0.0, 0.057)
    link_mass_scale: Range = (0.9, 1.1)
    base_com_offset_m: Range = (-0.02, 0.02)
    motor_strength: Range = (0.9, 1.1)
    joint_friction_scale: Range = (0.7, 1.3)
    joint_damping_scale: Range = (0.7, 1.3)

    def __post_init__(self) -> None:
        _check_ranges("physics", self)


@dataclass(frozen=True)
class DisturbanceRangesConfig:
    """push_count: [low, high] pushes per run (integers, inclusive); push_time_s: when each
    comes, s; push_dv_mps: the size of its base velocity change (direction uniform in the
    plane), m/s."""

    push_count: Range = (0.0, 2.0)
    push_time_s: Range = (2.0, 30.0)
    push_dv_mps: Range = (0.0, 0.3)

    def __post_init__(self) -> None:
        _check_ranges("disturbance", self)
        for i, bound in enumerate(self.push_count):
            integer(f"disturbance.push_count[{i}]", int(bound), minimum=0)
            if bound != int(bound):
                raise ConfigError(f"disturbance.push_count[{i}] must be an integer. Got {bound}")
        if self.push_time_s[0] < 0.0:
            raise ConfigError(f"disturbance.push_time_s[0] must be >= 0. Got {self.push_time_s}")
        if self.push_dv_mps[0] < 0.0:
            raise ConfigError(f"disturbance.push_dv_mps[0] must be >= 0. Got {self.push_dv_mps}")


@dataclass(frozen=True)
class SensingRangesConfig:
    """[low, high] of the robot's sensing: noise_scale multiplies every white-noise and
    bias-walk figure of the base file's ``sensing.sensors`` (its encoder quantum and its
    footForce offset stay), latency_ticks is the LowState's delay (integers, control ticks of
    1 ms). Each scenario also draws its own noise and fix seeds."""

    noise_scale: Range = (0.5, 2.0)
    latency_ticks: Range = (0, 5)

    def __post_init__(self) -> None:
        _check_ranges("sensing", self)
        if self.noise_scale[0] < 0.0:
            raise ConfigError(f"sensing.noise_scale[0] must be >= 0. Got {self.noise_scale}")
        low, high = self.latency_ticks
        for i, ticks in enumerate((low, high)):
            if not (float(ticks).is_integer() and ticks >= 0):
                raise ConfigError(
                    f"sensing.latency_ticks[{i}] must be a whole number of ticks >= 0. "
                    f"Got {ticks!r}"
                )
        if high > MAX_DELAY_TICKS:
            raise ConfigError(f"sensing.latency_ticks[1] must be <= {MAX_DELAY_TICKS}. Got {high}")


#: SensorConfig's noise figures a campaign scales.
_SENSOR_NOISE = (
    "gyro_noise_radps_per_rthz",
    "gyro_bias_walk_radps2_per_rthz",
    "accel_noise_mps2_per_rthz",
    "accel_bias_walk_mps3_per_rthz",
    "dq_noise_radps",
    "tau_noise_nm",
    "foot_force_noise_n",
)


@dataclass(frozen=True)
class CampaignConfig:
    """experiments/campaign.toml: the campaign's setup and the ranges it draws from."""

    campaign: CampaignSetupConfig = field(default_factory=CampaignSetupConfig)
    geometry: GeometryRangesConfig = field(default_factory=GeometryRangesConfig)
    physics: PhysicsRangesConfig = field(default_factory=PhysicsRangesConfig)
    disturbance: DisturbanceRangesConfig = field(default_factory=DisturbanceRangesConfig)
    sensing: SensingRangesConfig = field(default_factory=SensingRangesConfig)


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign: its config and its base experiment file's table (kept, so that a
    replay draws from the same base even if the file changed)."""

    config: CampaignConfig
    base: dict

    def record(self) -> dict:
        """The campaign as DIR/campaign.json holds it."""
        return {"campaign": to_dict(self.config), "base": self.base}

    @classmethod
    def from_record(cls, record: dict) -> Campaign:
        return _validated(from_dict(CampaignConfig, record["campaign"]), record["base"])


def _validated(config: CampaignConfig, base: dict) -> Campaign:
    kind = config.campaign.kind
    if base.get("experiment") != kind:
        raise ConfigError(
            f"campaign.base is a {base.get('experiment')!r} experiment, campaign.kind is {kind!r}"
        )
    from_dict(EXPERIMENTS[kind].schema, apply_overrides(base, list(config.campaign.overrides)))
    return Campaign(config, base)


def load_campaign(path: Path | str, overrides: list[str] | tuple[str, ...] = ()) -> Campaign:
    """The campaign file with ``key=value`` overrides, validated, with its base experiment file
    (ConfigError names the key, before anything runs)."""
    path = Path(path)
    config = from_dict(CampaignConfig, apply_overrides(read_toml(path), list(overrides)))
    return _validated(config, read_toml(path.parent / config.campaign.base))


@dataclass(frozen=True)
class Scenario:
    """Scenario k: overrides on the base (the geometry), the plant's perturbation, the drawn
    factors by name, the validated experiment config, and the draws that failed validation."""

    k: int
    overrides: tuple[str, ...]
    perturbation: PlantPerturbation
    factors: dict[str, float]
    config: Any
    redraws: int


@functools.cache
def _robot_model() -> mujoco.MjModel:
    """The robot alone (its MJCF), where a physics draw is checked."""
    return mujoco.MjModel.from_xml_path(str(MJCF_PATH))


def _uniform(rng: np.random.Generator, bounds: Range) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _spacing_offset(rng: np.random.Generator, g: GeometryRangesConfig) -> float:
    if g.tray_spacing_step_m == 0.0:
        return _uniform(rng, g.tray_spacing_offset_m)
    offsets = g.spacing_offsets_m()
    return offsets[int(rng.integers(len(offsets)))]


def _draw_once(
    config: CampaignConfig, rng: np.random.Generator
) -> tuple[dict[str, float], PhysicsConfig, tuple[Push, ...]]:
    """One draw of every factor, in a fixed order (the order is part of the determinism)."""
    g, p, d = config.geometry, config.physics, config.disturbance
    factors = {
        "manway_center_x_m": _uniform(rng, g.manway_center_x_m),
        "manway_center_y_m": _uniform(rng, g.manway_center_y_m),
        "manway_yaw_rad": _uniform(rng, g.manway_yaw_rad),
        "start_x_m": _uniform(rng, g.start_x_m),
        "start_y_m": _uniform(rng, g.start_y_m),
        "start_yaw_rad": _uniform(rng, g.start_yaw_rad),
        "tray_spacing_m": TRAY_SPACING_M + _spacing_offset(rng, g),
        "foot_friction": _uniform(rng, p.foot_friction),
        "payload_kg": _uniform(rng, p.payload_kg),
    }
    x, y, z = (_uniform(rng, b) for b in (p.payload_x_m, p.payload_y_m, p.payload_z_m))
    position = (x, y, z)
    links = robot_links(_robot_model())
    scales = tuple(_uniform(rng, p.link_mass_scale) for _ in links)
    cx, cy, cz = (_uniform(rng, p.base_com_offset_m) for _ in range(3))
    com = (cx, cy, cz)
    factors.update(
        {
            "payload_x_m": position[0],
            "payload_y_m": position[1],
            "payload_z_m": position[2],
            "link_mass_scale_mean": float(np.mean(scales)),
            "base_com_offset_x_m": com[0],
            "base_com_offset_y_m": com[1],
            "base_com_offset_z_m": com[2],
            "motor_strength": _uniform(rng, p.motor_strength),
            "joint_friction_scale": _uniform(rng, p.joint_friction_scale),
            "joint_damping_scale": _uniform(rng, p.joint_damping_scale),
        }
    )
    physics = PhysicsConfig(
        foot_friction=factors["foot_friction"],
        payload_kg=factors["payload_kg"],
        payload_position_m=position,
        link_mass_scales=scales,
        base_com_offset_m=com,
        motor_strength=factors["motor_strength"],
        joint_friction_scale=factors["joint_friction_scale"],
        joint_damping_scale=factors["joint_damping_scale"],
    )
    count = int(rng.integers(int(d.push_count[0]), int(d.push_count[1]) + 1))
    pushes = []
    for _ in range(count):
        t = _uniform(rng, d.push_time_s)
        size = _uniform(rng, d.push_dv_mps)
        angle = float(rng.uniform(0.0, 2.0 * math.pi))
        pushes.append(Push(t, (size * math.cos(angle), size * math.sin(angle))))
    factors["push_count"] = float(count)
    factors["push_dv_max_mps"] = max((math.hypot(*q.dv_mps) for q in pushes), default=0.0)
    n = config.sensing
    factors["sensing_noise_scale"] = _uniform(rng, n.noise_scale)
    low, high = int(n.latency_ticks[0]), int(n.latency_ticks[1])
    factors["sensing_latency_ticks"] = float(rng.integers(low, high + 1))
    factors["sensing_seed"] = float(rng.integers(0, 2**31))
    return factors, physics, tuple(pushes)


def _sensing_overrides(config: Any, factors: dict[str, float]) -> tuple[str, ...]:
    """The drawn sensing as ``--set`` overrides on the scenario's config (its sensors' own
    figures, scaled)."""
    kind = config.experiment
    sensors = approach_of(config).sensing.sensors
    scale, seed = factors["sensing_noise_scale"], int(factors["sensing_seed"])
    prefix = f"{KIND_KEYS[kind].walk}sensing"
    return (
        *(f"{prefix}.sensors.{name}={getattr(sensors, name) * scale!r}" for name in _SENSOR_NOISE),
        f"{prefix}.sensors.delay_ticks={int(factors['sensing_latency_ticks'])}",
        f"{prefix}.sensors.seed={seed}",
        f"{prefix}.fix.seed={seed}",
    )


def _overrides(factors: dict[str, float], video: bool, kind: str) -> tuple[str, ...]:
    """The geometry as ``--set`` overrides on an experiment file of ``kind`` (floats as repr:
    TOML reads them back exactly)."""
    f, keys = factors, KIND_KEYS[kind]
    spacing = () if keys.spacing is None else (f"{keys.spacing}={f['tray_spacing_m']!r}",)
    return (
        f"{keys.manway}.center_m=[{f['manway_center_x_m']!r}, {f['manway_center_y_m']!r}]",
        f"{keys.manway}.yaw_rad={f['manway_yaw_rad']!r}",
        f"{keys.start}.position_m=[{f['start_x_m']!r}, {f['start_y_m']!r}]",
        f"{keys.start}.yaw_rad={f['start_yaw_rad']!r}",
        f"{keys.walk}output.video={'true' if video else 'false'}",
        *spacing,
    )


def draw_scenario(campaign: Campaign, k: int, video: bool = False) -> Scenario:
    """Scenario k of ``campaign``: draws from ``default_rng([seed, k])`` until the experiment
    config and the physics validate (each failure a redraw).

    Raises:
        ConfigError: more than ``campaign.max_redraws`` draws failed (the last one's error).
    """
    setup = campaign.config.campaign
    integer("scenario", k, minimum=0)
    rng = np.random.default_rng([setup.seed, k])
    schema = EXPERIMENTS[setup.kind].schema
    for redraws in range(setup.max_redraws + 1):
        factors, physics, pushes = _draw_once(campaign.config, rng)
        overrides = (*setup.overrides, *_overrides(factors, video, setup.kind))
        try:
            config: Any = from_dict(schema, apply_overrides(campaign.base, list(overrides)))
            overrides = (*overrides, *_sensing_overrides(config, factors))
            config = from_dict(schema, apply_overrides(campaign.base, list(overrides)))
            apply_physics(copy.copy(_robot_model()), physics)
        except ConfigError as exc:
            error = exc
            continue
        perturbation = PlantPerturbation(physics, pushes, factors["tray_spacing_m"])
        return Scenario(k, overrides, perturbation, factors, config, redraws)
    raise ConfigError(
        f"scenario {k}: {setup.max_redraws + 1} draws failed validation; the last: {error}"
    )


def _run_dir(out_dir: Path, k: int) -> Path:
    return out_dir / "runs" / str(k)


def _done(out_dir: Path, k: int) -> bool:
    try:
        record = json.loads((_run_dir(out_dir, k) / "metrics.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and record.get("status") == "done"


def _scenario_record(scenario: Scenario) -> dict:
    return {
        "run": scenario.k,
        "redraws": scenario.redraws,
        "overrides": list(scenario.overrides),
        "factors": scenario.factors,
        "physics": to_dict(scenario.perturbation.physics),
        "pushes": [[p.t_s, *p.dv_mps] for p in scenario.perturbation.pushes],
        "tray_spacing_m": scenario.perturbation.spacing_m,
    }


def _run_one(record: dict, k: int, out_dir: str) -> dict:
    """Scenario k of the campaign ``record`` into ``out_dir``/runs/k (a Ray task's body)."""
    campaign = Campaign.from_record(record)
    scenario = draw_scenario(campaign, k)
    run_dir = _run_dir(Path(out_dir), k)
    _clear(run_dir)
    start = time.perf_counter()
    try:
        result = run_perturbed(scenario.config, scenario.perturbation, run_dir)
        status, success = "done", result.success
    except Exception as exc:  # noqa: BLE001 - a crashed run is a campaign result, not its end
        status, success = f"crashed: {type(exc).__name__}: {exc}", False
    finally:
        # Beside a run record only: a directory without one would be refused on resume.
        if (run_dir / "metrics.json").exists():
            write_json(run_dir / "scenario.json", _scenario_record(scenario))
    return {"run": k, "status": status, "success": success, "wall_s": time.perf_counter() - start}


def _clear(run_dir: Path) -> None:
    """Remove what an earlier, unfinished attempt at this run wrote (and nothing else: a run
    directory holding other files is refused by the run)."""
    for name in (*OUTPUTS, "scenario.json"):
        (run_dir / name).unlink(missing_ok=True)
    shutil.rmtree(run_dir / "replay", ignore_errors=True)


def _prepare(out_dir: Path, campaign: Campaign) -> None:
    """Create ``out_dir``, or resume in it: it must hold the same campaign (``runs`` may
    differ: the first runs of a longer campaign are the shorter one's)."""
    record = campaign.record()
    saved = out_dir / "campaign.json"
    if out_dir.is_dir() and any(out_dir.iterdir()):
        try:
            old = json.loads(saved.read_text())
        except (OSError, ValueError):
            raise ConfigError(
                f"--out {out_dir} is a non-empty directory that holds no campaign: choose an "
                f"empty or new directory"
            ) from None
        if _without_runs(old) != _without_runs(json.loads(json.dumps(record))):
            raise ConfigError(
                f"--out {out_dir} holds another campaign (campaign.json differs in more than "
                f"campaign.runs): choose another directory"
            )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_dir} cannot be created: {exc}") from None
    write_json(saved, record)


def _without_runs(record: dict) -> dict:
    out = copy.deepcopy(record)
    out.get("campaign", {}).get("campaign", {}).pop("runs", None)
    return out


def run_campaign(
    campaign: Campaign,
    out_dir: Path,
    address: str | None = None,
    progress: bool = True,
    workers: int | None = None,
) -> dict[str, Any]:
    """Run every scenario whose metrics.json is missing or not ``done`` as a Ray task
    (``num_cpus=1``; a local Ray of ``workers`` CPUs, default this machine's cores, or the
    cluster at ``address``), then write runs.parquet, summary.json and report.png. Returns the
    summary.

    Raises:
        ConfigError: ``workers`` < 1, or given with ``address`` (a cluster has its own).
    """
    import ray
    from tqdm import tqdm

    if workers is not None:
        workers = integer("--workers", workers, minimum=1)
        if address:
            raise ConfigError("--workers sizes the local Ray: a cluster (--address) has its own")
    out_dir = Path(out_dir).resolve()
    _prepare(out_dir, campaign)
    runs = campaign.config.campaign.runs
    scenarios = [draw_scenario(campaign, k) for k in range(runs)]
    pending = [k for k in range(runs) if not _done(out_dir, k)]
    cpus = 0
    start = time.perf_counter()
    if pending:
        started = not ray.is_initialized()
        if started:
            ray.init(
                address=address,
                num_cpus=None if address else (workers or os.cpu_count()),
                include_dashboard=False,
                logging_level=logging.ERROR,
            )
        cpus = int(ray.cluster_resources().get("CPU", 0))
        task = ray.remote(num_cpus=1)(_run_one)
        record = campaign.record()
        futures = [task.remote(record, k, str(out_dir)) for k in pending]
        finished = succeeded = 0
        bar = tqdm(total=len(pending), unit="run", disable=not progress)
        try:
            while futures:
                ready, futures = ray.wait(futures, num_returns=1)
                for outcome in ray.get(ready):
                    finished += 1
                    succeeded += int(outcome["success"])
                    bar.update(1)
                    bar.set_postfix(success=f"{succeeded / finished:.0%}")
        finally:
            bar.close()
            if started:
                ray.shutdown()
    wall_s = time.perf_counter() - start
    rows = campaign_rows(out_dir, scenarios, campaign.config.campaign.kind)
    write_parquet(rows, out_dir / "runs.parquet")
    summary = summarize(rows, computed=len(pending), wall_s=wall_s)
    # The CPUs the runs had (one run each at a time): what the throughput was measured on.
    summary["workers"] = cpus
    write_json(out_dir / "summary.json", summary)
    write_report(rows, out_dir / "report.png")
    return summary


def replay(out_dir: Path, k: int) -> tuple[RunResult, dict[str, tuple[Any, Any]]]:
    """Scenario k of the campaign in ``out_dir`` again, alone and with video, into
    ``out_dir``/runs/k/replay. Returns the result and the metrics that differ from the
    campaign's run (timings excepted; empty when it reproduced)."""
    out_dir = Path(out_dir)
    try:
        record = json.loads((out_dir / "campaign.json").read_text())
    except (OSError, ValueError):
        raise ConfigError(f"{out_dir} holds no campaign (campaign.json)") from None
    campaign = Campaign.from_record(record)
    runs = campaign.config.campaign.runs
    integer("--replay", k, minimum=0)
    if k >= runs:
        raise ConfigError(f"--replay {k}: the campaign has runs 0..{runs - 1}")
    if not _done(out_dir, k):
        raise ConfigError(f"--replay {k}: {_run_dir(out_dir, k)}/metrics.json is not done")
    original = json.loads((_run_dir(out_dir, k) / "metrics.json").read_text())
    scenario = draw_scenario(campaign, k, video=True)
    result = run_perturbed(scenario.config, scenario.perturbation, _run_dir(out_dir, k) / "replay")
    again = json.loads((_run_dir(out_dir, k) / "replay" / "metrics.json").read_text())
    skip = {"config", *TIMING_KEYS}
    keys = (set(original) | set(again)) - skip
    differ = {key: (original.get(key), again.get(key)) for key in sorted(keys)}
    return result, {key: pair for key, pair in differ.items() if pair[0] != pair[1]}
