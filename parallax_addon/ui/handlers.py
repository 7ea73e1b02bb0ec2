"""Handlers. File load: groups saved by an older version of the add-on are rebuilt once, when the file
opens, so that panels and api.settings() only ever read (Blender forbids ID writes in draw()).

Shadow light: a parallax shadow's Light input is a plain value (no scripted driver: untrusted files
never run scripts), kept on its Sun by a depsgraph handler (the Sun moved or rotated, in the viewport
or by a script) and a frame-change handler (an animated Sun, in playback and in animation renders,
which change frames before each render). Both write only a value that changed, so the depsgraph
update a write causes finds nothing more to do."""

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


@persistent
def shadow_light_on_depsgraph(scene, depsgraph=None):
    if depsgraph is None or any(
        isinstance(u.id, bpy.types.Object) and u.is_updated_transform for u in depsgraph.updates
    ):
        api.update_shadow_lights(scene)


@persistent
def shadow_light_on_frame(scene, _depsgraph=None):
    api.update_shadow_lights(scene)


_HANDLERS = (
    ("load_post", upgrade_on_load),
    ("depsgraph_update_post", shadow_light_on_depsgraph),
    ("frame_change_post", shadow_light_on_frame),
)


def append():
    for name, handler in _HANDLERS:
        if handler not in getattr(bpy.app.handlers, name):
            getattr(bpy.app.handlers, name).append(handler)


def remove():
    for name, handler in _HANDLERS:
        if handler in getattr(bpy.app.handlers, name):
            getattr(bpy.app.handlers, name).remove(handler)


CLASSES = ()
