"""The main job: a bundled material with parallax occlusion mapping next to true displacement.

Renders both from one camera (shaded, and as exact UV readback), writes POM | displacement |
difference side by side as a PNG and prints the UV error in texels and both render times.
"""

import os

import bpy
import numpy as np

from .. import api, render, scenes
from .. import numpy_parallax as npx
from .setups import load_asset


def shaded_material(name, asset):
    """Principled BSDF with the asset's albedo and normal map, all read through the active UV."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    albedo = nt.nodes.new("ShaderNodeTexImage")
    albedo.image = load_asset(asset, "albedo", non_color=False)
    albedo.location = (-500, 300)
    nt.links.new(albedo.outputs["Color"], bsdf.inputs["Base Color"])
    normal_tex = nt.nodes.new("ShaderNodeTexImage")
    normal_tex.image = load_asset(asset, "normal")
    normal_tex.location = (-500, -50)
    normal_map = nt.nodes.new("ShaderNodeNormalMap")
    normal_map.location = (-220, -50)
    nt.links.new(normal_tex.outputs["Color"], normal_map.inputs["Color"])
    nt.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def build_scene(resolution, samples):
    scene = scenes.reset()
    render.configure(scene, resolution=(resolution, resolution), samples=samples, exact=False)
    scene.render.film_transparent = True
    plane = scenes.plane("Floor", size=2.0)
    scenes.camera(elevation=35, azimuth=25, distance=2.1, lens=50)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (0.9, 0.2, 0.6)
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("World")
    world.color = (0.05, 0.05, 0.06)
    scene.world = world
    return scene, plane


def uv_readback(scene, plane, material):
    """Render the UV that `material`'s parallax (or displacement) lands on, exactly, 1 sample."""
    saved = (scene.cycles.samples, scene.cycles.pixel_filter_type, scene.cycles.filter_width)
    render.configure(scene, resolution=(scene.render.resolution_x, scene.render.resolution_y))
    scene.render.film_transparent = True
    plane.data.materials.clear()
    plane.data.materials.append(material)
    px, _ = render.render_array(scene)
    scene.cycles.samples, scene.cycles.pixel_filter_type, scene.cycles.filter_width = saved
    return px


def side_by_side(path, a, b):
    """POM | displacement | 4x absolute difference, as an 8-bit PNG."""
    diff = np.abs(a - b) * 4.0
    diff[..., 3] = 1.0
    render.save_png(path, np.concatenate([a, b, diff], axis=1))


def run(out="out/demo", asset="bricks", resolution=256, samples=16, layers=32, scale=0.08, pixel_size=0.5):
    """POM with `scale` metres of relief (Object space, as a Displacement node's Scale) on a 2 m plane,
    then the same material switched to true displacement with api.use_true_displacement."""
    os.makedirs(out, exist_ok=True)
    scene, plane = build_scene(resolution, samples)
    height = load_asset(asset, "height")

    mat = shaded_material("Bricks", asset)
    node = api.apply(mat, height=height, method="pom", layers=layers, units="OBJECT", scale=scale, midlevel=1.0)
    plane.data.materials.append(mat)
    pom_px, pom_s = render.render_array(scene, os.path.join(out, "pom.exr"), keep=True)
    pom_uv = uv_readback(scene, plane, scenes.uv_probe(mat, node.name))

    plane.data.materials.clear()
    plane.data.materials.append(mat)
    api.use_true_displacement(mat, True, dicing_rate=pixel_size)
    true_px, true_s = render.render_array(scene, os.path.join(out, "displacement.exr"), keep=True)
    true_uv = uv_readback(scene, plane, scenes.uv_probe(mat, node.name))

    both = (pom_uv[..., 3] > 0.5) & (true_uv[..., 3] > 0.5)
    size = height.size
    stats = npx.error_summary(npx.texel_error(pom_uv[..., :2][both], true_uv[..., :2][both], size))
    png = os.path.join(out, "pom_vs_displacement.png")
    side_by_side(png, pom_px, true_px)
    print(
        f"asset {asset}: POM {layers} layers, {scale} m relief (Object space), "
        f"{resolution}px, {samples} spp (Cycles CPU)"
    )
    print(
        f"UV error vs true displacement ({pixel_size} px adaptive): mean {stats['mean']:.4f} texel, "
        f"p95 {stats['p95']:.4f}, p99 {stats['p99']:.4f}, max {stats['max']:.3f} ({stats['n']} px)"
    )
    print(f"render time: POM {pom_s:.2f} s, true displacement {true_s:.2f} s")
    print(f"wrote {png}")
    return {"stats": stats, "pom_seconds": pom_s, "true_seconds": true_s, "png": png}
