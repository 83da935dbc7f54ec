"""The ``manway`` command line."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from manway.experiments.result import RunResult
    from manway.transition.solve import SolveProgress

__all__ = ["main"]


def _cmd_model(args: argparse.Namespace) -> int:
    from manway.model_info import model_info

    info = model_info()
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for key, value in info.items():
            print(f"{key}: {value}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from manway.sim.plant import MuJoCoPlant
    from manway.sim.render import render_png

    plant = MuJoCoPlant()
    render_png(
        plant.model, plant.data, args.out, camera=args.camera, width=args.width, height=args.height
    )
    print(f"wrote {args.out}")
    return 0


def _cmd_walk(args: argparse.Namespace) -> int:
    from manway.experiments import run
    from manway.experiments.specs import OutputConfig
    from manway.experiments.walk import WalkConfig

    config = WalkConfig(
        gait=args.gait,
        vx_mps=args.vx,
        vy_mps=args.vy,
        wz_radps=args.wz,
        duration_s=args.seconds,
        output=OutputConfig(video=not args.no_video),
    )
    return _report(run(config, args.out, progress=False), args.out)


def _cmd_plot_reduced(args: argparse.Namespace) -> int:
    from manway.safety.reduced_sim import plot_reduced_scenario

    metrics = plot_reduced_scenario(args.out)
    print(json.dumps(metrics, indent=2, default=float))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from manway.experiments import load_experiment, run

    config = load_experiment(args.experiment, args.set)
    return _report(run(config, args.out, progress=not args.quiet), args.out)


def _cmd_campaign(args: argparse.Namespace) -> int:
    """A campaign completed is exit 0, whatever its runs' verdicts (they are in summary.json);
    a replay is 0 when it reproduced its run's metrics, 1 when it did not."""
    from manway.errors import ConfigError
    from manway.experiments.campaign import load_campaign, replay, run_campaign

    if args.replay is not None:
        if args.set or args.address or args.workers:
            raise ConfigError(
                "--replay re-runs a campaign's run as it was: no --set, --address or --workers"
            )
        result, differ = replay(args.target, args.replay)
        out = args.target / "runs" / str(args.replay) / "replay"
        print(f"wrote {out}/metrics.json" + (f", {result.video.name}" if result.video else ""))
        for key, (before, after) in differ.items():
            print(f"manway: replay differs in {key}: {before!r} -> {after!r}", file=sys.stderr)
        return 1 if differ else 0
    if args.out is None:
        raise ConfigError("manway campaign FILE needs --out DIR (or DIR --replay K)")
    campaign = load_campaign(args.target, args.set)
    summary = run_campaign(
        campaign, args.out, address=args.address, progress=not args.quiet, workers=args.workers
    )
    shown = {k: v for k, v in summary.items() if k != "failures"}
    print(json.dumps(shown, indent=2, default=str))
    print(f"wrote {args.out}/summary.json, runs.parquet, report.png")
    return 0


def _check_out_dir(out: Path) -> None:
    """Refuse an output location that cannot be written, before anything long runs."""
    from manway.errors import ConfigError

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a directory")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: {probe} is not writable")


def _report(result: RunResult, out: Path) -> int:
    """Print the metrics and the files written; the exit code follows the run's verdict."""
    print(json.dumps(result.metrics, indent=2, default=str))
    files = [p.name for p in result.figures] + ([result.video.name] if result.video else [])
    print(f"wrote {out}/metrics.json" + "".join(f", {name}" for name in files))
    if not result.success:
        print(f"manway: run failed: {result.failure_reason}", file=sys.stderr)
    return 0 if result.success else 1


