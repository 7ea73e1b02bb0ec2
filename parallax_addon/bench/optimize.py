"""`python -m parallax_addon bench --optimize`: what api.optimize saves on a scene with several
materials at different distances.

Five 4 m floor tiles in a row away from a camera 1.7 m up (nearest 2 m, farthest about 40 m), each with
its own copy of the bench's lit bricks material, all at POM 64 in Object units (4 cm); a sun, no
bounces, 256 x 144 px, 8 samples. Renders with every material at POM 64, with what api.optimize
(0.5 texel, 0.5 px) chose but without its distance bands, and with them, in turns over `repeats`
rounds (medians of wall and CPU time). The error is the prediction's (the report's p95 per material,
against the exact numpy hit). The time saved optimize predicts (CPU seconds, its cost model) is set
beside the CPU time measured.
"""

import json
import os
import statistics
import sys
import time

import bpy

from .. import api, render, scenes
from . import setups

TILES = 5


def build(resolution=(256, 144)):
    scene = scenes.reset()
    render.configure(scene, resolution=resolution, exact=False)
    scene.cycles.max_bounces = 0
    world = bpy.data.worlds.new("World")
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    scenes.sun(elevation=40, azimuth=60, energy=3.0)
    scene_def = setups.SCENES["closeup"]
    base, height = setups.asset_material("Tile", "bricks", scene_def)
    api.remove(base)
    mats = []
    for k in range(TILES):
        tile = scenes.plane("Tile {}".format(k), size=4.0, location=(0.0, 4.0 + 8.0 * k, 0.0))
        mat = base.copy()
        mat.name = "Tile {}".format(k)
        tile.data.materials.append(mat)
        api.apply(mat, height=height, method="pom", layers=64, units="OBJECT", scale=0.04, midlevel=1.0, channel="L")
        mats.append(mat)
    cam = scenes.camera(elevation=8.0, azimuth=0.0, distance=12.0, target=(0.0, 10.0, 0.0), lens=35)
    cam.data.clip_end = 200
    return scene, mats


def run(out="out/bench", samples=8, repeats=3):
    scene, mats = build()
    scene.cycles.samples = samples
    before = {m.name: api.settings(m) for m in mats}
    t0 = time.perf_counter()
    reports = api.optimize(scene, budget_texels=0.5, budget_px=0.5)
    optimize_s = time.perf_counter() - t0
    after = {m.name: api.settings(m) for m in mats}

    def use(settings, bands=True):
        for m in mats:
            s = settings[m.name]
            api.update(
                m,
                method=s["method"],
                layers=max(s["layers"], 1),
                refine_steps=s["refine_steps"],
                lod_distance=s["lod_distance"] or 0,
                band=s["band"] if bands else None,
            )

    runs = (("POM 64", before, True), ("optimized, no bands", after, False), ("optimized", after, True))
    times = {label: [] for label, _, _ in runs}
    cpu = {label: [] for label, _, _ in runs}
    bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up
    for _ in range(repeats):
        for label, settings, bands in runs:
            use(settings, bands)
            t, c = time.perf_counter(), time.process_time()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times[label].append(time.perf_counter() - t)
            cpu[label].append(time.process_time() - c)
    medians = {k: statistics.median(v) for k, v in times.items()}
    cpu_medians = {k: statistics.median(v) for k, v in cpu.items()}
    predicted = sum(r.get("seconds_saved", 0.0) for r in reports)
    measured = cpu_medians["POM 64"] - cpu_medians["optimized"]
    lines = [
        "| material | before | after | band | predicted p95 (tx) | distance switch (m) | reads saved "
        "| predicted CPU s saved |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in reports:
        a = r.get("after", {})
        lines.append(
            "| {} | {} {} | {} | {} | {} | {} | {} | {} |".format(
                r["material"],
                r["before"]["method"],
                r["before"]["layers"],
                "flat (parallax off)"
                if r.get("parallax_off")
                else _config_text(a)
                if a
                else "unchanged: {}".format(r.get("reason", "")),
                _band_text(r.get("band"), r.get("band_p95")),
                "{:.3f}".format(r["p95"]) if "p95" in r else "-",
                "{:.1f}".format(r["lod_distance"]) if r.get("lod_distance") and not r.get("parallax_off") else "-",
                r.get("reads_saved", 0),
                "{:.3f}".format(r.get("seconds_saved", 0.0)),
            )
        )
    lines.append("")
    for label in medians:
        lines.append(
            "render {}: {:.2f} s wall ({:.2f}x), {:.2f} s CPU ({:.2f}x)".format(
                label,
                medians[label],
                medians[label] / medians["POM 64"],
                cpu_medians[label],
                cpu_medians[label] / cpu_medians["POM 64"],
            )
        )
    lines.append(
        "CPU seconds saved: predicted {:.2f}, measured {:.2f} ({:.0%} of measured); optimize took {:.1f} s".format(
            predicted, measured, predicted / measured if measured else float("nan"), optimize_s
        )
    )
    print("\n".join(lines))
    print(json.dumps({"wall": times, "cpu": cpu}), file=sys.stderr)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "optimize.json"), "w") as f:
        json.dump({"reports": reports, "times": times, "cpu": cpu, "optimize_s": optimize_s}, f, indent=1)
    return medians


def _config_text(settings):
    refine = "+{}".format(settings["refine_steps"]) if settings["refine_steps"] else ""
    return "{} {}{}".format(settings["method"], settings["layers"], refine)


def _band_text(band, p95):
    """The band column: its config, which side of which distance, its predicted p95."""
    if not band:
        return "-"
    where = "nearer than" if band["side"] == "near" else "from"
    config = _config_text(band)
    return "{} {} {:.1f} m (p95 {:.3f})".format(config, where, band["distance"], p95)
