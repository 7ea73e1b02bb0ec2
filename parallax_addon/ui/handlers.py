"""File-load handler: groups saved by an older version of the add-on are rebuilt once, when the file
opens, so that panels and api.settings() only ever read (Blender forbids ID writes in draw())."""

import bpy
from bpy.app.handlers import persistent

from .. import api


@persistent
def upgrade_on_load(_filepath=""):
    upgraded = api.upgrade_groups()
    if upgraded:
        print(
            "Parallax: rebuilt {} group(s) saved by an older add-on version: {}".format(
                len(upgraded), ", ".join(upgraded)
            )
        )


def append():
    if upgrade_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(upgrade_on_load)


def remove():
    if upgrade_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(upgrade_on_load)


CLASSES = ()
