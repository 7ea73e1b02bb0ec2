"""Numerical stress: every method at views down to edge-on and below the surface, scales 0-1, reference
planes 0-1, on a smooth map, a steep one, a constant one, a single-texel spike and a float map outside
[0, 1]. The numpy engine runs every configuration (vectorised); Cycles (exact readback) and EEVEE run a
few thousand pixels each at the extremes through the node groups, fed per pixel by
tools.stress_render. Checks: nothing non-finite; the UV shift within its bound (Scale x
MAX_SHIFT_RATIO x (max(reference, 1 - reference) + one layer)); the groups equal to numpy; and how far
a one-ulp change of the input UV or of V.z moves the result (layer decisions flip at near-ties),
reported as a distribution. Ends with one line, `stress: N configurations, K non-finite, worst ...`;
exit status 1 if K > 0 or a bound fails.

    python -m parallax_addon stress [--quick] [--no-render] [--json report.json]
"""

import json
import math
import os
import sys
import time

import numpy as np

from .. import max_mip
from .. import numpy_parallax as npx

HELP = "numerical stress test of every method at extreme views, scales and height maps"

F32 = np.float32
RES = 64  # height maps' size in texels: errors and one-ulp moves are in these texels
ELEVATIONS = (90.0, 89.9, 60.0, 35.0, 15.0, 5.0, 2.0, 1.0, 0.3, 0.1, 0.0, -0.1, -1.0, -10.0, -45.0, -90.0)
AZIMUTHS = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0, 17.3)
SCALES = (0.0, 1e-3, 0.01, 0.05, 0.2, 0.5, 1.0)
REFERENCES = (0.0, 0.25, 0.5, 1.0)
LAYERS = (1, 2, 3, 4, 8, 16, 32, 64, 128, 256)
ADAPTIVE = (4, 64)
POINTS = 8
QUICK = {
    "elevations": ELEVATIONS,
    "azimuths": (0.0, 135.0, 17.3),
    "scales": (0.0, 0.05, 1.0),
    "references": (0.0, 1.0),
    "layers": (1, 8, 256),
    "adaptive": ADAPTIVE,  # their steps past the pixel's count are where an unclamped march left the bound
    "points": 4,
}
FULL = {
    "elevations": ELEVATIONS,
    "azimuths": AZIMUTHS,
    "scales": SCALES,
    "references": REFERENCES,
    "layers": LAYERS,
    "adaptive": ADAPTIVE,
    "points": POINTS,
}
# One-ulp moves are binned in texels (the table groups them: <= 0.001, 0.001-1, 1-100, > 100).
MOVE_BINS = (0.0, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, math.inf)
NODES_TOL = 0.01  # texels: the node tests' bar for Cycles against numpy
# How far an engine may place a height read from where numpy does: Cycles, a float32 ulp of the UVs
# grazing rays reach (8-16); EEVEE on llvmpipe, its texture unit's 8-bit sub-texel position.
READ_JITTER = {"CYCLES": 2.0**-20, "EEVEE": 1.0 / (256 * RES)}
MISMATCH_SHARE = 0.001  # of the checked pixels, at most this share may be further from numpy


def add_arguments(parser):
    parser.add_argument("--quick", action="store_true", help="a smaller grid, for CI (under 30 s)")
    parser.add_argument("--no-render", action="store_true", help="numpy only: skip the Cycles and EEVEE groups")
    parser.add_argument("--no-eevee", action="store_true", help="skip EEVEE")
    parser.add_argument("--json", help="write the JSON report to this path (never overwrites a file)")


