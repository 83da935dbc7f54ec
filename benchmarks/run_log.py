"""What the replay log costs a run: a trot's wall time with and without the RunLog attached.

The same closed-loop walk (the trot at 0.3 m/s on an open column, deterministic) is run in
alternating passes without and with :class:`manway.sim.run_log.RunLog` (50 Hz); the fastest
pass of each is kept, and the ratio with/without is the log's overhead (target: under 1.05). In
the logged passes the hook's own time is also summed (a timing wrapper around it), which
measures the overhead without the run-to-run noise of the whole loop; ``save`` (once per run,
after the loop) is reported as a share of the run.

    python benchmarks/run_log.py [--seconds 3] [--passes 3] [--rate-hz 50]
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
from typing import Any

from manway.controller import ConstantCommand, Controller, WalkingPolicy
from manway.experiments.walk import open_column
from manway.locomotion import Command
from manway.robot import STANDING_HEIGHT_M, RobotModel
from manway.sim.loop import FallMonitor, Stop, simulate
from manway.sim.plant import MuJoCoPlant
from manway.sim.run_log import RunLog
from manway.sim.sensing import IdealSensing
from manway.types import Observation


class _Timed:
    """A hook wrapped so the time spent in it is summed (s)."""

    def __init__(self, hook: RunLog) -> None:
        self.hook = hook
        self.spent_s = 0.0

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        start = time.perf_counter()
        self.hook.before_step(tick, observation, info, plant)
        self.spent_s += time.perf_counter() - start

    def after_step(self, tick: int, plant: MuJoCoPlant) -> Stop | None:
        start = time.perf_counter()
        stop = self.hook.after_step(tick, plant)
        self.spent_s += time.perf_counter() - start
        return stop


def walk(robot: RobotModel, ticks: int, rate_hz: float | None) -> dict[str, float]:
    """One walk; with ``rate_hz``, the RunLog attached. Wall time of the loop, the hook's time
    and the save's (s)."""
    plant = MuJoCoPlant(column=open_column(2.0))
    plant.reset()
    controller = Controller(robot)
    command = ConstantCommand(Command(height=STANDING_HEIGHT_M, vx=0.3))
    policy = WalkingPolicy(controller, command, h_gait=1.0)
    hooks: tuple[Any, ...] = (FallMonitor(),)
    timed = None
    if rate_hz is not None:
        timed = _Timed(RunLog(plant, ticks, rate_hz=rate_hz))
        hooks += (timed,)
    gc.collect()
    loop = simulate(plant, policy, IdealSensing(plant), ticks, hooks=hooks)
    save_s = 0.0
    if timed is not None:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            timed.hook.save(out, touchdowns=controller.locomotion.touchdowns)
            save_s = time.perf_counter() - start
    return {
        "wall_s": loop.wall_s,
        "hook_s": timed.spent_s if timed else 0.0,
        "save_s": save_s,
        "frames": timed.hook.frames if timed else 0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--rate-hz", type=float, default=50.0)
    args = parser.parse_args()
    robot = RobotModel()
    ticks = int(round(args.seconds / 1e-3))
    walk(robot, 200, None)  # warm-up: imports, first QP set-ups
    plain, logged = [], []
    for _ in range(args.passes):
        plain.append(walk(robot, ticks, None))
        logged.append(walk(robot, ticks, args.rate_hz))
    base = min(p["wall_s"] for p in plain)
    best = min(logged, key=lambda p: p["wall_s"])
    hook_share = min(p["hook_s"] / p["wall_s"] for p in logged)
    print(
        f"trot {args.seconds:g} s ({ticks} ticks), log at {args.rate_hz:g} Hz, "
        f"{best['frames']:.0f} frames, best of {args.passes} passes"
    )
    print(f"  loop wall without log   {base:8.3f} s")
    print(f"  loop wall with log      {best['wall_s']:8.3f} s   x {best['wall_s'] / base:.3f}")
    print(f"  the hook's own time     {100 * hook_share:8.3f} % of the logged loop")
    print(
        f"  save (once, after)      {best['save_s']:8.3f} s   "
        f"{100 * best['save_s'] / best['wall_s']:.2f} % of the loop"
    )


if __name__ == "__main__":
    main()
