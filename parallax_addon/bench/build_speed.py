"""Benchmark of group generation: build time and node counts per method and layer count."""

import time

import bpy
import numpy as np

from .. import api, scenes
from .._deps import node_groups

METHODS = ("parallax", "offset_limited", "steep", "pom", "relief", "secant")
LAYERS = (8, 32, 64, 128, 256)


def run(repeats=3):
    rows = []
    print(
        f"{'method':15} {'layers':>6} {'build s (cold)':>15} {'build s (warm)':>15} "
        f"{'tree nodes':>10} {'flat nodes':>10} {'reads':>6}"
    )
    for method in METHODS:
        for layers in LAYERS if method in ("steep", "pom", "relief", "secant") else (1,):
            cold = []
            for _ in range(repeats):
                scenes.reset()
                image = scenes.float_image("h", np.zeros((8, 8)))
                t0 = time.perf_counter()
                group = api.build_group(method=method, layers=layers, height=image)
                cold.append(time.perf_counter() - t0)
            spec = api.group_spec(group)
            t0 = time.perf_counter()
            api.build_group(method=method, layers=layers, height=image)  # reuse: a lookup
            warm = time.perf_counter() - t0
            tree_nodes, flat_nodes = node_groups.node_counts(group)
            row = dict(
                method=method,
                layers=layers,
                build_s=float(np.median(cold)),
                reuse_s=warm,
                tree_nodes=tree_nodes,
                flat_nodes=flat_nodes,
                reads=spec.reads,
            )
            rows.append(row)
            print(
                f"{method:15} {layers:>6} {row['build_s']:>15.4f} {warm:>15.5f} "
                f"{tree_nodes:>10} {flat_nodes:>10} {spec.reads:>6}"
            )
    print(f"Blender {bpy.app.version_string}; median of {repeats} cold builds in a fresh file")
    return rows
