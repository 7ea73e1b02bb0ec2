"""`python -m parallax_addon bench --bump`: the cost of a Bump node on the traced height, and of the fix.

The bench's close-up (256 px, bricks, POM 16 in Object units, 8 samples): its lit material with the
normal map replaced by a Bump node that reads the height texture at the traced UV (what a user wires
when the relief has no normal map), against api.fix_bumps (the group's Normal output, 4 more reads)
and against the material with no normal at all. The variants take turns over `repeats` rounds.
"""

import json
import os
import statistics
import sys
import time

import bpy

from .. import api
from . import setups


def build():
    scene, _obj, mat, height = setups.closeup("bricks")
    scene_def = setups.SCENES["closeup"]
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    nt.nodes.remove(nt.nodes["Bench Normal Map"])
    nt.nodes.remove(nt.nodes["Bench Normal Texture"])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = height
    nt.links.new(api.parallax_node(mat).outputs["UV"], tex.inputs["Vector"])
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = scene_def.depth
    nt.links.new(tex.outputs["Color"], bump.inputs["Height"])
    return scene, mat, bump, bsdf


def run(out="out/bench", samples=8, repeats=3):
    scene, mat, bump, bsdf = build()
    scene.cycles.samples = samples
    nt = mat.node_tree
    times = {"no normal": [], "Bump on the traced height": [], "fix_bumps (Normal output)": []}
    bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up
    for _ in range(repeats):
        for label in times:
            if api.settings(mat)["shading_normal"]:
                api.remove(mat)  # back to the Bump: remove() relinks it
                api.apply(
                    mat,
                    height=bump.inputs["Height"].links[0].from_node.image,
                    method="pom",
                    layers=16,
                    units="OBJECT",
                    scale=setups.SCENES["closeup"].depth,
                    midlevel=1.0,
                    channel="L",
                )
            for link in list(bsdf.inputs["Normal"].links):
                nt.links.remove(link)
            if label != "no normal":
                nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
            if label.startswith("fix_bumps"):
                api.fix_bumps(mat)
            t = time.perf_counter()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times[label].append(time.perf_counter() - t)
    medians = {k: statistics.median(v) for k, v in times.items()}
    for label, median in medians.items():
        print("{}: {:.3f} s".format(label, median))
    print(json.dumps(times), file=sys.stderr)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "bumps.json"), "w") as f:
        json.dump(times, f, indent=1)
    return medians
