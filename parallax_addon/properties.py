"""The material's Parallax settings (Material.parallax) and their translation into api keyword arguments.

Method, layers, height scale, refine steps and error budget start from the add-on preferences: until a
material's own value is set, it reads the preference (so the panel shows what Apply will use).
"""

import json
import re

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from . import api, preferences
from .preferences import METHOD_ITEMS

_METHODS = [item[0] for item in METHOD_ITEMS]
_HEIGHT_WORDS = re.compile(r"height|disp|depth|bump|parallax", re.IGNORECASE)


def _from_preferences(name, enum_ids=None):
    """get/set callbacks that store the value on the material and fall back to the preference."""
    key = "px_" + name

    def getter(self):
        value = self.get(key)
        if value is None:
            value = getattr(preferences.get(), name)
        return enum_ids.index(value) if enum_ids else value

    def setter(self, value):
        self[key] = enum_ids[value] if enum_ids else value

    return {"get": getter, "set": setter}


def _shader_group(_self, tree):
    return tree.bl_idname == "ShaderNodeTree" and not tree.get("px_kind")


class ParallaxMaterialSettings(bpy.types.PropertyGroup):
    method: EnumProperty(name="Method", items=METHOD_ITEMS, **_from_preferences("method", _METHODS))
    adaptive: BoolProperty(
        name="Adaptive", description="Vary the layer count with the view angle, from Min (head-on) to Max (grazing)"
    )
    layers: IntProperty(
        name="Layers", description="Layer count of the ray march", min=1, max=256, **_from_preferences("layers")
    )
    min_layers: IntProperty(name="Min Layers", description="Layers when seen head-on", default=8, min=1, max=256)
    max_layers: IntProperty(name="Max Layers", description="Layers at grazing angles", default=32, min=1, max=256)
    refine_steps: IntProperty(
        name="Refine Steps",
        description="Binary (Relief) or secant (Secant) steps after the layer march",
        min=0,
        max=32,
        **_from_preferences("refine_steps"),
    )
    scale: FloatProperty(
        name="Height Scale",
        description="Relief depth in UV units (the group's Scale input)",
        min=0.0,
        soft_max=0.2,
        precision=3,
        step=0.1,
        **_from_preferences("scale"),
    )
    reference: FloatProperty(
        name="Reference Plane",
        description="Depth of the polygon inside the relief: 0 = the polygon is the top, 0.5 = half sinks, half rises",
        default=0.0,
        min=0.0,
        max=1.0,
    )
    height_source: EnumProperty(
        name="Height Source",
        items=[
            ("IMAGE", "Image", "Read heights from an image (one channel)"),
            ("GROUP", "Node Group", "Read heights from a shader node group: vector input (UV), value output"),
        ],
        default="IMAGE",
    )
    height_image: PointerProperty(
        name="Height Image",
        type=bpy.types.Image,
        description="Height map; if empty, an Image Texture in the material named like height/disp/bump is used",
    )
    height_group: PointerProperty(
        name="Height Group", type=bpy.types.NodeTree, poll=_shader_group, description="Procedural height"
    )
    channel: EnumProperty(name="Channel", items=[(c, c, f"Read the {c} channel") for c in "RGBA"], default="R")
    convention: EnumProperty(
        name="Convention",
        items=[
            ("HEIGHT", "Height", "1 (white) is the top of the relief"),
            ("DEPTH", "Depth", "0 (black) is the top of the relief"),
        ],
        default="HEIGHT",
    )
    invert: BoolProperty(name="Invert", description="Flip the height map")
    interpolation: EnumProperty(
        name="Interpolation",
        items=[(i, i, f"{i} image interpolation") for i in ("Linear", "Closest", "Cubic", "Smart")],
        default="Linear",
    )
    extension: EnumProperty(
        name="Extension",
        items=[(e, e.title(), f"{e.title()} the image outside [0, 1]") for e in ("REPEAT", "EXTEND", "CLIP", "MIRROR")],
        default="REPEAT",
    )
    uv_map: StringProperty(name="UV Map", description="UV map of the relief (empty: the active render UV map)")
    clip_edges: BoolProperty(
        name="Clip Edges", description="Make the surface transparent where the displaced UV leaves [0, 1]"
    )
    error_budget: FloatProperty(
        name="Error Budget",
        description="Auto Layers picks the fewest layers whose predicted 95th-percentile error is within this "
        "many texels",
        min=0.001,
        soft_max=4.0,
        precision=2,
        **_from_preferences("error_budget"),
    )


