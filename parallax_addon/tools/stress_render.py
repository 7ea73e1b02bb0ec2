"""Feed a parallax group any view, UV, scale and reference per pixel, render it, read the result back.

A plane fills an orthographic camera that looks straight down, so pixel (row j, column i) shows the
centre of texel (j, i) of the input images. Each pixel reads its inputs from float images (Closest):
the start UV, Scale and Reference, and the view vector, which replaces the group's tangent-space view
(in a copy of the group). So views no camera can produce on a plane (exactly edge-on, below the
surface, 0.1 degree) go through the very nodes that follow the view, and come back with exact EXR
readback in Cycles. EEVEE's Combined pass is half float and clamps negatives: there the shift is encoded
per pixel as 0.5 + 0.25 shift / bound (bound = 2 MAX_SHIFT_RATIO Scale, twice the largest shift the
group can make), so the readback keeps 11 bits relative to each pixel's own bound. EEVEE uploads float
images as half floats unless `use_half_precision` is off (it is on by default): the probe's images
have it off, and so must the height map under test. EEVEE mip-maps Linear reads, and a UV that jumps
from pixel to pixel (as the probe's do) reads a coarse level: probe EEVEE with Closest maps.
"""

import bpy
import numpy as np

from .. import api, render, scenes
from .._deps import node_groups


