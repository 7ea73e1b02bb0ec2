"""Add-on preferences: the defaults that new materials' Parallax settings and the Add menu start from.

The settings that have a preference are declared once, in SHARED: the preferences get them with their
defaults, the material settings (properties.py) get them with get/set callbacks that read the preference
until the material's own value is set.
"""

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty

from .vocabulary import DEFAULT_LOOP, LOOP_ITEMS, METHOD_ITEMS, UNITS_ITEMS

# The add-on root is the package above parallax_addon: bl_ext.<repo>.<id> once installed as an
# extension. In a source checkout parallax_addon is itself top-level and is its own root.
_PACKAGE = __package__.rpartition(".")[0]  # parallax_addon (this module is in parallax_addon.ui)
ADDON_ID = _PACKAGE.rpartition(".")[0] or _PACKAGE


class Defaults:
    """The built-in defaults, used where the preferences are not available (add-on not enabled through
    the Preferences, e.g. registered directly from a source checkout). Refine steps have no preference:
    they follow the method (api.DEFAULT_REFINE) until a material sets its own."""

    method = "pom"
    units = "UV"
    layers = 32
    scale = 0.05
    error_budget = 0.5
    loop = DEFAULT_LOOP  # api.default_loop(): ZONE where shader repeat zones exist


# name: (property function, its keyword arguments but the default, which Defaults gives)
SHARED = {
    "method": (EnumProperty, {"name": "Method", "items": METHOD_ITEMS}),
    "units": (EnumProperty, {"name": "Units", "description": "What Scale measures", "items": UNITS_ITEMS}),
    "layers": (IntProperty, {"name": "Layers", "description": "Layer count of the ray march", "min": 1, "max": 256}),
    "scale": (
        FloatProperty,
        {
            "name": "Scale",
            "description": "Relief depth: in UV units, or the Displacement node's Scale in Object or World space "
            "(see Units)",
            "min": 0.0,
            "soft_max": 0.2,
            "precision": 3,
            "step": 0.1,
        },
    ),
    "loop": (
        EnumProperty,
        {
            "name": "Loop",
            "description": "How the layer march and refinement are built: Repeat Zone (Blender 5.0+) or unrolled "
            "(every version; what a file for Blender 4.x needs)",
            "items": LOOP_ITEMS,
        },
    ),
    "error_budget": (
        FloatProperty,
        {
            "name": "Error Budget",
            "description": "Auto Layers picks the fewest layers whose predicted 95th-percentile error is within "
            "this many texels",
            "min": 0.001,
            "soft_max": 4.0,
            "precision": 2,
        },
    ),
}


def shared_properties(fallback=None):
    """The SHARED properties as an annotations dict. fallback(name, items) returns extra keyword
    arguments for each (the material's get/set); None gives the preferences' plain properties."""
    out = {}
    for name, (prop, kwargs) in SHARED.items():
        kwargs = dict(kwargs, default=getattr(Defaults, name))
        if fallback is not None:
            kwargs.update(fallback(name, kwargs.get("items")))
        out[name] = prop(**kwargs)
    return out


def with_shared_properties(fallback=None):
    """Class decorator: the SHARED properties first, then the class's own annotations."""

    def decorate(cls):
        cls.__annotations__ = {**shared_properties(fallback), **cls.__dict__.get("__annotations__", {})}
        return cls

    return decorate


def get(context=None):
    """The add-on's preferences, or Defaults when Blender holds none for it."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    prefs = getattr(addon, "preferences", None) if addon is not None else None
    return prefs if prefs is not None else Defaults


@with_shared_properties()
class ParallaxPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        layout.label(text="Defaults for new materials and the Add > Parallax menu")
        for name in SHARED:
            layout.prop(self, name)


CLASSES = (ParallaxPreferences,)
