"""Where a parallax group's render time goes, on the bench's close-up (256 px, 8 samples, bricks).

    .venv/bin/python scripts/where_time_goes.py

Prints the median of 5 Cycles renders for: the material without parallax, and with POM 64 switched
off (Parallax 0, which Cycles compiles away),
one-read parallax, POM 8/32/64 with channel R and with channel L, and POM 64 with its image read
replaced by the UV itself (a timing probe only: the result is wrong, the work per layer is not).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy

from parallax_addon import api
from parallax_addon.bench import run as bench
from parallax_addon.bench import setups as bench_scenes


def main():
    scene, obj, mat, height = bench_scenes.closeup("bricks")
    node = api.parallax_node(mat)

    def timed(label):
        seconds = bench._timed(scene, mat, obj, samples=8, repeats=5)[0]
        print(f"{label:55} {seconds:.3f} s", flush=True)

    settings = api.settings(mat)
    api.remove(mat)
    timed("the material without parallax")
    node = api.apply(
        mat,
        height=height,
        method="pom",
        layers=64,
        units="OBJECT",
        scale=settings["scale"],
        midlevel=settings["midlevel"],
        channel="R",
    )
    node.inputs["Parallax"].default_value = 0.0
    timed("pom 64 with Parallax 0 (the trace is compiled away)")
    node.inputs["Parallax"].default_value = 1.0
    api.update(mat, method="parallax", channel="R")
    timed("parallax, 1 read")
    for layers in (8, 32, 64):
        for channel in ("R", "L"):
            api.update(mat, method="pom", layers=layers, channel=channel)
            timed(f"pom {layers}, channel {channel}")
    api.update(mat, method="pom", layers=64, channel="R")
    sampler = next(g for g in bpy.data.node_groups if g.name.startswith(".PX Height"))
    pick = next(n for n in sampler.nodes if n.bl_idname == "ShaderNodeVectorMath")
    sampler.links.new(next(n for n in sampler.nodes if n.bl_idname == "NodeGroupInput").outputs["UV"], pick.inputs[0])
    timed("pom 64, image read replaced by the UV (timing probe)")


if __name__ == "__main__":
    main()