def height_maps(res=RES):
    """name -> (H, W) values, read with the HEIGHT convention (1 = top) and clamped like every map."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    spike = np.zeros((res, res))
    spike[res // 2, res // 2] = 1.0  # one texel up to the top, the rest at the bottom
    return {
        "smooth": 0.5
        + 0.25 * np.sin(2 * np.pi * 2 * x) * np.cos(2 * np.pi * 3 * y)
        + 0.2 * np.sin(2 * np.pi * (x + y)),
        "steep": np.where(((x * 4) % 1.0 > 0.2) & ((y * 4) % 1.0 > 0.2), 0.9, 0.15),
        "constant": np.full((res, res), 0.5),  # depth 0.5: exactly on a layer plane for even counts
        "spike": spike,
        "outside": np.random.default_rng(11).uniform(-0.5, 1.5, (res, res)),  # float map beyond [0, 1]
    }


def method_configs(grid):
    """(method, layers, adaptive (min, max) or None, refine steps) for every method and layer count."""
    out = [("parallax", 1, None, 0), ("offset_limited", 1, None, 0)]
    for method in npx.node_groups.LAYERED:
        refine = npx.node_groups.DEFAULT_REFINE.get(method, 0)
        out += [(method, n, None, refine) for n in grid["layers"]]
        if grid["adaptive"]:
            out.append((method, None, grid["adaptive"], refine))
    out += [("cone", n, None, 0) for n in grid["layers"]]  # steps; its cone map is baked once per map
    refine = npx.node_groups.DEFAULT_REFINE["maxmip"]  # traversal steps, then its tail; its atlas baked once
    out += [("maxmip", n, None, refine) for n in grid["layers"]]
    return out


def label(method, layers, adaptive, refine):
    name = method if layers is None and adaptive is None else f"{method} {layers or '%d-%d' % adaptive}"
    return name + (f"+{refine}" if refine else "")


def views(elevations, azimuths):
    """Unit tangent-space views; exactly (0, 0, 1) at 90 degrees and V.z exactly 0 at 0 degrees."""
    e, a = np.radians(np.asarray(elevations, np.float64)), np.radians(np.asarray(azimuths, np.float64))
    v = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    v[np.abs(np.asarray(elevations)) == 90.0, :2] = 0.0
    v[np.asarray(elevations) == 0.0, 2] = 0.0
    return v.astype(F32)


def settings_grid(grid, rng):
    """Every (elevation, azimuth, scale, reference, point) as flat per-point arrays."""
    e, a, s, r, k = np.meshgrid(
        grid["elevations"],
        grid["azimuths"],
        grid["scales"],
        grid["references"],
        np.arange(grid["points"]),
        indexing="ij",
    )
    points = rng.random((grid["points"], 2))
    points[: grid["points"] // 2] = 0.5 + rng.uniform(-2, 2, (grid["points"] // 2, 2)) / RES  # near the spike
    return {
        "elevation": e.ravel(),
        "view": views(e.ravel(), a.ravel()),
        "scale": s.ravel().astype(F32),
        "reference": r.ravel().astype(F32),
        "uv": points[k.ravel()].astype(F32),
    }


def shift_bound(scale, reference, layers):
    """The largest UV shift a group may make: Scale x MAX_SHIFT_RATIO x (max(ref, 1 - ref) + a layer)."""
    ld = 0.0 if layers is None else 1.0 / layers
    reach = np.maximum(reference, 1.0 - reference) + ld
    return scale.astype(np.float64) * npx.MAX_SHIFT_RATIO * reach


def trace(config, field, uv, view, scale, reference):
    method, layers, adaptive, refine = config
    lo, hi = adaptive or (None, None)
    return npx.trace(
        method,
        uv,
        view,
        field,
        scale,
        layers=layers,
        min_layers=lo,
        max_layers=hi,
        refine_steps=refine,
        reference=reference,
    )


def numpy_sweep(grid, log):
    """Run every configuration; return one summary row per method config and map."""
    rng = np.random.default_rng(0)
    pts = settings_grid(grid, rng)
    uv, view, scale, ref = pts["uv"], pts["view"], pts["scale"], pts["reference"]
    nudged = _one_ulp_away(uv, view, scale)[:4]  # up by one ulp: u, v, V.z, Scale
    rows = []
    for name, values in height_maps().items():
        field = npx.HeightField(values)
        for config in method_configs(grid):
            t0 = time.perf_counter()
            with np.errstate(all="ignore"):  # what goes wrong is counted below, not warned about
                r = trace(config, field, uv, view, scale, ref)
                moved = [trace(config, field, u, v, s, ref) for u, v, s in nudged]
            finite = np.isfinite(r.uv).all(axis=1) & np.isfinite(r.depth)
            shift = np.hypot(*(r.uv.astype(np.float64) - uv).T)
            single = config[0] not in npx.node_groups.LAYERED  # one read, no layer to overshoot
            layers = None if single else (config[1] or config[2][0])  # adaptive: its largest layer
            bound = shift_bound(scale, ref, layers)
            slack = 1e-4 * bound + 4 * np.spacing(np.abs(r.uv).max(axis=1).astype(F32)).astype(np.float64)
            over = np.where(finite, shift - bound - slack, 0.0)
            ratio = np.where(bound > 0, shift / np.where(bound > 0, bound, 1.0), 0.0)
            ld = 0.0 if layers is None else 1.0 / layers
            depth_bad = finite & ((r.depth < -ld - 1e-5) | (r.depth > 1.0 + ld + 1e-5))
            move = np.max([npx.texel_error(m.uv, r.uv, (RES, RES)) for m in moved], axis=0)
            move = np.where(np.isfinite(move), move, np.inf)
            worst = int(np.argmax(np.where(finite, ratio, -1.0)))
            jump = int(np.argmax(move))
            rows.append(
                {
                    "map": name,
                    "config": label(*config),
                    "method": config[0],
                    "n": int(uv.shape[0]),
                    "non_finite": int((~finite).sum()),
                    "over_bound": int((over > 0).sum()),
                    "depth_out_of_range": int(depth_bad.sum()),
                    "worst_ratio": float(ratio[worst]),
                    "worst_ratio_at": _where(pts, worst),
                    "move_hist": np.histogram(move, bins=MOVE_BINS)[0].tolist(),
                    "move_max": float(move[jump]),
                    "move_max_at": _where(pts, jump),
                    "seconds": time.perf_counter() - t0,
                }
            )
        log(f"numpy: {name} map done ({sum(r['n'] for r in rows if r['map'] == name)} configurations)")
    return rows


def _one_ulp_away(uv, view, scale):
    """The inputs moved by one ulp: u and v, V.z and Scale, each up and down. Scale matters most at
    grazing views: there the ray's UV reaches tens of units, whose ulps are far coarser than the input
    UV's, and a one-ulp change of Scale moves it by about one of those."""
    out = []
    for toward in (F32(np.inf), F32(-np.inf)):
        for k in (0, 1):
            moved = uv.copy()
            moved[:, k] = np.nextafter(uv[:, k], toward)
            out.append((moved, view, scale))
        moved = view.copy()
        moved[:, 2] = np.nextafter(view[:, 2], toward)
        out.append((uv, moved, scale))
        out.append((uv, view, np.nextafter(scale, toward)))
    return out


