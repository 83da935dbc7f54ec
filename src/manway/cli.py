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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
