"""Run time against error in Cycles: max-mip against POM, secant and the cone method, on the issue's maps
at its view (20 degrees, 0.08 UV of relief). A plane fills the frame; each config renders the group's UV
(exact readback at 1 sample: the pixel's centre, so the error is per ray) and is compared
with the exact first hit (max_mip.exact_hit). Configs are timed interleaved (each round renders each one
once, so load from other jobs hits them alike) at 1 and at --samples samples: the cost per shading point
is the difference of the median CPU seconds of this process over the extra samples (what the scene sync
and the shader compile cost, which grow with the node count, drops out), less the same for the plane with
no trace (the UV passed through), per million shading points; "setup" is the 1-sample render less that
of the plane with no trace.

    .venv/bin/python scripts/max_mip_time.py [--maps fbm6 ridges] [--res 128] [--samples 8] [--rounds 3]

Prints one markdown row per config, then per map the cheapest config of each method that reaches p95 <=
0.05 texel (the issue's bar), by time.
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests"))

import bpy  # noqa: F401  (bpy before the add-on, which imports mathutils)
from harness import Rig

from parallax_addon import api, max_mip, relief_maps, render
from parallax_addon import numpy_parallax as npx

SCALE = 0.08
BAR = 0.05  # texels, p95
CONFIGS = (
    [("pom", n, 0) for n in (16, 32, 64, 128)]
    + [("secant", n, 3) for n in (8, 16, 32, 64)]
    + [("cone", n, 0) for n in (16, 24, 32, 48)]
    + [("maxmip", n, 3) for n in (8, 16, 24, 32, 40)]
)


def _label(method, layers, refine):
    return "{} {}".format(method, layers) + ("+{}".format(refine) if refine else "")


def _cpu_render(rig, group, samples):
    """(UV (N, 2), CPU seconds): the group's UV output (the plain UV when group is None)."""
    rig.scene.cycles.samples = samples
    t0 = time.process_time()
    uv = rig.uv0()[0] if group is None else rig.group_output(group, SCALE)[0]
    return uv, time.process_time() - t0


def run(maps, res, samples, rounds):
    for name in maps:
        values = relief_maps.MAPS[name]()
        rig = Rig(elevation=20, resolution=res)
        rig.uv, rig.cover = rig.uv0()
        rig.v = rig.view()
        render.configure(rig.scene, resolution=(res, res), samples=samples)
        rig.scene.render.film_transparent = True
        image, stored = rig.image(name, values)
        c = rig.cover
        exact, _ = max_mip.exact_hit(rig.uv[c], rig.v[c], max_mip.depth_of(stored), SCALE)
        size = stored.shape[::-1]
        groups = {cfg: api.build_group(cfg[0], cfg[1], image, refine_steps=cfg[2]) for cfg in CONFIGS}
        times = {(cfg, n): [] for cfg in (None, *CONFIGS) for n in (1, samples)}
        errors = {}
        for _ in range(rounds):
            for cfg in (None, *CONFIGS):
                for n in (1, samples):
                    uv, seconds = _cpu_render(rig, groups.get(cfg), n)
                    times[cfg, n].append(seconds)
                    if cfg is not None and n == 1:  # more samples spread over the pixel: 1 is per ray
                        errors[cfg] = npx.error_summary(npx.texel_error(uv[c], exact, size))
        t = {key: statistics.median(v) for key, v in times.items()}
        extra = c.sum() * (samples - 1) / 1e6  # million shading points the extra samples add
        base = t[None, samples] - t[None, 1]
        print(
            f"\n{name} ({size[0]} px), {c.sum()} pixels, 1 and {samples} samples, {rounds} rounds; "
            f"no trace: {t[None, 1]:.2f} s CPU at 1 sample, {base / extra:.2f} s per M points"
        )
        print("| map | config | reads | CPU s per M points (trace) | setup s | mean / p95 / p99 texel |")
        print("|---|---|---|---|---|---|")
        rows = []
        for cfg in CONFIGS:
            cost = (t[cfg, samples] - t[cfg, 1] - base) / extra
            setup = t[cfg, 1] - t[None, 1]
            e = errors[cfg]
            reads = api.group_spec(groups[cfg]).reads
            rows.append((cfg, reads, cost, e))
            print(
                f"| {name} | {_label(*cfg)} | {reads} | {cost:.2f} | {setup:.2f} | "
                f"{e['mean']:.3f} / {e['p95']:.3f} / {e['p99']:.3f} |"
            )
        for method in dict.fromkeys(cfg[0] for cfg in CONFIGS):
            ok = [r for r in rows if r[0][0] == method and r[3]["p95"] <= BAR]
            best = min(ok, key=lambda r: r[2]) if ok else None
            print(
                f"  {name}: cheapest {method} with p95 <= {BAR}: "
                + (f"{_label(*best[0])} ({best[1]} reads, {best[2]:.2f} s per M points)" if best else "none")
            )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["fbm6", "ridges"], choices=sorted(relief_maps.MAPS))
    parser.add_argument("--res", type=int, default=128)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=3)
    a = parser.parse_args()
    run(a.maps, a.res, a.samples, a.rounds)
