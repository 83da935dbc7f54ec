"""Real-time budget of the control tick per QP backend, on recorded closed-loop trajectories,
and the closed loop's real-time factor.

Each trajectory runs once in MuJoCo (plant at 8 kHz, control at 1 kHz) through
:func:`manway.sim.loop.simulate` with ``--record-solver``; the run records every observation and
every QP the whole-body controller solved (P, g, K, bounds). The trajectories: trot, crawl, a
gait switch, the approach (experiments/approach.toml: the mission's CBF-filtered reference
governor and the reachable re-planner driving the trot towards the manway, the crawl at it) and
the shipped transition plans down and up, tracked by :class:`PlanTracker`. The walking policies
act on the observation's contacts. Then, per backend, on that SAME sequence:

- QP alone: a backend set up from the recording solves the recorded problems in order, so warm
  starts see the loop's tick-to-tick changes;
- tick: a fresh policy (:class:`Controller` for the gaits, the approach's whole
  :class:`WalkingPolicy` with its mission, :class:`PlanTracker` for the transitions) with that
  backend is fed the recorded observations in order: mission and governor (the approach), gait
  or plan, leg IK, the QP's assembly and solve, the impedance step.

Wall clock (``perf_counter``) and thread CPU (``thread_time``) per call: p50, p99, max and the
count over 1 ms. Each figure is the best of ``--passes`` passes (lowest wall p99), the passes
alternating between backends: on a shared machine preemption, not the solve, decides the wall
tail, and the CPU time shows it. Floors measured in the same run, on the same states:

- Pinocchio: ``computeAllTerms`` and the four foot Jacobians (``getFrameJacobian``), the model
  terms every whole-body tick needs;
- cold QP: the recorded problems solved by the fastest backend from nothing (set-up + solve);
- MuJoCo: the plant's 8 physics steps per tick, as wall time per simulated second.

Closed loop, per trajectory: a fresh plant and policy (the default backend, no recording, video
off) through :func:`simulate` with the experiments' default sensing (the A1's simulated sensors,
the contact detector and the Kalman filter, the manway fix where the trajectory has a manway),
timed whole: the real-time factor (simulated over wall time, and over the process's CPU time),
the share of the plant (of it MuJoCo's own ``mj_step``, by its timer), of the policy, of the
sensing's compute and of the rest (the sensor model, the fix, the loop), the robot's tick
(policy + sensing's compute, ``LoopResult.tick_s``), and Python's garbage collections during the
loop (count and longest, per generation). The recordings are frozen out of the collector's reach
(``gc.freeze``) once made, so that a collection during a timed replay traverses what a
controller holds; the replays report the collections they saw. The process is single-threaded
(BLAS threads 1: ``OPENBLAS_NUM_THREADS=1``), so it runs on one core.

Paced replays (``--pace sleep`` or ``--pace spin``): the default backend's QP and tick replays
run again with each call starting at its 1 ms period's start, as on the robot, whose loop waits
for its timer between ticks: by sleeping (``sleep``: the core may idle, its caches cool) or by
spinning (``spin``: the core stays busy). Printed beside the back-to-back rows, with the paced
figures' ratio to them. ``--fifo`` runs the paced replays under ``SCHED_FIFO`` (priority
:data:`FIFO_PRIORITY`) pinned to the last CPU, as a real-time controller runs; it needs the right
to (root or ``CAP_SYS_NICE``). Linux throttles real-time threads to ``sched_rt_runtime_us`` per
``sched_rt_period_us`` (950 of 1000 ms by default), so a FIFO thread that never sleeps stalls for
the rest of every second: ``--fifo`` takes ``--pace sleep`` (``spin`` only where the throttle is
off, runtime -1).

    python benchmarks/realtime.py [--seconds 4] [--passes 3]
        [--only trot,crawl,switch,approach,down,up] [--approach-seconds 8]
        [--pace none|sleep|spin] [--fifo]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
import pinocchio as pin

import manway.control.wbc as wbc_module
from manway.control import SOLVERS
from manway.control.qp import QpBackend, QpSolution, make_backend
from manway.controller import Controller, ControllerConfig, WalkingPolicy
from manway.experiments import load_experiment
from manway.experiments.approach import ApproachMission, approach_column
from manway.experiments.transition import column_for
from manway.experiments.walk import open_column
from manway.geometry import Manway
from manway.locomotion import Command, a1_legs
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.safety import ReachableReplanner
from manway.sim.loop import LoopResult, Stop, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import SensingConfig, make_sensing
from manway.transition import load_default_plan
from manway.transition.poses import TransitionGeometry
from manway.transition.tracking import PlanTracker, TrackingConfig
from manway.types import MotorCommand, Observation, RobotState

#: Targets: the QP alone at p99, the controller tick at p99 and at its maximum (ms).
QP_P99_MS = 0.25
TICK_P99_MS = 0.5
TICK_MAX_MS = 1.0
#: The control period the paced replays keep, s.
PERIOD_S = 1e-3
#: A paced sleep ends this long before its period starts and the rest is spun: the kernel wakes
#: a sleeper 50-100 us late here.
WAKE_EARLY_S = 2e-4
#: The real-time priority of ``--fifo`` (of 1-99): above every ordinary thread, below the
#: kernel's own real-time threads (99).
FIFO_PRIORITY = 80
#: Every how many recorded problems the cold-start floor is timed (it sets a solver up each).
COLD_EVERY = 10
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: The solver the closed-loop real-time factor is measured with: the default.
DEFAULT_SOLVER = ControllerConfig().wbc.solver
APPROACH_TOML = Path(__file__).resolve().parents[1] / "experiments" / "approach.toml"
#: One model for the sensing of every run (its estimator and detector).
ROBOT = RobotModel()


class Policy(Protocol):
    """A controller fed observations: the walking controller, the approach's walking policy or
    the plan tracker."""

    done: bool
    planned_contact: np.ndarray | None

    def step(self, observation: Observation) -> tuple[object, object]: ...


# -------------------------------------------------------------------------------- record
@dataclass
class Recording:
    """One closed-loop run: what the controller saw and the QPs it solved.

    setup: make_backend's arguments after the name (P, g, K, lower, upper, n_eq, pattern,
    settings); problems: per tick, g, the values of K inside ``pattern``, lower, upper;
    plant_s: wall time of each tick's plant step (8 physics steps), s; plant: a factory of the
    trajectory's plant at its start, for the closed-loop runs; manway: the map the sensing's
    manway fix is matched to (None: no manway, no fix).
    """

    name: str
    observations: list[Observation]
    setup: tuple
    problems: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    plant_s: np.ndarray
    policy: Callable[[str], Policy]
    plant: Callable[[], MuJoCoPlant]
    ticks: int
    manway: Manway | None

    def problem(self, k: int, K: np.ndarray) -> tuple[np.ndarray, ...]:
        """Tick k's (g, K, lower, upper), K written into the buffer ``K``."""
        g, values, lower, upper = self.problems[k]
        K[self.setup[6]] = values
        return g, K, lower, upper


