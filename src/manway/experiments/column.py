"""The column mission (``experiment = "column"``): down through manway after manway, inspecting
each tray reached, and back up to the top tray (docs/column.md).

The column's trays are stacked ``spacing_m`` apart, each with its own manway, each manway
offset from the one above: the robot walks across every tray it reaches to find the next way
down. On the top tray it walks to the top manway (experiment 2), gathers and descends
(experiment 1). On each tray below, down to the ``descents``-th, it walks to the tray's
inspection points and takes an image at each with its body camera, then walks to the next
manway and goes down again. From the deepest tray it walks back to where the up plan through
the manway above starts, gathers and climbs, tray after tray, and on the top tray it walks
back to where it started.

Every walk is an approach (:mod:`manway.experiments.approach`) resumed where the robot
observes itself, under the CBF filter of the manway of the tray it walks on; every
transition is the plan library's plan for the column's spacing (the one made under a tray
above below the top), placed rigidly at its manway. The mission state machine
(:data:`~manway.mission.COLUMN_MISSION`, docs/mission.md) runs the stages with the main job's
recoveries; one sensing estimate, one replay and one video span the mission, and the fix is
matched to the manway of the tray the robot walks on.

Everything the file sets is checked before anything runs: a manway that is not the plans'
size, a plan that would land a foot in the manway of the tray below or leave the column, an
inspection point in a manway or out of reach, a walk's goal in its manway: each is a
:class:`~manway.errors.ConfigError` naming the tray.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from manway.errors import ConfigError
from manway.experiments.approach import ApproachConfig
from manway.experiments.descent import (
    WALL_CLEARANCE_M,
    DescentConfig,
    GatherConfig,
    MainJob,
    MissionConfig,
    StateTimeoutsConfig,
    ascent_plan,
    descent_plan,
)
from manway.experiments.result import RunResult, failure
from manway.experiments.specs import ManwayConfig, StartConfig
from manway.experiments.transition import TransitionRunConfig, track_ticks
from manway.experiments.walk import start_q
from manway.geometry import TRAY_SPACING_M, Manway
from manway.mission import (
    ARRIVED,
    CLIMBED,
    FAILED,
    LANDED,
    TIMEOUT,
    Outcome,
)
from manway.mission.column import COLUMN_MISSION, INSPECTED
from manway.robot import RobotModel, yaw_of
from manway.robot.conventions import wrap_angle
from manway.sim.ground_truth import SceneTruth
from manway.sim.plant import MuJoCoPlant, PlantConfig
from manway.sim.render import Recorder, render_png
from manway.sim.run_log import RunLog
from manway.transition.plan_file import TransitionPlan
from manway.validation import finite, integer, positive
from manway.world import (
    INSPECTION_CAMERA,
    INSPECTION_CAMERA_YAW_RAD,
    ColumnConfig,
    TrayConfig,
    WeirConfig,
)

__all__ = [
    "ColumnMissionConfig",
    "ColumnStatesConfig",
    "ColumnTimeoutsConfig",
    "ColumnTrayConfig",
    "InspectionConfig",
    "InspectionPointConfig",
    "column_legs",
    "run_column",
]

_TICK_S = PlantConfig().control_dt_s
#: A foot of a plan's end pose must stand this far outside the manway of the tray it stands
#: on, m (the re-planner's own margin for the walking feet).
_FOOT_MANWAY_MARGIN_M = 0.05
#: A transition's base must pass this far from a weir of the tray it leaves or lands on, m:
#: the plans know nothing of weirs, and the robot reaches 0.4 m ahead of its base (the roller
#: set down past the manway's far edge, the front legs reaching down), with a margin.
_WEIR_CLEARANCE_M = 0.5
#: The names an inspection point may have: its image's file name is built from it.
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class InspectionPointConfig:
    """One inspection point: name (its image is ``tray<k>_<name>.png``), where the base stands
    (position_m, world x y, m) and which way the body camera looks there (yaw_rad, world; the
    base turns :data:`~manway.world.INSPECTION_CAMERA_YAW_RAD` less)."""

    RENAMED: ClassVar[dict[str, str]] = {"position": "position_m", "yaw": "yaw_rad"}

    name: str = ""
    position_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ConfigError(
                f"inspection point name must be letters, digits, '_' or '-' (it names the "
                f"image file). Got {self.name!r}"
            )
        finite("inspection point yaw_rad", self.yaw_rad)


@dataclass(frozen=True)
class ColumnTrayConfig:
    """One tray of the column file: its manway (none: a solid tray), its outlet weir (none:
    no weir) and its inspection points (the mission inspects every tray it descends to)."""

    manway: ManwayConfig | None = None
    weir: WeirConfig | None = None
    inspect: tuple[InspectionPointConfig, ...] = ()

    def __post_init__(self) -> None:
        names = [p.name for p in self.inspect]
        if len(set(names)) != len(names):
            raise ConfigError(f"inspection point names repeat on a tray: {names}")


def _default_trays() -> tuple[ColumnTrayConfig, ...]:
    """Four trays, each manway offset from the one above by 0.8-1.0 m across the column, so
    that every tray reached is walked across; trays 1 and 2 have inspection points along
    their weirs; tray 3 is solid."""
    weir_1 = WeirConfig(offset_m=1.0, direction_yaw_rad=math.pi / 2)
    weir_2 = WeirConfig(offset_m=1.0, direction_yaw_rad=math.pi / 2)
    return (
        ColumnTrayConfig(manway=ManwayConfig(center_m=(0.5, 0.0))),
        ColumnTrayConfig(
            manway=ManwayConfig(center_m=(0.5, -0.7), yaw_rad=math.pi / 2),
            weir=weir_1,
            inspect=(
                InspectionPointConfig("weir_west", (0.1, 0.45), math.pi / 2),
                InspectionPointConfig("weir_east", (0.9, 0.45), math.pi / 2),
            ),
        ),
        ColumnTrayConfig(
            manway=ManwayConfig(center_m=(1.2, 0.0), yaw_rad=math.pi),
            weir=weir_2,
            inspect=(InspectionPointConfig("weir_north", (0.5, 0.45), math.pi / 2),),
        ),
        ColumnTrayConfig(),
    )


@dataclass(frozen=True)
class ColumnTimeoutsConfig(StateTimeoutsConfig):
    """``[mission.timeout_s]``: the main job's states' timeouts and the column's own, simulated
    s: ``inspect`` (all of a tray's points), ``walk_to_next`` and ``return_to_start`` (one
    walk each)."""

    inspect: float = 200.0
    walk_to_next: float = 100.0
    return_to_start: float = 100.0


@dataclass(frozen=True)
class ColumnStatesConfig(MissionConfig):
    """``[mission]``: the main job's attempts and limits (their budgets span the whole mission:
    ``approach_attempts`` counts every walk's attempts together, less one per walk), and every
    state's timeout."""

    timeout_s: ColumnTimeoutsConfig = field(default_factory=ColumnTimeoutsConfig)


