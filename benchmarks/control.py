"""Control tick time and closed-loop speed of the walking controller.

1. Closed loop: a trot at ``--vx`` for ``--seconds`` in MuJoCo (plant at 8 kHz, controller at
   1 kHz, on a tray without a manway), with the ``--solver`` backend. Gives the whole
   controller tick (gait, leg IK, whole-body QP, impedance integrator) as the loop saw it, and
   the real-time factor: simulated time / wall time of the loop (plant and controller).
2. Replay: the states of that run are fed, in order, to a fresh :class:`Controller` per QP
   backend (OSQP, ProxSuite), so both solve the same sequence of problems with realistic warm
   starts. Gives the WBC tick (one :meth:`WholeBodyQP.solve`: Pinocchio terms, assembly, update
   and solve) and the controller tick per backend, and their ratio, from the same process.

    python benchmarks/control.py [--seconds 5] [--vx 0.3] [--solver osqp]
"""

from __future__ import annotations

import argparse

import numpy as np

from manway.control import WBCConfig
from manway.controller import Controller, ControllerConfig
from manway.locomotion import Command
from manway.robot import RobotModel
from manway.sim.loop import RunLog, simulate
from manway.sim.plant import MuJoCoPlant
from manway.types import RobotState
from manway.walk import open_column

#: Standing height the trot holds, m (the keyframe's).
HEIGHT_M = 0.2686
SOLVERS = ("osqp", "proxsuite")
#: Targets: WBC tick p99, controller tick p99 (ms), closed-loop real-time factor.
WBC_P99_MS = 0.5
CONTROLLER_P99_MS = 1.0
REAL_TIME_FACTOR = 1.0


def _config(solver: str) -> ControllerConfig:
    return ControllerConfig(wbc=WBCConfig(solver=solver))


def closed_loop(robot: RobotModel, command: Command, seconds: float, solver: str) -> RunLog:
    """The trot in MuJoCo, from the standing keyframe."""
    plant = MuJoCoPlant(column=open_column())
    plant.reset()
    controller = Controller(robot, _config(solver))
    return simulate(plant, controller, lambda state: command, seconds, h_gait=1.0)


def replay(
    robot: RobotModel, command: Command, states: list[RobotState], solver: str
) -> tuple[np.ndarray, np.ndarray, int]:
    """Controller tick and WBC tick times (s) over ``states``, and the QP fallbacks."""
    controller = Controller(robot, _config(solver))
    tick = np.empty(len(states))
    wbc = np.empty(len(states))
    for k, state in enumerate(states):
        _, info = controller.step(state, command, 1.0)
        tick[k], wbc[k] = info.tick_s, info.wbc_s
    return tick, wbc, controller.wbc.failures


def _ms(times_s: np.ndarray) -> tuple[float, float, float]:
    p50, p99 = np.percentile(times_s, [50, 99]) * 1e3
    return float(p50), float(p99), float(times_s.max() * 1e3)


def _verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated time, s")
    parser.add_argument("--vx", type=float, default=0.3, help="trot speed, m/s")
    parser.add_argument("--solver", choices=SOLVERS, default="osqp", help="closed-loop backend")
    args = parser.parse_args()
    robot = RobotModel()
    command = Command(height=HEIGHT_M, vx=args.vx)

    log = closed_loop(robot, command, args.seconds, args.solver)
    a = log.arrays()
    sim_s = len(a["t"]) * 1e-3
    rtf = sim_s / log.wall_s
    states = [
        RobotState(q=q, v=v, t=float(t)) for q, v, t in zip(a["q"], a["v"], a["t"], strict=True)
    ]
    print(
        f"trot at vx = {args.vx:g} m/s, {sim_s:g} s simulated ({len(states)} ticks), "
        f"fell: {log.fell}{' (' + log.fall_reason + ')' if log.fell else ''}"
    )

    print("\nreplay of the recorded states, per QP backend (ms):")
    print(f"{'':24s}{'p50':>8s}{'p99':>8s}{'max':>8s}  target")
    p50, p99 = {}, {}
    for solver in SOLVERS:
        tick, wbc, failures = replay(robot, command, states, solver)
        w50, w99, wmax = _ms(wbc)
        c50, c99, cmax = _ms(tick)
        p50[solver], p99[solver] = w50, w99
        print(
            f"{'WBC ' + solver:24s}{w50:8.3f}{w99:8.3f}{wmax:8.3f}  p99 <= {WBC_P99_MS} ms: "
            f"{_verdict(w99 <= WBC_P99_MS)}  (fallbacks {failures})"
        )
        print(
            f"{'controller ' + solver:24s}{c50:8.3f}{c99:8.3f}{cmax:8.3f}  p99 <= "
            f"{CONTROLLER_P99_MS} ms: {_verdict(c99 <= CONTROLLER_P99_MS)}"
        )
    print(
        f"WBC ratio osqp / proxsuite: p50 {p50['osqp'] / p50['proxsuite']:.2f}, "
        f"p99 {p99['osqp'] / p99['proxsuite']:.2f}"
    )

    c50, c99, cmax = _ms(a["tick_s"])
    w50, w99, wmax = _ms(a["wbc_s"])
    print(f"\nclosed loop ({args.solver}, ms):")
    print(f"{'':24s}{'p50':>8s}{'p99':>8s}{'max':>8s}  target")
    print(
        f"{'WBC':24s}{w50:8.3f}{w99:8.3f}{wmax:8.3f}  p99 <= {WBC_P99_MS} ms: "
        f"{_verdict(w99 <= WBC_P99_MS)}"
    )
    print(
        f"{'controller':24s}{c50:8.3f}{c99:8.3f}{cmax:8.3f}  p99 <= {CONTROLLER_P99_MS} ms: "
        f"{_verdict(c99 <= CONTROLLER_P99_MS)}"
    )
    print(
        f"real-time factor {rtf:.2f} ({sim_s:g} s in {log.wall_s:.1f} s wall)  "
        f">= {REAL_TIME_FACTOR:g}: {_verdict(rtf >= REAL_TIME_FACTOR)}"
    )


if __name__ == "__main__":
    main()
