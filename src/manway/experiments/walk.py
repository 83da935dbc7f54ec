"""One gait at a constant body-velocity command (``experiment = "walk"``, and ``manway walk``),
on a tray without a manway, with metrics, a plot and video; on the top tray, or on the second
tray of three, under the tray above (with the clearance to it scored)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from manway.controller import (  # noqa: E402
    ConstantCommand,
    Controller,
    ControllerConfig,
    TickInfo,
    WalkingPolicy,  # noqa: E402
)
from manway.errors import ConfigError, GeometryError  # noqa: E402
from manway.experiments.estimation_score import EstimationScorer  # noqa: E402
from manway.experiments.result import RunResult, deadline_metrics  # noqa: E402
from manway.experiments.specs import OutputConfig  # noqa: E402
from manway.geometry import ellipse_scale  # noqa: E402
from manway.locomotion import Command, TouchdownRecord, arm_pose_q  # noqa: E402
from manway.locomotion.crawl import turn_rate_limit_radps  # noqa: E402
from manway.locomotion.leg_ik import LegGeometry  # noqa: E402
from manway.robot import FEET, STANDING_HEIGHT_M, RobotModel  # noqa: E402
from manway.robot.conventions import base_rotation, yaw_of  # noqa: E402
from manway.robot.names import LEG_JOINTS  # noqa: E402
from manway.sim.ground_truth import feet_touching  # noqa: E402
from manway.sim.loop import FallMonitor, LoopResult, Stop, simulate  # noqa: E402
from manway.sim.plant import MuJoCoPlant, PlantConfig  # noqa: E402
from manway.sim.render import Recorder  # noqa: E402
from manway.sim.run_log import RunLog  # noqa: E402
from manway.sim.sensing import SensingConfig, make_sensing  # noqa: E402
from manway.sim.tick_records import TickRecords  # noqa: E402
from manway.types import Observation  # noqa: E402
from manway.validation import choice, in_range, integer  # noqa: E402
from manway.world import ColumnConfig, TrayConfig, robot_body_ids  # noqa: E402

__all__ = [
    "TrayAboveClearance",
    "WalkConfig",
    "WalkLog",
    "open_column",
    "run_walk",
    "start_q",
    "walk_metrics",
]

#: The longest walk a file may ask for, s (the scene is sized from speed x duration).
_MAX_DURATION_S = 600.0
#: The control period: a walk lasts at least one tick, s.
_TICK_S = PlantConfig().control_dt_s


@dataclass(frozen=True)
class WalkConfig:
    """gait: "trot" or "crawl"; vx_mps, vy_mps (body frame), wz_radps; duration_s of simulation.
    The walk happens on a tray without a manway (the robot would walk into it).

    tray: the tray the robot walks on, 0 (the top tray, nothing above) or 1 (the second of three
    solid trays, under the top one: ``column.spacing_m`` - ``thickness_m`` = 0.438 m of room).
    The arm's pose is ``controller.arm_pose`` ("stowed", or "low" to fit under a tray); the
    robot starts standing with its arm there.
    """

    RENAMED: ClassVar[dict[str, str]] = {
        "vx": "vx_mps",
        "vy": "vy_mps",
        "wz": "wz_radps",
        "seconds": "duration_s",
    }

    experiment: str = "walk"
    gait: str = "trot"
    vx_mps: float = 0.3
    vy_mps: float = 0.0
    wz_radps: float = 0.0
    duration_s: float = 10.0
    tray: int = 0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        choice("experiment", self.experiment, ("walk",))
        choice("walk.gait", self.gait, ("trot", "crawl"))
        # The gait's own limits: a command beyond them would be clipped, not walked.
        crawl = self.controller.crawl
        gait = self.controller.trot if self.gait == "trot" else crawl
        v, w = gait.max_speed_mps, gait.max_yaw_rate_radps
        if self.gait == "crawl":
            w = turn_rate_limit_radps(crawl, LegGeometry())
        # The trot's planar limit is a disc, the crawl's an ellipse (slower sideways).
        lateral = crawl.max_lateral_speed_mps if self.gait == "crawl" else v
        in_range("walk.vx_mps", self.vx_mps, -v, v, f"m/s (the {self.gait}'s limit)")
        in_range("walk.vy_mps", self.vy_mps, -lateral, lateral, f"m/s (the {self.gait}'s limit)")
        # (a relative 1e-9 over it is rounding, not a faster command)
        if ellipse_scale(self.vx_mps, self.vy_mps, v, lateral) < 1.0 - 1e-9:
            raise ConfigError(
                f"walk.vx_mps, walk.vy_mps ({self.vx_mps}, {self.vy_mps}) m/s exceed the "
                f"{self.gait}'s speed limit ({v:.4g} m/s forward, {lateral:.4g} m/s sideways, "
                "an ellipse between)"
            )
        in_range("walk.wz_radps", self.wz_radps, -w, w, f"rad/s (the {self.gait}'s limit)")
        in_range("walk.duration_s", self.duration_s, _TICK_S, _MAX_DURATION_S, "s")
        if integer("walk.tray", self.tray) not in (0, 1):
            raise ConfigError(f"walk.tray must be 0 or 1. Got {self.tray!r}")


def open_column(reach_m: float = 2.0, trays: int = 2) -> ColumnConfig:
    """A column of ``trays`` solid trays (no manway), wide enough to walk ``reach_m`` metres
    from the start in any direction (and 0.5 m more for the body)."""
    return ColumnConfig(
        trays=tuple(TrayConfig(manway=None) for _ in range(trays)),
        column_center_m=(0.0, 0.0),
        column_radius_m=max(reach_m, 0.5) + 0.8,
        wall=False,  # nothing reaches it, and its collision checks cost a third of a step
    )


def start_q(robot: RobotModel, column: ColumnConfig, tray: int, arm_pose: str) -> np.ndarray:
    """The robot standing (Pinocchio q) at the column's start pose on ``tray``, its arm in
    ``arm_pose``: the ``standing`` keyframe moved down to the tray's surface."""
    q = robot.standing_q.copy()
    yaw = column.start_yaw_rad
    q[0:3] = (*column.start_xy_m, q[2] + column.tray_top_z(tray))
    q[3:7] = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
    q[robot.actuated_q_index[len(LEG_JOINTS) :]] = arm_pose_q(arm_pose)
    return q


