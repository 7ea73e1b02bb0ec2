"""What Box projection's three traces cost against one planar trace, on the rotated cube of
tests/test_projection.py (its layout_material: an albedo and a height Image Texture on Object
coordinates through a Mapping, the height into a Displacement node), POM 32 in Object units.

Variants, each its own material on the same cube, rendered in turns over the rounds so load from
other jobs hits them alike: Flat projection and Box projection, each without parallax (the
Displacement unlinked) and with it. Prints per variant the nodes a shading point runs (group
instances expanded, frames, reroutes and group ends left out; a repeat zone counted once, not per
layer) and the median render time, wall clock and this process's CPU time (Cycles' threads run in
it), then the cost of the parallax (with - without) and Box's over Flat's.

    .venv/bin/python scripts/projection_cost.py [--rounds 5] [--resolution 256] [--samples 8]
"""

import argparse
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import bpy  # noqa: E402, F401  (bpy before the add-on, which imports mathutils)
from test_projection import _cube, layout_material  # noqa: E402

from parallax_addon import api, render, scenes  # noqa: E402

_SKIP = ("NodeFrame", "NodeReroute", "NodeGroupInput", "NodeGroupOutput", "ShaderNodeOutputMaterial")


def node_count(tree):
    n = 0
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            n += node_count(node.node_tree)
        elif node.bl_idname not in _SKIP:
            n += 1
    return n


def build(projection, parallax):
    mat = layout_material("Object", projection, 0.0)
    mat.name = "{} {}".format(projection, parallax)
    if parallax:  # Box always builds the relief's normal (its weights read it): "normal" for Flat too
        api.apply(mat, from_displacement=True, method="pom", layers=32, shading_normal=parallax == "normal")
    else:  # what the flat render shows: the material with its Displacement unlinked
        out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
        mat.node_tree.links.remove(out.inputs["Displacement"].links[0])
    return mat


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--samples", type=int, default=8)
    args = parser.parse_args(argv)
    scene = scenes.reset()
    render.configure(scene, resolution=(args.resolution, args.resolution), samples=args.samples)
    scene.render.film_transparent = True
    obj = _cube()
    scenes.camera(elevation=30, azimuth=35, distance=4.0)
    kinds = (("FLAT", False), ("FLAT", "parallax"), ("FLAT", "normal"), ("BOX", False), ("BOX", "normal"))
    variants = {k: build(*k) for k in kinds}
    times = {k: ([], []) for k in variants}
    for mat in variants.values():  # warm-up: kernels and images loaded once per variant
        obj.data.materials.clear()
        obj.data.materials.append(mat)
        render.render_array(scene)
    for _ in range(args.rounds):
        for k, mat in variants.items():
            obj.data.materials.clear()
            obj.data.materials.append(mat)
            wall, cpu = time.perf_counter(), time.process_time()
            render.render_array(scene)
            times[k][0].append(time.perf_counter() - wall)
            times[k][1].append(time.process_time() - cpu)
    out = {}
    for (p, x), mat in variants.items():
        wall, cpu = (statistics.median(t) for t in times[(p, x)])
        out["{} {}".format(p, x or "flat")] = dict(
            nodes=node_count(mat.node_tree), wall_s=round(wall, 3), cpu_s=round(cpu, 3)
        )
    keys = ("nodes", "wall_s", "cpu_s")
    for p, x in kinds[1:3] + kinds[4:]:
        a, b = out[p + " flat"], out["{} {}".format(p, x)]
        out["{} {} cost".format(p, x)] = {k: round(b[k] - a[k], 3) for k in keys}
    for f in ("FLAT parallax cost", "FLAT normal cost"):
        b, f_ = out["BOX normal cost"], out[f]
        out["BOX normal / " + f] = {k: round(b[k] / f_[k], 2) if f_[k] else None for k in keys}
    out["setup"] = dict(rounds=args.rounds, resolution=args.resolution, samples=args.samples, method="pom 32")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
