"""A campaign's results: one row per run (runs.parquet), the summary (summary.json) and the
report figure (report.png)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from manway.experiments.campaign import Scenario

__all__ = [
    "TIMING_KEYS",
    "campaign_rows",
    "h_path_key",
    "summarize",
    "wilson_interval",
    "write_parquet",
    "write_report",
]

#: Metrics measured on the wall clock: a replay need not reproduce them.
TIMING_KEYS = frozenset(
    {
        "wall_time_s",
        "controller_tick_p50_ms",
        "controller_tick_p99_ms",
        "controller_tick_max_ms",
        "deadline_misses",
    }
)
#: The least h_path of a run, by preference: the paper's ellipse, then the older name.
_H_PATH_KEYS = ("min_h_path_paper", "min_h_path")
#: The standard normal's 97.5 % quantile: a two-sided 95 % interval.
_Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion: with p = s/n,
    (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n); (0, 1) for n = 0."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # At p = 0 or 1 the bound is exactly 0 or 1; the float sum leaves a rounding error.
    low = 0.0 if successes == 0 else centre - half
    high = 1.0 if successes == n else centre + half
    return (low, high)


def h_path_key(row: dict[str, Any]) -> str | None:
    """The row's least-h_path key (the paper's ellipse preferred), or None."""
    return next((key for key in _H_PATH_KEYS if row.get(key) is not None), None)


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


def campaign_rows(out_dir: Path, scenarios: list[Scenario], kind: str) -> list[dict[str, Any]]:
    """One row per scenario: its number, status, verdict, failure stage and reason, redraws,
    drawn factors, and the run's scalar metrics (a missing or unreadable metrics.json is a
    run with status ``missing``)."""
    rows = []
    for scenario in scenarios:
        path = Path(out_dir) / "runs" / str(scenario.k) / "metrics.json"
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            record = {"status": "missing"}
        status = record.get("status", "missing")
        success = bool(status == "done" and record.get("success"))
        if status == "done":
            stage = "" if success else str(record.get("failed_stage") or kind)
            failure = record.get("failure_reason") or ""
            if isinstance(failure, dict):
                failure = f"{failure.get('code')}: {failure.get('detail')}"
            reason = str(failure)
        else:
            stage, reason = status, str(record.get("error", f"metrics.json is {status}"))
        row: dict[str, Any] = {
            "run": scenario.k,
            "status": status,
            "success": success,
            "stage": stage,
            "reason": reason,
            "redraws": scenario.redraws,
        }
        row.update({f"factor_{name}": value for name, value in scenario.factors.items()})
        skip = {"status", "success", "failure_reason", "experiment", "config", "error"}
        row.update({k: v for k, v in record.items() if k not in skip and _scalar(v)})
        rows.append(row)
    return rows


def write_parquet(rows: list[dict[str, Any]], path: Path) -> None:
    """The rows as a Parquet table (columns: the union of the rows' keys, absent = null),
    written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(dict.fromkeys(key for row in rows for key in row))
    table = pa.Table.from_pydict({c: [row.get(c) for row in rows] for c in columns})
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


def _violated(row: dict[str, Any]) -> bool:
    """A foot touched down in (or sank into) the manway, or the base entered h_path < 0."""
    key = h_path_key(row)
    entered = key is not None and row[key] < 0.0
    feet = (row.get("touchdowns_in_manway") or 0) + (row.get("feet_into_manway") or 0)
    return bool(entered or feet > 0)


def summarize(rows: list[dict[str, Any]], computed: int, wall_s: float) -> dict[str, Any]:
    """summary.json: counts, the success rate with its Wilson 95 % interval, the failures, and
    the throughput of this invocation (runs it computed per wall-clock hour)."""
    n = len(rows)
    succeeded = sum(row["success"] for row in rows)
    falls = sum(bool(row.get("fell")) for row in rows)
    misses = sum(
        row["status"] == "done" and not row["success"] and not row.get("fell") for row in rows
    )
    return {
        "runs": n,
        "succeeded": succeeded,
        "success_rate": succeeded / n if n else math.nan,
        "success_ci95": list(wilson_interval(succeeded, n)),
        "safety_violations": sum(_violated(row) for row in rows),
        "falls": falls,
        "goal_misses": misses,
        # Runs that did not finish (an internal error, a missing metrics.json): failures, and
        # counted, so that the rate and the counts add up to the runs.
        "crashed": sum(row["status"] != "done" for row in rows),
        "redraws": sum(row["redraws"] for row in rows),
        "engine": "ray",
        "failures": [
            {"run": row["run"], "stage": row["stage"], "reason": row["reason"]}
            for row in rows
            if not row["success"]
        ],
        "computed_runs": computed,
        "wall_time_s": wall_s,
        "runs_per_hour": 3600.0 * computed / wall_s if computed and wall_s > 0 else 0.0,
    }


def _column(rows: list[dict[str, Any]], key: str | None) -> np.ndarray:
    values = [row.get(key) if key else None for row in rows]
    return np.array([math.nan if v is None else float(v) for v in values])


def write_report(rows: list[dict[str, Any]], path: Path) -> None:
    """report.png: each randomised factor against the verdict (runs as dots, success at 1,
    failure at 0, and the success rate of each quarter of the factor's range), then the
    distributions of the least h_path and of the least foothold clearance to the manway."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    factors = [
        key
        for key in dict.fromkeys(k for row in rows for k in row)
        if key.startswith("factor_") and np.ptp(_column(rows, key)) > 0.0
    ]
    success = np.array([float(row["success"]) for row in rows])
    panels = len(factors) + 2
    cols = 4
    fig, axes = plt.subplots(
        math.ceil(panels / cols), cols, figsize=(4 * cols, 3 * math.ceil(panels / cols))
    )
    axes = np.atleast_1d(axes).reshape(-1)
    for ax, key in zip(axes, factors, strict=False):
        x = _column(rows, key)
        ax.plot(x, success, "o", alpha=0.5, color="tab:blue")
        edges = np.linspace(x.min(), x.max(), 5)
        which = np.clip(np.digitize(x, edges[1:-1]), 0, 3)
        rate = [success[which == b].mean() if np.any(which == b) else math.nan for b in range(4)]
        ax.step(edges, [*rate, rate[-1]], where="post", color="tab:red", label="success rate")
        ax.set_xlabel(key.removeprefix("factor_"))
        ax.set_ylim(-0.1, 1.1)
        ax.set_ylabel("success")
    h_keys = [h_path_key(row) for row in rows]
    h = np.array([_column([row], key)[0] for row, key in zip(rows, h_keys, strict=True)])
    for ax, values, label in (
        (axes[len(factors)], h, "least h_path (base, filter phase)"),
        (
            axes[len(factors) + 1],
            _column(rows, "min_foothold_clearance_m"),
            "least foothold clearance to the manway, m",
        ),
    ):
        finite = values[np.isfinite(values)]
        if finite.size:
            ax.hist(finite, bins=max(5, min(30, finite.size)), color="tab:gray")
        ax.axvline(0.0, color="tab:red", lw=1)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
    for ax in axes[panels:]:
        ax.axis("off")
    n = len(rows)
    fig.suptitle(f"campaign: {int(success.sum())}/{n} runs succeeded")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
