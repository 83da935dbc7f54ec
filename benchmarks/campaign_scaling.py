"""A campaign's throughput on 1 and on 2 workers: how its runs per hour scale with the cores.

The same campaign (experiments/campaign.toml's first ``--runs`` scenarios, each approach cut
to ``--seconds`` of simulated time so the figure comes in minutes) is run on a local Ray of 1
CPU and then of 2, each into a fresh directory; the summary's ``runs_per_hour`` of each, and
their ratio (ideal: 2.0 on 2 free cores), are printed. Each wall time includes Ray's start and
its workers' imports, as a user's campaign does; with few runs they weigh more, so the ratio is
a lower bound of the long campaigns' scaling.

    python benchmarks/campaign_scaling.py [--runs 4] [--seconds 6]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from manway.experiments.campaign import load_campaign, run_campaign

CAMPAIGN = Path(__file__).resolve().parents[1] / "experiments" / "campaign.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=6.0)
    args = parser.parse_args()
    overrides = [
        f"campaign.runs={args.runs}",
        f'campaign.overrides=["mission.timeout_s={args.seconds!r}"]',
    ]
    rates = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            summary = run_campaign(
                load_campaign(CAMPAIGN, overrides), Path(tmp) / "c", progress=False, workers=workers
            )
        rates[workers] = summary["runs_per_hour"]
        runs, wall = summary["computed_runs"], summary["wall_time_s"]
        print(
            f"{workers} worker(s): {runs} runs in {wall:.1f} s = {rates[workers]:.0f} runs/h "
            f"(on {summary['workers']} CPUs)"
        )
    print(f"scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x (ideal 2.00x)")


if __name__ == "__main__":
    main()
