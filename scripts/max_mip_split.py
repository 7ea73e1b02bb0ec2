"""Whether another split of max-mip's read budget (traversal steps + tail secant steps) meets the goal
where the default misses: p99 texel error against the exact first hit (max_mip.exact_hit) on the maps
and views where `bench --numpy`'s goals table misses, 2048 seeded rays, 0.08 UV of relief.

    .venv/bin/python scripts/max_mip_split.py      # about 2 minutes on 2 cores
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np

from parallax_addon import max_mip, relief_maps
from parallax_addon import numpy_parallax as npx
from parallax_addon.bench import exact_goals

MAPS = [("fbm6", 1024), ("sine", 256), ("block_bricks", 256), ("fbm6", 256), ("ridges", 256)]
BUDGETS = ((20, 32), (10, 48))  # (elevation in degrees, reads per point): the issue's
TAIL_REFINE = (3, 5, 8, 12)  # the tail's secant steps; the traversal gets the rest of the budget


def main():
    print("| map | px | elevation | reads | " + " | ".join("steps+{}".format(r) for r in TAIL_REFINE) + " |")
    print("|---|---|---|---|" + "---|" * len(TAIL_REFINE))
    for name, res in MAPS:
        values = relief_maps.MAPS[name](res)
        heights = npx.HeightField(values)
        for elevation, reads in BUDGETS:
            uv, view = exact_goals._rays(2048, elevation, np.random.default_rng(7))
            exact, _ = max_mip.exact_hit(uv, view, max_mip.depth_of(values), exact_goals.SCALE)
            cells = []
            for refine in TAIL_REFINE:
                steps = reads - max_mip.tail_reads(refine)
                r = npx.trace("maxmip", uv, view, heights, exact_goals.SCALE, layers=steps, refine_steps=refine)
                p99 = npx.error_summary(npx.texel_error(r.uv, exact, values.shape[::-1]))["p99"]
                cells.append("{}+{}: {:.3f}".format(steps, refine, p99))
            print("| {} | {} | {} | {} | {} |".format(name, res, elevation, reads, " | ".join(cells)), flush=True)


if __name__ == "__main__":
    main()
