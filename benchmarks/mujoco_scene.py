"""What MuJoCo's physics costs in the column scene, and why: the same recorded states stepped
through the scene and through variants of it that take one cost away each.

A closed loop (trot at 0.3 m/s in the walking column, or the approach of
experiments/approach.toml; the default, estimated sensing) records MuJoCo's full state before
every plant step (qpos, qvel, the solver's warm start, ctrl and the drivers' gains). Each
variant then re-runs every recorded step (8 physics steps) from that state, so all of them see
the same contacts and gaits; the column scene itself reproduces the recorded next state to the
bit. The variants, each a diagnosis (none is a scene an experiment may run in):

- ``column``: the scene the experiments build (:func:`manway.world.build_scene`);
- ``plane``: the trays' boxes replaced by one plane at the top tray's surface (the manway's hole
  gone: the trot's physics is the same to 1e-16, the approach's is not);
- ``no_arm_pairs``: the column with the arm's links excluded from colliding with the trunk and
  with each other (the stowed arm lies 1.3 cm above the trunk, so these pairs pass the broad
  phase every step; the arm can reach the trunk within its joint ranges, so the scene keeps
  them);
- ``robot_only``: no world geoms at all (no contacts: the robot's own dynamics, self-collision
  tests and the joints' friction-loss constraints);
- ``no_friction_loss``: the column with the joints' frictionloss set to 0 (17 constraint rows
  fewer in every step's solve).

Steps are replayed in chunks of 25 ticks, the variants in a shuffled order per chunk, each chunk
3 times keeping its fastest: thread CPU per simulated second, and the wall time of MuJoCo's
stages (its own timers) per physics step.

    python benchmarks/mujoco_scene.py [--trajectory trot|approach] [--seconds 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from manway.experiments import load_experiment
from manway.experiments.approach import approach_column
from manway.experiments.walk import open_column
from manway.locomotion import Command
from manway.robot import STANDING_HEIGHT_M
from manway.robot.description import ContactConfig
from manway.sim.loop import simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import SensingConfig, make_sensing
from manway.world import ColumnConfig, scene_spec

sys.path.insert(0, str(Path(__file__).resolve().parent))
import realtime as rt  # noqa: E402

STAGES = (
    "POS_KINEMATICS",
    "POS_INERTIA",
    "COL_BROAD",
    "COL_NARROW",
    "POS_MAKE",
    "CONSTRAINT",
    "VELOCITY",
    "ACTUATION",
    "ADVANCE",
)
ARM = ("arm_base", "arm_upper", "arm_fore", "arm_hand", "arm_extender", "roller")
CHUNK = 25
REPEATS = 3


class _StateRecorder:
    """A loop hook keeping MuJoCo's state before each plant step and the controls it got."""

    def __init__(self) -> None:
        self.rows: dict[str, list[np.ndarray]] = {
            k: [] for k in ("qpos", "qvel", "warm", "ctrl", "bias")
        }
        self.time: list[float] = []

    def before_step(self, tick: int, observation: object, info: object, plant: MuJoCoPlant) -> None:
        d = plant.data
        self.rows["qpos"].append(d.qpos.copy())
        self.rows["qvel"].append(d.qvel.copy())
        self.rows["warm"].append(d.qacc_warmstart.copy())
        self.time.append(float(d.time))

    def after_step(self, tick: int, plant: MuJoCoPlant) -> None:
        self.rows["ctrl"].append(plant.data.ctrl.copy())
        self.rows["bias"].append(plant.model.actuator_biasprm.copy())


def record(trajectory: str, seconds: float) -> tuple[ColumnConfig, _StateRecorder]:
    """The column and the recorded states of one closed-loop run."""
    if trajectory == "trot":
        column = open_column()
        policy = rt._walking(rt.ROBOT, Command(height=STANDING_HEIGHT_M, vx=0.3), lambda t: 1.0)
        manway = None
    else:
        config = load_experiment(rt.APPROACH_TOML)
        column = approach_column(config)
        policy = rt._approaching(rt.ROBOT, config)
        manway = config.manway.manway()
    plant = MuJoCoPlant(column=column)
    recorder = _StateRecorder()
    sensing = make_sensing(SensingConfig(), plant, manway, robot=rt.ROBOT)
    simulate(plant, policy(rt.DEFAULT_SOLVER), sensing, int(round(seconds * 1000)), (recorder,))
    return column, recorder