class Probe:
    """`run(group, uv, view, scale, reference)` -> (uv (N, 2), depth (N,)) for N <= res * res points."""

    def __init__(self, res=64, engine="CYCLES"):
        self.res = res
        self.engine = engine
        self.scene = scenes.reset()
        render.configure(self.scene, engine=engine, resolution=(res, res))
        self.plane = scenes.plane(size=2.0)
        data = bpy.data.cameras.new("Probe")
        data.type = "ORTHO"
        data.ortho_scale = 2.0
        cam = bpy.data.objects.new("Probe", data)
        self.scene.collection.objects.link(cam)
        cam.location = (0.0, 0.0, 5.0)  # no rotation: looks down -Z, image x = world x, y = world y
        self.scene.camera = cam
        self._check_texel_centres()

    def _check_texel_centres(self):
        """Pixel (j, i) must see the UV of texel (j, i)'s centre, or every input would be misread."""
        got = self._show(lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])[..., :2]
        centres = (np.mgrid[0 : self.res, 0 : self.res][::-1].transpose(1, 2, 0) + 0.5) / self.res
        if np.abs(got - centres).max() > 0.25 / self.res:
            raise RuntimeError("the probe's pixels do not land on texel centres; the readback would be wrong")

    def _show(self, connect):
        mat = scenes.emission_material("px_probe", connect)
        self.plane.data.materials.clear()
        self.plane.data.materials.append(mat)
        try:
            px, _ = render.render_array(self.scene)
        finally:
            bpy.data.materials.remove(mat)
        return px[..., :3]

    def _image(self, name, columns):
        """A float image whose texel k (row-major from v = 0) holds columns[c][k] in channel c."""
        n = self.res * self.res
        rgba = np.zeros((n, 4), np.float32)
        rgba[:, 3] = 1.0
        for c, values in enumerate(columns):
            rgba[: len(values), c] = values
        image = bpy.data.images.new(name, self.res, self.res, alpha=True, float_buffer=True, is_data=True)
        image.colorspace_settings.name = "Non-Color"
        image.use_half_precision = False  # EEVEE would read the inputs as half floats
        image.pixels.foreach_set(rgba.ravel())
        image.pack()
        return image

    def run(self, group, uv, view, scale, reference):
        n = len(uv)
        if n > self.res * self.res:
            raise ValueError(f"{n} points do not fit a {self.res} x {self.res} probe")
        scale = np.broadcast_to(np.asarray(scale, np.float32), (n,))
        reference = np.broadcast_to(np.asarray(reference, np.float32), (n,))
        gain = encoding_gain(scale)
        images = [
            self._image("px_probe_view", view.T),
            self._image("px_probe_uv", (uv[:, 0], uv[:, 1], scale)),
            self._image("px_probe_ref", (reference, gain)),
        ]
        probe_group, view_tree = self._with_view(group, images[0])
        encode = self.engine != "CYCLES"

        def connect(tree):
            def read(image):
                tex = tree.nodes.new("ShaderNodeTexImage")
                tex.image, tex.interpolation, tex.extension = image, "Closest", "EXTEND"
                tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], tex.inputs["Vector"])
                sep = tree.nodes.new("ShaderNodeSeparateXYZ")
                tree.links.new(tex.outputs["Color"], sep.inputs[0])
                return sep.outputs

            start, ref = read(images[1]), read(images[2])
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = probe_group
            uv_in = tree.nodes.new("ShaderNodeCombineXYZ")
            tree.links.new(start[0], uv_in.inputs[0])
            tree.links.new(start[1], uv_in.inputs[1])
            tree.links.new(uv_in.outputs[0], node.inputs["UV"])
            tree.links.new(start[2], node.inputs["Scale"])
            tree.links.new(ref[0], node.inputs["Reference"])
            sep = tree.nodes.new("ShaderNodeSeparateXYZ")
            tree.links.new(node.outputs["UV"], sep.inputs[0])
            out = tree.nodes.new("ShaderNodeCombineXYZ")
            for k, socket in enumerate((sep.outputs[0], sep.outputs[1], node.outputs["Depth"])):
                if encode:
                    if k < 2:  # the shift, not the UV, so the encoding's precision is the shift's
                        diff = tree.nodes.new("ShaderNodeMath")
                        diff.operation = "SUBTRACT"
                        tree.links.new(socket, diff.inputs[0])
                        tree.links.new(start[k], diff.inputs[1])
                        socket = diff.outputs[0]
                    enc = tree.nodes.new("ShaderNodeMath")
                    enc.operation = "MULTIPLY_ADD"
                    tree.links.new(socket, enc.inputs[0])
                    if k < 2:
                        tree.links.new(ref[1], enc.inputs[1])
                    else:
                        enc.inputs[1].default_value = 0.25
                    enc.inputs[2].default_value = 0.5 if k < 2 else 0.25
                    socket = enc.outputs[0]
                tree.links.new(socket, out.inputs[k])
            return out.outputs[0]

        try:
            px = self._show(connect).reshape(-1, 3)[:n]
        finally:
            bpy.data.node_groups.remove(probe_group)
            bpy.data.node_groups.remove(view_tree)
            for image in images:
                bpy.data.images.remove(image)
        if encode:
            return (px[:, :2] - 0.5) / gain[:, None] + uv, (px[:, 2] - 0.25) / 0.25
        return px[:, :2], px[:, 2]

    def _with_view(self, group, view_image):
        """A copy of `group` whose tangent-space view node reads `view_image` at the mesh UV instead."""
        spec = api.group_spec(group)
        if spec is None or spec.units != "UV":
            raise ValueError("the probe feeds the view of UV-units parallax groups only")
        view_tree = bpy.data.node_groups.new(".PX Probe View", "ShaderNodeTree")
        view_tree.interface.new_socket("View", in_out="OUTPUT", socket_type="NodeSocketVector")
        tex = view_tree.nodes.new("ShaderNodeTexImage")
        tex.image, tex.interpolation, tex.extension = view_image, "Closest", "EXTEND"
        view_tree.links.new(view_tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], tex.inputs["Vector"])
        view_tree.links.new(tex.outputs["Color"], view_tree.nodes.new("NodeGroupOutput").inputs["View"])
        copy = group.copy()
        for key in list(copy.keys()):  # no longer a generated group: get-or-create must never find it
            del copy[key]
        views = [n for n in copy.nodes if n.bl_idname == "ShaderNodeGroup" and "View" in n.outputs and not n.inputs]
        if len(views) != 1:
            raise RuntimeError("the group has no single tangent-space view node to replace")
        views[0].node_tree = view_tree
        return copy, view_tree


def encoding_gain(scale):
    """EEVEE's per-pixel encoding gain 0.25 / bound, as a half float (what its texture holds)."""
    bound = 2.0 * node_groups.spec.MAX_SHIFT_RATIO * np.maximum(np.asarray(scale, np.float32), 1e-3)
    return (0.25 / bound).astype(np.float16).astype(np.float32)
