"""The benchmark's scenes and its lit material.

Each scene is a surface, a camera, a hard sun and a black world: with no bounces and an angle-0 sun,
one Cycles sample per pixel gives noise-free shading, so the shaded error measures geometry, not noise.
Depths are physical (the Displacement node's Object-space Scale) so parallax and true displacement
render the same relief through api.use_true_displacement.
"""

import math
import os
from dataclasses import dataclass

import bpy
import numpy as np

from .. import api, render, scenes

# The repository's assets/ folder: bench/ -> parallax_addon/ -> the repository root.
ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "assets")


def load_asset(name, kind, non_color=True):
    """A bundled map (assets/<name>_<kind>.png), Non-Color unless it is an albedo."""
    image = bpy.data.images.load(os.path.join(ASSETS, f"{name}_{kind}.png"), check_existing=True)
    if non_color:
        image.colorspace_settings.name = "Non-Color"
    return image


@dataclass(frozen=True)
class Scene:
    name: str
    title: str
    resolution: tuple  # full run; --quick uses a quarter of each side
    depth: float  # Displacement Scale, object units (metres here)
    density: tuple  # UV units per metre along u and v, for the matching normal map
    sun: tuple = (40.0, 60.0)  # elevation, azimuth (degrees); the close-up's camera is at azimuth 20


SCENES = {
    "closeup": Scene("closeup", "2 m plane, camera at 35 degrees", (256, 256), 0.06, (0.5, 0.5)),
    # Self-shadows as users see them: the close-up under a low sun that grazes the relief, facing the
    # camera (shadows fall toward the viewer) or from its side.
    "lowsun": Scene(
        "lowsun", "the close-up, sun 20 degrees up facing the camera", (256, 256), 0.06, (0.5, 0.5), (20.0, 200.0)
    ),
    "sidesun": Scene(
        "sidesun", "the close-up, sun 20 degrees up from the side", (256, 256), 0.06, (0.5, 0.5), (20.0, 110.0)
    ),
    "floor": Scene("floor", "40 m floor tiled 20x, camera 1.7 m up, near grazing", (384, 216), 0.04, (0.5, 0.5)),
    "cylinder": Scene(
        "cylinder",
        "cylinder r 0.5 m (192 segments), 3x2 tiles, camera at 20 degrees",
        (256, 256),
        0.03,
        (3.0 / (2 * math.pi * 0.5), 1.0),
    ),
    "sphere": Scene(
        "sphere",
        "sphere r 0.5 m between -60 and 60 degrees latitude, 3x1 tiles, camera on the equator",
        (256, 256),
        0.03,
        (3.0 / (2 * math.pi * 0.5), 3.0 / (2 * math.pi * 0.5)),
    ),
}
CURVED_SCENES = ("cylinder", "sphere")
SHADOW_SCENES = ("lowsun", "sidesun")
CLOSEUPS = ("closeup",) + SHADOW_SCENES  # the same plane and camera


def build(scene_def, resolution):
    """Reset the file and build `scene_def`; returns (scene, surface object)."""
    scene = scenes.reset()
    render.configure(scene, resolution=resolution)
    scene.render.film_transparent = True
    world = bpy.data.worlds.new("World")
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    scenes.sun(elevation=scene_def.sun[0], azimuth=scene_def.sun[1], energy=3.0)
    if scene_def.name in CLOSEUPS:
        obj = scenes.plane("Closeup", size=2.0)
        scenes.camera(elevation=35, azimuth=20, distance=3.0, lens=50)
    elif scene_def.name == "floor":
        corners = [(0, 0), (20, 0), (20, 20), (0, 20)]
        obj = scenes.plane("Floor", size=40.0, uv_corners=corners)
        # 1.7 m eye height, looking at a point 12 m ahead: about 8 degrees above the floor.
        scenes.camera(elevation=8.0, azimuth=15, distance=12.0, lens=35)
    elif scene_def.name == "cylinder":
        # 192 segments: with 48, SIMPLE dicing displaces a prism whose flat facets (1 mm sagitta) the
        # curvature of the smooth normals does not describe (p95 0.8 texel where 192 gives 0.4).
        obj = scenes.cylinder(radius=0.5, height=2.0, segments=192, u_tiles=3.0, v_tiles=2.0)
        scenes.camera(elevation=20, azimuth=0, distance=3.6, lens=50)
    elif scene_def.name == "sphere":
        obj = scenes.sphere_band(radius=0.5, latitude=60.0, segments=192, rings=64, u_tiles=3.0, v_tiles=1.0)
        scenes.camera(elevation=0, azimuth=0, distance=3.6, lens=50)
    else:
        raise ValueError(f"unknown scene {scene_def.name!r}; use one of {', '.join(SCENES)}")
    return scene, obj


def height_path(path_or_name):
    """The file of a bundled asset name (bricks, toybox) or of a path; FileNotFoundError names both."""
    path = path_or_name
    if not os.path.exists(path):
        path = os.path.join(ASSETS, f"{path_or_name}_height.png")
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"height map {path_or_name!r}: no such file and no bundled asset of that name (bundled: bricks, toybox)"
        )
    return path