@dataclass(frozen=True)
class InspectionConfig:
    """The inspection images: width_px and height_px of each, and how long the robot stands at
    rest at a point before the image is taken (settle_s, s)."""

    width_px: int = 640
    height_px: int = 480

    def __post_init__(self) -> None:
        integer("inspection.width_px", self.width_px, minimum=16)
        integer("inspection.height_px", self.height_px, minimum=16)


@dataclass(frozen=True)
class ColumnMissionConfig:
    """experiments/column.toml.

    spacing_m: the trays' spacing (the plan library's plan for it is used, solved once and
    cached if it is not shipped); column_center_m, column_radius_m: the column's axis and inner
    radius; trays: top first (``[[trays]]``); descents: how many manways the robot goes down
    through (trays 0..descents each need a manway, and a tray below the deepest one);
    start: the robot's start on the top tray (and where it returns). ``[walk]``: every walk's
    gaits, safety layer, controller and sensing (an approach experiment's keys; its manway,
    tray and goal are the mission's, per walk); ``[gather]``, ``[descent]``, ``[ascent]``:
    as the main job's; ``[mission]``: attempts and timeouts; ``[inspection]``: the images.
    """

    experiment: str = "column"
    spacing_m: float = TRAY_SPACING_M
    column_center_m: tuple[float, float] = (0.5, 0.0)
    column_radius_m: float = 1.6
    trays: tuple[ColumnTrayConfig, ...] = field(default_factory=_default_trays)
    descents: int = 2
    start: StartConfig = field(default_factory=StartConfig)
    walk: ApproachConfig = field(default_factory=ApproachConfig)
    gather: GatherConfig = field(default_factory=GatherConfig)
    descent: TransitionRunConfig = field(default_factory=TransitionRunConfig)
    ascent: TransitionRunConfig = field(default_factory=lambda: TransitionRunConfig(direction="up"))
    mission: ColumnStatesConfig = field(default_factory=ColumnStatesConfig)
    inspection: InspectionConfig = field(default_factory=InspectionConfig)

    def __post_init__(self) -> None:
        if self.experiment != "column":
            raise ConfigError(f"experiment must be 'column'. Got {self.experiment!r}")
        positive("spacing_m", self.spacing_m)
        positive("column_radius_m", self.column_radius_m)
        integer("descents", self.descents, minimum=1)
        if len(self.trays) < self.descents + 2:
            raise ConfigError(
                f"descents = {self.descents} needs {self.descents + 2} trays (the deepest one "
                f"visited has a manway, and a tray below it). Got {len(self.trays)}"
            )
        for k in range(self.descents + 1):
            if self.trays[k].manway is None:
                raise ConfigError(
                    f"trays[{k}] has no manway: the mission walks on trays 0..{self.descents} "
                    f"under the CBF filter of each one's manway, and goes down through trays "
                    f"0..{self.descents - 1}"
                )
        walk = DescentConfig().approach
        for name in ("manway", "start", "mission", "tray"):
            if getattr(self.walk, name) != getattr(walk, name):
                raise ConfigError(
                    f"walk.{name} is the mission's, per walk: set trays[k].manway, start and "
                    f"the inspection points instead"
                )
        if self.walk.controller.arm_pose != "stowed":
            raise ConfigError(
                "walk.controller.arm_pose is the mission's: stowed on the top tray, low under "
                "a tray above"
            )
        if self.ascent.tracking.settle_s != TransitionRunConfig().tracking.settle_s:
            raise ConfigError("ascent.tracking.settle_s is the gather's: set gather.settle_s")
        # Every walk and plan, checked now: a column where no plan fits is refused on load.
        column_legs(self)

    def column(self) -> ColumnConfig:
        """The scene's column."""
        trays = tuple(
            TrayConfig(manway=None if t.manway is None else t.manway.manway(), weir=t.weir)
            for t in self.trays
        )
        return ColumnConfig(
            trays=trays,
            spacing_m=self.spacing_m,
            column_center_m=self.column_center_m,
            column_radius_m=self.column_radius_m,
            wall=False,
            start_xy_m=self.start.position_m,
            start_yaw_rad=self.start.yaw_rad,
        )


