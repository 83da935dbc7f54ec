"""The trot in closed loop over a patch of tray 2 cm higher (a pad) or lower (a pit) than the rest,
where the front right foot lands on its second step: the gaits act on the detected contacts
(:class:`~manway.sim.sensing.IdealSensing`), and the scoring reads the simulator's contacts.

The patch sits at the second touchdown of FR of a 0.2 m/s trot from the origin (measured:
(0.35, -0.125) m), 9 x 10 cm, so that FR's third step leaves it and no other foot reaches it
within the run.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from manway.controller import ConstantCommand, Controller, ControllerConfig, WalkingPolicy
from manway.locomotion import Command
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.robot.facts import FOOT_RADIUS_M
from manway.robot.names import FEET
from manway.sim.ground_truth import feet_touching
from manway.sim.loop import FallMonitor, LoopResult, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import IdealSensing
from manway.types import Observation, RobotState
from manway.world import ColumnConfig, TrayConfig, scene_spec

DURATION_S = 1.8
STEP_M = 0.02
#: The patch: centre (x, y) and half sizes, m.
PATCH_XY_M = (0.345, -0.125)
PATCH_HALF_M = (0.045, 0.05)
FOOT = FEET.index("FR")
COLUMN = ColumnConfig(
    trays=(TrayConfig(manway=None), TrayConfig(manway=None)),
    column_center_m=(0.0, 0.0),
    column_radius_m=3.0,
    start_xy_m=(0.0, 0.0),
)


def _add_box(spec: mujoco.MjSpec, name: str, lo: tuple, hi: tuple) -> None:
    """A static box from corner ``lo`` to ``hi`` (x, y, z), colliding like the trays; its name
    starts with "tray", so the sensing takes it for one."""
    plate = spec.geom("tray0_plate0")
    geom = spec.worldbody.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = [0.5 * (b - a) for a, b in zip(lo, hi, strict=True)]
    geom.pos = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
    geom.contype, geom.conaffinity, geom.solref = plate.contype, plate.conaffinity, plate.solref


def _plant(patch: str) -> tuple[MuJoCoPlant, float]:
    """The column with a pad on the tray, or a slab over it with a pit; and the height of the
    ground the robot starts on."""
    spec = scene_spec(COLUMN)
    top = COLUMN.tray_top_z(0)
    (cx, cy), (hx, hy) = PATCH_XY_M, PATCH_HALF_M
    x0, x1, y0, y1 = cx - hx, cx + hx, cy - hy, cy + hy
    if patch == "higher":
        _add_box(spec, "tray0_pad", (x0, y0, top), (x1, y1, top + STEP_M))
        start_z = top
    else:
        z = (top, top + STEP_M)
        for name, lo, hi in (
            ("back", (-0.8, -0.6), (x0, 0.6)),
            ("front", (x1, -0.6), (1.2, 0.6)),
            ("left", (x0, y1), (x1, 0.6)),
            ("right", (x0, -0.6), (x1, y0)),
        ):
            _add_box(spec, f"tray0_slab_{name}", (*lo, z[0]), (*hi, z[1]))
        start_z = top + STEP_M
    plant = MuJoCoPlant(model=spec.compile(), column=COLUMN)
    q = plant.state().q.copy()
    q[2] += start_z - top
    plant.reset(q=q)
    return plant, start_z


class _ScheduleOnly(Controller):
    """The controller as it was before it acted on contact: the schedule alone."""

    def step(
        self,
        state: RobotState,
        command: Command,
        h_gait=1.0,
        contact: np.ndarray | None = None,
    ):
        return super().step(state, command, h_gait, None)


@dataclass
class _Truth:
    """Per tick: FR's planned contact and QP force (N, world z), and from the simulator whether
    it touches, its vertical contact force (N) and its centre (m)."""

    planned: list
    qp_force_n: list
    touching: list
    force_n: list
    position: list

    def before_step(self, tick: int, observation: Observation, info, plant: MuJoCoPlant) -> None:
        self.planned.append(bool(info.reference.in_contact[FOOT]))
        self.qp_force_n.append(float(info.wbc.forces_world[FOOT, 2]))

    def after_step(self, tick: int, plant: MuJoCoPlant) -> None:
        self.touching.append(bool(feet_touching(plant)[FOOT]))
        force = sum(
            abs(c.force_world[2]) for c in plant.contacts() if "FR_foot" in (c.body1, c.body2)
        )
        self.force_n.append(force)
        self.position.append(plant.data.geom("FR_foot").xpos.copy())

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.__dict__.items()}


@dataclass
class _Run:
    loop: LoopResult
    truth: dict[str, np.ndarray]
    start_z: float
    mass_kg: float


def _run(patch: str, controller_type: type[Controller] = Controller) -> _Run:
    plant, start_z = _plant(patch)
    robot = RobotModel()
    policy = WalkingPolicy(
        controller_type(robot, ControllerConfig()),
        ConstantCommand(Command(STANDING_HEIGHT_M, vx=0.2)),
    )
    truth = _Truth([], [], [], [], [])
    ticks = int(round(DURATION_S / plant.config.control_dt_s))
    loop = simulate(
        plant,
        policy,
        IdealSensing(plant),
        ticks,
        hooks=(FallMonitor(ground_z_m=start_z), truth),
    )
    return _Run(loop, truth.arrays(), start_z, robot.total_mass)


@pytest.fixture(scope="module", params=["higher", "lower"])
def walk(request) -> tuple[str, _Run]:
    return request.param, _run(request.param)


def _on_patch(run: _Run) -> np.ndarray:
    """Ticks at which FR's centre is over the patch."""
    p = run.truth["position"]
    (cx, cy), (hx, hy) = PATCH_XY_M, PATCH_HALF_M
    return (np.abs(p[:, 0] - cx) < hx) & (np.abs(p[:, 1] - cy) < hy)