def load_height(path_or_name):
    """A bundled asset name or a path to any image Blender reads, as a Non-Color image."""
    image = bpy.data.images.load(height_path(path_or_name), check_existing=True)
    image.colorspace_settings.name = "Non-Color"
    return image


def albedo_for(height_image, name):
    """The asset's albedo if it has one, else a neutral grey shaded by the height (user maps)."""
    path = os.path.join(ASSETS, f"{name}_albedo.png")
    if os.path.exists(path):
        return bpy.data.images.load(path, check_existing=True)
    h = scenes.image_channel(height_image)
    grey = 0.35 + 0.4 * h
    return scenes.float_image(f"{name}_albedo", grey)


def normal_image(height_image, scene_def, name):
    """A tangent-space normal map that matches the physical relief of `scene_def`: the height
    gradient per metre is depth * dh/dtexel * texels per metre, per axis (central differences)."""
    h = scenes.image_channel(height_image).astype(np.float64)
    rows, cols = h.shape
    su = scene_def.depth * cols * scene_def.density[0]
    sv = scene_def.depth * rows * scene_def.density[1]
    dx = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * 0.5
    dy = (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) * 0.5
    n = np.stack([-su * dx, -sv * dy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    image = bpy.data.images.new(
        f"{name}_{scene_def.name}_normal", cols, rows, alpha=True, float_buffer=True, is_data=True
    )
    image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((rows, cols, 4), np.float32)
    rgba[..., :3] = n * 0.5 + 0.5
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    return image


def lit_material(name, albedo, normal, height, scene_def):
    """Principled BSDF (albedo, matching normal map, roughness 0.6) with parallax applied in physical
    units. The normal map only serves parallax; in true-displacement mode the geometry's own normals
    are what it shades with, so the Normal Map node is bypassed there (see set_normal_map)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.6
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = albedo
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    ntex = nt.nodes.new("ShaderNodeTexImage")
    ntex.name = "Bench Normal Texture"
    ntex.image = normal
    nmap = nt.nodes.new("ShaderNodeNormalMap")
    nmap.name = "Bench Normal Map"
    nt.links.new(ntex.outputs["Color"], nmap.inputs["Color"])
    nt.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    # Height maps here are greyscale: channel L (luminance) reads them exactly, one node per read fewer.
    api.apply(
        mat, height=height, method="pom", layers=16, units="OBJECT", scale=scene_def.depth, midlevel=1.0, channel="L"
    )
    return mat


def set_normal_map(material, enabled):
    """Normal map on for parallax, off (strength 0) for true displacement."""
    material.node_tree.nodes["Bench Normal Map"].inputs["Strength"].default_value = 1.0 if enabled else 0.0


def use_group_normal(material, enabled):
    """Light the material with the parallax group's Normal output (a height-only material) or with the
    matching normal map: api.update(shading_normal=...) wires the Normal into the BSDF once its Normal
    input is free, and frees it again."""
    nt = material.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    nmap = nt.nodes["Bench Normal Map"]
    if enabled:
        for link in list(bsdf.inputs["Normal"].links):
            nt.links.remove(link)
        api.update(material, shading_normal=True)
    else:
        api.update(material, shading_normal=False)
        if not bsdf.inputs["Normal"].is_linked:
            nt.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])


def use_shell_clip(material, enabled):
    """With curvature: mix the surface with a Transparent BSDF where the group's Shell output is 0 (the
    ray left the relief: a silhouette). The bench's surfaces are tiled, so clip_edges (which also
    clips outside the [0, 1] UV square) would not do."""
    nt = material.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    mix = nt.nodes.get("Bench Shell Clip")
    if enabled and mix is None:
        shader = out.inputs["Surface"].links[0].from_socket
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.name = "Bench Shell Clip"
        transparent = nt.nodes.new("ShaderNodeBsdfTransparent")
        transparent.name = "Bench Shell Transparent"
        nt.links.new(nt.nodes[api.NODE_NAME].outputs["Shell"], mix.inputs["Fac"])
        nt.links.new(transparent.outputs[0], mix.inputs[1])
        nt.links.new(shader, mix.inputs[2])
        nt.links.new(mix.outputs[0], out.inputs["Surface"])
    elif not enabled and mix is not None:
        nt.links.new(mix.inputs[2].links[0].from_socket, out.inputs["Surface"])
        nt.nodes.remove(nt.nodes["Bench Shell Transparent"])
        nt.nodes.remove(mix)


def asset_material(name, height_name, scene_def):
    """(lit_material for a bundled map or image path, its height image): albedo and matching normal map
    found or made as the bench does."""
    height = load_height(height_name)
    asset = asset_name(height_name)
    mat = lit_material(name, albedo_for(height, asset), normal_image(height, scene_def, asset), height, scene_def)
    return mat, height


def asset_name(height_name):
    """The name a height map is reported by: the bundled asset's, or the file's stem without _height."""
    return os.path.splitext(os.path.basename(height_name))[0].replace("_height", "")


def closeup(height_name="bricks", resolution=None):
    """The close-up scene with the lit bench material on its plane: (scene, plane, material, height)."""
    scene_def = SCENES["closeup"]
    scene, obj = build(scene_def, resolution or scene_def.resolution)
    mat, height = asset_material("Bench", height_name, scene_def)
    obj.data.materials.append(mat)
    return scene, obj, mat, height