class _Recorder:
    """Stands in for the QP backend: keeps each tick's problem, then solves it."""

    def __init__(self, backend: QpBackend, pattern: np.ndarray, out: list) -> None:
        self.backend, self.pattern, self.out = backend, pattern, out

    def solve(self, g, K, lower, upper) -> QpSolution:
        self.out.append((g.copy(), K[self.pattern], lower.copy(), upper.copy()))
        return self.backend.solve(g, K, lower, upper)


@contextlib.contextmanager
def _recording(setup: list, problems: list) -> Iterator[None]:
    """Every WholeBodyQP built inside records its set-up and its problems."""
    real = wbc_module.make_backend

    def make(name, P, g, K, lower, upper, n_eq, pattern, settings):
        setup[:] = [
            (
                P.copy(),
                g.copy(),
                K.copy(),
                lower.copy(),
                upper.copy(),
                n_eq,
                pattern.copy(),
                settings,
            )
        ]
        backend = real(name, P, g, K, lower, upper, n_eq, pattern, settings)
        return _Recorder(backend, pattern, problems)

    wbc_module.make_backend = make
    try:
        yield
    finally:
        wbc_module.make_backend = real


class _Walker:
    """The walking controller on a fixed command, h_gait a function of time, acting on the
    observed contacts."""

    done = False

    def __init__(
        self, controller: Controller, command: Command, h_gait: Callable[[float], float]
    ) -> None:
        self.controller, self.command, self.h_gait = controller, command, h_gait
        self.planned_contact = np.array([True] * 4 + [False])

    def step(self, observation: Observation) -> tuple[object, object]:
        state = observation.state
        motor, info = self.controller.step(
            state, self.command, self.h_gait(state.t), observation.contact
        )
        self.planned_contact[:4] = info.reference.in_contact
        return motor, info