def _jittered_reads(field, step):
    """The height field read `step` UV away in u or v: where the engine's texture unit or its rounding
    of a far-travelled UV lands a read that much off, numpy's answer must not depend on it."""

    def moved(du, dv):
        offset = np.array([du, dv], F32)
        read = lambda uv: field((uv + offset).astype(F32))
        if hasattr(field, "values"):  # max-mip: the same atlas (read at texel centres), the tail's reads moved
            base = max_mip.field_of(field)
            read._max_mip_field = max_mip.MaxMipField(base.atlas, read, base.w, base.h)
        return read

    return [moved(step, 0), moved(-step, 0), moved(0, step), moved(0, -step)]


def _where(pts, i):
    return {
        "elevation": float(pts["elevation"][i]),
        "scale": float(pts["scale"][i]),
        "reference": float(pts["reference"][i]),
        "uv": [float(x) for x in pts["uv"][i]],
        "view": [float(x) for x in pts["view"][i]],
    }


# --------------------------------------------------------------------------------------------------
# Through the node groups


RENDER_ELEVATIONS = (90.0, 89.9, 1.0, 0.5, 0.1, 0.0, -0.1, -5.0, -45.0)
RENDER_SCALES = (0.0, 1e-3, 0.3, 1.0)
RENDER_REFERENCES = (0.0, 0.5, 1.0)


def render_configs(quick, engine):
    if engine == "EEVEE":  # each EEVEE compile takes seconds: a few configs, layered ones small
        configs = [("pom", 8, None, 0)]
        if not quick:
            configs += [("parallax", 1, None, 0), ("offset_limited", 1, None, 0), ("steep", 8, None, 0)]
            configs += [("relief", 8, None, 6)]
            configs += [("secant", 4, None, 3)]
        return configs
    configs = [("parallax", 1, None, 0), ("offset_limited", 1, None, 0)]
    counts = (1, 256) if quick else (1, 8, 64, 256)
    for method in npx.node_groups.LAYERED:
        refine = npx.node_groups.DEFAULT_REFINE.get(method, 0)
        configs += [(method, n, None, refine) for n in counts]
    if not quick:
        configs += [(m, None, (4, 64), npx.node_groups.DEFAULT_REFINE.get(m, 0)) for m in ("pom", "secant")]
    # max-mip (Linear only: it solves the bilinear patches): a traversal that ends in the tail, one that hits
    configs += [
        ("maxmip", n, None, npx.node_groups.DEFAULT_REFINE["maxmip"]) for n in ((2, 32) if quick else (2, 8, 32))
    ]
    return configs


