"""Parallax mapping node groups for Cycles and EEVEE.

The package imports no bpy at module level, so `parallax_addon.numpy_parallax` works without Blender.
"""


def register():
    from . import registration

    registration.register()


def unregister():
    from . import registration

    registration.unregister()
