"""Parallax mapping node groups for Cycles and EEVEE.

The package imports no bpy at module level, so `parallax_addon.numpy_parallax` works without Blender.
Layout: api/ (the scripting API), numpy_parallax (the maths), ui/ (the Blender UI), tools/ (pipeline
commands), bench/ (demo and benchmark, source checkout only); the node builders are the sibling
package node_groups/.
"""


def register():
    from .ui import registration

    registration.register()


def unregister():
    from .ui import registration

    registration.unregister()
