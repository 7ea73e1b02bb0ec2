"""Small .blend files built from code, like users' files: height maps as image files on disk (EXR, exact
floats), a material with a Displacement node, one with only an unlinked height image, one with no
height, a mesh without UV map, libraries to link and append from."""

import os

import bpy
import numpy as np

from parallax_addon import render, scenes


def field(seed, res=32):
    """A smooth random-phase height field in [0.1, 0.9]."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    rng = np.random.default_rng(seed)
    a, b = rng.random(2) * 2 * np.pi
    return 0.5 + 0.2 * np.sin(2 * np.pi * 2 * x + a) * np.cos(2 * np.pi * 2 * y + b) + 0.15 * np.sin(2 * np.pi * x)


def height_image(folder, name, values):
    """An image file `name`.exr in `folder` holding `values`, loaded as a Non-Color image named `name`."""
    path = os.path.join(str(folder), name + ".exr")
    if not os.path.exists(path):
        tmp = scenes.float_image(name + "_tmp", values)
        tmp.filepath_raw = path
        tmp.file_format = "OPEN_EXR"
        tmp.save()
        bpy.data.images.remove(tmp)
    image = bpy.data.images.load(path)
    image.name = name
    image.colorspace_settings.name = "Non-Color"
    return image


def colour_image(name):
    image = bpy.data.images.new(name, 4, 4)
    image.generated_color = (0.8, 0.3, 0.2, 1.0)
    return image


def material(name, obj=None):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    if obj is not None:
        obj.data.materials.append(mat)
    return mat


def with_unlinked_height(name, height, obj=None):
    """Principled BSDF with an albedo (sRGB, into Base Color) and the height texture linked to nothing."""
    mat = material(name, obj)
    nt = mat.node_tree
    albedo = nt.nodes.new("ShaderNodeTexImage")
    albedo.name = "Albedo"
    albedo.image = colour_image(name + " albedo")
    nt.links.new(albedo.outputs["Color"], nt.nodes["Principled BSDF"].inputs["Base Color"])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = "Height"
    tex.image = height
    return mat


def with_displacement(name, height, obj=None, scale=0.1, midlevel=0.5):
    """A material set up for true displacement: Height texture -> Displacement (Object) -> Output."""
    mat = material(name, obj)
    nt = mat.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = height
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Scale"].default_value = scale
    disp.inputs["Midlevel"].default_value = midlevel
    nt.links.new(tex.outputs["Color"], disp.inputs["Height"])
    nt.links.new(disp.outputs[0], nt.nodes["Material Output"].inputs["Displacement"])
    return mat


def no_uv_mesh(name="NoUV"):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def scene_with_camera(resolution=64):
    """A factory-fresh scene with exact-readback Cycles settings and a camera looking at the origin."""
    scene = scenes.reset()
    render.configure(scene, resolution=(resolution, resolution))
    scenes.camera(elevation=40.0, azimuth=15.0, distance=2.5, lens=50)
    return scene


def save(path):
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return str(path)
