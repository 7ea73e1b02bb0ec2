"""`python -m parallax_addon bench --numpy`: error against texture reads, no rendering.

For each height map, thousands of (UV, view direction) pairs per elevation go through every method and
layer count of numpy_parallax, and the result is compared with the exact first hit of the ray with the
interpolated height field (numpy_parallax.exact_hit). Writes numpy_sweep.csv and numpy_sweep.png
(one panel per elevation, error p95 against reads per shading point, one line per method), and
numpy_equal_reads.md: at 20 degrees, the cone and max-mip methods against POM, relief and secant at equal
reads. Besides the bundled maps, "fbm" and "fbm_rough" name generated fractal maps (FBM) and the names of
relief_maps.MAPS its maps ("ridges": the bricks read as height, the mortar a thin raised ridge, where relaxed
cones skip features; "fbm6": 6-octave fBm at 256 px). Without --height it also writes
numpy_exact_goals.md (exact_goals.py: the issue's views and budgets against the exact patch-by-patch hit).
"""

import csv
import os
import time

import numpy as np

from .. import cone_maps, max_mip, relief_maps
from .. import numpy_parallax as npx
from . import exact_goals

ELEVATIONS = (10, 20, 35, 60, 80)  # degrees above the surface
SWEEP = {
    "parallax": [(1, 0)],
    "offset_limited": [(1, 0)],
    "steep": [(n, 0) for n in (4, 8, 16, 32, 64, 128)],
    "pom": [(n, 0) for n in (4, 8, 16, 32, 64, 128)],
    "relief": [(n, 6) for n in (4, 8, 16, 32, 64)],
    "secant": [(n, 3) for n in (4, 8, 16, 32, 64)],
}
CONE = [8, 12, 16, 24, 32]  # reads per point (one RGBA fetch of depth + cone each)
# max-mip: traversal steps (one atlas read each), then its tail (max_mip.tail_reads: 8 reads with 3 secant)
MAX_MIP = [(n, max_mip.DEFAULT_TAIL_REFINE) for n in (4, 8, 16, 24, 32, 40)]
MAX_MIP_TAIL = max_mip.tail_reads()
# Equal reads: (reads, {method: (layers, refine)}) such that every config reads exactly `reads` times.
# cone_bounded: the cone method on a map baked exact only within 1/BOUNDED_FRACTION UV and bounded from
# below beyond (cone_maps.far_bound), the radius the default bake (EXACT_RADIUS rings) has at 2048 px:
# the error cost of the fast bake, measured on these 256 px maps.
EQUAL_READS = [
    (
        r,
        {
            "pom": (r - 1, 0),
            "relief": (r - 7, 6),
            "secant": (r - 4, 3),
            "cone": (r, 0),
            "cone_bounded": (r, 0),
            "maxmip": (r - MAX_MIP_TAIL, max_mip.DEFAULT_TAIL_REFINE),
        },
    )
    for r in (12, 16, 24, 32)
]
BOUNDED_FRACTION = 2048 // cone_maps.EXACT_RADIUS
EQUAL_ELEVATION = 20
SCALE = 0.04  # relief depth in UV units: 8 cm on a 2 m tile
FBM = {"fbm": 0.7, "fbm_rough": 0.85}  # name -> persistence (amplitude ratio per octave) of a 256 px map
FBM_SIZE = 256


def fbm(n=FBM_SIZE, persistence=0.7, seed=0):
    """A tiling fractal height map (H, W) in [0, 1]: random phases, amplitude persistence**octave."""
    rng = np.random.default_rng(seed)
    k = np.fft.fftfreq(n) * n
    r = np.hypot(*np.meshgrid(k, k))
    amplitude = np.where(r > 0, np.maximum(r, 1.0) ** (np.log2(persistence) - 1.0), 0.0)
    spec = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) * amplitude
    out = np.real(np.fft.ifft2(spec))
    out -= out.min()
    return (out / out.max()).astype(np.float32)


def load(name_or_path):
    """Heights as float32 (H, W): a bundled asset (PNG, read without bpy) or any path bpy can read."""
    import sys

    from .setups import ASSETS as assets
    from .setups import height_path

    if name_or_path in FBM:
        return fbm(persistence=FBM[name_or_path])
    if name_or_path in relief_maps.MAPS and name_or_path != "bricks":  # "bricks": the bundled asset below
        return relief_maps.MAPS[name_or_path]()
    path = height_path(name_or_path)
    if path.endswith(".png") and os.path.dirname(os.path.abspath(path)) == assets:
        sys.path.insert(0, assets)
        try:
            import generate_assets
        finally:
            sys.path.remove(assets)
        return generate_assets.read_png_gray16(path).astype(np.float32)
    import bpy

    from .. import scenes

    image = bpy.data.images.load(path, check_existing=True)
    image.colorspace_settings.name = "Non-Color"
    return scenes.image_channel(image)