@dataclass(frozen=True)
class _Leg:
    """A walk's main-job config (its approach on its tray, by its manway, to its goal) and the
    plan the gather after it re-places the feet for (None: no gather follows)."""

    config: DescentConfig
    plan: TransitionPlan | None


@dataclass(frozen=True)
class ColumnLegs:
    """Every walk and plan of the mission, made and checked before it runs.

    down[k]: on tray k, to manway k's edge, then the down plan through it (k < descents);
    up[k]: on tray k, to where the up plan through manway k - 1 starts, and that plan
    (1 <= k <= descents; up[0] is unused); home: on the top tray back to the start;
    inspect[k]: the walks to tray k's inspection points, in order (1 <= k <= descents).
    """

    down: tuple[_Leg, ...]
    up: tuple[_Leg | None, ...]
    home: _Leg
    inspect: tuple[tuple[tuple[InspectionPointConfig, _Leg], ...], ...]


def _walk_config(
    config: ColumnMissionConfig,
    tray: int,
    goal_xy: np.ndarray | None,
    goal_yaw: float | None,
    what: str,
    start: StartConfig | None = None,
) -> DescentConfig:
    """The main-job config of one walk on ``tray``, by its manway, to the goal (world; None:
    the approach's own goal on the manway's edge). ``start``: the mission's start, for its
    first walk; every other walk resumes where the robot observes itself, and its config
    holds the approach's default start by that manway (which nothing runs from).
    ConfigError names ``what``."""
    spec = config.trays[tray].manway
    assert spec is not None
    manway = spec.manway()
    walk = config.walk
    # The first walk, from the start, is the paper's approach. Every other one ends at a goal
    # the mission names, often far from the manway, where h_gait would trot: it turns and
    # steps onto the goal on the crawl (a trot there swayed 10 cm about an inspection point
    # and bounced 4-5 cm, to 0.9 cm under the tray above; with other physics the arm
    # touched that tray).
    mission = walk.mission if start is not None else replace(walk.mission, crawl_from="turn")
    if start is None:
        x, y = manway.to_world(np.array([-0.5 * manway.size_x - 0.3, 0.0]))
        start = StartConfig((float(x), float(y)), manway.yaw)
    if goal_xy is not None and goal_yaw is not None:
        local = manway.to_local(goal_xy)
        point = (float(local[0]), float(local[1]))
        mission = replace(
            mission,
            goal_m=point,
            intermediate_m=point,
            goal_yaw_rad=wrap_angle(goal_yaw - manway.yaw),
        )
        reach = float(np.linalg.norm(goal_xy - np.asarray(config.column_center_m)))
        if reach > config.column_radius_m - WALL_CLEARANCE_M:
            raise ConfigError(
                f"{what}: ({goal_xy[0]:.3f}, {goal_xy[1]:.3f}) is {reach:.3f} m from the "
                f"column's axis, more than column_radius_m - {WALL_CLEARANCE_M} m: the robot "
                f"does not fit there"
            )
    controller = replace(walk.controller, arm_pose="stowed" if tray == 0 else "low")
    try:
        approach = replace(
            walk,
            tray=tray,
            manway=spec,
            start=start,
            mission=mission,
            controller=controller,
        )
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None
    return DescentConfig(
        approach=approach,
        gather=config.gather,
        descent=config.descent,
        ascent=config.ascent,
        mission=config.mission,
    )


