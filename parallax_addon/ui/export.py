"""File > Export > Parallax Material Library: the current file's parallax materials as an Asset Browser
library, written by the `library` command (tools/library.py) run on a copy of them."""

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from .. import api
from ..tools import library_export, options

THIS_BLENDER = "CURRENT"


def _target_items():
    """This Blender, then the versions --target-blender names (tools/options.py), each with the loop its
    groups get (api.loop_for_target) or why this Blender cannot write for it. Fixed for a Blender
    version, so built once (a static list: no strings for Blender to lose)."""
    items = [(THIS_BLENDER, "This Blender", "Groups as they are in this file", 0)]
    for k, version in enumerate(options.TARGET_VERSIONS, start=1):
        problem = options.target_blender_problem(version)
        if problem:
            description = problem
        elif api.loop_for_target(version) == "UNROLL":
            description = "Repeat-zone groups are rebuilt unrolled in the library (what Blender {} runs)".format(
                version
            )
        else:
            description = "Groups as they are (Blender {} runs repeat zones)".format(version)
        items.append((version, version, description, k))
    return items


TARGET_ITEMS = _target_items()


class PARALLAX_OT_export_library(bpy.types.Operator):
    """Export this file's parallax materials as an Asset Browser library, with engine parameters"""

    bl_idname = "parallax.export_library"
    bl_label = "Export Parallax Material Library"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Library Folder", subtype="DIR_PATH")
    catalog: StringProperty(name="Catalog", description="Catalog path for the assets (default Parallax/<file name>)")
    preview: EnumProperty(
        name="Preview",
        items=[
            ("plane", "Plane", "A tilted plane at a low angle (shows the relief)"),
            ("sphere", "Sphere", "A sphere"),
            ("none", "None", "No preview render"),
        ],
        default="plane",
    )
    pack: BoolProperty(name="Pack Images", default=True, description="Pack images into the library file")
    force: BoolProperty(
        name="Force", default=False, description="Overwrite library files that were changed since the last export"
    )
    target_blender: EnumProperty(
        name="Target Blender",
        description="The Blender the library is for (the library command's --target-blender): for 4.x its "
        "repeat-zone groups are written unrolled",
        items=TARGET_ITEMS,
        default=THIS_BLENDER,
    )

    @classmethod
    def poll(cls, context):
        if not library_export.parallax_materials():
            cls.poll_message_set("No material in this file has parallax: apply it first")
            return False
        return True

    def invoke(self, context, _event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.directory:
            self.report({"ERROR"}, "Choose a library folder")
            return {"CANCELLED"}
        try:
            code, report, errors = library_export.export_current_file(
                self.directory,
                catalog=self.catalog or None,
                preview=self.preview,
                pack=self.pack,
                force=self.force,
                target_blender=None if self.target_blender == THIS_BLENDER else self.target_blender,
            )
        except (api.ParallaxError, OSError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        if code != 0:
            lines = [line for line in errors.splitlines() if line.startswith("error:") or ": " in line]
            self.report({"ERROR"}, lines[-1] if lines else "Export failed (exit status {})".format(code))
            return {"CANCELLED"}
        assets = [m["asset"] for entry in report["inputs"] for m in entry.get("materials", [])]
        self.report({"INFO"}, "Exported {} to {}".format(", ".join(assets), self.directory))
        return {"FINISHED"}


def _draw_export(self, _context):
    self.layout.operator(PARALLAX_OT_export_library.bl_idname, text="Parallax Material Library")


def append():
    bpy.types.TOPBAR_MT_file_export.append(_draw_export)


def remove():
    bpy.types.TOPBAR_MT_file_export.remove(_draw_export)


CLASSES = (PARALLAX_OT_export_library,)
