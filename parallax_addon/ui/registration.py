"""One place that registers the add-on's classes, in order, and unregisters them in reverse.

A registration error raises after what was already registered is unregistered again, so a failed
enable leaves Blender as it was.
"""

import bpy

from . import export, handlers, menus, operators, panels, preferences, properties

# (module, after its classes are registered, before they are unregistered)
_STEPS = (
    (preferences, None, None),
    (properties, properties.register_pointer, properties.unregister_pointer),
    (operators, None, None),
    (menus, menus.append, menus.remove),
    (export, export.append, export.remove),
    (panels, None, None),
    (handlers, handlers.append, handlers.remove),
)


def _undo(done):
    for kind, item in reversed(done):
        if kind == "class":
            bpy.utils.unregister_class(item)
        else:
            item()


def register():
    done = []
    try:
        for module, after, before in _STEPS:
            for cls in module.CLASSES:
                bpy.utils.register_class(cls)
                done.append(("class", cls))
            if after is not None:
                after()
                done.append(("call", before))
    except Exception:
        _undo(done)
        raise


def unregister():
    for module, _after, before in reversed(_STEPS):
        if before is not None:
            before()
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
