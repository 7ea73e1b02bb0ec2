"""What a layer costs on the bench's close-up (256 px, 8 samples), and the cheapest configs against
1 px displacement, timed interleaved: every variant is its own material (its groups deep-copied, so
a probe's edits touch nothing else), and each round renders each variant once, so load from other
jobs on the machine hits them alike; medians over the rounds, wall clock and this process's CPU time.

    .venv/bin/python scripts/layer_cost.py [--map bricks|toybox] [--rounds 5] [--configs "pom 3" ...]

Variants: the material with the trace compiled away (Parallax 0), 1 px displacement, POM 4 and POM
36 (their difference over 32 layers is the cost of a layer; both again with the clamp on every read,
as the march was before it read unclamped), and POM 36 with one part of every layer removed, as
probes (results wrong, work per layer not): the image read (the UV fed to the flip instead), the
convention flip and clamp, the Prev mix; and one-read parallax with its two Bump nodes (the surface
view's UV gradients) cut. Then the configs given (default: the cheapest within p95 0.5 texel on the
close-up per bench, for the map). Prints READ_COST_S and TRACE_COST_S for api/optimize.py: CPU
seconds per layer, and of a one-read trace, per million shading points (the covered pixels times the
samples).
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy

from parallax_addon import api, render
from parallax_addon.bench import setups

# The cheapest configs within p95 0.5 texel of the 0.5 px render on the close-up (bench, this branch).
CHEAPEST = {"bricks": ["secant 1+1", "secant 1+2", "pom 3"], "toybox": ["secant 1+2", "secant 2+2", "pom 4"]}
SAMPLES = 8


def _deep(tree):
    copy = tree.copy()
    for n in copy.nodes:
        if n.bl_idname == "ShaderNodeGroup" and n.node_tree is not None:
            n.node_tree = _deep(n.node_tree)
    return copy


def _inner(tree, prefix):
    found = []
    for n in tree.nodes:
        if n.bl_idname == "ShaderNodeGroup" and n.node_tree is not None:
            if n.node_tree.name.startswith(prefix) and n.node_tree not in found:
                found.append(n.node_tree)
            found += [g for g in _inner(n.node_tree, prefix) if g not in found]
    return found


def _ends(group):
    kind = {n.bl_idname: n for n in group.nodes}
    return kind["NodeGroupInput"], kind["NodeGroupOutput"]


def _no_read(top):
    for g in _inner(top, ".PX Height"):
        flip = next(n for n in g.nodes if n.bl_idname == "ShaderNodeMath")
        g.links.new(_ends(g)[0].outputs["UV"], flip.inputs[0])


def _no_flip(top):
    for g in _inner(top, ".PX Height"):
        tex = next(n for n in g.nodes if n.bl_idname == "ShaderNodeTexImage")
        g.links.new(tex.outputs["Color"], _ends(g)[1].inputs[0])


def _clamp_each_read(top):
    """The march as it was before its sampler dropped the clamp (parts.height_sampler)."""
    for g in _inner(top, ".PX Height"):
        for n in g.nodes:
            if n.bl_idname == "ShaderNodeMath":
                n.use_clamp = True


def _no_prev(top):
    for g in _inner(top, ".PX Layer Step"):
        given, out = _ends(g)
        g.links.new(given.outputs["D"], out.inputs["Prev"])


def _no_bumps(top):
    for g in _inner(top, ".PX Surface View"):
        for n in [n for n in g.nodes if n.bl_idname == "ShaderNodeBump"]:
            normal = n.inputs["Normal"].links[0].from_socket
            for link in list(n.outputs[0].links):
                g.links.new(normal, link.to_socket)


def _parse(label):
    words = label.split()
    method = words[0]
    if method in ("parallax", "offset_limited"):
        return method, 1, None
    layers, _, refine = words[1].partition("+")
    return method, int(layers), int(refine) if refine else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="bricks", choices=("bricks", "toybox"))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--configs", nargs="*", help="config labels as the bench writes them")
    args = parser.parse_args()
    scene, obj, mat, _ = setups.closeup(args.map)
    scene.cycles.samples = SAMPLES

    def variant(label, method, layers, refine=None, probe=None, parallax=1.0, loop=None):
        api.update(mat, method=method, layers=layers, refine_steps=refine, loop=loop)
        copy = mat.copy()
        copy.name = label
        node = copy.node_tree.nodes[api.NODE_NAME]
        node.node_tree = _deep(node.node_tree)
        node.inputs["Parallax"].default_value = parallax
        if probe:
            probe(node.node_tree)
        return label, copy

    disp = mat.copy()
    disp.name = "displacement 1 px"
    variants = [
        variant("no trace (Parallax 0)", "pom", 4, parallax=0.0),
        ("displacement 1 px", disp),
        variant("pom 4", "pom", 4, loop="UNROLL"),
        variant("pom 36", "pom", 36, loop="UNROLL"),
        variant("pom 36 zone", "pom", 36, loop="ZONE"),
        variant("pom 4, clamp per read (before)", "pom", 4, probe=_clamp_each_read, loop="UNROLL"),
        variant("pom 36, clamp per read (before)", "pom", 36, probe=_clamp_each_read, loop="UNROLL"),
        variant("pom 36, no image read (probe)", "pom", 36, probe=_no_read, loop="UNROLL"),
        variant("pom 36, no flip/clamp (probe)", "pom", 36, probe=_no_flip, loop="UNROLL"),
        variant("pom 36, no Prev mix (probe)", "pom", 36, probe=_no_prev, loop="UNROLL"),
        variant("parallax", "parallax", 1),
        variant("parallax, no Bumps (probe)", "parallax", 1, probe=_no_bumps),
    ]
    for label in args.configs or CHEAPEST[args.map]:
        variants.append(variant(label, *_parse(label)))

    wall = {label: [] for label, _ in variants}
    cpu = {label: [] for label, _ in variants}
    for _ in range(args.rounds):
        for label, material in variants:
            obj.data.materials.clear()
            obj.data.materials.append(material)
            if material is disp:
                api.use_true_displacement(disp, True, dicing_rate=1.0)
                setups.set_normal_map(disp, False)
            t0, c0 = time.perf_counter(), time.process_time()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            wall[label].append(time.perf_counter() - t0)
            cpu[label].append(time.process_time() - c0)
            if material is disp:
                api.use_true_displacement(disp, False)
                setups.set_normal_map(disp, True)
    med = {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in wall}
    ref_wall, ref_cpu = med["displacement 1 px"]
    print(f"close-up, {args.map}, 256 px, {SAMPLES} samples, {args.rounds} interleaved rounds, medians")
    print(f"{'variant':34} {'wall s':>8} {'cpu s':>8} {'wall vs 1px':>12} {'cpu vs 1px':>11}")
    for label, (w, c) in med.items():
        print(f"{label:34} {w:8.3f} {c:8.3f} {w / ref_wall:12.2f} {c / ref_cpu:11.2f}")

    def per_layer(a, b, layers):
        return ((med[b][0] - med[a][0]) / layers * 1e3, (med[b][1] - med[a][1]) / layers * 1e3)

    w, c = per_layer("pom 4", "pom 36", 32)
    wb, cb = per_layer("pom 4, clamp per read (before)", "pom 36, clamp per read (before)", 32)
    print(f"per layer: {w:.1f} ms wall, {c:.1f} ms CPU; with the clamp per read as before: {wb:.1f} / {cb:.1f}")
    for probe in ("no image read", "no flip/clamp", "no Prev mix"):
        label = f"pom 36, {probe} (probe)"
        saved = (med["pom 36"][1] - med[label][1]) / 36 * 1e3
        print(f"  {probe}: {saved:.1f} ms CPU per layer less ({saved / c:.0%} of a layer)")
    print(f"  two Bumps: {(med['parallax'][1] - med['parallax, no Bumps (probe)'][1]) * 1e3:.0f} ms CPU per render")
    covered = _covered(scene, mat, obj)
    points = covered * SAMPLES / 1e6
    print(f"covered pixels {covered}; READ_COST_S = {c / 1e3 / points:.4f} (CPU s per read per 1e6 shading points)")
    trace = (med["parallax"][1] - med["no trace (Parallax 0)"][1]) / points
    print(f"TRACE_COST_S = {trace:.3f} (parallax against no trace, CPU s per 1e6 shading points)")


def _covered(scene, mat, obj):
    """Pixels the plane covers (the exact render's alpha), at the close-up's resolution."""
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    px, _ = render.render_array(scene)
    return int((px[..., 3] > 0.5).sum())


if __name__ == "__main__":
    main()