def _check_landing(config: ColumnMissionConfig, plan: TransitionPlan, tray: int) -> None:
    """The plan's last pose stands on tray ``tray`` inside the column, no foot in or near that
    tray's manway."""
    robot = RobotModel()
    feet = robot.foot_positions(plan.q[-1])[:, :2]
    centre = np.asarray(config.column_center_m)
    spec = config.trays[tray].manway
    for foot, xy in zip(("FL", "FR", "RL", "RR"), feet, strict=True):
        if np.linalg.norm(xy - centre) > config.column_radius_m - 0.05:
            raise ConfigError(
                f"trays[{tray - 1}].manway: the plan through it lands the {foot} foot at "
                f"({xy[0]:.3f}, {xy[1]:.3f}), outside the column: no plan fits there"
            )
        if spec is not None and spec.manway().contains(xy, margin=_FOOT_MANWAY_MARGIN_M):
            raise ConfigError(
                f"trays[{tray}].manway (center_m={spec.center_m}) lies where the plan through "
                f"trays[{tray - 1}].manway lands the {foot} foot ({xy[0]:.3f}, {xy[1]:.3f}): "
                f"no plan fits; move one of the two manways"
            )


def _check_weirs(config: ColumnMissionConfig, plan: TransitionPlan, manway_tray: int) -> None:
    """No weir of the tray the plan leaves or lands on within :data:`_WEIR_CLEARANCE_M` of the
    plan's base path (the weir's chord taken as the whole line: a conservative test)."""
    centre = np.asarray(config.column_center_m)
    for k in (manway_tray, manway_tray + 1):
        weir = config.trays[k].weir
        if weir is None:
            continue
        normal = np.array([math.cos(weir.direction_yaw_rad), math.sin(weir.direction_yaw_rad)])
        distance = float(np.min(np.abs((plan.q[:, :2] - centre) @ normal - weir.offset_m)))
        if distance < _WEIR_CLEARANCE_M:
            raise ConfigError(
                f"trays[{k}].weir stands {distance:.3f} m from the base path of the plan through "
                f"trays[{manway_tray}].manway (at least {_WEIR_CLEARANCE_M} m: the plans know "
                f"nothing of weirs): no plan fits; move the weir or the manway"
            )


@functools.lru_cache(maxsize=8)
def column_legs(config: ColumnMissionConfig) -> ColumnLegs:
    """Every walk and plan of the mission, checked (ConfigError before anything runs); made
    once per config (the file's check on load and the run share them)."""
    spacing = config.spacing_m
    down: list[_Leg] = []
    up: list[_Leg | None] = [None]
    for k in range(config.descents):
        leg = _walk_config(
            config,
            k,
            None,
            None,
            f"the walk to trays[{k}]'s manway",
            config.start if k == 0 else None,
        )
        try:
            plan = descent_plan(leg, spacing)
            back = ascent_plan(leg, plan, spacing)
        except ConfigError as exc:
            raise ConfigError(f"trays[{k}].manway: {exc}") from None
        _check_landing(config, plan, k + 1)
        _check_weirs(config, plan, k)
        down.append(_Leg(leg, plan))
        up.append(
            _Leg(
                _walk_config(
                    config,
                    k + 1,
                    back.q[0, :2],
                    yaw_of(back.q[0]),
                    f"the walk on trays[{k + 1}] to the up plan through trays[{k}].manway",
                ),
                back,
            )
        )
    top_up = up[1]
    assert top_up is not None and top_up.plan is not None
    home = _Leg(
        _walk_config(
            config,
            0,
            np.asarray(config.start.position_m, dtype=float),
            config.start.yaw_rad,
            "the walk back to start",
        ),
        None,
    )
    inspect: list[tuple[tuple[InspectionPointConfig, _Leg], ...]] = [()]
    for k in range(1, config.descents + 1):
        walks = []
        for point in config.trays[k].inspect:
            walks.append(
                (
                    point,
                    _Leg(
                        _walk_config(
                            config,
                            k,
                            np.asarray(point.position_m, dtype=float),
                            # The camera looks left of the heading: the base turns that
                            # much less.
                            point.yaw_rad - INSPECTION_CAMERA_YAW_RAD,
                            f"trays[{k}].inspect {point.name!r}",
                        ),
                        None,
                    ),
                )
            )
        inspect.append(tuple(walks))
    return ColumnLegs(tuple(down), tuple(up), home, tuple(inspect))


