"""Exact-readback rigs for the node tests: render what a group computes, per pixel, next to the inputs
the numpy oracle needs (the undisplaced UV and the tangent-space view vector)."""

import numpy as np

from node_groups import parts
from parallax_addon import numpy_parallax as npx
from parallax_addon import render, scenes
from parallax_addon.bench import geometry

RES = 128  # height map size in texels


def smooth_field(res=RES):
    """Rolling sinusoid bumps: no steep walls."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    return 0.5 + 0.25 * np.sin(2 * np.pi * 2 * x) * np.cos(2 * np.pi * 3 * y) + 0.2 * np.sin(2 * np.pi * (x + y))


def steep_field(res=RES):
    """Raised squares with vertical walls on a low floor (like the tutorial's toy box)."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    cell = ((x * 4) % 1.0 > 0.2) & ((y * 4) % 1.0 > 0.2)
    return np.where(cell, 0.9, 0.15) + 0.05 * np.sin(2 * np.pi * 5 * x)


def principled_material(name):
    """A Principled material whose base colour reads a random albedo image through its implicit UV."""
    import bpy

    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    albedo = nt.nodes.new("ShaderNodeTexImage")
    albedo.image = scenes.float_image("albedo", np.random.default_rng(1).random((16, 16)))
    nt.links.new(albedo.outputs[0], nt.nodes["Principled BSDF"].inputs["Base Color"])
    return mat


def uv_material(name, obj):
    """A material on `obj` that emits its Texture Coordinate UV (the parallax UV once applied): the
    rendered colour is the UV the surface reads."""
    import bpy

    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], nt.nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    obj.data.materials.append(mat)
    return mat


def eevee_rig(elevation):
    """A Rig whose undisplaced UV, view and the smooth and steep maps are read in Cycles (exact), then
    switched to EEVEE at 64 px for the renders under test."""
    r = Rig(elevation=elevation)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {"steep": r.image("steep", steep_field()), "smooth": r.image("smooth", smooth_field())}
    render.configure(r.scene, engine="EEVEE", resolution=(64, 64))
    r.scene.render.film_transparent = True
    return r


class Rig:
    """One plane, one camera, exact Cycles settings; `show(connect)` renders a material that emits
    `connect(tree)` and returns (H*W, 3) values plus the coverage mask."""

    def __init__(self, elevation=35.0, azimuth=20.0, resolution=64, engine="CYCLES", **plane_kwargs):
        self.scene = scenes.reset()
        render.configure(self.scene, engine=engine, resolution=(resolution, resolution))
        self.scene.render.film_transparent = True
        self.plane = scenes.plane(**plane_kwargs)
        self.camera = scenes.camera(elevation=elevation, azimuth=azimuth, distance=2.0, lens=50)

    def image(self, name, values):
        img = scenes.float_image(name, values)
        return img, scenes.image_channel(img)

    def show(self, connect):
        mat = scenes.emission_material("probe", connect)
        self.plane.data.materials.clear()
        self.plane.data.materials.append(mat)
        px, _ = render.render_array(self.scene)
        import bpy

        bpy.data.materials.remove(mat)
        return px[..., :3].reshape(-1, 3), px[..., 3].reshape(-1) > 0.5

    def uv0(self):
        vals, cover = self.show(lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])
        return vals[:, :2], cover

    def view(self, uv_map=""):
        def connect(tree):
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = parts.tangent_view(uv_map)
            return node.outputs["View"]

        vals, _ = self.show(connect)
        return vals

    def trace(self, method, field, scale, **kwargs):
        """numpy_parallax.trace over the covered pixels: what the group must render there (needs the
        fixture's .uv, .v and .cover, from uv0() and view())."""
        c = self.cover
        return npx.trace(method, self.uv[c], self.v[c], field, scale, **kwargs)

    def group_output(self, group, scale, reference=0.0):
        """(UV, Depth) of `group` fed with the plane's UV."""

        def connect(tree):
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = group
            node.inputs["Scale"].default_value = scale
            node.inputs["Reference"].default_value = reference
            tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
            sep = tree.nodes.new("ShaderNodeSeparateXYZ")
            tree.links.new(node.outputs["UV"], sep.inputs[0])
            comb = tree.nodes.new("ShaderNodeCombineXYZ")
            tree.links.new(sep.outputs[0], comb.inputs[0])
            tree.links.new(sep.outputs[1], comb.inputs[1])
            tree.links.new(node.outputs["Depth"], comb.inputs[2])
            return comb.outputs[0]

        vals, _ = self.show(connect)
        return vals[:, :2], vals[:, 2]


def analytic_view(rig, uv0, cover):
    """Tangent-space view vectors from the scene geometry alone (float64), for checking the frame.

    Maps each pixel's UV back to its world point through the plane's affine UV -> world map, and
    projects the direction to the camera on dP/du, dP/dv (normalised) and the face normal."""
    p0, u0, jac, _, normal = geometry.plane_frame(rig.plane)
    t_axis = jac[:, 0] / np.linalg.norm(jac[:, 0])
    b_axis = jac[:, 1] / np.linalg.norm(jac[:, 1])
    cam = np.array(rig.camera.matrix_world.translation)
    pts = p0 + (uv0.astype(np.float64) - u0) @ jac.T
    inc = cam - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    if np.dot(inc[cover].mean(axis=0), normal) < 0:
        normal = -normal
    return np.stack([inc @ t_axis, inc @ b_axis, inc @ normal], axis=1)


def analytic_surface_view(rig, uv0, units):
    """The physical-units view vector from the scene geometry alone (geometry.plane_surface_view)."""
    return geometry.plane_surface_view(rig.plane, rig.camera, uv0, units)