class _Approacher:
    """The approach's walking policy (mission, governor, re-planner, controller) as a
    :class:`Policy`: it never reports done (the tick budget ends the run)."""

    done = False

    def __init__(self, policy: WalkingPolicy) -> None:
        self.policy = policy

    @property
    def planned_contact(self) -> np.ndarray | None:
        return getattr(self.policy, "planned_contact", None)

    def step(self, observation: Observation) -> tuple[object, object]:
        return self.policy.step(observation)


def _with_solver(config, solver: str):
    """``config`` (whose ``wbc`` field is a WBCConfig) with the QP backend ``solver``."""
    return dataclasses.replace(config, wbc=dataclasses.replace(config.wbc, solver=solver))


def _walking(robot: RobotModel, command: Command, h_gait: Callable[[float], float]):
    """A policy factory: backend name -> a fresh walking controller."""
    return lambda solver: _Walker(
        Controller(robot, _with_solver(ControllerConfig(), solver)), command, h_gait
    )


def _approaching(robot: RobotModel, config: Any):
    """A policy factory: backend name -> a fresh approach policy, built as the experiment builds
    it (manway.experiments.approach_run.simulate_approach)."""

    def make(solver: str) -> _Approacher:
        cfg = dataclasses.replace(config, controller=_with_solver(config.controller, solver))
        mission = ApproachMission(cfg, dt_s=1e-3)
        replanner = (
            ReachableReplanner(mission.manway, a1_legs(), cfg.replanner)
            if cfg.safety.replanning
            else None
        )
        policy = WalkingPolicy(
            Controller(robot, cfg.controller),
            mission,
            mission.h_gait.h,
            replanner=replanner,
            height_m=cfg.gait.height_m,
        )
        return _Approacher(policy)

    return make


def _tracking(robot: RobotModel, plan):
    """A policy factory: backend name -> a fresh plan tracker."""
    return lambda solver: PlanTracker(robot, plan, _with_solver(TrackingConfig(), solver))


class _Observed:
    """The loop's policy slot: keeps every observation on its way to ``policy``."""

    def __init__(self, policy: Policy, observations: list[Observation] | None) -> None:
        self.policy, self.observations = policy, observations

    @property
    def planned_contact(self) -> np.ndarray | None:
        return getattr(self.policy, "planned_contact", None)

    def step(self, observation: Observation) -> tuple[MotorCommand, object]:
        if self.observations is not None:
            self.observations.append(observation)
        motor, info = self.policy.step(observation)
        assert isinstance(motor, MotorCommand)
        return motor, info


