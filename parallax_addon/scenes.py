"""Scene pieces built from code: planes with chosen UVs, cameras by elevation, float height images.

Used by the demo, the benchmark and the tests, so that all three look at the same geometry.
"""

import math

import bpy
import numpy as np
from mathutils import Vector

from .pixels import LUMINANCE as LUMINANCE  # the pixel readers live in pixels.py; named here too (tests)
from .pixels import file_channel as file_channel
from .pixels import frame_channel as frame_channel
from .pixels import image_channel as image_channel
from .pixels import tile_channels as tile_channels


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def plane(name="Plane", size=2.0, uv_corners=None, location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1)):
    """A two-triangle plane on z = 0 of `size`, UVs (0,0)-(1,1) unless `uv_corners` (4 (u, v) pairs in
    the order (-,-), (+,-), (+,+), (-,+)) says otherwise."""
    h = size / 2
    verts = [(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    corners = uv_corners or [(0, 0), (1, 0), (1, 1), (0, 1)]
    for loop in mesh.loops:
        uv.data[loop.index].uv = corners[loop.vertex_index]
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.view_layer.update()  # so matrix_world is current for callers
    return obj


def cylinder(name="Cylinder", radius=0.5, height=2.0, segments=48, u_tiles=3.0, v_tiles=2.0, location=(0, 0, 0)):
    """An open, smooth-shaded cylinder along z with a seam at +x: u runs 0..u_tiles around it and v
    0..v_tiles up it (choose the tiles so a texel is about square: u_tiles / v_tiles = 2 pi r / h)."""
    verts, faces, uvs = [], [], []
    for k in range(segments + 1):  # the seam column is duplicated so u can run to u_tiles
        a = 2 * math.pi * k / segments
        verts += [
            (radius * math.cos(a), radius * math.sin(a), -height / 2),
            (radius * math.cos(a), radius * math.sin(a), height / 2),
        ]
    for k in range(segments):
        faces.append((2 * k, 2 * k + 2, 2 * k + 3, 2 * k + 1))
        uvs += [
            (k / segments * u_tiles, 0),
            ((k + 1) / segments * u_tiles, 0),
            ((k + 1) / segments * u_tiles, v_tiles),
            (k / segments * u_tiles, v_tiles),
        ]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    for i, loop in enumerate(mesh.loops):
        uv.data[loop.index].uv = uvs[i]
    mesh.shade_smooth()
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    bpy.context.view_layer.update()
    return obj


def sphere_band(name="Sphere", radius=0.5, latitude=60.0, segments=128, rings=48, u_tiles=3.0, v_tiles=1.0):
    """A smooth-shaded UV sphere between -latitude and +latitude degrees (no poles, where UVs
    degenerate), radial vertex normals; u runs 0..u_tiles around it, v 0..v_tiles from bottom to top
    (u_tiles 3, v_tiles 1 at 60 degrees gives square texels on the equator)."""
    lat = math.radians(latitude)
    verts, normals, faces, uvs = [], [], [], []
    for j in range(rings + 1):
        b = -lat + 2 * lat * j / rings
        for k in range(segments + 1):  # the seam column is duplicated so u can run to u_tiles
            a = 2 * math.pi * k / segments
            n = (math.cos(b) * math.cos(a), math.cos(b) * math.sin(a), math.sin(b))
            normals.append(n)
            verts.append(tuple(radius * c for c in n))
    row = segments + 1
    for j in range(rings):
        for k in range(segments):
            i = j * row + k
            faces.append((i, i + 1, i + row + 1, i + row))
            uvs += [
                (k / segments * u_tiles, j / rings * v_tiles),
                ((k + 1) / segments * u_tiles, j / rings * v_tiles),
                ((k + 1) / segments * u_tiles, (j + 1) / rings * v_tiles),
                (k / segments * u_tiles, (j + 1) / rings * v_tiles),
            ]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    for i, loop in enumerate(mesh.loops):
        uv.data[loop.index].uv = uvs[i]
    mesh.shade_smooth()
    mesh.normals_split_custom_set_from_vertices(normals)  # radial at the band's edges too
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    return obj


def sun(elevation=40.0, azimuth=60.0, energy=3.0):
    """A hard-edged sun (angle 0): with no bounces its lighting is noise-free at one sample."""
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy = energy
    light.angle = 0.0
    obj = bpy.data.objects.new("Sun", light)
    bpy.context.scene.collection.objects.link(obj)
    e, a = math.radians(elevation), math.radians(azimuth)
    direction = Vector((math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a), math.sin(e)))
    obj.rotation_euler = direction.to_track_quat("Z", "Y").to_euler()
    return obj


def look_at(obj, target):
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def camera(elevation=35.0, azimuth=0.0, distance=3.0, target=(0, 0, 0), lens=50.0, ortho_scale=None):
    """A camera `distance` from `target`, `elevation` degrees above the z = 0 plane."""
    scene = bpy.context.scene
    data = bpy.data.cameras.new("Camera")
    data.lens = lens
    if ortho_scale:
        data.type = "ORTHO"
        data.ortho_scale = ortho_scale
    cam = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(cam)
    e, a = math.radians(elevation), math.radians(azimuth)
    offset = Vector((math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a), math.sin(e))) * distance
    cam.location = Vector(target) + offset
    look_at(cam, target)
    scene.camera = cam
    bpy.context.view_layer.update()
    return cam


def float_image(name, values, alpha=None):
    """A packed, non-colour float image holding `values` (H, W) in every colour channel (row 0 = v 0).

    Colour space is set before the pixels are written (setting it after resets them) and the image is
    packed so EEVEE uploads it."""
    values = np.asarray(values, dtype=np.float32)
    h, w = values.shape
    image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True, is_data=True)
    image.colorspace_settings.name = "Non-Color"
    rgba = np.empty((h, w, 4), dtype=np.float32)
    rgba[..., :3] = values[..., None]
    rgba[..., 3] = 1.0 if alpha is None else alpha
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    return image


def emission_material(name, connect):
    """A material whose surface emits a vector; `connect(tree) -> socket` makes the value to show."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    mat.node_tree.links.new(emit.outputs[0], out.inputs["Surface"])
    mat.node_tree.links.new(connect(mat.node_tree), emit.inputs["Color"])
    return mat


def displaced_material(name, image, depth, midlevel=1.0, emit_uv=True):
    """True displacement of `image` (height convention, 1 = top) by `depth` object units downwards
    from the surface (Midlevel 1: the polygon is the top, as reference plane 0). Emits the UV so a
    render reads back where each pixel landed on the texture."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    coords = nt.nodes.new("ShaderNodeTexCoord")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    nt.links.new(coords.outputs["UV"], tex.inputs["Vector"])
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Midlevel"].default_value = midlevel
    disp.inputs["Scale"].default_value = depth
    nt.links.new(tex.outputs["Color"], disp.inputs["Height"])
    nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    if emit_uv:
        emit = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(coords.outputs["UV"], emit.inputs["Color"])
        nt.links.new(emit.outputs[0], out.inputs["Surface"])
    mat.displacement_method = "DISPLACEMENT"
    return mat


def uv_probe(material, node_name="Parallax"):
    """A copy of `material` that emits the UV its textures read (the output of node `node_name`)."""
    probe = material.copy()
    nt = probe.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(nt.nodes[node_name].outputs["UV"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    return probe
