"""Blender extension entry point: the add-on lives in parallax_addon/, its node builders in node_groups/."""

# Blender imports the extension as a package (bl_ext.<repo>.<id>). pytest may import this file on its
# own, as module "__init__", when the checkout's folder name is not an identifier: nothing to load then.
if __package__:
    from .parallax_addon import register, unregister  # noqa: F401
