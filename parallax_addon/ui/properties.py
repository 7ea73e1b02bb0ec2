"""The material's Parallax settings (Material.parallax) and their translation into api keyword arguments.

Method, units, layers, scale and error budget start from the add-on preferences (preferences.SHARED):
until a material's own value is set, it reads the preference, so the panel shows what Apply will use.
Refine steps likewise follow the method's default (api.DEFAULT_REFINE). Midlevel is the reference plane
seen from the other side (1 - reference) and stores nothing of its own.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from .. import api
from .._deps import node_groups
from . import preferences
from .vocabulary import (
    CHANNEL_ITEMS,
    CONVENTION_ITEMS,
    ENGINE_LAYERS_ITEMS,
    EXTENSION_ITEMS,
    INTERPOLATION_ITEMS,
    RAYS_ITEMS,
    SHADOW_ITEMS,
)


def _from_preferences(name, items=None):
    """get/set callbacks that store the value on the material and fall back to the preference."""
    key = "px_" + name
    numbers = {item[0]: item[3] for item in items} if items else None
    ids = {n: i for i, n in numbers.items()} if items else None

    def getter(self):
        value = self.get(key)
        if value is None:
            value = getattr(preferences.get(), name)
        return numbers[value] if items else value

    def setter(self, value):
        self[key] = ids[value] if items else value

    return {"get": getter, "set": setter}


def _refine_get(self):
    return self.get("px_refine_steps", api.DEFAULT_REFINE.get(self.method, 0))


def _refine_set(self, value):
    self["px_refine_steps"] = value


def _midlevel_get(self):
    return 1.0 - self.reference


def _midlevel_set(self, value):
    self.reference = 1.0 - value


def _shader_group(_self, tree):
    return tree.bl_idname == "ShaderNodeTree" and not node_groups.is_generated(tree)


@preferences.with_shared_properties(_from_preferences)
class ParallaxMaterialSettings(bpy.types.PropertyGroup):
    # method, units, layers, scale, loop and error_budget: preferences.SHARED
    adaptive: BoolProperty(
        name="Adaptive", description="Vary the layer count with the view angle, from Min (head-on) to Max (grazing)"
    )
    min_layers: IntProperty(name="Min Layers", description="Layers when seen head-on", default=8, min=1, max=256)
    max_layers: IntProperty(name="Max Layers", description="Layers at grazing angles", default=32, min=1, max=256)
    refine_steps: IntProperty(
        name="Refine Steps",
        description="Binary (Relief) or secant (Secant) steps after the layer march; until set, the method's "
        "default (Relief 6, Secant 3)",
        min=0,
        max=32,
        get=_refine_get,
        set=_refine_set,
    )
    reference: FloatProperty(
        name="Reference Plane",
        description="Depth of the polygon inside the relief: 0 = the polygon is the top, 0.5 = half sinks, half rises",
        default=0.0,
        min=0.0,
        max=1.0,
    )
    midlevel: FloatProperty(
        name="Midlevel",
        description="The height that stays on the polygon, as on the Displacement node: 1 = the polygon is the "
        "top, 0.5 = half sinks, half rises (the Reference Plane seen from the other side: 1 - Reference)",
        min=0.0,
        max=1.0,
        get=_midlevel_get,
        set=_midlevel_set,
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
    channel: EnumProperty(
        name="Channel",
        items=CHANNEL_ITEMS,
        default="R",
    )
    convention: EnumProperty(
        name="Convention",
        items=CONVENTION_ITEMS,
        default="HEIGHT",
    )
    invert: BoolProperty(name="Invert", description="Flip the height map")
    interpolation: EnumProperty(
        name="Interpolation",
        items=INTERPOLATION_ITEMS,
        default="Linear",
    )
    extension: EnumProperty(
        name="Extension",
        items=EXTENSION_ITEMS,
        default="REPEAT",
    )
    uv_map: StringProperty(name="UV Map", description="UV map of the relief (empty: the active render UV map)")
    clip_edges: BoolProperty(
        name="Clip Edges", description="Make the surface transparent where the displaced UV leaves [0, 1]"
    )
    shading_normal: BoolProperty(
        name="Shading Normal",
        description="Light the relief without a normal map: the group's Normal output (the relief's normal at the "
        "traced UV, 4 more height reads) feeds every shader whose Normal input is free",
    )
    curvature: BoolProperty(
        name="Curved Surface",
        description="Trace below the curved surface (the mesh's curvature along the view, from its smooth "
        "normals) instead of its tangent plane, and report in the Shell output where the ray leaves the relief "
        "(a silhouette); Object or World units and a layered method",
    )
    rays: EnumProperty(name="Rays", description="Which rays trace the relief", items=RAYS_ITEMS, default="ALL")
    engine_layers: EnumProperty(
        name="Engine Layers",
        description="How adaptive layers reach each engine (with a Repeat Zone loop)",
        items=ENGINE_LAYERS_ITEMS,
        default="SAME",
    )
    shadow: EnumProperty(
        name="Shadow",
        description="Self-shadowing: trace the relief's shadow toward a Sun and darken the surface by it "
        "(exact for that Sun's direct light when it is the only light; other light is darkened too)",
        items=SHADOW_ITEMS,
        default="NONE",
    )
    shadow_steps: IntProperty(
        name="Shadow Steps",
        description="Height reads along the shadow ray",
        default=node_groups.spec.DEFAULT_SHADOW_STEPS,
        min=1,
        max=node_groups.spec.MAX_SHADOW_STEPS,
    )
    shadow_softness: FloatProperty(
        name="Softness",
        description="Soft shadow: how dark one unit of normalised relief height above the shadow ray is",
        default=20.0,
        min=0.0,
        soft_max=100.0,
    )
    shadow_light: PointerProperty(
        name="Sun",
        description="The Sun the shadow follows (empty: the scene's strongest Sun)",
        type=bpy.types.Object,
        poll=lambda _self, obj: obj.type == "LIGHT" and obj.data.type == "SUN",
    )
    dicing_rate: FloatProperty(
        name="Dicing Rate",
        description="True Displacement gives the objects using the material an adaptive subdivision of this many "
        "pixels per micropolygon (Cycles); 0 adds none and displaces the mesh as it is",
        default=1.0,
        min=0.0,
        soft_max=8.0,
        precision=2,
        subtype="PIXEL",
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


def detect_height_image(material, found=None):
    """The height image api.find_height finds in the material (the rule batch and library use too), or
    None; `found`: that call's result, when the caller has it already."""
    if material.node_tree is None:
        return None
    if found is None:
        found = api.find_height(material)
    if found.through:  # the image alone is not the height: Parallax from Displacement traces the chain
        return None
    height = found.height
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        return height.image
    return height if isinstance(height, bpy.types.Image) else None