class _UntilDone:
    """A loop hook that ends the run once the policy is done (the plan tracker's last sample)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def before_step(
        self, tick: int, observation: Observation, info: object, plant: MuJoCoPlant
    ) -> None:
        return None

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        return Stop("done", "plan tracked") if self.policy.done else None


@contextlib.contextmanager
def _timed_plant(plant: MuJoCoPlant, out: list[float]) -> Iterator[None]:
    """Every ``plant.step`` inside appends its wall time (s) to ``out``."""
    step = plant.step

    def timed(command: MotorCommand) -> RobotState:
        start = time.perf_counter()
        state = step(command)
        out.append(time.perf_counter() - start)
        return state

    plant.step = timed  # type: ignore[method-assign]
    try:
        yield
    finally:
        del plant.step


@contextlib.contextmanager
def _collections(out: list[tuple[int, float]]) -> Iterator[None]:
    """Every garbage collection inside appends (generation, duration s) to ``out``."""
    started: list[float] = []

    def callback(phase: str, info: dict) -> None:
        if phase == "start":
            started.append(time.perf_counter())
        elif started:
            out.append((int(info["generation"]), time.perf_counter() - started.pop()))

    gc.callbacks.append(callback)
    try:
        yield
    finally:
        gc.callbacks.remove(callback)


def _run(
    plant: MuJoCoPlant,
    policy: Policy,
    ticks: int,
    observations: list | None,
    manway: Manway | None,
) -> tuple[LoopResult, list[float], list[tuple[int, float]], float]:
    """The loop as every experiment runs it (the default, estimated sensing; no video): its
    result, the plant steps' wall times, the collections, and the process CPU time of the
    whole loop (s)."""
    plant_s: list[float] = []
    collections: list[tuple[int, float]] = []
    sensing = make_sensing(SensingConfig(), plant, manway, robot=ROBOT)
    with _timed_plant(plant, plant_s), _collections(collections):
        cpu = time.process_time()
        loop = simulate(
            plant,
            _Observed(policy, observations),
            sensing,
            ticks,
            (_UntilDone(policy),),
        )
        cpu = time.process_time() - cpu
    return loop, plant_s, collections, cpu


def record(
    name: str,
    make_plant: Callable[[], MuJoCoPlant],
    policy: Callable[[str], Policy],
    ticks: int,
    solver: str,
    manway: Manway | None = None,
) -> Recording:
    """Run ``policy(solver)`` in a new plant for ``ticks`` or until it is done, recording."""
    setup: list = []
    problems: list = []
    with _recording(setup, problems):
        controller = policy(solver)
    observations: list[Observation] = []
    _, plant_s, _, _ = _run(make_plant(), controller, ticks, observations, manway)
    # The loop observes once more after its last step; the policy never saw that observation.
    observations = observations[: len(problems)]
    # The recording is long-lived: out of the collector's reach, so that a collection inside a
    # timed tick traverses what a controller holds, not the benchmark's recordings.
    gc.collect()
    gc.freeze()
    return Recording(
        name,
        observations,
        setup[0],
        problems,
        np.array(plant_s),
        policy,
        make_plant,
        ticks,
        manway,
    )


def _walk_plant() -> MuJoCoPlant:
    plant = MuJoCoPlant(column=open_column())
    plant.reset()
    return plant


def trajectories(
    robot: RobotModel, seconds: float, approach_seconds: float, solver: str, only: set[str]
) -> Iterator[tuple[str, Recording]]:
    """The recorded runs, one at a time (each holds its problems in memory)."""
    ticks = int(round(seconds * 1000))
    height = STANDING_HEIGHT_M
    walks = {
        "trot": (Command(height=height, vx=0.3), lambda t: 1.0, "trot at 0.3 m/s"),
        "crawl": (Command(height=height, vx=0.1), lambda t: -1.0, "crawl at 0.1 m/s"),
        "switch": (
            Command(height=height, vx=0.2),
            lambda t: -1.0 if 0.3 * seconds <= t < 0.6 * seconds else 1.0,
            "trot, crawl, trot at 0.2 m/s",
        ),
    }
    for name, (command, h_gait, label) in walks.items():
        if name in only:
            policy = _walking(robot, command, h_gait)
            yield label, record(name, _walk_plant, policy, ticks, solver)
    if "approach" in only:
        config = load_experiment(APPROACH_TOML)

        def approach_plant() -> MuJoCoPlant:
            plant = MuJoCoPlant(column=approach_column(config))
            plant.reset()
            return plant

        label = f"approach ({approach_seconds:g} s of experiments/approach.toml)"
        yield (
            label,
            record(
                "approach",
                approach_plant,
                _approaching(robot, config),
                int(round(approach_seconds * 1000)),
                solver,
                config.manway.manway(),
            ),
        )
    for direction in ("down", "up"):
        if direction in only:
            plan = load_default_plan(direction)

            def transition_plant(plan=plan) -> MuJoCoPlant:
                plant = MuJoCoPlant(column=column_for(plan))
                plant.reset(q=plan.q[0])
                return plant

            policy = _tracking(robot, plan)
            label = f"transition {direction} ({plan.duration_s:.1f} s plan)"
            # Up to 2 s more than the plan for the clock's waits at touch-downs.
            manway = TransitionGeometry.from_dict(plan.metadata["geometry"]).manway
            yield (
                label,
                record(direction, transition_plant, policy, plan.t.size + 2000, solver, manway),
            )


# --------------------------------------------------------------------------------- time
class Pacer:
    """Starts each call at its period's start (``mode`` "sleep" or "spin", see the module
    docstring); "none" lets the calls run back to back. A call that overruns its period leaves
    the grid where it is: the next one starts at once, as a timer-driven loop's would."""

    def __init__(self, mode: str = "none") -> None:
        self.mode = mode
        self._next_s: float | None = None

    def wait(self) -> None:
        if self.mode == "none":
            return
        now = time.perf_counter()
        self._next_s = now if self._next_s is None else self._next_s + PERIOD_S
        if self.mode == "sleep" and self._next_s - now > WAKE_EARLY_S:
            time.sleep(self._next_s - now - WAKE_EARLY_S)
        while time.perf_counter() < self._next_s:
            pass