class TrayAboveClearance:
    """Scorer (ground truth): the least distance, over the run, from the robot's collision
    geoms to the underside of the tray above the one it walks on, and the ticks on which any
    robot geom touches that tray.

    Each geom's highest point is exact for MuJoCo's primitives (sphere: z + r; capsule, axis
    a: z + |a_z| h + r; cylinder: z + |a_z| h + r sqrt(1 - a_z^2); box: z + sum_i |R_zi| s_i)
    and its bounding sphere otherwise; the tray above is taken as a flat plate at
    ``underside_z_m`` over the whole column (its manway, if it has one, counts as plate: under
    the hole the figure is the clearance the robot would have there), so the clearance is the
    underside's height minus the highest point. Negative: the robot pierces the plate.

    Attributes:
        geom_ids: the robot's collision geoms; tray_geom_ids: the plates of the tray above.
        min_clearance_m, contact_ticks: the run's figures so far.
    """

    def __init__(self, plant: MuJoCoPlant, tray: int) -> None:
        m = plant.model
        column = plant.column
        if not 1 <= tray < len(column.trays):
            raise GeometryError(f"tray {tray} has no tray above it in this column")
        self.underside_z_m = column.tray_top_z(tray - 1) - column.thickness_m
        bodies = robot_body_ids(m)
        geoms = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] in bodies and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]
        self.geom_ids = np.array(geoms)
        self._type = m.geom_type[self.geom_ids]
        self._size = m.geom_size[self.geom_ids]
        self._rbound = m.geom_rbound[self.geom_ids]
        prefix = f"tray{tray - 1}_"
        self.tray_geom_ids = {g for g in range(m.ngeom) if m.geom(g).name.startswith(prefix)}
        self.min_clearance_m = math.inf
        self.contact_ticks = 0
        self._observe(plant)

    def highest_points_z(self, data: mujoco.MjData) -> np.ndarray:
        """The highest point (world z, m) of each of the robot's collision geoms."""
        z = data.geom_xpos[self.geom_ids, 2]
        rz = data.geom_xmat[self.geom_ids, 6:9]  # the world z row of each geom's rotation
        az = np.abs(rz[:, 2])
        r, h = self._size[:, 0], self._size[:, 1]
        top = z + self._rbound
        t = self._type
        top = np.where(t == mujoco.mjtGeom.mjGEOM_SPHERE, z + r, top)
        top = np.where(t == mujoco.mjtGeom.mjGEOM_CAPSULE, z + az * h + r, top)
        cylinder = z + az * h + r * np.sqrt(np.maximum(0.0, 1.0 - az**2))
        top = np.where(t == mujoco.mjtGeom.mjGEOM_CYLINDER, cylinder, top)
        box = z + np.sum(np.abs(rz) * self._size, axis=1)
        return np.where(t == mujoco.mjtGeom.mjGEOM_BOX, box, top)

    def clearance_m(self, data: mujoco.MjData) -> float:
        """The underside of the tray above minus the robot's highest point, m."""
        return float(self.underside_z_m - np.max(self.highest_points_z(data)))

    def _observe(self, plant: MuJoCoPlant) -> None:
        d = plant.data
        self.min_clearance_m = min(self.min_clearance_m, self.clearance_m(d))
        touching = self.tray_geom_ids
        if any(
            d.contact[i].geom1 in touching or d.contact[i].geom2 in touching for i in range(d.ncon)
        ):
            self.contact_ticks += 1

    def before_step(
        self, tick: int, observation: Observation, info: TickInfo, plant: MuJoCoPlant
    ) -> None:
        return None

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        self._observe(plant)
        return None

    def metrics(self) -> dict[str, Any]:
        """``min_clearance_to_tray_above_m`` and ``tray_above_contact_ticks``."""
        return {
            "min_clearance_to_tray_above_m": self.min_clearance_m,
            "tray_above_contact_ticks": self.contact_ticks,
        }


