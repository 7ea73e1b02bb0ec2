"""Benchmark of group generation: build time and node counts per method and layer count."""

import time

import bpy
import numpy as np

from .. import api, scenes
from .._deps import node_groups

METHODS = ("parallax", "offset_limited", "steep", "pom", "relief", "secant")
LAYERS = (8, 32, 64, 128, 256)


def run(repeats=3):
    """Both loops where this Blender has repeat zones (the single-tap methods have no loop)."""
    rows = []
    loops = node_groups.LOOPS if api.zones_supported() else ("UNROLL",)
    print(
        f"{'method':15} {'layers':>6} {'loop':>6} {'build s (cold)':>15} {'build s (warm)':>15} "
        f"{'tree nodes':>10} {'flat nodes':>10} {'reads':>6}"
    )
    for method, layers, loop in [
        (m, n, loop)
        for m in METHODS
        for n in (LAYERS if m in node_groups.LAYERED else (1,))
        for loop in (loops if m in node_groups.LAYERED else ("UNROLL",))
    ]:
        cold = []
        for _ in range(repeats):
            scenes.reset()
            image = scenes.float_image("h", np.zeros((8, 8)))
            t0 = time.perf_counter()
            group = api.build_group(method=method, layers=layers, height=image, loop=loop)
            cold.append(time.perf_counter() - t0)
        spec = api.group_spec(group)
        t0 = time.perf_counter()
        api.build_group(method=method, layers=layers, height=image, loop=loop)  # reuse: a lookup
        warm = time.perf_counter() - t0
        tree_nodes, flat_nodes = node_groups.node_counts(group)
        row = dict(
            method=method,
            layers=layers,
            loop=spec.loop_used,
            build_s=float(np.median(cold)),
            reuse_s=warm,
            tree_nodes=tree_nodes,
            flat_nodes=flat_nodes,
            reads=spec.reads,
        )
        rows.append(row)
        print(
            f"{method:15} {layers:>6} {row['loop']:>6} {row['build_s']:>15.4f} {warm:>15.5f} "
            f"{tree_nodes:>10} {flat_nodes:>10} {spec.reads:>6}"
        )
    print(f"Blender {bpy.app.version_string}; median of {repeats} cold builds in a fresh file")
    return rows
