"""Repeat zones against unrolled chunks: EEVEE compile, Cycles render time, and a per-pixel layer
count in EEVEE, on the bench's close-up (bricks, read through channel L, as the bench does).

    .venv/bin/python scripts/zone_timings.py [eevee] [cycles] [dynamic]   (default: all three)

Prints:
- EEVEE compile (s, median of 3): the material with the trace compiled away (Parallax 0), then POM 128,
  relief 64+6 and secant 64+3 with each loop. As in the bench: the first 64 px render of a fresh copy
  of the material minus the median of three more, the engine warmed first, the driver's shader cache
  off (MESA_SHADER_CACHE_DISABLE=true). Here that is llvmpipe (software OpenGL), no GPU.
- Cycles render time (256 px, 8 samples, median of 5, the two loops interleaved) of POM 8/32/128/256:
  wall clock and this process's CPU time.
- EEVEE render time (256 px, 16 samples, median of 3, after compiling) of adaptive POM 8-64 as a zone
  with the constant count (64, what the API builds) and with a per-pixel count (min(ceil(n) + 1, 64),
  which this script links in: the API never builds it, since Cycles runs 0 iterations for any count
  that does not fold to a constant), and the largest UV difference between the two in EEVEE.
"""

import os
import statistics
import sys
import time

os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy  # noqa: E402  (bpy before the add-on, which imports mathutils)
import numpy as np  # noqa: E402

from parallax_addon import api, render, scenes  # noqa: E402
from parallax_addon.bench import run as bench  # noqa: E402
from parallax_addon.bench import setups  # noqa: E402


def main():
    scene, obj, mat, height = setups.closeup("bricks")
    scene_def = setups.SCENES["closeup"]

    def compile_s(material):
        # Once per shader: EEVEE reuses a compiled shader for any material with the same code, so a
        # second copy of a config would read about 0.
        return bench._eevee_compile(scene, material, obj)

    parts = sys.argv[1:] or ["eevee", "cycles", "dynamic"]
    print(f"Blender {bpy.app.version_string}; EEVEE on llvmpipe (software OpenGL), no GPU", flush=True)
    if "eevee" in parts:
        _compile_times(mat, compile_s)
    if "cycles" in parts:
        _cycles_times(scene, mat, obj)
    if "dynamic" in parts:
        _dynamic_count(scene, scene_def, mat, obj)


def _compile_times(mat, compile_s):
    warm = scenes.emission_material("warm", lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])
    warm_node = warm.node_tree.nodes.new("ShaderNodeGroup")  # _eevee_compile switches a Parallax node
    warm_node.node_tree = bpy.data.node_groups.new("warm", "ShaderNodeTree")
    warm_node.node_tree.interface.new_socket("Parallax", in_out="INPUT", socket_type="NodeSocketFloat")
    warm_node.name = api.NODE_NAME
    compile_s(warm)  # its first render compiles EEVEE's own shaders
    plain = mat.copy()
    plain.node_tree.nodes[api.NODE_NAME].inputs["Parallax"].default_value = 0.0  # EEVEE cuts the trace
    print(f"EEVEE compile, material with Parallax 0: {compile_s(plain):.2f} s", flush=True)
    for method, layers, refine in (("pom", 128, 0), ("relief", 64, 6), ("secant", 64, 3)):
        for loop in ("UNROLL", "ZONE"):
            api.update(mat, method=method, layers=layers, refine_steps=refine or None, loop=loop)
            print(f"EEVEE compile, {method} {layers} {loop}: {compile_s(mat):.2f} s", flush=True)