# --------------------------------------------------------------------------------------------------
# Context and settings helpers shared by the operators, panels and menus


def active_material(context):
    """The material the Shader Editor shows, else the Properties editor's, else the active object's."""
    space = getattr(context, "space_data", None)
    if space is not None and space.type == "NODE_EDITOR" and isinstance(space.id, bpy.types.Material):
        return space.id
    material = getattr(context, "material", None)
    if material is not None:
        return material
    obj = getattr(context, "object", None)
    return obj.active_material if obj is not None else None


def selected_materials(context):
    """The materials of the selected objects, each once, in selection order."""
    found = []
    for obj in getattr(context, "selected_objects", None) or ():
        for slot in obj.material_slots:
            if slot.material is not None and slot.material not in found:
                found.append(slot.material)
    return found


def detect_height_image(material):
    """The image of an Image Texture node in the material that is named like a height map, or None."""
    tree = material.node_tree
    for node in tree.nodes if tree is not None else ():
        image = node.image if node.bl_idname == "ShaderNodeTexImage" else None
        if image is not None and (_HEIGHT_WORDS.search(image.name) or _HEIGHT_WORDS.search(node.label)):
            return image
    return None


def height_of(material):
    """The height source the settings name (image or node group), else a detected height image, else the
    one the applied group reads; None if none is known."""
    s = material.parallax
    if s.height_source == "GROUP":
        return s.height_group
    image = s.height_image or detect_height_image(material)
    if image is None and api.parallax_node(material) is not None:
        try:
            image = bpy.data.images.get(api.settings(material)["height"]["image"])
        except api.ParallaxError:  # the node's group was replaced by hand: nothing to learn from it
            image = None
    return image


def spec_kwargs(material):
    """The group settings as api keyword arguments (api.make_spec / api.update)."""
    s = material.parallax
    return {
        "method": s.method,
        "layers": s.layers,
        "height": height_of(material),
        "adaptive": s.adaptive,
        "min_layers": s.min_layers,
        "max_layers": s.max_layers,
        "refine_steps": s.refine_steps,
        "uv_map": s.uv_map or None,
        "channel": s.channel,
        "convention": s.convention,
        "invert": s.invert,
        "interpolation": s.interpolation,
        "extension": s.extension,
    }


def apply_kwargs(material):
    """Everything api.apply takes, from the material's settings."""
    s = material.parallax
    return dict(spec_kwargs(material), scale=s.scale, reference=s.reference, clip_edges=s.clip_edges)


def update_kwargs(material):
    """Everything api.update takes, from the material's settings."""
    s = material.parallax
    return dict(spec_kwargs(material), scale=s.scale, reference=s.reference)


def applied_clip_edges(material):
    """Whether the applied parallax has edge clipping (api.apply's clip_edges)."""
    state = json.loads(material[api.STATE_PROP])
    return any(name.startswith("Parallax Clip") for name in state["nodes"])


def needs_reapply(material):
    """api.update keeps the nodes apply() added, so a change of edge clipping or of the UV map (which
    apply() wires into the material) needs remove() and apply() instead."""
    s = material.parallax
    applied = api.settings(material)
    return applied_clip_edges(material) != s.clip_edges or applied["uv_map"] != s.uv_map


def pending_changes(material):
    """True when the settings differ from what is applied, False when not, or an api error message."""
    try:
        spec = api.make_spec(**spec_kwargs(material)).canonical()
        applied = api.settings(material)
    except api.ParallaxError as err:
        return str(err)
    s = material.parallax
    values = {k: applied.pop(k) for k in ("scale", "reference", "midlevel", "clip_edges", "true_displacement")}
    close = abs(values["scale"] - s.scale) < 1e-6 and abs(values["reference"] - s.reference) < 1e-6
    return not (close and applied == spec and applied_clip_edges(material) == s.clip_edges)


def register_pointer():
    bpy.types.Material.parallax = PointerProperty(type=ParallaxMaterialSettings)


def unregister_pointer():
    del bpy.types.Material.parallax


CLASSES = (ParallaxMaterialSettings,)
