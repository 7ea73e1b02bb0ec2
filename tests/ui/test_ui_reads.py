"""Reading state never writes it: api.settings() and the panel's draw on a file whose groups an older
add-on version saved change no ID; the file-load handler is the one place such groups are upgraded."""

import bpy
import pytest
from ui_support import draw, override

import node_groups
from node_groups import trees
from parallax_addon import api
from parallax_addon.ui import handlers, panels, properties


def _group_state(group):
    return (group[trees.VERSION_PROP], len(group.nodes), group[trees.SETTINGS_PROP], group.name)


@pytest.fixture
def old_file(scene, tmp_path):
    """The scene's material with parallax, its group marked as built by the previous version, saved."""
    api.apply(scene["mat"], height=scene["image"], method="pom", layers=8)
    group = api.parallax_node(scene["mat"]).node_tree
    group[trees.VERSION_PROP] = node_groups.GROUP_VERSION - 1
    path = str(tmp_path / "old.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    obj = bpy.data.objects["Plane"]
    mat = bpy.data.materials["Tiles"]
    return {"obj": obj, "mat": mat, "image": bpy.data.images["tiles_height"], "scene": bpy.context.scene}


def test_settings_and_draw_change_no_id_on_an_old_file(old_file):
    handlers.remove()  # open it as a file that nothing has upgraded yet
    try:
        s = _open(old_file)
    finally:
        handlers.append()
    mat = s["mat"]
    group = api.parallax_node(mat).node_tree
    assert not node_groups.is_current(group)
    before, state, dirty = api.snapshot(mat), _group_state(group), bpy.data.is_dirty
    groups = sorted(g.name for g in bpy.data.node_groups)

    got = api.settings(mat)
    assert got["layers"] == 8 and got["method"] == "pom"
    assert properties.applied_settings(mat)["layers"] == 8
    assert properties.pending_changes(mat) in (True, False)
    with override(s):
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
    assert "parallax.update" in layout.names("operator")

    assert api.snapshot(mat) == before
    assert _group_state(group) == state, "a read rebuilt the stale group"
    assert sorted(g.name for g in bpy.data.node_groups) == groups
    assert bpy.data.is_dirty == dirty

    api.update(mat, scale=0.07)  # the first write upgrades it
    assert node_groups.is_current(group) and api.settings(mat)["layers"] == 8


def test_the_load_handler_upgrades_old_groups_once(old_file):
    s = _open(old_file)  # the add-on is registered: its load_post handler runs
    node = api.parallax_node(s["mat"])
    assert node_groups.is_current(node.node_tree)
    assert node.inputs["UV"].is_linked and node.outputs["UV"].is_linked, "links survive the rebuild"
    assert api.settings(s["mat"])["layers"] == 8