@contextlib.contextmanager
def _scheduled(fifo: bool) -> Iterator[None]:
    """With ``fifo``, the process runs under SCHED_FIFO pinned to its last CPU inside, and as
    before after; without, nothing changes."""
    if not fifo:
        yield
        return
    cpus, policy, param = os.sched_getaffinity(0), os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setaffinity(0, {max(cpus)})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except PermissionError:
        os.sched_setaffinity(0, cpus)
        raise SystemExit(
            "--fifo needs the right to real-time scheduling (root or CAP_SYS_NICE)"
        ) from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)
        os.sched_setaffinity(0, cpus)


def _rt_limits() -> tuple[int, int] | None:
    """The kernel's real-time throttle (module docstring): runtime and period, us (runtime -1:
    none), or None where the kernel does not say."""
    try:
        runtime = int(Path("/proc/sys/kernel/sched_rt_runtime_us").read_text())
        period = int(Path("/proc/sys/kernel/sched_rt_period_us").read_text())
    except (OSError, ValueError):
        return None
    return runtime, period


def _throttled() -> bool:
    limits = _rt_limits()
    return limits is None or limits[0] >= 0


def _rt_throttle() -> str:
    limits = _rt_limits()
    if limits is None:
        return "the kernel's real-time throttle unknown"
    if limits[0] < 0:
        return "real-time threads not throttled"
    return f"real-time threads throttled to {limits[0] / 1e3:g} ms per {limits[1] / 1e3:g} ms"