def chain_height(material, found=None):
    """The names of the scalar nodes (ColorRamp, Math...) the detected height goes through on its way to
    the Displacement (or Bump) node, when the panel names no height of its own; else []. Apply then
    takes that chain, as batch does (chain_kwargs: api.find_height's settings). `found`: as for
    detect_height_image."""
    s = material.parallax
    if s.height_source != "IMAGE" or s.height_image is not None or material.node_tree is None:
        return []
    return (api.find_height(material) if found is None else found).through


FROM_DISPLACEMENT_KEEPS = (
    "method",
    "layers",
    "adaptive",
    "min_layers",
    "max_layers",
    "refine_steps",
    "uv_map",
    "shading_normal",
    "curvature",
)


def from_displacement_kwargs(material):
    """api.apply's keyword arguments for a height read from the Displacement node: the panel's trace
    settings; height, units, scale and midlevel come from the node."""
    s = material.parallax
    keep = {k: v for k, v in spec_kwargs(material).items() if k in FROM_DISPLACEMENT_KEEPS}
    return dict(keep, from_displacement=True, clip_edges=s.clip_edges, rays=s.rays)


def chain_kwargs(material):
    """api.apply's keyword arguments for a detected height chain: from the Displacement node, or (a
    Bump's chain) the chain with the panel's own settings."""
    settings = api.find_height(material).settings
    if settings.get("from_displacement"):
        return from_displacement_kwargs(material)
    return dict(api_kwargs(material), **settings)


def height_of(material):
    """The height source the settings name (image or node group), else a detected height image, else the
    one the applied group reads; None if none is known."""
    s = material.parallax
    if s.height_source == "GROUP":
        return s.height_group
    image = s.height_image or detect_height_image(material)
    applied = applied_settings(material) if image is None else None
    return bpy.data.images.get(applied["height"]["image"]) if applied else image


def spec_kwargs(material):
    """The group settings as api keyword arguments (api.make_spec)."""
    s = material.parallax
    return {
        "method": s.method,
        "layers": s.layers,
        "height": height_of(material),
        "adaptive": s.adaptive and s.method in node_groups.LAYERED,  # not the cone method's fixed steps
        "min_layers": s.min_layers,
        "max_layers": s.max_layers,
        "refine_steps": s.refine_steps if s.method != "cone" else 0,  # its steps bisect by themselves
        "units": s.units,
        "uv_map": s.uv_map,  # "" (the active map) is a value too: api.update switches back to it
        "channel": s.channel,
        "convention": s.convention,
        "invert": s.invert,
        "interpolation": s.interpolation,
        "extension": s.extension,
        "shading_normal": s.shading_normal,
        # only where it applies, so a tick left on does not block UV units or a single-tap method
        "curvature": s.curvature and s.units in node_groups.spec.PHYSICAL and s.method in node_groups.LAYERED,
        "shadow": s.shadow if shadow_on(s) else None,
        "shadow_steps": s.shadow_steps if shadow_on(s) else None,
        "loop": s.loop,
    }


