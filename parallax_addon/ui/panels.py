"""The Parallax panel, in the Shader Editor sidebar and in Material Properties: settings, cost, predicted
error and the operator buttons. Both panels draw the same thing."""

import bpy

from .. import api
from .._deps import node_groups
from . import predict, properties
from .vocabulary import LAYERED, PHYSICAL, REFINED, STEPPED

SCALE_LABELS = {"UV": "Depth (UV)", "OBJECT": "Scale (Displacement node)", "WORLD": "Scale (Displacement node)"}


def node_counts(tree):
    """(nodes in the distinct trees, nodes once every group is expanded as Cycles flattens it)."""
    return node_groups.node_counts(tree)


def reads_per_point(s):
    """Texture reads per shading point for the settings, counted as their group's GroupSpec.reads
    (node_groups.spec.total_reads), without building a spec (the height may not be chosen yet)."""
    steps = 0 if s.method not in STEPPED else s.max_layers if s.adaptive and s.method in LAYERED else s.layers
    curved = s.curvature and s.units in PHYSICAL  # spec_kwargs's rule: only where it applies
    shadow_steps = s.shadow_steps if properties.shadow_on(s) else 0
    return node_groups.spec.total_reads(s.method, steps, s.refine_steps, s.shading_normal, curved, shadow_steps)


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
    elif s.method in ("cone", "maxmip"):  # each step one read of the cone image or the max-mip atlas
        col.prop(s, "layers", text="Steps")
    if s.method in REFINED:
        col.prop(s, "refine_steps")
    elif s.method == "maxmip":  # the secant steps of its tail
        col.prop(s, "refine_steps", text="Tail Secant Steps")
    if s.method in STEPPED:
        col.prop(s, "loop")
        if s.loop == "ZONE" and not api.zones_supported():
            col.label(text="Repeat zones need Blender 5.0: use Unrolled", icon="ERROR")
        elif s.loop == "ZONE" and s.adaptive:
            col.prop(s, "engine_layers")
    col.prop(s, "units")
    if s.units in PHYSICAL and s.method in LAYERED:
        col.prop(s, "curvature")
    col.prop(s, "scale", text=SCALE_LABELS[s.units])
    # One stored value: the reference plane, shown as the Displacement node's Midlevel in physical units.
    col.prop(s, "midlevel" if s.units in PHYSICAL else "reference")

    box = layout.box()
    box.prop(s, "height_source")
    if s.height_source == "IMAGE":
        box.prop(s, "height_image")
        if s.height_image is None:
            found = api.find_height(material) if material.node_tree is not None else None  # one walk per draw
            detected = properties.detect_height_image(material, found)
            through = properties.chain_height(material, found)
            if detected is not None:
                box.label(text="Using {}".format(detected.name), icon="INFO")
            elif through:  # Apply traces that chain, as batch does
                box.label(text="Using the height through {}".format(", ".join(through))[:120], icon="INFO")
            else:  # the reason api.find_height gives (ambiguous candidates, a Displacement it cannot take...)
                box.label(text="No height image found", icon="INFO")
                reason = found.reason if found is not None else ""
                if reason:
                    box.label(text=reason[:120])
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
    col.prop(s, "shading_normal")
    col.prop(s, "rays")
    if s.method != "cone":  # the cone method has no shadow ray
        col.prop(s, "shadow")
    if properties.shadow_on(s):
        sub = col.column(align=True)
        sub.prop(s, "shadow_steps")
        if s.shadow == "SOFT":
            sub.prop(s, "shadow_softness")
        sub.prop(s, "shadow_light")

    applied = properties.applied_settings(material)
    _draw_true_displacement(layout.box(), s, applied)
    _draw_cost(layout.box(), material, s)
    _draw_error(layout.box(), context, material, s)
    _draw_buttons(layout, material, applied)


