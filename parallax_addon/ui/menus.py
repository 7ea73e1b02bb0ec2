"""Add > Parallax in the Shader Editor: one entry per method, each adding a group node (operators.py)."""

import bpy

from .vocabulary import METHOD_ITEMS

# The shader Add menu's contents are NODE_MT_shader_node_add_all in Blender 4.0 to 5.0; NODE_MT_add is the
# add menu of every node editor, the fallback for versions that name it differently.
_HOSTS = ("NODE_MT_shader_node_add_all", "NODE_MT_add")


class PARALLAX_MT_add(bpy.types.Menu):
    bl_idname = "PARALLAX_MT_add"
    bl_label = "Parallax"

    def draw(self, _context):
        layout = self.layout
        for method, label, _description, _number in METHOD_ITEMS:
            layout.operator("parallax.add_node", text=label).method = method


def _draw_entry(self, context):
    space = context.space_data
    if getattr(space, "tree_type", None) == "ShaderNodeTree":
        self.layout.separator()
        self.layout.menu(PARALLAX_MT_add.bl_idname, icon="MOD_DISPLACE")


def host_menu():
    """The menu class the Parallax submenu is appended to."""
    for name in _HOSTS:
        menu = getattr(bpy.types, name, None)
        if menu is not None:
            return menu
    raise RuntimeError("none of the node add menus {} exists in Blender {}".format(_HOSTS, bpy.app.version_string))


def append():
    host_menu().append(_draw_entry)


def remove():
    host_menu().remove(_draw_entry)


CLASSES = (PARALLAX_MT_add,)
