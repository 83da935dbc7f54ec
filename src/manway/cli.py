"""The ``manway`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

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
    from manway.walk import WalkSpec, run_walk

    spec = WalkSpec(gait=args.gait, vx=args.vx, vy=args.vy, wz=args.wz, seconds=args.seconds)
    metrics = run_walk(spec, args.out, video=not args.no_video)
    print(json.dumps(metrics, indent=2))
    return 1 if metrics["fell"] else 0


def _cmd_plot_reduced(args: argparse.Namespace) -> int:
    from manway.safety.reduced_sim import plot_reduced_scenario

    metrics = plot_reduced_scenario(args.out)
    print(json.dumps(metrics, indent=2, default=float))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import tomllib

    from manway.errors import ConfigError

    try:
        kind = tomllib.loads(args.experiment.read_text()).get("experiment", "approach")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read {args.experiment}: {exc}") from None
    if kind == "approach":
        from manway.experiment import load_approach, run_approach

        config = load_approach(args.experiment, args.set)
        result = run_approach(config, args.out, progress=not args.quiet)
        metrics = {k: v for k, v in result.metrics.items() if k != "config"}
        figure = "fig8.png"
        video = ", run.mp4" if config.output.video else ""
    elif kind == "descent":
        from manway.descent import load_descent, run_descent

        config = load_descent(args.experiment, args.set)
        metrics = run_descent(config, args.out, progress=not args.quiet)
        figure = "fig8.png, fig6.png" + (", fig6_up.png" if config.climb_back else "")
        video = ", run.mp4" if config.approach.output.video else ""
    elif kind == "transition":
        from manway.transition.experiment import load_transition, run_transition

        config = load_transition(args.experiment, args.set)
        metrics = run_transition(config, args.out, progress=not args.quiet).metrics
        figure = "fig6.png"
        video = ", run.mp4" if config.output.video else ""
    else:
        raise ConfigError(f"{args.experiment}: unknown experiment {kind!r}")
    print(json.dumps(metrics, indent=2))
    print(f"wrote {args.out}/metrics.json, {figure}{video}")
    # A run that fails its own success criterion exits 1, so scripts can tell.
    return 0 if metrics["success"] else 1


def _cmd_transition_plan(args: argparse.Namespace) -> int:
    from manway.transition import main_plan

    plan = main_plan(args.direction, args.out, progress=not args.quiet)
    print(json.dumps(plan.metadata.get("solver", {}), indent=2, default=str))
    return 0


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

    p = sub.add_parser("transition", help="tray-to-tray transitions (optimal control)")
    tsub = p.add_subparsers(dest="action", required=True)
    t = tsub.add_parser("plan", help="solve a transition and save it (default: the shipped plan)")
    t.add_argument("--direction", choices=["down", "up"], required=True)
    t.add_argument("--out", type=Path, default=None, help="npz path (default: the shipped plan)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_transition_plan)

    p = sub.add_parser("plot", help="figures that need no simulator")
    plot = p.add_subparsers(dest="figure", required=True)
    r = plot.add_parser("reduced", help="the paper's scenario on the reduced model alone")
    r.add_argument("--out", type=Path, default=Path("reduced.png"))
    r.set_defaults(func=_cmd_plot_reduced)
    return parser


def main(argv: list[str] | None = None) -> int:
    from manway.errors import ManwayError

    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except ManwayError as exc:
        print(f"manway: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