class _ColumnJob(MainJob):
    """The column mission's stages on one plant, as the mission machine's handlers. It runs the
    main job's handlers leg by leg (:meth:`_use` points them at a walk's config, its manway and
    the plan its gather is for) and adds the column's own: inspect, walk_to_next,
    return_to_start. :attr:`records` holds every stage run, in order, with its tray."""

    def __init__(
        self,
        config: ColumnMissionConfig,
        legs: ColumnLegs,
        plant: MuJoCoPlant,
        recorder: Recorder | None,
        log: RunLog,
        progress: bool,
        image_dir: Path | None,
    ) -> None:
        first = legs.down[0]
        assert first.plan is not None
        super().__init__(
            first.config,
            plant,
            SceneTruth(plant, plant.column, 0),
            first.plan,
            None,
            recorder,
            log,
            progress,
        )
        self.column_config, self.legs, self.image_dir = config, legs, image_dir
        #: The tray the robot stands on, and whether it has been down to the deepest one.
        self.tray = 0
        self.reached_deepest = False
        #: The state whose handler runs (each record names it).
        self.state = ""
        self.records: list[dict[str, Any]] = []
        #: Per inspection point reached: tray, name, where the base stood, the image's file.
        self.inspections: list[dict[str, Any]] = []
        #: The runs the figures show, by file stem: the last walk to each manway on the way
        #: down (fig8_tray<k>) and each transition (fig6_tray<k>_down / _up, k the manway's).
        self.figure_runs: dict[str, Any] = {}

    # The guards.
    def going_down(self) -> bool:
        """The robot has not yet reached the deepest tray to visit."""
        return not self.reached_deepest

    def on_top(self) -> bool:
        return self.tray == 0

    def _use(self, leg: _Leg) -> None:
        """Point the main job's handlers at ``leg``: its walk, its manway (the filter's and the
        fix's), its tray and the plan its gather re-places the feet for."""
        self.config = leg.config
        if leg.plan is not None:
            self.plan = leg.plan
        self._map(leg.config.approach.manway.manway(), leg.config.approach.tray)

    def _map(self, manway: Manway, tray: int) -> None:
        """From now on the robot navigates by ``manway``, on tray ``tray``: the filter's and
        the fix's."""
        self.manway = manway
        self.tray_z_m = self.plant.column.tray_top_z(tray)
        if self.sensing is not None:
            self.sensing.set_map(self.manway, self.tray_z_m)

    def _keep(self, stage: str, metrics: dict[str, Any]) -> None:
        self.failure = None
        self.records.append(
            {"state": self.state, "stage": stage, "tray": self.tray, "metrics": metrics}
        )
        self.stage = stage

    def _walk_on(self, state: str, leg: _Leg, budget_s: float, figure: bool = False) -> Outcome:
        """The main job's approach as ``state``, to ``leg``'s goal: from where the robot
        observes itself (the first walk: from the mission's start). ``figure``: a walk to a
        manway on the way down, which fig8_tray<k> shows."""
        self.state = state
        self._use(leg)
        outcome = MainJob.approach(self, budget_s, state)
        if outcome.event == ARRIVED and figure:
            self.figure_runs[f"fig8_tray{self.tray}"] = self.stages[state]
        return outcome

    # The handlers.
    def approach(self, budget_s: float, stage: str = "approach") -> Outcome:
        return self._walk_on("approach", self.legs.down[0], budget_s, figure=True)

    def gather(self, budget_s: float) -> Outcome:
        self.state = "gather"
        return super().gather(budget_s)

    def back_off(self, budget_s: float) -> Outcome:
        self.state = "back_off"
        return super().back_off(budget_s)

    def descend(self, budget_s: float) -> Outcome:
        self.state = "descend"
        self.scene = SceneTruth(self.plant, self.plant.column, self.tray)
        outcome = super().descend(budget_s)
        self.figure_runs[f"fig6_tray{self.tray}_down"] = self.stages["descent"]
        if outcome.event == LANDED:
            self.tray += 1
            self.reached_deepest = self.tray >= self.column_config.descents
        return outcome

    def ascend(self, budget_s: float) -> Outcome:
        self.state = "ascend"
        leg = self.legs.up[self.tray]
        assert leg is not None and leg.plan is not None
        self.scene = SceneTruth(self.plant, self.plant.column, self.tray - 1)
        # The climb is by the manway it passes, ahead of the robot the whole way up, and the
        # walk after it is on that manway's tray: the fix matches it from the start (matched
        # to the manway of the tray below, behind the robot, it saw nothing and the estimate's
        # 3 sigma grew past the filter's 5 cm budget in the climb).
        climbed = self.column_config.trays[self.tray - 1].manway
        assert climbed is not None
        self._map(climbed.manway(), self.tray - 1)
        # Every ascent here starts from a gather (the main job's starts where its descent
        # ended, on the plan's first pose): it is blended onto the plan and identifies its own
        # load first, as a descent does.
        outcome = self._track("ascent", leg.plan, self._from_gather(self.config.ascent))
        self.figure_runs[f"fig6_tray{self.tray - 1}_up"] = self.stages["ascent"]
        if outcome.event == CLIMBED:
            self.tray -= 1
        return outcome

    def walk_to_next(self, budget_s: float) -> Outcome:
        if self.going_down():
            return self._walk_on("walk_to_next", self.legs.down[self.tray], budget_s, True)
        up = self.legs.up[self.tray]
        assert up is not None
        return self._walk_on("walk_to_next", up, budget_s)

    def return_to_start(self, budget_s: float) -> Outcome:
        return self._walk_on("return_to_start", self.legs.home, budget_s)

    def inspect(self, budget_s: float) -> Outcome:
        """Walk to each of the tray's points not yet inspected and take its image there, at
        rest; a walk that fails ends the state with its outcome (a re-approach goes on with
        the points left)."""
        end = self.clock() + budget_s
        done = {(i["tray"], i["name"]) for i in self.inspections}
        for point, leg in self.legs.inspect[self.tray]:
            if (self.tray, point.name) in done:
                continue
            outcome = self._walk_on("inspect", leg, max(end - self.clock(), _TICK_S))
            if outcome.event != ARRIVED:
                return outcome
            self.inspections.append(self._capture(point))
        self.state = "inspect"
        return Outcome(INSPECTED, f"{len(self.legs.inspect[self.tray])} points inspected")

    def _capture(self, point: InspectionPointConfig) -> dict[str, Any]:
        """The body camera's image at ``point`` (written under ``image_dir`` when there is
        one), and where the base truly stood when it was taken."""
        spec = self.column_config.inspection
        name = f"tray{self.tray}_{point.name}.png"
        path = None if self.image_dir is None else self.image_dir / name
        model, data = self.plant.model, self.plant.data
        if path is not None:
            image = render_png(model, data, path, INSPECTION_CAMERA, spec.width_px, spec.height_px)
        else:
            import mujoco

            with mujoco.Renderer(model, height=spec.height_px, width=spec.width_px) as r:
                r.update_scene(data, camera=INSPECTION_CAMERA)
                image = r.render()
        q = self.plant.state().q
        goal = np.asarray(point.position_m, dtype=float)
        return {
            "tray": self.tray,
            "name": point.name,
            "t_s": self.clock(),
            "image": None if path is None else str(path.name),
            "image_std": float(np.std(image)),
            "position_m": [float(q[0]), float(q[1])],
            "position_error_m": float(np.linalg.norm(q[:2] - goal)),
            "view_yaw_error_rad": abs(
                wrap_angle(yaw_of(q) + INSPECTION_CAMERA_YAW_RAD - point.yaw_rad)
            ),
        }