def sweep(values, count=2048, seed=0, scale=SCALE):
    """Rows of (elevation, method, layers, refine, reads, mean, p95, p99) in texels; the cone method's
    "layers" are its reads. Also the EQUAL_READS configs at EQUAL_ELEVATION, with equal=True."""
    rng = np.random.default_rng(seed)
    field = npx.HeightField(values)  # HEIGHT convention: 1 is the top
    cones = cone_maps.ConeField(*cone_maps.bake(values))
    depth = cones.depth
    bounded = cone_maps.relaxed_cone_map(depth, exact_radius=max(1, max(depth.shape) // BOUNDED_FRACTION))
    bounded = cone_maps.ConeField(depth, bounded)
    size = values.shape[::-1]
    pow2 = not max_mip.check_size(*size)  # the max-mip pyramid needs a power-of-two map
    rows = []

    def row(elevation, method, layers, refine, r, exact, equal=False):
        s = npx.error_summary(npx.texel_error(r.uv, exact, size))
        return dict(
            elevation=elevation,
            method=method,
            layers=layers,
            refine_steps=refine,
            reads=r.reads,
            mean=s["mean"],
            p95=s["p95"],
            p99=s["p99"],
            equal=equal,
        )

    def run_one(method, layers, refine, uv, view):
        if method in ("cone", "cone_bounded"):
            return cone_maps.cone_trace(uv, view, cones if method == "cone" else bounded, scale, layers)
        return npx.trace(method, uv, view, field, scale, layers=layers, refine_steps=refine)

    methods = {**SWEEP, "cone": [(n, 0) for n in CONE], **({"maxmip": MAX_MIP} if pow2 else {})}
    for elevation in ELEVATIONS:
        e = np.radians(elevation)
        azimuth = rng.uniform(0, 2 * np.pi, count)
        view = np.stack([np.cos(e) * np.cos(azimuth), np.cos(e) * np.sin(azimuth), np.full(count, np.sin(e))], axis=1)
        uv = rng.uniform(0, 1, (count, 2))
        exact, _ = npx.exact_hit(uv, view, field, scale, texel_size=size)
        for method, settings in methods.items():
            for layers, refine in settings:
                rows.append(row(elevation, method, layers, refine, run_one(method, layers, refine, uv, view), exact))
        if elevation == EQUAL_ELEVATION:
            for _, configs in EQUAL_READS:
                for method, (layers, refine) in configs.items():
                    if method == "maxmip" and not pow2:
                        continue
                    r = run_one(method, layers, refine, uv, view)
                    rows.append(row(elevation, method, layers, refine, r, exact, equal=True))
    return rows


def equal_reads_table(rows):
    """Markdown: per height map and read count, mean / p95 texels of each method at EQUAL_ELEVATION."""
    methods = list(EQUAL_READS[0][1])
    head = "| map | reads | " + " | ".join(methods) + " |\n|---|---|" + "---|" * len(methods) + "\n"
    lines = []
    for height in dict.fromkeys(r["height"] for r in rows):
        for reads, _ in EQUAL_READS:
            cells = []
            for method in methods:
                hit = [r for r in rows if r.get("equal") and r["height"] == height and r["reads"] == reads]
                hit = [r for r in hit if r["method"] == method]
                cells.append("{:.3f} / {:.3f}".format(hit[0]["mean"], hit[0]["p95"]) if hit else "-")
            lines.append("| {} | {} | {} |".format(height, reads, " | ".join(cells)))
    return head + "\n".join(lines) + "\n"


def plot(rows, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ELEVATIONS), figsize=(3.3 * len(ELEVATIONS), 3.3), sharey=True)
    for ax, elevation in zip(axes, ELEVATIONS):
        for method in (*SWEEP, "cone", "maxmip"):
            pts = sorted(
                (r["reads"], max(r["p95"], 1e-4))
                for r in rows
                if r["elevation"] == elevation and r["method"] == method and not r["equal"]
            )
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", markersize=3, label=method)
        ax.axhline(0.5, color="grey", linewidth=0.8, linestyle="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{elevation} deg", fontsize=9)
        ax.set_xlabel("height reads per point")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("UV error p95 vs exact hit (texels)")
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(out="out/bench", heights=None, quick=False):
    os.makedirs(out, exist_ok=True)
    heights_given = bool(heights)
    heights = heights or (["bricks", "toybox", "ridges"] if quick else ["bricks", "toybox", "ridges", "fbm6", *FBM])
    count = 256 if quick else 2048
    all_rows = []
    for name in heights:
        t0 = time.perf_counter()
        values = load(name)
        rows = sweep(values, count=count)
        label = os.path.splitext(os.path.basename(name))[0].replace("_height", "")  # as bench.py names it
        for r in rows:
            r["height"] = label
        all_rows += rows
        plot(
            rows,
            os.path.join(out, f"numpy_sweep_{label}.png"),
            f"{label}: {count} views per elevation, depth {SCALE} UV, error against the exact hit",
        )
        print(f"numpy sweep {label}: {len(rows)} configs x {count} views in {time.perf_counter() - t0:.1f} s")
        for elevation in ELEVATIONS:
            ok = [r for r in rows if r["elevation"] == elevation and r["p95"] <= 0.5 and not r["equal"]]
            best = min(ok, key=lambda r: r["reads"]) if ok else None
            print(
                f"  {elevation:2d} deg: fewest reads for p95 <= 0.5 texel: "
                + (
                    f"{best['method']} {best['layers']}"
                    + (f"+{best['refine_steps']}" if best["refine_steps"] else "")
                    + f" ({best['reads']} reads, p95 {best['p95']:.3f})"
                    if best
                    else "none swept"
                )
            )
    with open(os.path.join(out, "numpy_sweep.csv"), "w", newline="") as f:
        w = csv.DictWriter(
            f,
            fieldnames=["height", "elevation", "method", "layers", "refine_steps", "reads"]
            + ["mean", "p95", "p99", "equal"],
        )
        w.writeheader()
        w.writerows(all_rows)
    table = equal_reads_table(all_rows)
    with open(os.path.join(out, "numpy_equal_reads.md"), "w") as f:
        f.write(table)
    print(f"{EQUAL_ELEVATION} deg, equal reads, mean / p95 texels against the exact hit:\n{table}")
    if not heights_given:  # the max-mip goals on relief_maps' maps (exact_goals.py)
        exact_goals.run(os.path.join(out, "numpy_exact_goals.md"), quick=quick)
    print(f"wrote {out}/numpy_sweep.csv, numpy_equal_reads.md, numpy_sweep_<height>.png and numpy_exact_goals.md")
    return all_rows