def _cmd_transition_plan(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from manway.errors import ConfigError
    from manway.geometry import TRAY_SPACING_M
    from manway.transition import default_plan_path, main_plan
    from manway.transition.library import transition_config

    spacing_m = TRAY_SPACING_M if args.spacing_m is None else args.spacing_m
    config = transition_config(spacing_m, args.tray_above)
    if args.out is None and (args.tray_above or args.spacing_m is not None):
        raise ConfigError(
            "--tray-above and --spacing-m solve another problem than the shipped plan's: "
            "give --out PATH"
        )
    target = default_plan_path(args.direction) if args.out is None else args.out
    # Checked before the solve: a minute of IPOPT must not end on an unwritable path.
    _check_out_dir(target.parent)
    bar = tqdm(unit="it", disable=args.quiet, bar_format="{desc} {n} it {postfix}")

    def progress(step: SolveProgress) -> None:
        bar.set_description(step.label)
        bar.total = step.max_iter
        bar.n = step.iteration
        bar.set_postfix(cost=f"{step.cost:.4g}", violation=f"{step.violation:.1e}")

    try:
        saved = main_plan(args.direction, args.out, progress=progress, config=config)
    finally:
        bar.close()
    print(json.dumps(saved.plan.metadata.get("solver", {}), indent=2, default=str))
    print(f"wrote {saved.npz} and {saved.json}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    """Serve the replay until Ctrl-C (exit 0), or with --export write it to one file."""
    from manway.viewer import ReplayViewer, export_replay, open_replay

    replay = open_replay(args.dir, args.run)
    if args.export is not None:
        summary = export_replay(replay, args.export)
        print(f"wrote {args.export}: {summary.frames} frames, {summary.duration_s:.2f} s")
        return 0
    # Ctrl-C (SIGINT) stops the viewer even when its parent ignores SIGINT, as a test
    # runner's workers do: an ignored signal is inherited, and Python then installs no handler.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    viewer = ReplayViewer(replay, port=args.port, title=str(replay.path.parent))
    print(f"manway view: http://localhost:{viewer.port} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    viewer.stop()
    # Leave now: viser's callback pool is joined at interpreter exit, and a callback still in
    # flight when its event loop stopped can wait on that loop for ever (a Ctrl-C that did not
    # end the process was seen). The viewer holds nothing that needs writing.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="manway", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("model", help="print the robot model's dimensions and limits")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("render", help="render the default scene with the robot standing")
    p.add_argument("--out", type=Path, default=Path("scene.png"))
    p.add_argument("--camera", default="overview", choices=["overview", "side"])
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=720)
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("walk", help="walk one gait at a constant command in MuJoCo")
    p.add_argument("--gait", choices=["trot", "crawl"], default="trot")
    p.add_argument("--vx", type=float, default=0.3, help="m/s, body frame")
    p.add_argument("--vy", type=float, default=0.0, help="m/s, body frame")
    p.add_argument("--wz", type=float, default=0.0, help="rad/s")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--out", type=Path, default=Path("out/walk"))
    p.add_argument("--no-video", action="store_true")
    p.set_defaults(func=_cmd_walk)

    p = sub.add_parser("run", help="run an experiment file (experiments/*.toml)")
    p.add_argument("experiment", type=Path)
    p.add_argument("--out", type=Path, default=Path("out/run"))
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter, VALUE read as TOML (e.g. manway.center=[0.6,0.1])",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "campaign",
        help="a randomised campaign on Ray (FILE --out DIR), or one of its runs again "
        "(DIR --replay K)",
    )
    p.add_argument("target", type=Path, help="the campaign file, or with --replay its DIR")
    p.add_argument("--out", type=Path, default=None, help="the campaign's directory")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a campaign parameter, VALUE read as TOML (e.g. campaign.runs=4)",
    )
    p.add_argument("--address", default=None, help="a Ray cluster's address (default: local)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="runs at a time on the local Ray (default: one per core)",
    )
    p.add_argument("--replay", type=int, default=None, metavar="K", help="re-run run K, video on")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_campaign)

    p = sub.add_parser("transition", help="tray-to-tray transitions (optimal control)")
    tsub = p.add_subparsers(dest="action", required=True)
    t = tsub.add_parser("plan", help="solve a transition and save it (default: the shipped plan)")
    t.add_argument("--direction", choices=["down", "up"], required=True)
    t.add_argument("--out", type=Path, default=None, help="npz path (default: the shipped plan)")
    t.add_argument(
        "--spacing-m",
        type=float,
        default=None,
        help="tray spacing, m (default: the shipped plans')",
    )
    t.add_argument(
        "--tray-above",
        action="store_true",
        help="below the column's top: keep clear of the tray above, the arm low at both ends",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_transition_plan)

    p = sub.add_parser("view", help="a run's interactive replay in the browser (docs/viewer.md)")
    p.add_argument("dir", type=Path, help="a run directory (its replay.npz), or a campaign's")
    p.add_argument("--port", type=int, default=8080, help="the server's port (default 8080)")
    p.add_argument("--run", type=int, default=None, metavar="K", help="run K of a campaign DIR")
    p.add_argument(
        "--export", type=Path, default=None, metavar="FILE", help="write FILE (.html or .viser)"
    )
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("plot", help="figures that need no simulator")
    plot = p.add_subparsers(dest="figure", required=True)
    r = plot.add_parser("reduced", help="the paper's scenario on the reduced model alone")
    r.add_argument("--out", type=Path, default=Path("reduced.png"))
    r.set_defaults(func=_cmd_plot_reduced)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 the run succeeded; 1 it ran and failed (its reason in metrics.json);
    2 bad input (one line naming the key or file); 3 an internal error (one line naming the
    log file that holds the traceback)."""
    from manway.errors import ManwayError

    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except ManwayError as exc:
        print(f"manway: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the one place that turns a bug into exit 3
        fd, log = tempfile.mkstemp(prefix="manway-crash-", suffix=".log")
        with os.fdopen(fd, "w") as f:
            traceback.print_exc(file=f)
        print(f"manway: internal error ({type(exc).__name__}); traceback in {log}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