#: The stages that walk on a tray by its manway (their safety keys are the walks').
_WALKS = ("approach", "back_off", "inspect", "walk_to_next", "return_to_start")


def _tray_safety(records: list[dict[str, Any]], tray: int) -> dict[str, Any]:
    """Tray ``tray``'s safety figures over every stage run on it: its walks' feet on and over
    its manway and their least h_path, a fall, the least clearance to the tray above (below
    the top) and the transitions' least clearances to the edges of the manways they pass, of
    the body and of the feet."""
    on = [r for r in records if r["tray"] == tray]
    walks = [r["metrics"] for r in on if r["stage"] in _WALKS]
    passes = [r["metrics"] for r in on if r["stage"] in ("descent", "ascent")]

    def least(rows: list[dict[str, Any]], key: str) -> float | None:
        values = [m[key] for m in rows if m.get(key) is not None]
        return min(values) if values else None

    return {
        "stages": len(on),
        "touchdowns_in_manway": sum(int(m.get("touchdowns_in_manway", 0)) for m in walks),
        "feet_into_manway": sum(int(m.get("feet_into_manway", 0)) for m in walks),
        "min_h_path_paper": least(walks, "min_h_path_paper"),
        "min_h_path_enforced": least(walks, "min_h_path_enforced"),
        "min_clearance_to_tray_above_m": least(walks, "min_clearance_to_tray_above_m"),
        "min_clearance_to_manway_edges_m": least(passes, "min_clearance_to_manway_edges_m"),
        "min_foot_clearance_to_manway_edges_m": least(
            passes, "min_foot_clearance_to_manway_edges_m"
        ),
        # Ticks of contact of the world other than the feet's and the roller's (the walks')
        # or than the plan's (the transitions').
        "unplanned_collision_ticks": sum(
            int(r["metrics"].get("unplanned_collision_ticks", 0))
            + int(r["metrics"].get("unplanned_collisions", 0))
            for r in on
        ),
        "fell": any(bool(r["metrics"].get("fell")) for r in on),
    }


