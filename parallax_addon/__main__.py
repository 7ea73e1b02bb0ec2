"""Command line: `python -m parallax_addon {demo,bench-build}` (bpy as a Python module)."""

import argparse
import sys


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m parallax_addon", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="POM vs true displacement on a bundled material")
    demo.add_argument("--out", default="out/demo")
    demo.add_argument("--asset", default="bricks", choices=("bricks", "toybox"))
    demo.add_argument("--resolution", type=int, default=256)
    demo.add_argument("--samples", type=int, default=16)
    demo.add_argument("--layers", type=int, default=32)
    demo.add_argument("--scale", type=float, default=0.04)
    bench_build = sub.add_parser("bench-build", help="group build time and node count per method/layers")
    bench_build.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    if args.command == "demo":
        from . import demo as job

        job.run(out=args.out, asset=args.asset, resolution=args.resolution, samples=args.samples,
                layers=args.layers, scale=args.scale)
    elif args.command == "bench-build":
        from . import bench_build

        bench_build.run(repeats=args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
