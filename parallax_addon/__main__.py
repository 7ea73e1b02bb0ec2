"""Command line: `python -m parallax_addon <command>` (bpy as a Python module)."""

import argparse
import importlib
import sys

# Pipeline commands in tools/: command name -> module. Each module has `add_arguments(parser)`,
# `HELP` (one line) and `run(args) -> exit status` (0 ok, 1 something failed, 2 bad usage).
TOOLS = {"batch": "batch", "library": "library", "stress": "stress", "fuzz": "fuzz"}


def build_parser():
    """The whole command line as one argparse parser (main() parses with it; the manual is generated from it)."""
    parser = argparse.ArgumentParser(prog="python -m parallax_addon", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="POM vs true displacement on a bundled material")
    demo.add_argument("--out", default="out/demo", help="folder for the renders and the comparison")
    demo.add_argument("--asset", default="bricks", choices=("bricks", "toybox"), help="bundled material")
    demo.add_argument("--resolution", type=int, default=256, help="render width and height, pixels")
    demo.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel")
    demo.add_argument("--layers", type=int, default=32, help="POM layers")
    demo.add_argument("--scale", type=float, default=0.08, help="relief depth, metres (Object space)")
    bench_build = sub.add_parser("bench-build", help="group build time and node count per method/layers")
    bench_build.add_argument("--repeats", type=int, default=3, help="builds per config (the median is kept)")
    bench = sub.add_parser("bench", help="run time against error: parallax vs true displacement (Cycles)")
    bench.add_argument("--out", default="out/bench", help="folder for bench.csv, bench.json, bench.md and the plots")
    bench.add_argument("--quick", action="store_true", help="2 scenes, 2 configs, small renders (CI)")
    bench.add_argument("--numpy", action="store_true", help="numpy sweep: error against reads, exact hit")
    bench.add_argument("--rays", action="store_true", help="room corner: render time per rays= mode")
    bench.add_argument("--optimize", action="store_true", help="five materials at five distances: api.optimize")
    bench.add_argument("--bump", action="store_true", help="a Bump node on the traced height against fix_bumps")
    bench.add_argument("--height", action="append", help="bundled asset name or image path (repeatable)")
    bench.add_argument(
        "--scene", action="append", choices=("closeup", "floor", "cylinder", "sphere", "lowsun", "sidesun")
    )
    bench.add_argument("--samples", type=int, help="samples of the timed renders (full 8, quick 1)")
    bench.add_argument("--repeats", type=int, help="timed renders per config (full 3, quick 1)")
    bench.add_argument("--no-eevee", action="store_true", help="skip EEVEE compile times")
    bench.add_argument(
        "--config",
        action="append",
        help="only this parallax config, as labelled in the table (repeatable): "
        "'pom 16', 'secant 8+3', 'pom 16 N' (lit by the group's Normal output), 'secant 8+3 S8' (8-step shadow), "
        "'secant 8+3 S8 soft'",
    )
    bench.add_argument(
        "--loop",
        choices=("UNROLL", "ZONE", "both"),
        help="loop of the layered configs (default: ZONE on Blender 5.0+, else UNROLL); both: each config both ways",
    )
    for name, module in TOOLS.items():
        tool = importlib.import_module(f".tools.{module}", __package__)
        tool.add_arguments(sub.add_parser(name, help=tool.HELP, description=tool.__doc__))
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)

    if args.command in TOOLS:
        return importlib.import_module(f".tools.{TOOLS[args.command]}", __package__).run(args)

    if args.command == "demo":
        from .bench import demo as job

        job.run(
            out=args.out,
            asset=args.asset,
            resolution=args.resolution,
            samples=args.samples,
            layers=args.layers,
            scale=args.scale,
        )
    elif args.command == "bench" and args.rays:
        from .bench import rays

        rays.run(out=args.out, samples=args.samples or 16, repeats=args.repeats or 3)
    elif args.command == "bench" and args.bump:
        from .bench import bumps

        bumps.run(out=args.out, samples=args.samples or 8, repeats=args.repeats or 3)
    elif args.command == "bench" and args.optimize:
        from .bench import optimize

        optimize.run(out=args.out, samples=args.samples or 8, repeats=args.repeats or 3)
    elif args.command == "bench" and args.numpy:
        from .bench import numpy_sweep

        numpy_sweep.run(out=args.out, heights=args.height, quick=args.quick)
    elif args.command == "bench":
        from .bench import run as bench

        rows = bench.run(
            out=args.out,
            quick=args.quick,
            heights=args.height,
            scene_names=args.scene,
            samples=args.samples,
            repeats=args.repeats,
            eevee="off" if args.no_eevee else "auto",
            configs=args.config,
            loops=("UNROLL", "ZONE") if args.loop == "both" else (args.loop,) if args.loop else None,
        )
        return 0 if rows else 1
    elif args.command == "bench-build":
        from .bench import build_speed

        build_speed.run(repeats=args.repeats)
    return 0


def _cli():
    """main() with bad input reported as one line (what is wrong, how to fix it) and exit status 2."""
    try:
        return main()
    except (FileNotFoundError, ValueError) as err:  # api.ParallaxError is a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(_cli())
