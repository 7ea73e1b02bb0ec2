"""Repeat zones against unrolled chunks: EEVEE compile, Cycles render time, and a per-pixel layer
count in EEVEE, on the bench's close-up (bricks, read through channel L, as the bench does).

    .venv/bin/python scripts/zone_timings.py [eevee] [cycles] [dynamic] [dynamic-closeup]
    (default: the first three)

Prints:
- EEVEE compile (s, median of 3): the material with the trace compiled away (Parallax 0), then POM 128,
  relief 64+6 and secant 64+3 with each loop. As in the bench: the first 64 px render of a fresh copy
  of the material minus the median of three more, the engine warmed first, the driver's shader cache
  off (MESA_SHADER_CACHE_DISABLE=true). Here that is llvmpipe (software OpenGL), no GPU.
- Cycles render time (256 px, 8 samples, median of 5, the two loops interleaved) of POM 8/32/128/256:
  wall clock and this process's CPU time.
- EEVEE render time, CPU and wall (192x108 px, 4 samples, median of 5 renders interleaved, after compiling) of
  adaptive POM 8-32 and 8-128 on the bench's grazing floor, with engine_layers SAME (the constant max
  count), DYNAMIC (EEVEE's own output runs min(ceil(n) + 1, max) steps per pixel) and a control (the
  DYNAMIC layout with the constant count); the spread of the per-pixel count over the frame, and the
  UV difference between SAME and DYNAMIC in EEVEE.
"""

import os
import statistics
import sys
import time

os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy
import numpy as np

from parallax_addon import api, render, scenes
from parallax_addon.bench import run as bench
from parallax_addon.bench import setups


def main():
    scene, obj, mat, height = setups.closeup("bricks")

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
    if "dynamic" in parts:  # last: it builds its own scene
        _dynamic_count()
    if "dynamic-closeup" in parts:  # the close-up at 35 degrees: about half the max count per pixel
        _dynamic_count("closeup", size=(128, 128))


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


def _dynamic_count(scene_name="floor", layer_counts=(32, 128), size=(192, 108), samples=4, rounds=5):
    """EEVEE frame time of adaptive POM 8-N on a bench scene (the grazing floor): engine_layers SAME
    (every pixel runs N steps) against DYNAMIC (EEVEE's output runs min(ceil(n) + 1, N) per pixel), and
    a control with DYNAMIC's two outputs and copy but the constant count. One material copy each, compiled first,
    then rendered in turn `rounds` times (EEVEE keeps each copy's shader), medians reported."""
    scene_def = setups.SCENES[scene_name]
    scene, obj = setups.build(scene_def, size)
    mat, _ = setups.asset_material("Dynamic", "bricks", scene_def)
    obj.data.materials.append(mat)
    cos = _view_cos(scene, obj)
    for layers in layer_counts:
        f = np.maximum(cos, 0.0)
        counts = np.minimum(np.ceil(layers * (1.0 - f) + 8 * f) + 1, layers)
        print(
            f"{scene_name} {size[0]}x{size[1]}, adaptive pom 8-{layers}: per-pixel steps min {counts.min():.0f}, "
            f"median {np.median(counts):.0f}, mean {counts.mean():.1f}, max {counts.max():.0f}",
            flush=True,
        )
        api.update(mat, method="pom", adaptive=True, min_layers=8, max_layers=layers, loop="ZONE")
        copies = {}
        for mode in ("SAME", "DYNAMIC", "control"):
            api.update(mat, engine_layers="SAME" if mode == "SAME" else "DYNAMIC")
            copies[mode] = mat.copy()
            if mode == "control":  # the copy's second group node reads the constant-count group
                nodes = copies[mode].node_tree.nodes
                nodes["Parallax EEVEE"].node_tree = nodes[api.NODE_NAME].node_tree
        api.update(mat, engine_layers="SAME")
        wall, cpu = _eevee_render_times(scene, obj, copies, size, samples, rounds)
        for mode, label in (
            ("SAME", "engine_layers SAME"),
            ("DYNAMIC", "engine_layers DYNAMIC"),
            ("control", "DYNAMIC's outputs, constant count (control)"),
        ):
            print(
                f"EEVEE render ({samples} samples), {label}: CPU median {statistics.median(cpu[mode]):.3f} s "
                f"(of {', '.join(f'{t:.2f}' for t in cpu[mode])}); wall median {statistics.median(wall[mode]):.3f} s",
                flush=True,
            )
        render.configure(scene, engine="EEVEE", resolution=size)
        uvs = {mode: bench._render_exact(scene, _eevee_uv_probe(copies[mode]), obj) for mode in ("SAME", "DYNAMIC")}
        render.configure(scene, engine="CYCLES", resolution=size)
        a, b = uvs["SAME"], uvs["DYNAMIC"]
        both = (a[..., 3] > 0.5) & (b[..., 3] > 0.5)
        diff = np.abs(a - b)[..., :2][both]
        print(
            f"EEVEE UV (half-float readback: steps of 2^-6 at the floor's UVs, up to 20), DYNAMIC against SAME: "
            f"max difference {diff.max():.2e}, pixels that differ {(diff.max(axis=1) > 0).mean():.4f}",
            flush=True,
        )
        for copy in copies.values():
            bpy.data.materials.remove(copy)


def _eevee_render_times(scene, obj, materials, size, samples, rounds):
    """({label: [wall s]}, {label: [CPU s]}) of EEVEE renders of each material on `obj`, compiled
    first, then in turn. CPU: this process's, llvmpipe's threads included (other jobs on a shared
    machine disturb it less than the wall clock)."""
    render.configure(scene, engine="EEVEE", resolution=size, samples=samples, exact=False)
    times = {label: [] for label in materials}
    cpu = {label: [] for label in materials}
    try:
        for k in range(rounds + 1):
            for label, material in materials.items():
                obj.data.materials.clear()
                obj.data.materials.append(material)
                t0, c0 = time.perf_counter(), time.process_time()
                bpy.ops.render.render(write_still=False, scene=scene.name)
                if k:  # the first round compiles
                    times[label].append(time.perf_counter() - t0)
                    cpu[label].append(time.process_time() - c0)
    finally:
        render.configure(scene, engine="CYCLES", resolution=size)
        scene.render.film_transparent = True
        obj.data.materials.clear()
    return times, cpu


def _eevee_uv_probe(material):
    """scenes.uv_probe for what EEVEE shows: the UV of the group node its output reads (with DYNAMIC,
    the EEVEE output's own, "Parallax EEVEE")."""
    probe = scenes.uv_probe(material)
    nt = probe.node_tree
    out = next((n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.target == "EEVEE"), None)
    if out is not None:
        emit = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(nt.nodes["Parallax EEVEE"].outputs["UV"], emit.inputs["Color"])
        nt.links.new(emit.outputs[0], out.inputs["Surface"])
    return probe


def _view_cos(scene, obj):
    """cos(view, normal) per covered pixel (Geometry Incoming . Normal, exact Cycles readback)."""

    def connect(tree):
        geometry = tree.nodes.new("ShaderNodeNewGeometry")
        dot = tree.nodes.new("ShaderNodeVectorMath")
        dot.operation = "DOT_PRODUCT"
        tree.links.new(geometry.outputs["Incoming"], dot.inputs[0])
        tree.links.new(geometry.outputs["Normal"], dot.inputs[1])
        return dot.outputs["Value"]

    probe = scenes.emission_material("cos probe", connect)
    px = bench._render_exact(scene, probe, obj)
    bpy.data.materials.remove(probe)
    return px[..., 0][px[..., 3] > 0.5]


if __name__ == "__main__":
    main()