def shadow_on(s):
    """Whether the settings `s` trace a shadow: Shadow is on and the method has a shadow ray (the cone
    method has none, and the panel hides the setting for it, so a choice left on does not block it)."""
    return s.shadow != "NONE" and s.method != "cone"


def api_kwargs(material):
    """Everything api.apply and api.update take, from the material's settings."""
    s = material.parallax
    out = dict(spec_kwargs(material), scale=s.scale, reference=s.reference, clip_edges=s.clip_edges, rays=s.rays)
    out["engine_layers"] = engine_layers(material)
    if shadow_on(s):  # the shadow's values, which api.update refuses without a shadow
        out.update(shadow_softness=s.shadow_softness, light=s.shadow_light)
    return out


def engine_layers(material):
    """The panel's Engine Layers where the panel shows it (adaptive layers of a layered method in a
    Repeat Zone, Blender 5.0+), else SAME: so a choice left on does not block other settings."""
    s = material.parallax
    shown = s.method in node_groups.LAYERED and s.adaptive and s.loop == "ZONE" and api.zones_supported()
    return s.engine_layers if shown else "SAME"


def adopt_applied(material):
    """Set the material's Parallax settings to what is applied (after from_displacement filled them in)."""
    a = api.settings(material)
    s = material.parallax
    h = a["height"]
    if h["image"]:
        s.height_source, s.height_image = "IMAGE", bpy.data.images[h["image"]]
    elif h["group"]:  # a height through scalar nodes: its generated group (api/height_chain.py)
        s.height_source, s.height_group = "GROUP", bpy.data.node_groups[h["group"]]
    for key in ("channel", "convention", "invert", "interpolation", "extension"):
        setattr(s, key, h[key])
    s.units, s.scale, s.reference, s.rays = a["units"], a["scale"], a["reference"], a["rays"]


def applied_settings(material):
    """api.settings(material), or None when the material has no (intact) parallax."""
    if api.parallax_node(material) is None:
        return None
    try:
        return api.settings(material)
    except api.ParallaxError:  # the node's group was replaced by hand
        return None


# What api.settings() reports beside the panel's settings: the True Displacement switch, reports about
# the material and what the trace follows, and settings made through the API only (lod_distance, band).
NOT_PANEL_SETTINGS = (
    "true_displacement",
    "dicing_rate",
    "unrouted",
    "traced_bumps",
    "vector",
    "other_coordinates",
    "replaced_bumps",
    "projection",
    "lod_distance",
    "band",
)


def pending_changes(material):
    """True when the settings differ from what is applied, False when not, or an api error message."""
    try:
        spec = api.make_spec(**spec_kwargs(material))
        applied = api.settings(material)
    except api.ParallaxError as err:
        return str(err)
    applied = {k: v for k, v in applied.items() if k not in NOT_PANEL_SETTINGS}
    return not _same(applied, panel_settings(material, spec))


def panel_settings(material, spec):
    """The panel's settings in api.settings()'s shape (`spec`: the GroupSpec they make)."""
    s = material.parallax
    out = spec.canonical()
    out.pop("uv_map")  # settings() reports the map the material reads, whatever the units
    out.update(shading_normal=spec.shading_normal, curvature=spec.curvature, loop=spec.loop_used)
    out.update(shadow=spec.shadow or None, shadow_steps=spec.shadow_steps, uv_map=s.uv_map)
    out.update(scale=s.scale, reference=s.reference, midlevel=1.0 - s.reference, clip_edges=s.clip_edges)
    out.update(rays=s.rays, engine_layers=engine_layers(material))
    on = shadow_on(s)
    out["shadow_softness"] = s.shadow_softness if on else None
    out["light"] = (s.shadow_light.name if s.shadow_light else "") if on else None
    return out


def _same(a, b):
    """Two settings dicts equal, floats to 1e-6 (the panel's properties are float32)."""
    if a.keys() != b.keys():
        return False
    return all(
        abs(a[k] - b[k]) < 1e-6 if isinstance(a[k], float) and isinstance(b[k], float) else a[k] == b[k] for k in a
    )


def register_pointer():
    bpy.types.Material.parallax = PointerProperty(type=ParallaxMaterialSettings)


def unregister_pointer():
    del bpy.types.Material.parallax


CLASSES = (ParallaxMaterialSettings,)
