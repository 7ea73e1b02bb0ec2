"""Add-on preferences: the defaults that new materials' Parallax settings and the Add menu start from."""

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty

# The add-on root is the package above this one: bl_ext.<repo>.<id> once installed as an extension.
# In a source checkout parallax_addon is itself top-level and is its own root.
ADDON_ID = __package__.rpartition(".")[0] or __package__

METHOD_ITEMS = [
    ("parallax", "Parallax", "Plain offset mapping: one height read, for shallow relief seen from above", 0),
    ("offset_limited", "Offset Limited", "Offset mapping without the 1/V.z term: no swimming at grazing angles", 1),
    ("steep", "Steep", "Steep parallax: march the layers, take the first one below the surface", 2),
    ("pom", "Parallax Occlusion", "Steep parallax plus linear interpolation between the last two layers", 3),
    ("relief", "Relief", "Layer march followed by binary-search refinement steps", 4),
    ("secant", "Secant", "Layer march followed by secant (regula falsi) refinement steps", 5),
]
LAYERED = ("steep", "pom", "relief", "secant")
REFINED = ("relief", "secant")


class Defaults:
    """The built-in defaults, used where the preferences are not available (add-on not enabled through
    the Preferences, e.g. registered directly from a source checkout)."""

    method = "pom"
    layers = 32
    scale = 0.05
    refine_steps = 6
    error_budget = 0.5


def get(context=None):
    """The add-on's preferences, or Defaults when Blender holds none for it."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    prefs = getattr(addon, "preferences", None) if addon is not None else None
    return prefs if prefs is not None else Defaults


class ParallaxPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    method: EnumProperty(name="Method", items=METHOD_ITEMS, default=Defaults.method)
    layers: IntProperty(
        name="Layers", description="Default layer count of the layered methods", default=Defaults.layers, min=1, max=256
    )
    scale: FloatProperty(
        name="Height Scale",
        description="Default relief depth in UV units",
        default=Defaults.scale,
        min=0.0,
        soft_max=0.2,
        precision=3,
        step=0.1,
    )
    refine_steps: IntProperty(
        name="Refine Steps",
        description="Default refinement steps of Relief and Secant after the layer march",
        default=Defaults.refine_steps,
        min=0,
        max=32,
    )
    error_budget: FloatProperty(
        name="Error Budget",
        description="Default error budget of Auto Layers: the 95th percentile of the predicted error, in texels",
        default=Defaults.error_budget,
        min=0.001,
        soft_max=4.0,
        precision=2,
    )

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        layout.label(text="Defaults for new materials and the Add > Parallax menu")
        for name in ("method", "layers", "scale", "refine_steps", "error_budget"):
            layout.prop(self, name)


CLASSES = (ParallaxPreferences,)