def _cycles_times(scene, mat, obj):
    """Wall and CPU time (this process, all threads: less sensitive to other jobs on the machine)."""
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    scene.cycles.samples = 8
    for layers in (8, 32, 128, 256):
        wall, cpu = {"UNROLL": [], "ZONE": []}, {"UNROLL": [], "ZONE": []}
        for _ in range(5):  # interleaved, so that load from elsewhere hits both alike
            for loop in wall:
                api.update(mat, method="pom", layers=layers, loop=loop)
                t0, c0 = time.perf_counter(), time.process_time()
                bpy.ops.render.render(write_still=False, scene=scene.name)
                wall[loop].append(time.perf_counter() - t0)
                cpu[loop].append(time.process_time() - c0)
        w = {loop: statistics.median(t) for loop, t in wall.items()}
        c = {loop: statistics.median(t) for loop, t in cpu.items()}
        print(
            f"Cycles render, pom {layers}: wall UNROLL {w['UNROLL']:.3f} s, ZONE {w['ZONE']:.3f} s; "
            f"CPU UNROLL {c['UNROLL']:.3f} s, ZONE {c['ZONE']:.3f} s",
            flush=True,
        )
    scene.cycles.samples = 1


def _dynamic_count(scene, scene_def, mat, obj):
    api.update(mat, method="pom", adaptive=True, min_layers=8, max_layers=64, loop="ZONE")
    fixed, dynamic = mat.copy(), mat.copy()
    node = dynamic.node_tree.nodes[api.NODE_NAME]
    node.node_tree = node.node_tree.copy()
    _link_per_pixel_count(node.node_tree, 64)
    uvs = {}
    for label, m in (("constant count 64", fixed), ("per-pixel count", dynamic)):
        print(f"EEVEE render, adaptive pom 8-64 zone, {label}: {_eevee_render_s(scene, m, obj):.3f} s", flush=True)
        render.configure(scene, engine="EEVEE", resolution=(64, 64))
        uvs[label] = bench._render_exact(scene, scenes.uv_probe(m), obj)
        render.configure(scene, engine="CYCLES", resolution=scene_def.resolution)
    a, b = uvs["constant count 64"], uvs["per-pixel count"]
    both = (a[..., 3] > 0.5) & (b[..., 3] > 0.5)
    print(f"EEVEE UV, per-pixel against constant count: max difference {np.abs(a - b)[..., :2][both].max():.2e}")


def _eevee_render_s(scene, material, obj, size=(256, 256), samples=16):
    render.configure(scene, engine="EEVEE", resolution=size, samples=samples, exact=False)
    before = list(obj.data.materials)
    obj.data.materials.clear()
    obj.data.materials.append(material)
    try:
        bpy.ops.render.render(write_still=False, scene=scene.name)  # compiles
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times.append(time.perf_counter() - t0)
    finally:
        render.configure(scene, engine="CYCLES", resolution=setups.SCENES["closeup"].resolution)
        scene.render.film_transparent = True
        obj.data.materials.clear()
        for m in before:
            obj.data.materials.append(m)
    return statistics.median(times)


def _link_per_pixel_count(group, max_layers):
    """Feed the layer zone's Iterations with min(ceil(n) + 1, max): n is the layer count the group
    divides 1 by (ld = 1 / n); the steps after ceil(n) are no-ops, the + 1 covers rounding in T."""
    divide = next(
        n
        for n in group.nodes
        if n.bl_idname == "ShaderNodeMath"
        and n.operation == "DIVIDE"
        and n.inputs[1].is_linked
        and not n.inputs[0].is_linked
        and n.inputs[0].default_value == 1.0
    )
    n_socket = divide.inputs[1].links[0].from_socket
    zone = next(n for n in group.nodes if n.bl_idname == "GeometryNodeRepeatInput")
    ceil = group.nodes.new("ShaderNodeMath")
    ceil.operation = "CEIL"
    group.links.new(n_socket, ceil.inputs[0])
    plus = group.nodes.new("ShaderNodeMath")
    plus.operation = "ADD"
    plus.inputs[1].default_value = 1.0
    group.links.new(ceil.outputs[0], plus.inputs[0])
    cap = group.nodes.new("ShaderNodeMath")
    cap.operation = "MINIMUM"
    cap.inputs[1].default_value = float(max_layers)
    group.links.new(plus.outputs[0], cap.inputs[0])
    group.links.new(cap.outputs[0], zone.inputs["Iterations"])


if __name__ == "__main__":
    main()