def _draw_true_displacement(box, s, applied):
    on = bool(applied and applied["true_displacement"])
    box.prop(s, "dicing_rate")
    op = box.operator("parallax.true_displacement", text="True Displacement", icon="MOD_DISPLACE", depress=on)
    op.enable = not on
    op.dicing_rate = s.dicing_rate
    if on:
        box.label(text="Cycles displaces the mesh; the parallax passes its UV through", icon="INFO")


def _draw_cost(box, material, s):
    box.label(text="Texture reads per point: {}".format(reads_per_point(s)), icon="TEXTURE")
    node = api.parallax_node(material)
    if node is not None and node.node_tree is not None:
        unique, expanded = node_counts(node.node_tree)
        box.label(text="Nodes: {} in the groups, {} expanded".format(unique, expanded), icon="NODETREE")


def _draw_error(box, context, material, s):
    """The last prediction the Predict Error or Auto Layers operator made (draw computes nothing)."""
    result, current = predict.shown(material, context.scene)
    camera = context.scene.camera
    reason = predict.quick_reason(material, [camera])
    if reason:
        box.label(text="No error prediction: {}".format(reason), icon="CAMERA_DATA")
    elif result is None:
        box.label(text="Predicted error: press Predict", icon="CAMERA_DATA")
    elif not result.ok:
        box.label(text="No error prediction: {}".format(result.reason), icon="CAMERA_DATA")
    else:
        text = "Predicted error ({}): mean {:.3g}, p95 {:.3g} texel".format(
            camera.name if camera else "-", result.mean, result.p95
        )
        box.label(text=text if current else text + " (before the last change)", icon="CAMERA_DATA")
        if result.shadow == result.shadow:  # not NaN: the settings have a shadow
            text = "Shadow: {:.1%} mean difference from the exact shadow ray".format(result.shadow)
            box.label(text=text, icon="LIGHT_SUN")
        if result.note:
            box.label(text=result.note, icon="INFO")
    row = box.row(align=True)
    row.operator("parallax.predict_error", text="Predict", icon="VIEWZOOM")
    row.prop(s, "error_budget")
    row.operator("parallax.auto_layers", text="Auto Layers")


def _draw_buttons(layout, material, applied):
    if not api.has_record(material):
        row = layout.row(align=True)
        row.operator("parallax.apply", text="Apply", icon="CHECKMARK").target = "ACTIVE"
        row.operator("parallax.apply", text="Apply to Selected").target = "SELECTED"
        if api.has_displacement_node(material):
            layout.operator("parallax.from_displacement", text="Parallax from Displacement", icon="MOD_DISPLACE")
        return
    pending = properties.pending_changes(material) if applied is not None else False
    if isinstance(pending, str):
        layout.label(text=pending, icon="ERROR")
    elif pending:
        layout.label(text="Settings changed: press Update", icon="INFO")
    row = layout.row(align=True)
    row.operator("parallax.update", text="Update", icon="FILE_REFRESH")
    row.operator("parallax.remove", text="Remove", icon="X")
    layout.operator("parallax.export_library", text="Export Library", icon="ASSET_MANAGER")
    layout.operator("parallax.optimize_scene", text="Optimize for Scene", icon="SCENE_DATA")


class _ParallaxPanel:
    """What both panels share: the label and draw_settings for the material `material_of` picks."""

    bl_label = "Parallax"

    @staticmethod
    def material_of(context):
        return properties.active_material(context)

    def draw(self, context):
        draw_settings(self.layout, context, self.material_of(context))


class PARALLAX_PT_shader_editor(_ParallaxPanel, bpy.types.Panel):
    bl_idname = "PARALLAX_PT_shader_editor"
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


class PARALLAX_PT_material(_ParallaxPanel, bpy.types.Panel):
    bl_idname = "PARALLAX_PT_material"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}

    @staticmethod
    def material_of(context):
        return context.material

    @classmethod
    def poll(cls, context):
        return getattr(context, "material", None) is not None


CLASSES = (PARALLAX_PT_shader_editor, PARALLAX_PT_material)