def _time_qp(
    rec: Recording, solver: str, pacer: Pacer | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Wall and CPU time (s) of each recorded problem's solve, and how many failed."""
    P, g, K, lower, upper, n_eq, pattern, settings = rec.setup
    backend = make_backend(solver, P, g, K, lower, upper, n_eq, pattern, settings)
    buffer = np.zeros_like(K)
    n = len(rec.problems)
    wall, cpu = np.empty(n), np.empty(n)
    failed = 0
    pacer = pacer or Pacer()
    for k in range(n):
        data = rec.problem(k, buffer)
        pacer.wait()
        w0, c0 = time.perf_counter(), time.thread_time()
        solution = backend.solve(*data)
        cpu[k] = time.thread_time() - c0
        wall[k] = time.perf_counter() - w0
        failed += not solution.solved
    return wall, cpu, failed


def _time_ticks(
    rec: Recording, solver: str, pacer: Pacer | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Wall and CPU time (s) of each tick of a fresh controller fed the recorded observations,
    and how many of its QPs fell back."""
    return _time_ticks_and_controller(rec, solver, pacer)[:3]


def _time_ticks_and_controller(
    rec: Recording, solver: str, pacer: Pacer | None = None
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """:func:`_time_ticks`, and the wall time (s) of the :class:`Controller` step inside each
    tick as its TickInfo gives it (NaN for the plan tracker)."""
    controller = rec.policy(solver)
    n = len(rec.observations)
    wall, cpu, inner = np.empty(n), np.empty(n), np.full(n, np.nan)
    failed = 0
    collections: list[tuple[int, float]] = []
    pacer = pacer or Pacer()
    with _collections(collections):
        for k, observation in enumerate(rec.observations):
            pacer.wait()
            w0, c0 = time.perf_counter(), time.thread_time()
            _, info = controller.step(observation)
            cpu[k] = time.thread_time() - c0
            wall[k] = time.perf_counter() - w0
            failed += not info.wbc.ok  # type: ignore[attr-defined]
            inner[k] = getattr(info, "tick_s", np.nan)
    if collections:
        print(
            f"  ({solver}: {len(collections)} garbage collections during the replay, longest "
            f"{max(d for _, d in collections) * 1e3:.2f} ms)"
        )
    return wall, cpu, failed, inner


def _best(runs: list[tuple[np.ndarray, np.ndarray, int]]) -> tuple[np.ndarray, np.ndarray, int]:
    return min(runs, key=lambda run: np.percentile(run[0], 99))


def _pinocchio_floor(robot: RobotModel, rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU time (s) of computeAllTerms and the four foot Jacobians, per state."""
    model, data = robot.model, robot.model.createData()
    frames = robot.foot_frames
    n = len(rec.observations)
    wall, cpu = np.empty(n), np.empty(n)
    for k, observation in enumerate(rec.observations):
        q, v = observation.state.q, observation.state.v
        w0, c0 = time.perf_counter(), time.thread_time()
        pin.computeAllTerms(model, data, q, v)
        for frame in frames:
            pin.getFrameJacobian(model, data, frame, _LWA)
        cpu[k] = time.thread_time() - c0
        wall[k] = time.perf_counter() - w0
    return wall, cpu


def _cold_floor(rec: Recording, solver: str) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU time (s) of set-up and solve from nothing, every COLD_EVERY-th problem."""
    P, _, _, _, _, n_eq, pattern, settings = rec.setup
    buffer = np.zeros(pattern.shape)
    wall, cpu = [], []
    for k in range(0, len(rec.problems), COLD_EVERY):
        g, K, lower, upper = rec.problem(k, buffer)
        w0, c0 = time.perf_counter(), time.thread_time()
        make_backend(solver, P, g, K, lower, upper, n_eq, pattern, settings).solve(
            g, K, lower, upper
        )
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    return np.array(wall), np.array(cpu)


@dataclass(frozen=True)
class ClosedLoop:
    """One closed-loop run, s: simulated, wall, process CPU; the plant's steps, the policy's
    steps and the sensing's compute (the loop's own timing), MuJoCo's physics alone (its own
    mj_step timer over the run's steps); the collections (generation, duration s) and the
    robot's per-tick compute (policy + sensing) wall times."""

    simulated_s: float
    wall_s: float
    cpu_s: float
    plant_s: float
    policy_s: float
    sensing_s: float
    mujoco_s: float
    collections: list[tuple[int, float]]
    ticks_s: np.ndarray

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_s

    @property
    def cpu_real_time_factor(self) -> float:
        return self.simulated_s / self.cpu_s


def closed_loop(rec: Recording) -> ClosedLoop:
    """A fresh plant and policy (the default backend) through :func:`simulate`, timed whole."""
    plant = rec.plant()
    step_timer = plant.data.timer[int(mujoco.mjtTimer.mjTIMER_STEP)]
    step_timer.duration, step_timer.number = 0.0, 0
    loop, plant_s, collections, cpu = _run(
        plant, rec.policy(DEFAULT_SOLVER), rec.ticks, None, rec.manway
    )
    return ClosedLoop(
        simulated_s=loop.ticks * plant.config.control_dt_s,
        wall_s=loop.wall_s,
        cpu_s=cpu,
        plant_s=float(np.sum(plant_s)),
        policy_s=float(np.sum(loop.policy_s)),
        sensing_s=float(np.sum(loop.sensing_s)),
        mujoco_s=float(step_timer.duration),
        collections=collections,
        ticks_s=loop.tick_s,
    )


def _closed_loop_lines(run: ClosedLoop) -> list[str]:
    per = 1.0 / run.simulated_s
    rest = run.wall_s - run.plant_s - run.policy_s - run.sensing_s
    p50, p99, peak, over = _stats(run.ticks_s)
    by_generation = []
    for generation in (0, 1, 2):
        times = [d for g, d in run.collections if g == generation]
        longest = f", longest {max(times) * 1e3:.2f} ms" if times else ""
        by_generation.append(f"gen {generation}: {len(times)}{longest}")
    return [
        f"closed loop ({DEFAULT_SOLVER}, estimated sensing, video off): {run.simulated_s:.1f} s "
        f"simulated in {run.wall_s:.2f} s wall = {run.real_time_factor:.2f}x real time "
        f"({run.cpu_real_time_factor:.2f}x on the process's CPU time)",
        f"  per simulated s: plant {run.plant_s * per:.3f} s (of it MuJoCo's mj_step "
        f"{run.mujoco_s * per:.3f} s), policy {run.policy_s * per:.3f} s, sensing's compute "
        f"{run.sensing_s * per:.3f} s, the rest (sensor model, fix, loop) {rest * per:.3f} s; "
        f"the plant alone would allow {run.simulated_s / run.plant_s:.1f}x, MuJoCo alone "
        f"{run.simulated_s / run.mujoco_s:.1f}x",
        f"  the robot's tick in the loop (policy + sensing's compute), wall ms: p50 {p50:.3f}, "
        f"p99 {p99:.3f}, max {peak:.3f}, {over} over 1 ms; garbage collections "
        f"{'; '.join(by_generation)}",
    ]


# -------------------------------------------------------------------------------- print
def _stats(times_s: np.ndarray) -> tuple[float, float, float, int]:
    """p50, p99, max (ms) and the count over 1 ms."""
    p50, p99 = np.percentile(times_s, [50, 99]) * 1e3
    return float(p50), float(p99), float(times_s.max() * 1e3), int((times_s > 1e-3).sum())


def _row(label: str, run: tuple[np.ndarray, np.ndarray, int], floor_cpu_ms: float) -> str:
    wall, cpu, failed = run
    w, c = _stats(wall), _stats(cpu)
    return (
        f"{label:18s}{w[0]:7.3f}{w[1]:7.3f}{w[2]:7.3f}{w[3]:6d} |{c[0]:7.3f}{c[1]:7.3f}"
        f"{c[2]:7.3f}{c[3]:6d} |{failed:5d} |{c[1] / floor_cpu_ms:7.1f}"
    )


def _paced_ratios(
    free: tuple[np.ndarray, np.ndarray, int], paced: tuple[np.ndarray, np.ndarray, int], mode: str
) -> str:
    """The paced ticks' p50 and p99 over the back-to-back ones', wall and CPU."""
    cells = [
        f"{name} p50 {np.percentile(b, 50) / np.percentile(a, 50):.2f}x, p99 "
        f"{np.percentile(b, 99) / np.percentile(a, 99):.2f}x"
        for name, a, b in (("wall", free[0], paced[0]), ("cpu", free[1], paced[1]))
    ]
    return f"  ticks paced at 1 kHz ({mode}) over back to back: {'; '.join(cells)}"


def _verdict(wall_ms: float, cpu_ms: float, target_ms: float) -> str:
    return f"wall {'met' if wall_ms <= target_ms else 'MISSED'}, cpu " + (
        "met" if cpu_ms <= target_ms else "MISSED"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="walking runs, s")
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--only", default="trot,crawl,switch,approach,down,up")
    parser.add_argument("--approach-seconds", type=float, default=8.0, help="approach run, s")
    parser.add_argument("--record-solver", default=DEFAULT_SOLVER, choices=sorted(SOLVERS))
    parser.add_argument("--solvers", default=",".join(sorted(SOLVERS)))
    parser.add_argument("--pace", default="none", choices=("none", "sleep", "spin"))
    parser.add_argument("--fifo", action="store_true", help="replays under SCHED_FIFO")
    args = parser.parse_args()
    if args.fifo and (args.pace == "none" or (args.pace == "spin" and _throttled())):
        parser.error(
            "--fifo runs the paced replays only, and a FIFO thread that never sleeps is "
            "throttled: give --pace sleep (or spin where real-time threads are not throttled)"
        )
    solvers = args.solvers.split(",")
    robot = RobotModel()
    # Per backend, one row per trajectory: p99 and max of the QP, then of the tick, each wall
    # then CPU, ms.
    worst: dict[str, list[list[float]]] = {s: [] for s in solvers}
    paced_key = f"{DEFAULT_SOLVER}, paced ({args.pace}{', FIFO' if args.fifo else ''})"
    if args.pace != "none":
        worst[paced_key] = []
    if args.fifo:
        print(f"paced replays under SCHED_FIFO {FIFO_PRIORITY} on one CPU; {_rt_throttle()}")
    header = (
        f"{'':18s}{'p50':>7s}{'p99':>7s}{'max':>7s}{'>1ms':>6s} |{'p50':>7s}{'p99':>7s}"
        f"{'max':>7s}{'>1ms':>6s} |{'fail':>5s} |{'floors':>7s}"
    )
    only = set(args.only.split(","))
    loops: dict[str, ClosedLoop] = {}
    records = trajectories(robot, args.seconds, args.approach_seconds, args.record_solver, only)
    for label, rec in records:
        qp_runs: dict[str, list] = {s: [] for s in solvers}
        tick_runs: dict[str, list] = {s: [] for s in solvers}
        paced_runs: dict[str, list] = {"qp": [], "tick": []}
        for _ in range(args.passes):
            for solver in solvers:
                qp_runs[solver].append(_time_qp(rec, solver))
                tick_runs[solver].append(_time_ticks(rec, solver))
            if args.pace != "none":
                with _scheduled(args.fifo):
                    paced_runs["qp"].append(_time_qp(rec, DEFAULT_SOLVER, Pacer(args.pace)))
                    paced_runs["tick"].append(_time_ticks(rec, DEFAULT_SOLVER, Pacer(args.pace)))
        qp = {s: _best(r) for s, r in qp_runs.items()}
        ticks = {s: _best(r) for s, r in tick_runs.items()}
        if args.pace != "none":
            qp[paced_key] = _best(paced_runs["qp"])
            ticks[paced_key] = _best(paced_runs["tick"])
        fastest = min(solvers, key=lambda s: np.percentile(qp[s][1], 99))
        pin_wall, pin_cpu = (_stats(t) for t in _pinocchio_floor(robot, rec))
        cold_wall, cold_cpu = (_stats(t) for t in _cold_floor(rec, fastest))
        print(f"\n{label}: {len(rec.problems)} ticks recorded with {args.record_solver}")
        print(
            f"floors, p50 / p99 ms (cpu): Pinocchio terms + 4 Jacobians {pin_cpu[0]:.3f} / "
            f"{pin_cpu[1]:.3f}; cold QP ({fastest}, set-up + solve) {cold_cpu[0]:.3f} / "
            f"{cold_cpu[1]:.3f}; MuJoCo at 8 kHz {rec.plant_s.mean() * 1e3:.2f} s wall per "
            "simulated s"
        )
        print(f"{'':18s}{'wall, ms':^27s} |{'thread cpu, ms':^27s} |")
        print(header)
        for solver in solvers:
            print(_row(f"QP {solver}", qp[solver], cold_cpu[0]))
        for solver in solvers:
            print(_row(f"tick {solver}", ticks[solver], pin_cpu[0]))
        if args.pace != "none":
            print(_row(f"QP {DEFAULT_SOLVER} paced", qp[paced_key], cold_cpu[0]))
            print(_row(f"tick {DEFAULT_SOLVER} paced", ticks[paced_key], pin_cpu[0]))
            print(_paced_ratios(ticks[DEFAULT_SOLVER], ticks[paced_key], args.pace))
        print("floors: cpu p99 over the cold QP's cpu p50 (QP rows), over Pinocchio's (ticks)")
        if rec.name == "approach" and DEFAULT_SOLVER in solvers:
            inner = _time_ticks_and_controller(rec, DEFAULT_SOLVER)[3]
            p50, p99, peak, over = _stats(inner)
            print(
                f"  of the approach's tick ({DEFAULT_SOLVER}), Controller.step alone, wall ms: "
                f"p50 {p50:.3f}, p99 {p99:.3f}, max {peak:.3f}, {over} over 1 ms (the rest: "
                "the mission, its governor and CBF filter, the re-planner's context)"
            )
        loops[rec.name] = closed_loop(rec)
        for line in _closed_loop_lines(loops[rec.name]):
            print(line)
        for key in worst:
            worst[key].append(
                [
                    1e3 * f(times)
                    for times in (*qp[key][:2], *ticks[key][:2])
                    for f in (lambda t: np.percentile(t, 99), np.max)
                ]
            )

    print(
        f"\nworst over the trajectories, ms: p99 and max, wall / cpu; targets QP p99 <= "
        f"{QP_P99_MS}, tick p99 <= {TICK_P99_MS}, tick max <= {TICK_MAX_MS}"
    )
    print(f"{'':12s}{'QP p99':>16s}{'QP max':>16s}{'tick p99':>16s}{'tick max':>16s}")
    for key, rows in worst.items():
        w = np.max(rows, axis=0)
        # Columns of w: QP wall p99, max, QP cpu p99, max, tick wall p99, max, tick cpu p99, max.
        cells = "".join(f"{w[i]:8.3f}/{w[i + 2]:<7.3f}" for i in (0, 1, 4, 5))
        print(f"{key}\n{'':12s}{cells}" if len(key) > 12 else f"{key:12s}{cells}")
        print(
            f"{'':12s}QP p99 {_verdict(w[0], w[2], QP_P99_MS)}; tick p99 "
            f"{_verdict(w[4], w[6], TICK_P99_MS)}; tick max {_verdict(w[5], w[7], TICK_MAX_MS)}"
        )
    print(
        f"\nclosed loop, {DEFAULT_SOLVER}: real-time factor (wall / process CPU), target >= 3x "
        "for the trot and the crawl"
    )
    for name, run in loops.items():
        verdict = ""
        if name in ("trot", "crawl"):
            verdict = "met" if run.real_time_factor >= 3.0 else "MISSED"
            verdict = f"  wall {verdict}, cpu " + (
                "met" if run.cpu_real_time_factor >= 3.0 else "MISSED"
            )
        print(
            f"{name:12s}{run.real_time_factor:6.2f}x /{run.cpu_real_time_factor:6.2f}x  "
            f"(plant alone {run.simulated_s / run.plant_s:.1f}x, MuJoCo alone "
            f"{run.simulated_s / run.mujoco_s:.1f}x){verdict}"
        )


if __name__ == "__main__":
    main()
