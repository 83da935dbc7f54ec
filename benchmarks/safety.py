"""Per-call cost of the safety filter and of the foothold re-planner.

Run: ``PYTHONPATH=src python benchmarks/safety.py``. Prints p50 / p99 in microseconds per call,
the closed-form and OSQP paths of the filter on the same inputs in the same run (and their
ratio), and the re-planner called per foothold and batched.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from manway.geometry import Manway
from manway.safety import SafetyFilter, cbf_constraint, paper_barriers
from manway.safety.footholds import FootholdReplanner

REPEATS = 5


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    p50, p99 = np.percentile(np.asarray(samples_ns) / 1e3, [50, 99])
    return float(p50), float(p99)


def _time_calls(call: Callable[..., object], args: list[tuple]) -> list[int]:
    samples = []
    for _ in range(REPEATS):
        for a in args:
            start = time.perf_counter_ns()
            call(*a)
            samples.append(time.perf_counter_ns() - start)
    return samples


def _active_row_instances(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """States near h_path moving towards it, with commands the single-row projection fixes."""
    h_path, _ = paper_barriers()
    probe = SafetyFilter([h_path])
    rng = np.random.default_rng(0)
    out = []
    while len(out) < n:
        angle = rng.uniform(0, 2 * np.pi)
        p = h_path.center + 1.3 * np.array([h_path.a * np.cos(angle), h_path.b * np.sin(angle)])
        v = -0.3 * (p - h_path.center) / np.linalg.norm(p - h_path.center)
        x = np.concatenate([p, v])
        nu_d = rng.normal(scale=0.5, size=2)
        g, r, _ = cbf_constraint(h_path, x, probe.params)
        _, info = probe(x, nu_d)
        if g @ nu_d < r and info.solver == "closed_form":
            out.append((x, nu_d))
    return out


def main() -> None:
    h_path, _ = paper_barriers()
    instances = _active_row_instances(2000)
    closed = SafetyFilter([h_path])
    osqp_only = SafetyFilter([h_path], closed_form=False)
    cf = _percentiles(_time_calls(closed, instances))
    qp = _percentiles(_time_calls(osqp_only, instances))

    replanner = FootholdReplanner.from_manway(Manway())
    rng = np.random.default_rng(1)
    feet = Manway().to_world(rng.uniform([-0.19, -0.28], [0.19, 0.28], (2000, 2)))
    single = _percentiles(_time_calls(replanner, [(f,) for f in feet]))
    batch_ns = []
    for _ in range(REPEATS * 20):
        start = time.perf_counter_ns()
        replanner.replan_many(feet)
        batch_ns.append((time.perf_counter_ns() - start) / len(feet))
    batch = _percentiles(batch_ns)

    print("safety layer, microseconds per call (p50 / p99)")
    print(f"  filter, closed form (one active row)  {cf[0]:8.1f} / {cf[1]:8.1f}")
    print(f"  filter, OSQP on the same inputs       {qp[0]:8.1f} / {qp[1]:8.1f}")
    print(f"  OSQP / closed form (p50)              {qp[0] / cf[0]:8.2f}x")
    print(f"  foothold replan, one call             {single[0]:8.1f} / {single[1]:8.1f}")
    print(f"  foothold replan, per point in a batch {batch[0]:8.3f} / {batch[1]:8.3f}")


if __name__ == "__main__":
    main()
