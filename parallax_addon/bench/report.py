"""The benchmark's outputs: CSV and JSON, the targets, a Pareto plot and comparison images."""

import csv
import json
import math
import os
import platform

import numpy as np

from .. import numpy_parallax as npx
from .. import render
from .setups import CLOSEUPS

SHADOW_LIT = 0.05  # shadow masks: pixels the unshadowed config lights above this fraction of its p95

TARGET_P95 = 0.5  # texels
CLOSEUP_RATIO = 0.6  # the issue's goal: the close-up's cheapest config within budget against 1 px displacement


def machine():
    import bpy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Cycles CPU, Blender {bpy.app.version_string}"


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write(out, rows, columns, targets, machine):
    with open(os.path.join(out, "bench.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    with open(os.path.join(out, "bench.json"), "w") as f:
        json.dump(
            {"machine": machine, "rows": [{k: _clean(v) for k, v in r.items()} for r in rows], "targets": targets},
            f,
            indent=1,
        )


def targets(rows):
    """Per scene and height: the cheapest parallax config with UV p95 <= 0.5 texel, against the
    issue's bars (floor: <= 1/2 the time and <= 1/4 the memory of 0.5 px displacement; close-up: at
    most CLOSEUP_RATIO the time of 1 px displacement)."""
    found = []
    for key in sorted({(r["scene"], r["height"]) for r in rows}):
        group = [r for r in rows if (r["scene"], r["height"]) == key]
        ref = next(r for r in group if r["method"] == "displacement" and r["dicing_px"] == 0.5)
        coarse = next(r for r in group if r["method"] == "displacement" and r["dicing_px"] == 1.0)
        found += [
            _target(key, group, ref, coarse, column)
            for column in ("uv_p95", "uv_p95_exact")
            if all(math.isfinite(r[column]) for r in group if r["method"] != "displacement")
        ]
    return found


def _target(key, group, ref, coarse, column):
    """The cheapest config within TARGET_P95 on `column` (uv_p95: against the 0.5 px render;
    uv_p95_exact: against the exact hit) and how it compares with the bar of its scene."""
    ok = [r for r in group if r["method"] != "displacement" and r[column] <= TARGET_P95]
    best = min(ok, key=lambda r: r["render_s"]) if ok else None
    t = {
        "scene": key[0],
        "height": key[1],
        "against": column,
        "config": best["config"] if best else None,
        "reference_vs_exact_p95": ref["uv_p95_exact"],
        "uv_p95": best[column] if best else None,
        "time_vs_0.5px": best["render_s"] / ref["render_s"] if best else None,
        "mem_vs_0.5px": best["cycles_mem_mb"] / ref["cycles_mem_mb"] if best and ref["cycles_mem_mb"] else None,
        "time_vs_1px": best["render_s"] / coarse["render_s"] if best else None,
        "cpu_vs_1px": best["render_cpu_s"] / coarse["render_cpu_s"] if best else None,
    }
    if key[0] == "floor":
        t["bar"] = "time <= 0.5x and memory <= 0.25x of 0.5 px displacement"
        t["met"] = bool(best) and t["time_vs_0.5px"] <= 0.5 and (t["mem_vs_0.5px"] or 0) <= 0.25
    elif key[0] == "closeup":
        t["bar"] = "at most {:g}x the time of 1 px displacement".format(CLOSEUP_RATIO)
        t["met"] = bool(best) and t["time_vs_1px"] <= CLOSEUP_RATIO
    elif key[0] in CLOSEUPS:  # the shadow scenes: the close-up under a low sun
        t["bar"] = "no slower than 1 px displacement"
        t["met"] = bool(best) and t["time_vs_1px"] <= 1.0
    else:
        t["bar"] = (
            "none (curved surfaces; the issue's goal, p95 0.5 on bricks and 1.0 on toybox, is read off the table)"
        )
        t["met"] = None
    return t


def print_targets(found):
    print(
        "targets (cheapest parallax config with UV p95 <= 0.5 texel, against the 0.5 px displacement"
        " render, and on flat scenes against the exact hit):"
    )
    for t in found:
        against = "vs 0.5px" if t["against"] == "uv_p95" else "vs exact"
        if t["config"] is None:
            ref = t["reference_vs_exact_p95"]
            note = f" (the 0.5 px render is itself at p95 {ref:.3f} from the exact hit)" if math.isfinite(ref) else ""
            print(
                f"  {t['scene']:8} {t['height']:7} {against}: no parallax config reaches p95 <= 0.5 texel{note}; "
                f"bar: {t['bar']}"
            )
            continue
        verdict = {True: "MET", False: "NOT MET", None: "-"}[t["met"]]
        mem = f"{t['mem_vs_0.5px']:.2f}x" if t["mem_vs_0.5px"] is not None else "n/a"
        print(
            f"  {t['scene']:8} {t['height']:7} {against}: {t['config']:14} p95 {t['uv_p95']:.3f}: "
            f"time {t['time_vs_0.5px']:.2f}x of 0.5 px, "
            f"{t['time_vs_1px']:.2f}x of 1 px (CPU {t['cpu_vs_1px']:.2f}x); memory {mem} of 0.5 px  "
            f"[{verdict}: {t['bar']}]"
        )


def pareto(out, rows, path=None):
    """Render time against UV p95 error, one line per method, one panel per scene and height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["scene"], r["height"]) for r in rows})
    cols = min(len(keys), 3)
    nrows = -(-len(keys) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.8 * nrows), squeeze=False)
    for ax in axes.flat[len(keys) :]:
        ax.set_visible(False)
    for ax, key in zip(axes.flat, keys):
        group = [r for r in rows if (r["scene"], r["height"]) == key]
        for method in dict.fromkeys(r["method"] for r in group):
            pts = sorted((r["render_s"], max(r["uv_p95"], 1e-4), r["config"]) for r in group if r["method"] == method)
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            style = dict(marker="s", linestyle="none", markersize=8) if method == "displacement" else dict(marker="o")
            ax.plot(xs, ys, label=method, **style)
            if method == "displacement":
                for x, y, c in pts:
                    ax.annotate(c.replace("displacement ", ""), (x, y), fontsize=7)
        ax.axhline(TARGET_P95, color="grey", linewidth=0.8, linestyle="--")
        ax.set_yscale("log")
        ax.set_xlabel("render time (s)")
        ax.set_ylabel("UV error p95 (texels)")
        ax.set_title(f"{key[0]} / {key[1]}", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    path = path or os.path.join(out, "pareto.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def images(out, scene_rows, images, reference, size):
    """<scene>_<height>_compare.png: shaded parallax | shaded displacement | 4x difference, above a
    UV-error heat map (0..1 texel, white > 1), for the cheapest config meeting p95 <= 0.5 texel
    (else the most accurate one)."""
    tests = [r for r in scene_rows if r["method"] != "displacement"]
    ok = [r for r in tests if r["uv_p95"] <= TARGET_P95]
    pick = min(ok, key=lambda r: r["render_s"]) if ok else min(tests, key=lambda r: r["uv_p95"])
    shaded, uv = images[pick["config"]]
    ref_shaded, ref_uv = reference
    diff = np.abs(shaded - ref_shaded) * 4.0
    diff[..., 3] = 1.0
    err = npx.texel_error(uv[..., :2], ref_uv[..., :2], size)
    both = (uv[..., 3] > 0.5) & (ref_uv[..., 3] > 0.5)
    heat = np.zeros_like(shaded)
    e = np.clip(np.where(both, err, 0.0), 0.0, 1.0)
    heat[..., 0] = e
    heat[..., 1] = np.where(err > 1.0, 1.0, e * 0.3)
    heat[..., 2] = np.where(err > 1.0, 1.0, 1.0 - e) * both
    heat[..., 3] = 1.0
    top = np.concatenate([shaded, ref_shaded, diff], axis=1)
    bottom = np.concatenate([heat, np.zeros_like(heat), np.zeros_like(heat)], axis=1)
    bottom[..., 3] = 1.0
    name = f"{pick['scene']}_{pick['height']}_compare.png"
    render.save_png(os.path.join(out, name), np.concatenate([bottom, top], axis=0))  # row 0 is the bottom
    return name


def shadow_masks(shaded, plain, ref):
    """(reference dark, shaded dark): the pixels below half the brightness of `plain` (the config without
    the shadow), among those `plain` lights at all (5 % of its 95th percentile: near the terminator
    both are black, and a ratio of two near-zero values says nothing)."""
    lum = lambda a: a[..., :3].mean(axis=-1)
    cover = (ref[..., 3] > 0.5) & (plain[..., 3] > 0.5)
    base = lum(plain)
    lit = cover & (base > SHADOW_LIT * np.percentile(base[cover], 95)) if cover.any() else cover
    return (lum(ref) < 0.5 * base) & lit, (lum(shaded) < 0.5 * base) & lit


def shadow_images(out, scene_rows, images, reference):
    """<scene>_<height>_shadow.png for a scene with shadow rows: displacement | the best shadow config
    (by PSNR) | the same config without the shadow, above the shadow masks (green: both dark, red: only
    displacement, blue: only the shadow) and the shadow's 4x difference. None without shadow rows."""
    rows = [r for r in scene_rows if r.get("shadow_of") in images]
    if not rows:
        return None
    best = max(rows, key=lambda r: r["shaded_psnr_db"])
    shaded, plain, ref = images[best["config"]][0], images[best["shadow_of"]][0], reference[0]
    dark_ref, dark = shadow_masks(shaded, plain, ref)
    masks = np.zeros_like(ref)
    masks[..., 0], masks[..., 1], masks[..., 2] = dark_ref & ~dark, dark_ref & dark, dark & ~dark_ref
    masks[..., 3] = 1.0
    diff = np.abs(shaded - ref) * 4.0
    diff[..., 3] = 1.0
    top = np.concatenate([ref, shaded, plain], axis=1)
    bottom = np.concatenate([masks, diff, np.zeros_like(diff)], axis=1)
    bottom[..., 3] = 1.0
    name = f"{best['scene']}_{best['height']}_shadow.png"
    render.save_png(os.path.join(out, name), np.concatenate([bottom, top], axis=0))  # row 0 is the bottom
    return name


README_CONFIGS = (
    "displacement 0.5px",
    "displacement 1px",
    "pom 4",
    "pom 8",
    "pom 16",
    "pom 32",
    "pom 128",
    "relief 8+6",
    "secant 4+2",
    "secant 8+3",
    "pom 16 N",
    "secant 8+3 N",
    "pom 16 C",
    "pom 32 C",
    "secant 8+3 C",
    "relief 8+6 C",
    "cone 16",
    "cone 24",
)
EEVEE_FLOOR = 0.3  # s: EEVEE compile times below this are within its render-time spread here


def _compile(seconds):
    if seconds is None or not math.isfinite(seconds):
        return "-"
    return f"< {EEVEE_FLOOR}" if seconds < EEVEE_FLOOR else f"{seconds:.1f}"


def markdown(out, rows, found, machine, configs=README_CONFIGS):
    """bench.md: the README's table (a subset of configs per scene) and the targets, from the rows."""

    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)

    lines = [
        f"Machine: {machine}.",
        "",
        "| scene | height | config | loop | UV p95 vs 0.5 px (tx) | UV p95 vs exact (tx) | silhouette agree "
        "| PSNR (dB) | render (s) | Cycles mem (MB) | nodes | reads | EEVEE compile (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        base = r["config"].removesuffix(" " + str(r.get("loop", "")).lower())  # a run of both loops
        if base not in configs:
            continue
        lines.append(
            f"| {r['scene']} | {r['height']} | {base} | {r.get('loop', '-')} "
            f"| {f(r['uv_p95'], '.3f')} | {f(r['uv_p95_exact'], '.3f')} "
            f"| {f(r['silhouette_agree'], '.3f')} | {f(r['shaded_psnr_db'], '.1f')} | {f(r['render_s'], '.3f')} "
            f"| {f(r['cycles_mem_mb'], '.0f')} "
            f"| {r['nodes']} | {r['reads']} | {_compile(r['eevee_compile_s'])} |"
        )
    lines += [
        "",
        "| scene | height | against | cheapest config with p95 <= 0.5 tx | time vs 0.5 px | time vs 1 px "
        "| CPU time vs 1 px | memory vs 0.5 px | bar | met |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in found:
        lines.append(
            f"| {t['scene']} | {t['height']} | {'0.5 px render' if t['against'] == 'uv_p95' else 'exact hit'} "
            f"| {t['config'] or 'none'} | {f(t['time_vs_0.5px'], '.2f')} | {f(t['time_vs_1px'], '.2f')} "
            f"| {f(t['cpu_vs_1px'], '.2f')} | {f(t['mem_vs_0.5px'], '.3f')} | {t['bar']} "
            f"| {({True: 'yes', False: 'no', None: '-'})[t['met']]} |"
        )
    lines += shadow_table(rows)
    with open(os.path.join(out, "bench.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def shadow_table(rows):
    """The shadow rows (and their bases) as the README's self-shadowing table: shadow PSNR (the PSNR
    against displacement on a scene where shadows matter), its gain over the same config without the
    shadow, the perfect-shadow bound, how many of displacement's shadowed pixels the shadow darkens and
    how many it darkens that displacement lights."""
    shadowed = [r for r in rows if r.get("shadow_steps")]
    if not shadowed:
        return []
    keys = {(r["scene"], r["height"]) for r in shadowed}
    base = {(r["scene"], r["height"], r["config"]): r for r in rows}
    f = lambda v, fmt: "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)
    lines = [
        "",
        "| scene | height | config | reads | shadow PSNR (dB) | gain (dB) | bound (dB) | shadowed px matched "
        "| px darkened wrongly | render (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if (r["scene"], r["height"]) not in keys or r["method"] == "displacement":
            continue
        plain = base.get((r["scene"], r["height"], r.get("shadow_of") or r["config"]))
        gain = r["shaded_psnr_db"] - plain["shaded_psnr_db"] if plain and r.get("shadow_steps") else float("nan")
        lines.append(
            f"| {r['scene']} | {r['height']} | {r['config']} | {r['reads']} | {f(r['shaded_psnr_db'], '.2f')} "
            f"| {f(gain, '+.2f')} | {f(r['shadow_bound_psnr_db'], '.2f')} | {f(r.get('shadow_matched'), '.3f')} "
            f"| {r.get('shadow_wrong', '-')} | {f(r['render_s'], '.3f')} |"
        )
    return lines