def _mission_log(config: ColumnMissionConfig, legs: ColumnLegs, plant: MuJoCoPlant) -> RunLog:
    """One replay for the whole mission, sized for every state's timeout, each walk's attempts
    and every transition's budget."""
    dt = plant.config.control_dt_s
    t = config.mission.timeout_s
    m = config.mission
    walks = 2 * config.descents + 1 + m.approach_attempts + m.gather_attempts
    seconds = walks * max(t.approach, t.walk_to_next, t.return_to_start, t.back_off)
    seconds += config.descents * t.inspect + m.safe_stop_s
    seconds += 2 * config.descents * m.gather_attempts * config.gather.timeout_s
    ticks = int(round(seconds / dt))
    for leg in (*legs.down, *(u for u in legs.up if u is not None)):
        assert leg.plan is not None
        ticks += track_ticks(leg.plan, config.descent, dt)
    return RunLog(plant, ticks)


def run_column(
    config: ColumnMissionConfig,
    out_dir: Path | None = None,
    progress: bool = False,
    plant: MuJoCoPlant | None = None,
) -> RunResult:
    """The column mission, run by :data:`~manway.mission.COLUMN_MISSION`; with ``out_dir``,
    write the inspection images (``inspection/tray<k>_<name>.png``), the side view of the
    column with the path (column.png), fig8 of each tray's walk to its manway
    (fig8_tray<k>.png), fig6 of each transition (fig6_tray<k>_down.png / _up.png),
    estimation.png, replay.npz and run.mp4. ``plant`` (default: the nominal one on the file's
    column) is where it runs: a campaign passes a perturbed one."""
    legs = column_legs(config)
    column = config.column()
    if plant is None:
        plant = MuJoCoPlant(column=column)
    elif abs(plant.column.spacing_m - config.spacing_m) > 1e-9:
        raise ConfigError(
            f"the plant's trays are {plant.column.spacing_m} m apart, the mission's plans are "
            f"for {config.spacing_m} m"
        )
    plant.reset(q=start_q(RobotModel(), plant.column, 0, "stowed"))
    output = config.walk.output
    video = out_dir / "run.mp4" if out_dir is not None and output.video else None
    recorder = None
    if video is not None:
        recorder = Recorder(plant.model, video, fps=output.fps)
    log = _mission_log(config, legs, plant)
    image_dir = None if out_dir is None else out_dir / "inspection"
    job = _ColumnJob(config, legs, plant, recorder, log, progress, image_dir)
    m = config.mission
    record = job.run_table(
        COLUMN_MISSION,
        m.timeout_s.by_state(),
        (m.approach_attempts, m.gather_attempts),
        guards={"going_down": job.going_down, "on_top": job.on_top},
        handlers={
            "inspect": job.inspect,
            "walk_to_next": job.walk_to_next,
            "return_to_start": job.return_to_start,
        },
    )
    planned = sum(len(config.trays[k].inspect) for k in range(1, config.descents + 1))
    trays = {f"tray{k}": _tray_safety(job.records, k) for k in range(config.descents + 1)}
    safety: dict[str, Any] = {
        "touchdowns_in_manway": sum(t["touchdowns_in_manway"] for t in trays.values()),
        "feet_into_manway": sum(t["feet_into_manway"] for t in trays.values()),
        "unplanned_collision_ticks": sum(t["unplanned_collision_ticks"] for t in trays.values()),
        "fell": any(t["fell"] for t in trays.values())
        or bool(job.metrics.get("safe_stop", {}).get("fell")),
    }
    # The least of each clearance over the trays, where a campaign's row reads it.
    for key in (
        "min_h_path_paper",
        "min_h_path_enforced",
        "min_clearance_to_manway_edges_m",
        "min_foot_clearance_to_manway_edges_m",
    ):
        values = [t[key] for t in trays.values() if t[key] is not None]
        safety[key] = min(values) if values else None
    visited = sorted({r["tray"] for r in job.records} | {job.tray})
    metrics: dict[str, Any] = {
        "success": False,
        "failed_stage": "",
        "failure_reason": None,
        "final_state": record.final,
        "final_tray": job.tray,
        "trays_visited": len(visited),
        "descents": sum(
            1 for r in job.records if r["stage"] == "descent" and r["metrics"]["success"]
        ),
        "ascents": sum(
            1 for r in job.records if r["stage"] == "ascent" and r["metrics"]["success"]
        ),
        "inspections_planned": planned,
        "inspections_taken": len(job.inspections),
        "inspections": job.inspections,
        "state_transitions": [change.as_dict() for change in record.changes],
        "recoveries": record.recoveries,
        **safety,
        "per_tray": trays,
        "stages": [
            {"state": r["state"], "stage": r["stage"], "tray": r["tray"], "metrics": r["metrics"]}
            for r in job.records
        ],
        **({"safe_stop": job.metrics["safe_stop"]} if "safe_stop" in job.metrics else {}),
    }
    if job.estimation is not None:
        metrics.update(job.estimation.metrics(_TICK_S))
    # Success: the mission ended in done on the top tray with every inspection taken, and no
    # stage of any attempt put a foot in a manway, collided or fell.
    metrics["success"] = (
        record.final == "done"
        and job.tray == 0
        and len(job.inspections) == planned
        and safety["touchdowns_in_manway"] == 0
        and safety["feet_into_manway"] == 0
        and safety["unplanned_collision_ticks"] == 0
        and not safety["fell"]
    )
    sentence = ""
    if not metrics["success"]:
        reason = job.failure
        if reason is None and record.last_outcome is not None:
            reason = failure(
                TIMEOUT if record.final == "safe_stop" else FAILED, record.last_outcome.detail
            )
        if reason is None:
            reason = failure("unsafe", "a stage put a foot in a manway, collided or fell")
        metrics["failed_stage"] = job.stage
        metrics["failure_reason"] = {
            "code": reason["code"],
            "detail": f"{job.stage}: {reason['detail']}",
        }
        sentence = f"{reason['code']}: {job.stage}: {reason['detail']}"
    figures = _figures(job, out_dir) if out_dir is not None else ()
    return RunResult(
        "column", bool(metrics["success"]), metrics, figures, video, sentence, job.stages
    )


def _figures(job: _ColumnJob, out_dir: Path) -> tuple[Path, ...]:
    """The side and top views of the column with the path, fig8 of each walk to a manway on
    the way down, fig6 of each transition, the estimation figure; and the replay."""
    from manway.experiments.approach_run import save_replay
    from manway.experiments.figures import plot_column_path, plot_fig6, plot_fig8

    figures = [out_dir / "column.png"]
    plot_column_path(job.log, job.plant.column, job.inspections, figures[0])
    robot = RobotModel()
    for stem, run in job.figure_runs.items():
        path = out_dir / f"{stem}.png"
        if stem.startswith("fig8"):
            plot_fig8(run, path)
        else:
            plot_fig6(run, robot, path)
        figures.append(path)
    if job.estimation is not None:
        job.estimation.plot(out_dir / "estimation.png")
        figures.append(out_dir / "estimation.png")
    first = job.stages.get("approach")
    if first is not None:
        save_replay(job.log, first, out_dir, "column")
    return tuple(figures)
