"""The Parallax panel, in the Shader Editor sidebar and in Material Properties: settings, cost, predicted
error and the operator buttons. Both panels draw the same thing."""

import bpy

from . import api, numpy_parallax, predict, properties
from .preferences import LAYERED, REFINED


def node_counts(tree):
    """(nodes in the distinct trees, nodes once every group is expanded as Cycles flattens it)."""
    seen, memo = set(), {}

    def visit(t):
        if t.name in memo:
            return memo[t.name]
        seen.add(t.name)
        total = 0
        for node in t.nodes:
            total += 1
            if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
                total += visit(node.node_tree)
        memo[t.name] = total
        return total

    expanded = visit(tree)
    unique = sum(len(bpy.data.node_groups[name].nodes) for name in seen if name in bpy.data.node_groups)
    return unique, expanded


def reads_per_point(s):
    """Texture reads per shading point for the settings (numpy_parallax.reads_per_point)."""
    if s.adaptive and s.method in LAYERED:
        return numpy_parallax.reads_per_point(
            s.method, min_layers=s.min_layers, max_layers=s.max_layers, refine_steps=s.refine_steps
        )
    return numpy_parallax.reads_per_point(s.method, layers=s.layers, refine_steps=s.refine_steps)


def draw_settings(layout, context, material):
    s = material.parallax
    layout.use_property_split = True
    layout.use_property_decorate = False

    col = layout.column()
    col.prop(s, "method")
    if s.method in LAYERED:
        col.prop(s, "adaptive")
        if s.adaptive:
            sub = col.column(align=True)
            sub.prop(s, "min_layers", text="Layers Min")
            sub.prop(s, "max_layers", text="Max")
        else:
            col.prop(s, "layers")
    if s.method in REFINED:
        col.prop(s, "refine_steps")
    col.prop(s, "scale")
    col.prop(s, "reference")

    box = layout.box()
    box.prop(s, "height_source")
    if s.height_source == "IMAGE":
        box.prop(s, "height_image")
        if s.height_image is None:
            detected = properties.detect_height_image(material)
            box.label(text=f"Using {detected.name}" if detected else "No height image found", icon="INFO")
        box.prop(s, "channel")
        box.prop(s, "interpolation")
        box.prop(s, "extension")
    else:
        box.prop(s, "height_group")
    box.prop(s, "convention")
    box.prop(s, "invert")

    col = layout.column()
    obj = context.object
    if obj is not None and obj.type == "MESH":
        col.prop_search(s, "uv_map", obj.data, "uv_layers", icon="GROUP_UVS")
    else:
        col.prop(s, "uv_map")
    col.prop(s, "clip_edges")

    _draw_cost(layout.box(), material, s)
    _draw_error(layout.box(), context, material, s)
    _draw_buttons(layout, material)


def _draw_cost(box, material, s):
    box.label(text=f"Texture reads per point: {reads_per_point(s)}", icon="TEXTURE")
    node = api.parallax_node(material)
    if node is not None and node.node_tree is not None:
        unique, expanded = node_counts(node.node_tree)
        box.label(text=f"Nodes: {unique} in the groups, {expanded} expanded", icon="NODETREE")


def _draw_error(box, context, material, s):
    result = predict.predict(material, scene=context.scene)
    camera = context.scene.camera
    if result.ok:
        box.label(
            text=f"Predicted error ({camera.name}): mean {result.mean:.3g}, p95 {result.p95:.3g} texel",
            icon="CAMERA_DATA",
        )
    else:
        box.label(text=f"No error prediction: {result.reason}", icon="CAMERA_DATA")
    row = box.row(align=True)
    row.prop(s, "error_budget")
    row.operator("parallax.auto_layers", text="Auto Layers")


def _draw_buttons(layout, material):
    if api.STATE_PROP not in material:
        row = layout.row(align=True)
        row.operator("parallax.apply", text="Apply", icon="CHECKMARK").target = "ACTIVE"
        row.operator("parallax.apply", text="Apply to Selected").target = "SELECTED"
        return
    pending = properties.pending_changes(material) if api.parallax_node(material) is not None else False
    if isinstance(pending, str):
        layout.label(text=pending, icon="ERROR")
    elif pending:
        layout.label(text="Settings changed: press Update", icon="INFO")
    row = layout.row(align=True)
    row.operator("parallax.update", text="Update", icon="FILE_REFRESH")
    row.operator("parallax.remove", text="Remove", icon="X")


class PARALLAX_PT_shader_editor(bpy.types.Panel):
    bl_idname = "PARALLAX_PT_shader_editor"
    bl_label = "Parallax"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Parallax"

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return (
            space.tree_type == "ShaderNodeTree"
            and space.shader_type == "OBJECT"
            and properties.active_material(context) is not None
        )

    def draw(self, context):
        draw_settings(self.layout, context, properties.active_material(context))


class PARALLAX_PT_material(bpy.types.Panel):
    bl_idname = "PARALLAX_PT_material"
    bl_label = "Parallax"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}  # noqa: RUF012  (Blender reads a set)

    @classmethod
    def poll(cls, context):
        return getattr(context, "material", None) is not None

    def draw(self, context):
        draw_settings(self.layout, context, context.material)


CLASSES = (PARALLAX_PT_shader_editor, PARALLAX_PT_material)