def _patch_z(patch: str, run: _Run) -> float:
    """Height of FR's centre standing on the patch, m."""
    step = STEP_M if patch == "higher" else -STEP_M
    return run.start_z + step + FOOT_RADIUS_M


def test_the_trot_steps_on_the_patch_without_falling_and_loads_the_foot(walk, record_property):
    patch, run = walk
    assert not run.loop.fell, run.loop.fall_reason
    assert run.loop.ticks == int(round(DURATION_S * 1000))
    truth = run.truth
    stance = _on_patch(run) & truth["planned"]
    assert stance.sum() > 150, "FR did not stand on the patch for most of a stance"
    # It stands on the patch's own level, neither held above a pit nor pushed into a pad.
    z = truth["position"][stance, 2]
    assert np.median(z) == pytest.approx(_patch_z(patch, run), abs=3e-3)
    # And carries its share of the weight there (a trot pair carries m g: ~m g / 2 each).
    mean_force = float(truth["force_n"][stance].mean())
    record_property("fr_mean_force_on_patch_n", round(mean_force, 1))
    assert mean_force > 0.25 * run.mass_kg * 9.81


def test_acting_on_contact_pushes_less_on_a_foot_in_the_air(walk, record_property):
    """The QP's force on FR while the simulator has it in the air, integrated over the run: the
    schedule alone plans stance forces on a foot still above a pit (or lets a foot on a pad go on
    pushing a swing that has ended); acting on contact plans far less."""
    patch, run = walk
    schedule = _run(patch, _ScheduleOnly)
    impulses = []
    for r in (run, schedule):
        air = ~r.truth["touching"]
        impulses.append(float(np.clip(r.truth["qp_force_n"][air], 0.0, None).sum()) * 1e-3)
    record_property("qp_impulse_on_fr_in_air_ns", [round(x, 3) for x in impulses])
    assert not schedule.loop.fell
    # Measured (WBCConfig defaults): 0.25 against 1.35 N s on the pit, 0.59 against 1.07 N s on
    # the pad. (With f_min_n = 0 and the cone at 0.4: 0.69 against 1.24 and 0.81 against 0.91,
    # the QP unloading FR in stance after the step, and FR rising 2 cm off the ground.)
    assert impulses[0] < 0.75 * impulses[1]