def _exclude_arm(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    for i, a in enumerate(ARM):
        for b in ("trunk", *ARM[i + 1 :]):
            exclude = spec.add_exclude()
            exclude.bodyname1, exclude.bodyname2 = b, a
    return spec


def _without_trays(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    for geom in list(spec.geoms):
        if geom.name.startswith("tray"):
            spec.delete(geom)
    return spec


def _plane(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    plane = _without_trays(spec).worldbody.add_geom()
    plane.type = mujoco.mjtGeom.mjGEOM_PLANE
    plane.size = [0.0, 0.0, 1.0]
    plane.solref = [ContactConfig.solref_timeconst_s, ContactConfig.solref_dampratio]
    return spec


def _no_friction_loss(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    for joint in spec.joints:
        joint.frictionloss = 0.0
    return spec


VARIANTS: dict[str, Callable[[mujoco.MjSpec], mujoco.MjSpec]] = {
    "column": lambda spec: spec,
    "plane": _plane,
    "no_arm_pairs": _exclude_arm,
    "robot_only": _without_trays,
    "no_friction_loss": _no_friction_loss,
}


def replay(column: ColumnConfig, rec: _StateRecorder, substeps: int = 8) -> None:
    """Time every variant on the recorded steps and print the table."""
    models = {name: make(scene_spec(column)).compile() for name, make in VARIANTS.items()}
    datas = {}
    for model in models.values():
        model.opt.timestep = 1e-3 / substeps
    for name, model in models.items():
        datas[name] = mujoco.MjData(model)
    rows = {k: np.array(v) for k, v in rec.rows.items()}
    n = len(rows["ctrl"]) - 1
    cpu = dict.fromkeys(models, 0.0)
    stages = {name: np.zeros(len(STAGES)) for name in models}
    deviation = dict.fromkeys(models, 0.0)
    contacts = dict.fromkeys(models, 0)
    stage_ids = [int(getattr(mujoco.mjtTimer, f"mjTIMER_{s}")) for s in STAGES]
    order = np.random.default_rng(0)
    for k0 in range(0, n, CHUNK):
        ticks = range(k0, min(n, k0 + CHUNK))
        for name in order.permutation(list(models)):
            m, d = models[name], datas[name]
            best, best_stages = np.inf, np.zeros(len(STAGES))
            for repeat in range(REPEATS):
                for i in stage_ids:
                    d.timer[i].duration = 0.0
                start = time.thread_time()
                for k in ticks:
                    d.qpos[:], d.qvel[:] = rows["qpos"][k], rows["qvel"][k]
                    d.qacc_warmstart[:], d.ctrl[:] = rows["warm"][k], rows["ctrl"][k]
                    d.time = rec.time[k]
                    m.actuator_biasprm[:] = rows["bias"][k]
                    mujoco.mj_step(m, d, nstep=substeps)
                    if repeat == 0:
                        error = float(np.abs(d.qpos - rows["qpos"][k + 1]).max())
                        deviation[name] = max(deviation[name], error)
                        contacts[name] += d.ncon
                spent = time.thread_time() - start
                if spent < best:
                    best = spent
                    best_stages = np.array([d.timer[i].duration for i in stage_ids])
            cpu[name] += best
            stages[name] += best_stages
    simulated = n * 1e-3
    steps = n * substeps
    print(
        f"{n} recorded ticks; thread CPU per simulated s, MuJoCo's stages in wall us per "
        "physics step"
    )
    header = "".join(f"{s.lower()[:9]:>10s}" for s in STAGES)
    print(f"{'variant':18s}{'ngeom':>6s}{'cpu s/s':>9s}{'ratio':>7s}{'ncon':>6s}{header}  max|dq|")
    base = cpu["column"]
    for name in models:
        cells = "".join(f"{x / steps * 1e6:10.2f}" for x in stages[name])
        print(
            f"{name:18s}{models[name].ngeom:6d}{cpu[name] / simulated:9.3f}"
            f"{cpu[name] / base:7.2f}{contacts[name] / n:6.2f}{cells}  {deviation[name]:.1e}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trajectory", default="trot", choices=("trot", "approach"))
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    column, rec = record(args.trajectory, args.seconds)
    replay(column, rec)


if __name__ == "__main__":
    main()
