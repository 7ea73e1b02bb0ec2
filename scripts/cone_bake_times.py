"""Cone step map bake time (cone_maps.bake) at 256, 512, 1024 and 2048 px, and how far the default bake
(exact within EXACT_RADIUS rings, bounded from below beyond) is from the exact one where both ran.

    .venv/bin/python scripts/cone_bake_times.py [--exact-up-to N] [--sizes 256,512,1024,2048]
                                                [--maps bricks,fbm_rough]

Maps: the bundled bricks map nearest-upscaled to each size, and numpy_sweep.fbm(size, 0.85) (fbm_rough
generated at that size). The exact bake (exact_radius=None) runs up to --exact-up-to px (default 1024:
its cost grows about 16x per doubling). One process, one thread of numpy; prints a Markdown table of
CPU seconds (this process's, which other jobs on a shared machine inflate less than the wall clock).
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np

from parallax_addon import cone_maps
from parallax_addon.bench import numpy_sweep


def maps(size, names):
    if "bricks" in names:
        bricks = numpy_sweep.load("bricks")
        yield "bricks", np.kron(bricks, np.ones((size // bricks.shape[0],) * 2, np.float32))
    if "fbm_rough" in names:
        yield "fbm_rough", numpy_sweep.fbm(size, numpy_sweep.FBM["fbm_rough"])


def timed(values, exact_radius):
    start = time.process_time()
    cone = cone_maps.bake(values, exact_radius=exact_radius)[1]
    return time.process_time() - start, cone


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exact-up-to", type=int, default=1024)
    parser.add_argument("--sizes", default="256,512,1024,2048")
    parser.add_argument("--maps", default="bricks,fbm_rough")
    args = parser.parse_args(argv)
    print("| map | px | bake (CPU s) | exact bake (CPU s) | texels equal to exact | mean cone / exact |")
    print("|---|---|---|---|---|---|")
    for size in (int(s) for s in args.sizes.split(",")):
        for name, values in maps(size, args.maps.split(",")):
            seconds, cone = timed(values, cone_maps.EXACT_RADIUS)
            cells = ["-", "-", "-"]
            if size <= args.exact_up_to:
                exact_seconds, exact = timed(values, None)
                assert (cone <= exact).all(), "the bound widened a cone"
                cells = ["{:.1f}".format(exact_seconds), "{:.3f}".format((cone == exact).mean())]
                cells.append("{:.3f}".format((cone / exact).mean()))
            print("| {} | {} | {:.1f} | {} |".format(name, size, seconds, " | ".join(cells)), flush=True)


if __name__ == "__main__":
    main()
