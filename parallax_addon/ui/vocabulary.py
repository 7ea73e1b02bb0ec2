"""The UI's enum items and method groups, derived from node_groups.spec (the one vocabulary) and, for
the rays modes, api.rays."""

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
LAYERED = _spec.LAYERED
REFINED = _spec.REFINED
PHYSICAL = _spec.PHYSICAL
