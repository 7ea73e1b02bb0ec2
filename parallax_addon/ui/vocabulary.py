"""The UI's enum items and method groups, derived from node_groups.spec (the one vocabulary) and, for
the rays modes, api.rays."""

import bpy

from .._deps import node_groups
from ..api import rays

_spec = node_groups.spec


def enum_items(info):
    """EnumProperty items (identifier, label, description, number) from a spec *_INFO table; the
    number is the position, which is what a saved file stores."""
    return [(key, label, description, i) for i, (key, (label, description)) in enumerate(info.items())]


METHOD_ITEMS = enum_items(_spec.METHOD_INFO)
UNITS_ITEMS = enum_items(_spec.UNIT_INFO)
CHANNEL_ITEMS = enum_items(_spec.CHANNEL_INFO)
CONVENTION_ITEMS = enum_items(_spec.CONVENTION_INFO)
INTERPOLATION_ITEMS = enum_items(_spec.INTERPOLATION_INFO)
EXTENSION_ITEMS = enum_items(_spec.EXTENSION_INFO)
RAYS_ITEMS = enum_items(rays.MODE_INFO)
# "NONE" (no shadow) first, so a material that never set it reads Off.
SHADOW_ITEMS = enum_items({"NONE": ("Off", "No self-shadowing"), **_spec.SHADOW_INFO})
# Both loops on every Blender, so a saved choice survives a round trip through 4.x; there ZONE says
# it cannot run, and the API refuses it with the fix.
_ZONES = bpy.app.version >= _spec.ZONE_MIN_VERSION
LOOP_ITEMS = enum_items(
    {
        key: (label, description if key != "ZONE" or _ZONES else "Not in this Blender (needs 5.0). " + description)
        for key, (label, description) in _spec.LOOP_INFO.items()
    }
)
DEFAULT_LOOP = "ZONE" if _ZONES else "UNROLL"
ENGINE_LAYERS_ITEMS = enum_items(_spec.ENGINE_LAYERS_INFO)
LAYERED = _spec.LAYERED
STEPPED = _spec.STEPPED  # a step count and a loop: the layered methods and the cone method
REFINED = _spec.REFINED
PHYSICAL = _spec.PHYSICAL
