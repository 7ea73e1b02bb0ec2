"""Asset previews that show the relief: a small headless Cycles render of the material on a plane seen at
a low angle (or on a sphere), in a scene of its own that is removed afterwards."""

import math

import bmesh
import bpy
import numpy as np
from mathutils import Vector

from .. import render

KINDS = ("plane", "sphere", "none")
SIZE = 128
SAMPLES = 16
ELEVATION = 28.0  # degrees above the plane: low enough that the relief occludes itself


def render_preview(material, kind="plane", size=SIZE, samples=SAMPLES, tile_m=1.0, object_scale=1.0):
    """(size, size, 4) display-referred RGBA floats (row 0 at the bottom) of `material` on a plane or a
    sphere. tile_m: the world size of one UV unit on the user's mesh, so that physical depths look as
    they do there; object_scale: the object scale Object-space depths follow."""
    scene = bpy.data.scenes.new("px_preview")
    made = []
    try:
        render.configure(scene, resolution=(size, size), samples=samples, exact=False)
        scene.cycles.max_bounces = 2
        scene.world = bpy.data.worlds.new("px_preview")
        made.append(scene.world)
        scene.world.color = (0.05, 0.05, 0.06)
        if kind == "sphere":
            obj = _sphere(tile_m / object_scale, material, made)
            elevation, distance, lens = 15.0, 2.4 * tile_m, 50.0
        else:
            corner, side = uv_square(material)
            obj = _plane(tile_m / object_scale, material, made, corner, side)
            elevation, distance, lens = ELEVATION, 1.6 * tile_m * side / 3.0, 50.0
        obj.scale = (object_scale,) * 3
        scene.collection.objects.link(obj)
        _add(scene, made, _camera(scene, elevation, distance, lens))
        _add(scene, made, _sun())
        pixels, _ = render.render_array(scene)
    finally:
        bpy.data.scenes.remove(scene)
        for block in reversed(made):
            _remove(block)
    return display(pixels)


def display(linear):
    """The sRGB transfer of linear RGB (the Standard view transform), alpha kept, clipped to [0, 1]."""
    out = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    rgb = out[..., :3]
    out[..., :3] = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
    return out.astype(np.float32)


def set_preview(datablock, pixels):
    """Write (H, W, 4) floats (row 0 at the bottom) into the ID's preview image."""
    h, w = pixels.shape[:2]
    preview = datablock.preview_ensure()
    preview.image_size = (w, h)
    preview.image_pixels_float.foreach_set(np.ascontiguousarray(pixels, dtype=np.float32).ravel())


def uv_square(material):
    """((u, v) of the lower corner, side) of the UV square the preview plane shows: three tiles across
    (UVs -1..2), so that the frame is all relief at a low angle; for a material with a UDIM texture,
    the largest square (up to 3) centred in its tiles' rectangle, so that it shows its tiles and their
    edges, not the clamped or missing UVs around them (magenta, for the user's own textures)."""
    tree = material.node_tree
    tiled = [n.image for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image] if tree else []
    tiled = [i for i in tiled if i.source == "TILED" and len(i.tiles)]
    if not tiled:
        return (-1.0, -1.0), 3.0
    cells = [((t.number - 1001) % 10, (t.number - 1001) // 10) for t in tiled[0].tiles]
    u0, v0 = min(c[0] for c in cells), min(c[1] for c in cells)
    u1, v1 = max(c[0] for c in cells) + 1, max(c[1] for c in cells) + 1
    side = float(min(u1 - u0, v1 - v0, 3))
    return ((u0 + u1 - side) / 2.0, (v0 + v1 - side) / 2.0), side


def _plane(size, material, made, corner=(-1.0, -1.0), side=3.0):
    """A plane `side` UV units across from UV `corner` (uv_square), `size` per UV unit."""
    h = 0.5 * side * size
    mesh = bpy.data.meshes.new("px_preview")
    made.append(mesh)
    mesh.from_pydata([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    (u, v), d = corner, side
    corners = [(u, v), (u + d, v), (u + d, v + d), (u, v + d)]
    for loop in mesh.loops:
        uv.data[loop.index].uv = corners[loop.vertex_index]
    mesh.materials.append(material)
    obj = bpy.data.objects.new("px_preview", mesh)
    made.append(obj)
    return obj


def _sphere(size, material, made):
    """A smooth UV sphere one tile across (the texture wraps once around it)."""
    mesh = bpy.data.meshes.new("px_preview")
    made.append(mesh)
    bm = bmesh.new()
    bm.loops.layers.uv.new("UVMap")  # create_uvsphere fills it (calc_uvs needs the layer)
    bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=0.5 * size, calc_uvs=True)
    for face in bm.faces:
        face.smooth = True
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(material)
    obj = bpy.data.objects.new("px_preview", mesh)
    made.append(obj)
    return obj


def _camera(scene, elevation, distance, lens):
    data = bpy.data.cameras.new("px_preview")
    data.lens = lens
    cam = bpy.data.objects.new("px_preview_camera", data)
    e = math.radians(elevation)
    cam.location = Vector((0.0, -math.cos(e) * distance, math.sin(e) * distance))
    cam.rotation_euler = (-cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


def _sun():
    light = bpy.data.lights.new("px_preview", "SUN")
    light.energy = 4.0
    light.angle = math.radians(2.0)
    obj = bpy.data.objects.new("px_preview_sun", light)
    e, a = math.radians(35.0), math.radians(120.0)
    direction = Vector((math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a), math.sin(e)))
    obj.rotation_euler = direction.to_track_quat("Z", "Y").to_euler()
    return obj


def _add(scene, made, obj):
    made += [obj.data, obj]
    scene.collection.objects.link(obj)


_COLLECTIONS = (
    (bpy.types.Object, "objects"),
    (bpy.types.Mesh, "meshes"),
    (bpy.types.Camera, "cameras"),
    (bpy.types.Light, "lights"),
    (bpy.types.World, "worlds"),
)


def _remove(block):
    for kind, collection in _COLLECTIONS:
        if isinstance(block, kind):
            getattr(bpy.data, collection).remove(block)
            return