def render_points(n, rng):
    """n pixels' inputs drawn from the extremes."""
    e = rng.choice(RENDER_ELEVATIONS, n)
    v = views(e, rng.uniform(0.0, 360.0, n))
    uv = rng.random((n, 2)).astype(F32)
    uv[: n // 4] = (0.5 + rng.uniform(-2, 2, (n // 4, 2)) / RES).astype(F32)  # around the spike
    scale = rng.choice(RENDER_SCALES, n).astype(F32)
    ref = rng.choice(RENDER_REFERENCES, n).astype(F32)
    return uv, v, scale, ref


def render_sweep(quick, engines, log):
    """Each engine's group output against numpy on the same inputs, one row per config and map."""
    import bpy

    from .. import api, scenes
    from .stress_render import Probe, encoding_gain

    rows = []
    maps = height_maps()
    for engine in engines:
        # quick: the two maps that break things most; EEVEE's compiles take seconds, so one there
        map_names = tuple(maps) if not quick else ("spike", "outside") if engine == "CYCLES" else ("outside",)
        probe = Probe(64, engine=engine)
        interp = "Linear" if engine == "CYCLES" else "Closest"
        rng = np.random.default_rng(1)
        for name in map_names:
            image = scenes.float_image(f"stress_{name}", maps[name])
            image.use_half_precision = False  # else EEVEE reads the map as half floats (its default)
            values = scenes.image_channel(image)
            field = npx.HeightField(values, interpolation=interp)
            for config in render_configs(quick, engine):
                method, layers, adaptive, refine = config
                options = {"adaptive": True, "min_layers": adaptive[0], "max_layers": adaptive[1]} if adaptive else {}
                group = api.build_group(
                    method=method,
                    layers=layers or 32,
                    height=image,
                    interpolation=interp,
                    refine_steps=refine,
                    **options,
                )
                uv, view, scale, ref = render_points(probe.res * probe.res, rng)
                t0 = time.perf_counter()
                got_uv, got_depth = probe.run(group, uv, view, scale, ref)
                seconds = time.perf_counter() - t0
                with np.errstate(all="ignore"):
                    want = trace(config, field, uv, view, scale, ref)
                    nearby = [trace(config, field, u, v, s, ref) for u, v, s in _one_ulp_away(uv, view, scale)]
                    step = READ_JITTER[engine]
                    nearby += [trace(config, f, uv, view, scale, ref) for f in _jittered_reads(field, step)]
                finite = np.isfinite(got_uv).all(axis=1) & np.isfinite(got_depth)
                err = npx.texel_error(got_uv, want.uv, (RES, RES))
                if engine == "CYCLES":
                    tol = np.full(len(uv), NODES_TOL)
                else:  # the readback holds the shift to a half-float step of each pixel's encoding
                    tol = 2.0 * 2.0**-11 / encoding_gain(scale) * RES
                # Where a one-ulp change of the input moves numpy itself by more than the tolerance, a
                # float rounding difference in the engine can too: those pixels are counted, not checked.
                unstable = np.zeros(len(uv), bool)
                for other in nearby:
                    unstable |= ~(npx.texel_error(other.uv, want.uv, (RES, RES)) <= tol)
                checked = finite & ~unstable
                agree = err[checked] <= tol[checked]
                row = {
                    "engine": engine,
                    "map": name,
                    "config": label(*config),
                    "n": int(len(uv)),
                    "non_finite": int((~finite).sum()),
                    "unstable": int(unstable.sum()),
                    "mismatched": int((~agree).sum()),
                    "p99": float(np.percentile(err[checked], 99)) if checked.any() else 0.0,
                    "max": float(err[checked].max()) if checked.any() else 0.0,
                    "seconds": seconds,
                }
                row["ok"] = bool(row["non_finite"] == 0 and row["mismatched"] <= MISMATCH_SHARE * checked.sum())
                rows.append(row)
                bpy.data.node_groups.remove(group)
            bpy.data.images.remove(image)
        log(f"{engine}: {sum(r['n'] for r in rows if r['engine'] == engine)} pixels through the groups")
    return rows


# --------------------------------------------------------------------------------------------------
# Report


def summarise(numpy_rows, render_rows):
    by_method = {}
    for r in numpy_rows:
        m = by_method.setdefault(
            r["method"], {"n": 0, "non_finite": 0, "over_bound": 0, "depth": 0, "hist": np.zeros(len(MOVE_BINS) - 1)}
        )
        m["n"] += r["n"]
        m["non_finite"] += r["non_finite"]
        m["over_bound"] += r["over_bound"] + r["depth_out_of_range"]
        m["hist"] += r["move_hist"]
        if r["worst_ratio"] >= m.get("ratio", (-1,))[0]:
            m["ratio"] = (r["worst_ratio"], r)
        if r["move_max"] >= m.get("move", (-1,))[0]:
            m["move"] = (r["move_max"], r)
    return by_method


def table(by_method, render_rows):
    lines = [
        "| method | configurations | non-finite | over the shift bound | worst shift / bound | "
        "one-ulp move <= 0.001 tx | 0.001-1 tx | 1-100 tx | > 100 tx | largest move (tx) | where |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method, m in by_method.items():
        h = m["hist"] / max(m["n"], 1)
        move, row = m["move"]
        at = row["move_max_at"]
        lines.append(
            f"| {method} | {m['n']} | {m['non_finite']} | {m['over_bound']} | {m['ratio'][0]:.3f} | "
            f"{h[:2].sum():.4%} | {h[2:5].sum():.4%} | {h[5:7].sum():.4%} | {h[7:].sum():.4%} | {move:.3g} | "
            f"{row['config']}, {row['map']} map, {at['elevation']:g} deg, scale {at['scale']:g} |"
        )
    if render_rows:
        lines += [
            "",
            "| engine | configs | pixels | non-finite | unstable (one ulp, read jitter) | checked: beyond tolerance | "
            "p99 (tx) | max (tx) | configs passing |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for engine in dict.fromkeys(r["engine"] for r in render_rows):
            rows = [r for r in render_rows if r["engine"] == engine]
            lines.append(
                f"| {engine} | {len(rows)} | {sum(r['n'] for r in rows)} | {sum(r['non_finite'] for r in rows)} | "
                f"{sum(r['unstable'] for r in rows)} | {sum(r['mismatched'] for r in rows)} | "
                f"{max(r['p99'] for r in rows):.2g} | {max(r['max'] for r in rows):.3g} | "
                f"{sum(r['ok'] for r in rows)}/{len(rows)} |"
            )
    return "\n".join(lines)


def run(args):
    if args.json and os.path.exists(args.json):
        print(f"error: {args.json} exists; remove it or pass another --json path", file=sys.stderr)
        return 2

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    grid = QUICK if args.quick else FULL
    numpy_rows = numpy_sweep(grid, log)
    engines = [] if args.no_render else ["CYCLES"] + ([] if args.no_eevee else ["EEVEE"])
    render_rows = render_sweep(args.quick, engines, log) if engines else []
    by_method = summarise(numpy_rows, render_rows)
    n = sum(r["n"] for r in numpy_rows) + sum(r["n"] for r in render_rows)
    non_finite = sum(r["non_finite"] for r in numpy_rows) + sum(r["non_finite"] for r in render_rows)
    over = sum(m["over_bound"] for m in by_method.values())
    failed_renders = [r for r in render_rows if not r["ok"]]
    print(table(by_method, render_rows))
    ratio, ratio_row = max((m["ratio"] for m in by_method.values()), key=lambda x: x[0])
    move, move_row = max((m["move"] for m in by_method.values()), key=lambda x: x[0])
    nodes = max((r["p99"] for r in render_rows if r["engine"] == "CYCLES"), default=float("nan"))
    report = {
        "quick": bool(args.quick),
        "configurations": n,
        "non_finite": non_finite,
        "over_bound": over,
        "failed_renders": len(failed_renders),
        "seconds": time.perf_counter() - t0,
        "numpy": numpy_rows,
        "render": render_rows,
    }
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    print(
        f"stress: {n} configurations, {non_finite} non-finite, worst shift {ratio:.3f} of its bound "
        f"({ratio_row['config']}, {ratio_row['map']}), {over} over it, worst one-ulp move {move:.3g} texels "
        f"({move_row['config']}, {move_row['map']}, {move_row['move_max_at']['elevation']:g} deg), "
        f"Cycles p99 vs numpy {nodes:.2g} texels, {len(failed_renders)} of {len(render_rows)} renders failing, "
        f"{report['seconds']:.0f} s"
    )
    return 1 if non_finite or over or failed_renders else 0