def walk_metrics(log: WalkLog, loop: LoopResult, settle_s: float = 1.0) -> dict[str, Any]:
    """fell, mean body-frame velocity after ``settle_s``, QP failures, tick timings, real-time
    factor."""
    a = log.arrays()
    t = a["t"]
    keep = t >= min(settle_s, t[-1] * 0.5)
    v_body = []
    for q, v in zip(a["q"][keep], a["v"][keep], strict=True):
        r = base_rotation(q)
        yaw = yaw_of(q)
        c, s = np.cos(yaw), np.sin(yaw)
        v_world = r @ v[0:3]
        # Velocity in the heading (yaw-only) frame, the frame the command is given in.
        v_body.append(
            (c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], (r @ v[3:6])[2])
        )
    sim_s = float(t[-1] - t[0]) + 1e-3
    return {
        # A walk has no goal: it succeeds when the robot did not fall.
        "success": not loop.fell,
        "failure_reason": {"code": "fell", "detail": f"fell ({loop.fall_reason})"}
        if loop.fell
        else None,
        "fell": bool(loop.fell),
        "fall_reason": loop.fall_reason,
        "mean_velocity_body": np.mean(v_body, axis=0).tolist(),
        "qp_failures": int(np.sum(~a["wbc_ok"])),
        **deadline_metrics(loop.tick_s),
        "wbc_tick_p99_ms": float(np.percentile(1e3 * a["wbc_s"], 99)),
        "real_time_factor": sim_s / loop.wall_s,
        "sim_duration_s": sim_s,
        "wall_time_s": loop.wall_s,
        "torque_clipped_ticks": log.torque_clipped_ticks,
        **(log.estimation.metrics(_TICK_S) if log.estimation is not None else {}),
        **(log.clearance.metrics() if log.clearance is not None else {}),
    }


