"""`python -m parallax_addon bench --rays`: what each rays= mode saves on a room corner.

A 4 m floor (the bench's lit bricks material, POM 32 from api.apply, Object units, 4 cm) meets two
white walls; a sun lights it, Cycles traces 4 bounces at 16 samples, 192 x 192 px. For each mode the
median of `repeats` renders, against the same material with Parallax 0 (the trace compiled away):
the parallax's share is (mode - off) / (ALL - off). The modes take turns, round after round.
"""

import json
import math
import os
import statistics
import sys
import time

import bpy

from .. import api, render, scenes
from . import setups

MODES = ("ALL", "CAMERA_GLOSSY", "CAMERA")


def build(resolution=192):
    scene = scenes.reset()
    render.configure(scene, resolution=(resolution, resolution), exact=False)
    c = scene.cycles
    c.max_bounces, c.diffuse_bounces, c.glossy_bounces = 4, 4, 4
    c.transmission_bounces = c.transparent_max_bounces = 4
    world = bpy.data.worlds.new("World")
    world.color = (0.05, 0.05, 0.05)
    scene.world = world
    scenes.sun(elevation=35, azimuth=40, energy=4.0)
    floor = scenes.plane("Floor", size=4.0, uv_corners=[(0, 0), (2, 0), (2, 2), (0, 2)])
    wall = bpy.data.materials.new("Wall")
    for name, location, rotation in (
        ("Wall X", (-2.0, 0.0, 2.0), (0.0, math.radians(90), 0.0)),
        ("Wall Y", (0.0, 2.0, 2.0), (math.radians(90), 0.0, 0.0)),
    ):
        scenes.plane(name, size=4.0, location=location, rotation=rotation).data.materials.append(wall)
    cam = scenes.camera(elevation=30, azimuth=45, distance=4.5, target=(-0.6, 0.6, 0.5), lens=28)
    cam.data.clip_end = 50
    scene_def = setups.SCENES["closeup"]
    mat, height = setups.asset_material("Room Floor", "bricks", scene_def)
    api.update(mat, layers=32)
    floor.data.materials.append(mat)
    return scene, mat


def _set(mat, mode):
    """Parallax off (the trace compiled away) or on with a rays mode."""
    api.parallax_node(mat).inputs["Parallax"].default_value = 0.0 if mode == "off" else 1.0
    api.update(mat, rays="ALL" if mode == "off" else mode)


def run(out="out/bench", resolution=192, samples=16, repeats=3):
    """Renders the modes in turn, `repeats` rounds, so that a change in the machine's load shifts every
    mode alike; returns mode -> (median seconds, all seconds)."""
    scene, mat = build(resolution)
    scene.cycles.samples = samples
    times = {mode: [] for mode in ("off",) + MODES}
    bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up: image loads, kernel setup
    for _ in range(repeats):
        for mode in times:
            _set(mat, mode)
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times[mode].append(time.perf_counter() - t0)
    rows = {mode: (statistics.median(ts), ts) for mode, ts in times.items()}
    for mode, (median, _) in rows.items():
        print(f"rays {mode}: {median:.2f} s", file=sys.stderr, flush=True)
    off, full = rows["off"][0], rows["ALL"][0]
    table = [
        "| rays | render (s) | vs ALL | parallax's share of the time, vs ALL |",
        "|---|---|---|---|",
        f"| (Parallax 0) | {off:.2f} | {off / full:.2f} | 0 |",
    ]
    for mode in MODES:
        t = rows[mode][0]
        table.append(f"| {mode} | {t:.2f} | {t / full:.2f} | {(t - off) / (full - off):.2f} |")
    print("\n".join(table))
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "rays.json"), "w") as f:
        json.dump({k: {"median_s": v[0], "all_s": v[1]} for k, v in rows.items()}, f, indent=1)
    return rows
