"""`python -m parallax_addon bench --numpy`: error against texture reads, no rendering.

For each height map, thousands of (UV, view direction) pairs per elevation go through every method and
layer count of numpy_parallax, and the result is compared with the exact first hit of the ray with the
interpolated height field (numpy_parallax.exact_hit). Writes numpy_sweep.csv and numpy_sweep.png
(one panel per elevation, error p95 against reads per shading point, one line per method).
"""

import csv
import os
import time

import numpy as np

from .. import numpy_parallax as npx

ELEVATIONS = (10, 20, 35, 60, 80)  # degrees above the surface
SWEEP = {
    "parallax": [(1, 0)],
    "offset_limited": [(1, 0)],
    "steep": [(n, 0) for n in (4, 8, 16, 32, 64, 128)],
    "pom": [(n, 0) for n in (4, 8, 16, 32, 64, 128)],
    "relief": [(n, 6) for n in (4, 8, 16, 32, 64)],
    "secant": [(n, 3) for n in (4, 8, 16, 32, 64)],
}
SCALE = 0.04  # relief depth in UV units: 8 cm on a 2 m tile


def load(name_or_path):
    """Heights as float32 (H, W): a bundled asset (PNG, read without bpy) or any path bpy can read."""
    import sys

    from .setups import ASSETS as assets
    from .setups import height_path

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
    """Rows of (elevation, method, layers, refine, reads, mean, p95, p99) in texels."""
    rng = np.random.default_rng(seed)
    field = npx.HeightField(values)  # HEIGHT convention: 1 is the top
    size = values.shape[::-1]
    rows = []
    for elevation in ELEVATIONS:
        e = np.radians(elevation)
        azimuth = rng.uniform(0, 2 * np.pi, count)
        view = np.stack([np.cos(e) * np.cos(azimuth), np.cos(e) * np.sin(azimuth), np.full(count, np.sin(e))], axis=1)
        uv = rng.uniform(0, 1, (count, 2))
        exact, _ = npx.exact_hit(uv, view, field, scale, texel_size=size)
        for method, settings in SWEEP.items():
            for layers, refine in settings:
                r = npx.trace(method, uv, view, field, scale, layers=layers, refine_steps=refine)
                s = npx.error_summary(npx.texel_error(r.uv, exact, size))
                rows.append(
                    dict(
                        elevation=elevation,
                        method=method,
                        layers=layers,
                        refine_steps=refine,
                        reads=r.reads,
                        mean=s["mean"],
                        p95=s["p95"],
                        p99=s["p99"],
                    )
                )
    return rows


def plot(rows, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ELEVATIONS), figsize=(3.3 * len(ELEVATIONS), 3.3), sharey=True)
    for ax, elevation in zip(axes, ELEVATIONS):
        for method in SWEEP:
            pts = sorted(
                (r["reads"], max(r["p95"], 1e-4)) for r in rows if r["elevation"] == elevation and r["method"] == method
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
    heights = heights or ["bricks", "toybox"]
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
            ok = [r for r in rows if r["elevation"] == elevation and r["p95"] <= 0.5]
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
            f, fieldnames=["height", "elevation", "method", "layers", "refine_steps", "reads", "mean", "p95", "p99"]
        )
        w.writeheader()
        w.writerows(all_rows)
    print(f"wrote {out}/numpy_sweep.csv and numpy_sweep_<height>.png")
    return all_rows
