"""How well the robot knew its state: the observation the policy acted on against the
simulator's truth, per tick, for every experiment's metrics.json and its estimation figure.

A scorer (it reads ground truth beside the loop; nothing here reaches the policy). One
:class:`EstimationScorer` spans a whole mission: each stage's loop gets the same hook.

Contacts are scored against MuJoCo's contact list with the contact carrying more than
``LOADED_N`` (at lift-off an unloaded ball stays in the list for some 10 ms while the leg
starts to rise; docs/estimation.md). A touchdown is a loaded contact that begins after at least
``TOUCHDOWN_GAP_TICKS`` unloaded ticks and lasts ``TOUCHDOWN_HOLD_TICKS``; its delay is the
ticks until the detector says so (0 when it already did), at most ``MAX_DELAY_TICKS``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from manway.robot import CONTACT_POINTS, yaw_of
from manway.robot.conventions import base_rotation
from manway.sim.ground_truth import contact_point_forces
from manway.sim.plant import MuJoCoPlant
from manway.sim.sensing import EstimatedSensing, Sensing
from manway.sim.tick_records import TickRecords
from manway.types import Observation

__all__ = ["LOADED_N", "EstimationScorer"]

#: A listed contact counts as true above this normal force, N.
LOADED_N = 1.0
TOUCHDOWN_GAP_TICKS = 20
TOUCHDOWN_HOLD_TICKS = 20
MAX_DELAY_TICKS = 100
_N = len(CONTACT_POINTS)


class EstimationScorer:
    """The loop hook: per tick, the observed and the true base position (world, m), velocity
    (world, m/s) and heading (rad), the position uncertainty, the detected contacts, the
    detector's probabilities (the booleans as 0/1 on ideal sensing) and the true normal forces,
    in :class:`~manway.sim.tick_records.TickRecords` of ``capacity`` rows (the run's ticks)."""

    def __init__(self, sensing: Sensing, capacity: int = 4096) -> None:
        self.sensing = sensing
        self.mode = "estimated" if isinstance(sensing, EstimatedSensing) else "ideal"
        self.records = TickRecords(
            {
                "t": ((), float),
                "p_true": ((3,), float),
                "p_est": ((3,), float),
                "v_true": ((3,), float),
                "v_est": ((3,), float),
                "yaw_true": ((), float),
                "yaw_est": ((), float),
                "std": ((), float),
                "detected": ((_N,), bool),
                "probability": ((_N,), float),
                "force": ((_N,), float),
            },
            capacity,
        )

    def before_step(
        self, tick: int, observation: Observation, info: Any, plant: MuJoCoPlant
    ) -> None:
        truth, est = plant.state(), observation.state
        sensing = self.sensing
        self.records.append(
            t=truth.t,
            p_true=truth.q[0:3],
            p_est=est.q[0:3],
            v_true=base_rotation(truth.q) @ truth.v[0:3],
            v_est=base_rotation(est.q) @ est.v[0:3],
            yaw_true=yaw_of(truth.q),
            yaw_est=yaw_of(est.q),
            std=observation.position_std_m,
            detected=observation.contact,
            probability=sensing.detector.probability
            if isinstance(sensing, EstimatedSensing)
            else observation.contact,
            force=contact_point_forces(plant),
        )

    def after_step(self, tick: int, plant: MuJoCoPlant) -> None:
        return None

    # ---------------------------------------------------------------------------- verdicts
    def loaded(self) -> np.ndarray:
        """(n, 5) bool: the true contacts."""
        return self.records["force"] > LOADED_N

    def touchdown_delays_ticks(self) -> np.ndarray:
        """Every touchdown's detection delay, ticks (see the module docstring)."""
        r = self.records
        truth, detected = self.loaded(), r["detected"]
        delays: list[int] = []
        for i in range(_N):
            on = truth[:, i]
            for k in np.flatnonzero(on[1:] & ~on[:-1]) + 1:
                before = on[max(0, k - TOUCHDOWN_GAP_TICKS) : k]
                if k < TOUCHDOWN_GAP_TICKS or before.any():
                    continue
                if not on[k : k + TOUCHDOWN_HOLD_TICKS].all():
                    continue
                found = np.flatnonzero(detected[k : k + MAX_DELAY_TICKS, i])
                delays.append(int(found[0]) if found.size else MAX_DELAY_TICKS)
        return np.asarray(delays, dtype=float)

    def metrics(self, dt_s: float) -> dict[str, Any]:
        """``estimation`` and ``contact_detection`` of metrics.json (docs/estimation.md)."""
        r = self.records
        if len(r) == 0:
            return {"estimation": {"mode": self.mode}, "contact_detection": {}}
        position = np.linalg.norm(r["p_est"] - r["p_true"], axis=1)
        velocity = np.linalg.norm(r["v_est"] - r["v_true"], axis=1)
        yaw = np.abs(np.remainder(r["yaw_est"] - r["yaw_true"] + math.pi, 2 * math.pi) - math.pi)
        truth, detected = self.loaded(), r["detected"]
        tp = int(np.sum(truth & detected))
        wrong = int(np.sum(truth != detected))
        delays_ms = self.touchdown_delays_ticks() * dt_s * 1e3
        return {
            "estimation": {
                "mode": self.mode,
                "velocity_rms_mps": float(np.sqrt(np.mean(velocity**2))),
                "position_error_final_m": float(position[-1]),
                "position_error_max_m": float(np.max(position)),
                "horizontal_error_final_m": float(
                    np.linalg.norm(r["p_est"][-1, :2] - r["p_true"][-1, :2])
                ),
                "yaw_error_max_rad": float(np.max(yaw)),
                "position_std_max_m": float(np.max(r["std"])),
            },
            "contact_detection": {
                "f1": 2 * tp / (2 * tp + wrong) if tp + wrong else 1.0,
                "touchdowns": int(delays_ms.size),
                "touchdown_delay_p50_ms": float(np.percentile(delays_ms, 50))
                if delays_ms.size
                else 0.0,
                "touchdown_delay_p95_ms": float(np.percentile(delays_ms, 95))
                if delays_ms.size
                else 0.0,
            },
        }

    def plot(self, path: Path) -> None:
        """The estimation figure: the estimated against the true base path and velocity, and
        the contact probabilities over the true contacts."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        r = self.records
        fig = plt.figure(figsize=(11, 8), constrained_layout=True)
        grid = fig.add_gridspec(3 + _N, 2, width_ratios=(1, 1.6))
        ax = fig.add_subplot(grid[:, 0])
        ax.plot(*r["p_true"][:, :2].T, "k-", lw=1.2, label="true")
        ax.plot(*r["p_est"][:, :2].T, "C1--", lw=1.0, label=f"observed ({self.mode})")
        ax.set(xlabel="x (m)", ylabel="y (m)", title="base path")
        ax.axis("equal")
        ax.legend(loc="best", fontsize=8)
        t = r["t"]
        for j, axis in enumerate("xyz"):
            a = fig.add_subplot(grid[j, 1])
            a.plot(t, r["v_true"][:, j], "k-", lw=0.8)
            a.plot(t, r["v_est"][:, j], "C1-", lw=0.6, alpha=0.8)
            a.set_ylabel(f"v{axis} (m/s)")
            a.tick_params(labelbottom=False)
        loaded = self.loaded()
        for i, name in enumerate(CONTACT_POINTS):
            a = fig.add_subplot(grid[3 + i, 1])
            a.fill_between(t, 0, loaded[:, i], step="post", color="0.8", lw=0, label="true")
            a.plot(t, r["probability"][:, i], "C0-", lw=0.7, label="probability")
            a.set(ylim=(-0.05, 1.05), ylabel=name)
            if i < _N - 1:
                a.tick_params(labelbottom=False)
        a.set_xlabel("t (s)")
        fig.savefig(path, dpi=110)
        plt.close(fig)