def plot_walk(log: WalkLog, config: WalkConfig, path: Path) -> None:
    """Base velocity (heading frame) against the command, and foot contacts over time."""
    a = log.arrays()
    t = a["t"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    v_world = np.einsum("nij,nj->ni", np.array([base_rotation(q) for q in a["q"]]), a["v"][:, :3])
    axes[0].plot(t, v_world[:, 0], label="vx world")
    axes[0].plot(t, v_world[:, 1], label="vy world")
    axes[0].plot(t, a["v"][:, 5], label="yaw rate")
    axes[0].plot(t, a["command"][:, 1], "k--", lw=0.8, label="vx command (body)")
    axes[0].set_ylabel("m/s, rad/s")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{config.gait}: vx={config.vx_mps} vy={config.vy_mps} wz={config.wz_radps}")
    for i in range(len(FEET)):
        on = a["actual_contact"][:, i]
        axes[1].fill_between(t, i + 0.05, i + 0.45, where=on, step="post", color="C0")
        planned = a["planned_contact"][:, i]
        axes[1].fill_between(t, i + 0.55, i + 0.95, where=planned, step="post", color="C1")
    axes[1].set_yticks(np.arange(4) + 0.5, FEET)
    axes[1].set_xlabel("t (s)")
    axes[1].set_title("foot contact: measured (blue, lower) / planned (orange, upper)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


class WalkLog:
    """The loop's hook for a walk: per-tick records of the simulated robot (ground truth) and
    of what the controller decided."""

    def __init__(self, robot: RobotModel, capacity: int = 4096) -> None:
        self.robot = robot
        #: One row per tick, in columns preallocated for the walk (gait and phase as text).
        self.records = TickRecords(
            {
                "t": ((), float),
                "q": ((robot.nq,), float),
                "v": ((robot.nv,), float),
                "command": ((4,), float),
                "gait": ((), "U16"),
                "phase": ((), "U32"),
                "planned_contact": ((4,), bool),
                "actual_contact": ((4,), bool),
                "foot_position": ((4, 3), float),
                "wbc_ok": ((), bool),
                "tau": ((robot.nv - 6,), float),  # the actuated joints
                "tick_s": ((), float),
                "wbc_s": ((), float),
            },
            capacity,
        )
        #: Ticks on which the plant or the integrator clipped a torque to its limit.
        self.torque_clipped_ticks = {"plant": 0, "integrator": 0}
        #: How well the robot knew its state, and the replay (set by :func:`simulate_walk`).
        self.estimation: EstimationScorer | None = None
        self.replay: RunLog | None = None
        #: Clearance to the tray above (set by :func:`simulate_walk` on a lower tray).
        self.clearance: TrayAboveClearance | None = None
        self.touchdowns: list[TouchdownRecord] = []

    def before_step(
        self, tick: int, observation: Observation, info: TickInfo, plant: MuJoCoPlant
    ) -> None:
        truth, c, ref = plant.state(), info.command, info.reference
        self.records.append(
            t=truth.t,
            q=truth.q,
            v=truth.v,
            command=(c.height, c.vx, c.vy, c.wz),
            gait=ref.gait,
            phase=ref.phase,
            planned_contact=ref.in_contact,
            actual_contact=feet_touching(plant),
            foot_position=self.robot.foot_positions(truth.q),
            wbc_ok=info.wbc.ok,
            tau=info.wbc.tau,
            tick_s=info.tick_s,
            wbc_s=info.wbc_s,
        )

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        return None

    def arrays(self) -> dict[str, np.ndarray]:
        """Every per-tick record as an array (strings as unicode arrays)."""
        return self.records.arrays()


def simulate_walk(
    config: WalkConfig,
    recorder_path: Path | None = None,
    plant: MuJoCoPlant | None = None,
    h_gait: Callable[[np.ndarray], float | np.ndarray] | None = None,
) -> tuple[WalkLog, LoopResult]:
    """Walk ``config``'s command on an open tray (or on ``plant``, already reset on
    ``config.tray``). ``h_gait`` (the selector's input as a function of the base's x, y)
    replaces the gait's constant one: a gait switch where it changes sign."""
    robot = RobotModel()
    if plant is None:
        reach = math.hypot(config.vx_mps, config.vy_mps) * config.duration_s
        plant = MuJoCoPlant(column=open_column(reach, trays=2 if config.tray == 0 else 3))
        if config.tray == 0 and config.controller.arm_pose == "stowed":
            plant.reset()
        else:
            plant.reset(q=start_q(robot, plant.column, config.tray, config.controller.arm_pose))
    tray_z = plant.column.tray_top_z(config.tray)
    command = Command(
        height=STANDING_HEIGHT_M, vx=config.vx_mps, vy=config.vy_mps, wz=config.wz_radps
    )
    # The selector's input: positive keeps the trot, negative asks for the crawl.
    constant = 1.0 if config.gait == "trot" else -1.0
    policy = WalkingPolicy(
        Controller(robot, config.controller),
        ConstantCommand(command),
        constant if h_gait is None else h_gait,
    )
    ticks = max(1, int(round(config.duration_s / plant.config.control_dt_s)))
    log = WalkLog(robot, ticks)
    # An open tray has no manway to fix the position on: odometry alone.
    sensing = make_sensing(config.sensing, plant, tray_z_m=tray_z, robot=robot)
    log.estimation = EstimationScorer(sensing, ticks)
    log.replay = RunLog(plant, ticks)
    if config.tray > 0:
        log.clearance = TrayAboveClearance(plant, config.tray)
    scorers = (log.clearance,) if log.clearance is not None else ()
    clipped = plant.clipped_ticks
    recorder = (
        Recorder(plant.model, recorder_path, fps=config.output.fps) if recorder_path else None
    )
    try:
        loop = simulate(
            plant,
            policy,
            sensing,
            ticks,
            hooks=(FallMonitor(ground_z_m=tray_z), log, log.estimation, log.replay, *scorers),
            recorder=recorder,
        )
    finally:
        if recorder is not None:
            recorder.close()
    log.touchdowns = policy.controller.locomotion.touchdowns
    log.torque_clipped_ticks = {
        "plant": plant.clipped_ticks - clipped,
        "integrator": policy.controller.impedance.clipped_ticks,
    }
    return log, loop


def run_walk(config: WalkConfig, out_dir: Path | None = None, progress: bool = False) -> RunResult:
    """Simulate; with ``out_dir``, write walk.png and run.mp4."""
    video = out_dir / "run.mp4" if out_dir is not None and config.output.video else None
    log, loop = simulate_walk(config, video)
    metrics = walk_metrics(log, loop)
    metrics["command"] = [config.vx_mps, config.vy_mps, config.wz_radps]
    metrics["gait"] = config.gait
    figures: tuple[Path, ...] = ()
    if out_dir is not None:
        plot_walk(log, config, out_dir / "walk.png")
        figures = (out_dir / "walk.png",)
        if log.estimation is not None:
            log.estimation.plot(out_dir / "estimation.png")
            figures += (out_dir / "estimation.png",)
        if log.replay is not None:
            log.replay.save(out_dir, touchdowns=log.touchdowns, experiment="walk")
    failure = metrics["failure_reason"]
    reason = "" if failure is None else f"{failure['code']}: {failure['detail']}"
    return RunResult("walk", metrics["success"], metrics, figures, video, reason, (log, loop))
