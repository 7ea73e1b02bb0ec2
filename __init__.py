"""Blender extension entry point: the add-on lives in parallax_addon/, its node builders in node_groups/."""

from .parallax_addon import register, unregister  # noqa: F401
