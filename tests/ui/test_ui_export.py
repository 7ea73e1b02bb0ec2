"""File > Export > Parallax Material Library and the panel's button: the current file's parallax
materials become a library (through the library command, on a copy) and the file itself is unchanged.

What it checks (the manual's test page is generated from these docstrings):

The export's Target Blender (4.5 writes unrolled groups, 4.2 refused before anything is written).

The operator writes the library and leaves the open file unchanged (snapshot, images, scenes), refuses a
changed file without Force; the menu entry and the panel button.
"""

import json

import bpy
import pytest
from ui_support import draw, override

from parallax_addon import api
from parallax_addon.tools import library_export
from parallax_addon.ui import export, panels


def test_export_operator_writes_a_library_and_leaves_the_file_alone(scene, tmp_path):
    mat = scene["mat"]
    with override(scene):
        assert not bpy.ops.parallax.export_library.poll()  # nothing has parallax yet
        bpy.ops.parallax.apply()
    before = api.snapshot(mat)
    images = [(i.name, i.packed_file is not None, i.filepath) for i in bpy.data.images]
    out = tmp_path / "lib"
    with override(scene):
        assert bpy.ops.parallax.export_library(directory=str(out), preview="none") == {"FINISHED"}
    with bpy.data.libraries.load(str(out / "untitled.blend"), assets_only=True) as (src, _dst):
        assert list(src.materials) == ["Tiles"]
        assert list(src.node_groups) == [api.parallax_node(mat).node_tree.name]
    spec = json.loads((out / "engines" / "untitled" / "Tiles.json").read_text())["parallax"]
    assert spec == json.loads(json.dumps(api.settings(mat)))
    # the current file: no asset mark, no rename, no packing, no preview scene left behind
    assert mat.asset_data is None and mat.name == "Tiles"
    assert api.snapshot(mat) == before
    assert [(i.name, i.packed_file is not None, i.filepath) for i in bpy.data.images] == images
    assert [s.name for s in bpy.data.scenes] == [scene["scene"].name]
    # a second export into the same folder is fine; a changed file is refused, with the reason
    with override(scene):
        assert bpy.ops.parallax.export_library(directory=str(out), preview="none") == {"FINISHED"}
    (out / "untitled.blend").write_bytes(b"changed")
    with override(scene), pytest.raises(RuntimeError, match="Force"):
        bpy.ops.parallax.export_library(directory=str(out), preview="none")
    with override(scene):
        assert bpy.ops.parallax.export_library(directory=str(out), preview="none", force=True) == {"FINISHED"}


def test_export_is_in_the_file_menu_and_the_panel(scene):
    assert export._draw_export in bpy.types.TOPBAR_MT_file_export.draw._draw_funcs
    with override(scene):
        bpy.ops.parallax.apply()
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
    assert layout.operators("parallax.export_library")
    assert library_export.parallax_materials() == [scene["mat"]]


def _repeat_zones(path):
    """How many repeat zones the node groups of the library file at `path` hold."""
    with bpy.data.libraries.load(str(path)) as (found, wanted):
        wanted.node_groups = list(found.node_groups)
    count = sum(n.bl_idname == "GeometryNodeRepeatInput" for g in wanted.node_groups for n in g.nodes)
    for group in wanted.node_groups:
        bpy.data.node_groups.remove(group)
    return count


@pytest.mark.skipif(not api.zones_supported(), reason="a 4.x target differs from this Blender's own in 5.0 only")
def test_export_for_a_target_blender(scene, tmp_path):
    """Target Blender 4.5 writes the library with unrolled groups (the file's own stay zones); 4.2, which
    cannot open a file 5.0 writes, is refused with the library command's reason, before anything is written."""
    assert [item[0] for item in export.TARGET_ITEMS] == [export.THIS_BLENDER, *library_export.options.TARGET_VERSIONS]
    assert "cannot open files written by Blender 5.0" in dict((i[0], i[2]) for i in export.TARGET_ITEMS)["4.2"]
    with override(scene):
        bpy.ops.parallax.apply()
    group = api.parallax_node(scene["mat"]).node_tree
    assert api.group_spec(group).loop == "ZONE"
    with override(scene):
        assert bpy.ops.parallax.export_library(directory=str(tmp_path / "own"), preview="none") == {"FINISHED"}
        assert bpy.ops.parallax.export_library(
            directory=str(tmp_path / "lib45"), preview="none", target_blender="4.5"
        ) == {"FINISHED"}
    assert _repeat_zones(tmp_path / "own" / "untitled.blend") > 0
    assert _repeat_zones(tmp_path / "lib45" / "untitled.blend") == 0
    assert api.group_spec(group).loop == "ZONE", "the open file keeps its zone group"
    with override(scene), pytest.raises(RuntimeError, match="cannot open files written by Blender 5.0"):
        bpy.ops.parallax.export_library(directory=str(tmp_path / "lib42"), preview="none", target_blender="4.2")
    assert not (tmp_path / "lib42").exists()
