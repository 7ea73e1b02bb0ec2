"""The max-mip goals table of `bench --numpy`: on relief_maps' maps, at the issue's views and read budgets
(20 degrees with 24 and 32 reads, 10 degrees with 48), 0.08 UV of relief, each method's mean / p95 / p99
texel error against the exact first hit (max_mip.exact_hit: every bilinear patch along the ray, float64).
POM, secant and the cone method (relaxed, and the safe variant: strict cones with the max-mip cell skip)
read as often as max-mip does, so the table shows where relaxed cones skip thin features (thin_ridges)
and where the layered methods fall short. Writes numpy_exact_goals.md."""

import time

import numpy as np

from .. import cone_maps, max_mip, relief_maps
from .. import numpy_parallax as npx

SCALE = 0.08  # UV of relief: the issue's
BUDGETS = ((20, 24), (20, 32), (10, 48))  # (elevation in degrees, reads per point)
MAPS = [(name, 256) for name in relief_maps.MAPS] + [("fbm6", 512), ("fbm6", 1024)]
QUICK_MAPS = [("fbm6", 256), ("ridges", 256)]
GOAL_P99 = 0.05  # texels: the bar for max-mip


def configs(reads):
    """method -> (layers, refine steps) reading `reads` times per point."""
    tail = max_mip.tail_reads()
    return {
        "pom": (reads - 1, 0),
        "secant": (reads - 4, 3),
        "cone": (reads, 0),
        "cone_safe": (reads, 0),  # the guarded cone method (cone_maps.field_of(guard=True))
        "maxmip": (reads - tail, max_mip.DEFAULT_TAIL_REFINE),
    }


def _rays(count, elevation, rng):
    e, az = np.radians(elevation), rng.uniform(0, 2 * np.pi, count)
    view = np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(count, np.sin(e))], 1)
    return rng.uniform(0, 1, (count, 2)).astype(np.float32), view.astype(np.float32)


def measure(values, count=2048, seed=7):
    """Rows (elevation, reads, method, mean, p95, p99) for one map (HEIGHT convention)."""
    heights = npx.HeightField(values)
    size = values.shape[::-1]
    rng = np.random.default_rng(seed)
    rows = []
    for elevation, reads in BUDGETS:
        uv, view = _rays(count, elevation, rng)
        exact, _ = max_mip.exact_hit(uv, view, max_mip.depth_of(values), SCALE)
        for method, (layers, refine) in configs(reads).items():
            t0 = time.perf_counter()
            if method in ("cone", "cone_safe"):
                field = cone_maps.field_of(heights, guard=method == "cone_safe")
                r = cone_maps.cone_trace(uv, view, field, SCALE, layers)
            else:
                r = npx.trace(method, uv, view, heights, SCALE, layers=layers, refine_steps=refine)
            assert r.reads == reads, (method, r.reads, reads)
            s = npx.error_summary(npx.texel_error(r.uv, exact, size))
            rows.append(dict(elevation=elevation, reads=reads, method=method, seconds=time.perf_counter() - t0, **s))
    return rows


def table(results):
    """Markdown: one line per map and budget, mean / p95 / p99 texels per method; max-mip's p99 bold
    where it misses the goal."""
    methods = list(configs(32))
    head = "| map | view, reads | " + " | ".join(methods) + " |\n|---|---|" + "---|" * len(methods) + "\n"
    lines = []
    for label, rows in results:
        for elevation, reads in BUDGETS:
            cells = []
            for method in methods:
                (r,) = [r for r in rows if (r["elevation"], r["reads"], r["method"]) == (elevation, reads, method)]
                p99 = "{:.3f}".format(r["p99"])
                if method == "maxmip" and r["p99"] > GOAL_P99:
                    p99 = "**" + p99 + "**"
                cells.append("{:.3f} / {:.3f} / {}".format(r["mean"], r["p95"], p99))
            lines.append("| {} | {} deg, {} | {} |".format(label, elevation, reads, " | ".join(cells)))
    return head + "\n".join(lines) + "\n"


def run(path, quick=False, log=print):
    results = []
    for name, n in QUICK_MAPS if quick else MAPS:
        t0 = time.perf_counter()
        rows = measure(relief_maps.MAPS[name](n), count=512 if quick else 2048)
        results.append(("{} {} px".format(name, n), rows))
        log("exact goals {} {} px: {:.1f} s".format(name, n, time.perf_counter() - t0))
    text = table(results)
    with open(path, "w") as f:
        f.write(text)
    log("{} UV of relief, mean / p95 / p99 texels against the exact hit:\n{}".format(SCALE, text))
    return results
