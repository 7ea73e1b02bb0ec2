"""The operators through bpy.ops with context overrides: apply, update, remove, true displacement,
Auto Layers, Parallax from Displacement, the Add menu.

What it checks (the manual's test page is generated from these docstrings):

Engine Layers in the panel;

The Rays setting through Apply, Update and Remove.
"""

import bpy
import pytest
from ui_support import Recorder, draw, height_values, override, textured_material

from parallax_addon import api, scenes
from parallax_addon.ui import menus, panels, predict, preferences, properties

# --------------------------------------------------------------------------------------------------
# Operators


@pytest.mark.smoke
def test_apply_then_remove_restores_the_material(scene):
    mat = scene["mat"]
    before = api.snapshot(mat)
    with override(scene):
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        assert api.parallax_node(mat) is not None
        assert api.snapshot(mat) != before
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == before
    assert api.STATE_PROP not in mat
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


def test_apply_uses_the_settings(scene):
    mat = scene["mat"]
    s = mat.parallax
    s.method, s.layers, s.scale, s.reference, s.clip_edges = "secant", 12, 0.03, 0.5, True
    s.refine_steps, s.convention = 2, "DEPTH"
    with override(scene):
        bpy.ops.parallax.apply()
    got = api.settings(mat)
    assert (got["method"], got["layers"], got["refine_steps"]) == ("secant", 12, 2)
    assert got["height"]["convention"] == "DEPTH" and got["height"]["image"] == "tiles_height"
    assert got["scale"] == pytest.approx(0.03) and got["reference"] == pytest.approx(0.5)
    assert got["clip_edges"] and got["units"] == "UV" and not got["true_displacement"]
    assert not properties.pending_changes(mat)


def test_apply_uses_physical_units_and_midlevel(scene):
    mat = scene["mat"]
    s = mat.parallax
    s.units, s.scale, s.midlevel = "WORLD", 0.2, 0.25
    assert s.reference == pytest.approx(0.75)  # one stored value
    with override(scene):
        bpy.ops.parallax.apply()
    got = api.settings(mat)
    assert got["units"] == "WORLD" and got["scale"] == pytest.approx(0.2)
    assert got["midlevel"] == pytest.approx(0.25) and got["reference"] == pytest.approx(0.75)
    assert not properties.pending_changes(mat)
    s.midlevel = 0.5
    assert properties.pending_changes(mat) is True


def test_poll_messages(scene):
    with override(scene, object=None, active_object=None, material=None):
        assert not bpy.ops.parallax.apply.poll()
        with pytest.raises(RuntimeError, match="No active material"):
            bpy.ops.parallax.apply()
    with override(scene):
        assert not bpy.ops.parallax.update.poll()
        assert not bpy.ops.parallax.remove.poll()
        with pytest.raises(RuntimeError, match="has no parallax: press Apply first"):
            bpy.ops.parallax.remove()
        bpy.ops.parallax.apply()
        with pytest.raises(RuntimeError, match="already has parallax"):
            bpy.ops.parallax.apply()
        scene["mat"].parallax.method = "parallax"
        with pytest.raises(RuntimeError, match="needs a layered method"):
            bpy.ops.parallax.auto_layers()
    plain = textured_material("Plain", None)
    scene["obj"].data.materials[0] = plain
    with override(scene, material=plain), pytest.raises(RuntimeError, match="has no height source"):
        bpy.ops.parallax.apply()
    scene["obj"].data.materials[0] = scene["mat"]
    scene["scene"].camera = None
    other = textured_material("Other", scene["image"])
    with override(scene, material=other), pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.parallax.auto_layers()


def test_api_errors_are_reported_and_cancel(scene):
    s = scene["mat"].parallax
    s.uv_map = "NoSuchMap"
    before = api.snapshot(scene["mat"])
    with override(scene), pytest.raises(RuntimeError, match="has no UV map 'NoSuchMap'"):
        bpy.ops.parallax.apply()
    assert api.snapshot(scene["mat"]) == before


def test_apply_to_selected_is_all_or_nothing(scene):
    second = scenes.plane("Second", location=(3, 0, 0))
    other = textured_material("Other", scenes.float_image("other_height", height_values(32)))
    second.data.materials.append(other)
    third = scenes.plane("Third", location=(-3, 0, 0))
    no_height = textured_material("NoHeight", None)
    third.data.materials.append(no_height)
    selected = [scene["obj"], second]
    everything = override(scene, selected_objects=[*selected, third])
    with everything, pytest.raises(RuntimeError, match="NoHeight: no height given"):
        bpy.ops.parallax.apply(target="SELECTED")
    assert not any(api.STATE_PROP in m for m in (scene["mat"], other, no_height))
    with override(scene, selected_objects=selected):
        assert bpy.ops.parallax.apply(target="SELECTED") == {"FINISHED"}
    assert api.STATE_PROP in scene["mat"] and api.STATE_PROP in other
    assert api.settings(other)["height"]["image"] == "other_height"


def test_update_rebuilds_only_for_group_settings(scene):
    mat = scene["mat"]
    with override(scene):
        bpy.ops.parallax.apply()
        node = api.parallax_node(mat)
        group, nodes = node.node_tree, len(node.node_tree.nodes)
        mat.parallax.scale, mat.parallax.reference = 0.12, 0.25
        assert bpy.ops.parallax.update() == {"FINISHED"}
        node = api.parallax_node(mat)
        assert node.node_tree == group and len(group.nodes) == nodes and group["px_settings"]
        assert node.inputs["Scale"].default_value == pytest.approx(0.12)
        assert node.inputs["Reference"].default_value == pytest.approx(0.25)
        key = group["px_key"]
        mat.parallax.layers = 8
        bpy.ops.parallax.update()
        node = api.parallax_node(mat)
        assert api.settings(mat)["layers"] == 8 and node.node_tree["px_key"] != key
        assert not properties.pending_changes(mat)


@pytest.mark.smoke
def test_update_changes_clip_edges_and_uv_map_in_place(scene):
    mat = scene["mat"]
    original = api.snapshot(mat)
    scene["obj"].data.uv_layers.new(name="Second")
    with override(scene):
        bpy.ops.parallax.apply()
        node = api.parallax_node(mat)
        node["px_test_tag"] = 1  # a remove() and apply() would make a new node without it
        applied = api.snapshot(mat)

        mat.parallax.clip_edges = True
        mat.parallax.uv_map = "Second"
        assert properties.pending_changes(mat) is True
        assert bpy.ops.parallax.update() == {"FINISHED"}
        node = api.parallax_node(mat)
        assert node.get("px_test_tag") == 1
        got = api.settings(mat)
        assert got["clip_edges"] and got["uv_map"] == "Second" and not properties.pending_changes(mat)
        uv_node = node.inputs["UV"].links[0].from_node
        assert uv_node.bl_idname == "ShaderNodeUVMap" and uv_node.uv_map == "Second"
        after = api.snapshot(mat)
        added = set(after["nodes"]) - set(applied["nodes"])
        assert added == {"Parallax Clip", "Parallax Clip Transparent"}, added
        for name in ("Image Texture", "Principled BSDF", "Material Output", "Parallax"):
            assert after["nodes"][name] == applied["nodes"][name], name

        mat.parallax.clip_edges = False
        mat.parallax.uv_map = ""
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert api.parallax_node(mat).get("px_test_tag") == 1
        assert api.snapshot(mat) == applied  # back to what apply() made, exactly
        bpy.ops.parallax.remove()
    assert api.snapshot(mat) == original


def test_rays_setting_applies_updates_and_removes(scene):
    mat = scene["mat"]
    original = api.snapshot(mat)
    with override(scene):
        mat.parallax.rays = "CAMERA_GLOSSY"
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        assert api.settings(mat)["rays"] == "CAMERA_GLOSSY" and not properties.pending_changes(mat)
        assert "Parallax Flat Switch" in mat.node_tree.nodes
        mat.parallax.rays = "ALL"
        assert properties.pending_changes(mat) is True
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert "Parallax Flat Switch" not in mat.node_tree.nodes and not properties.pending_changes(mat)
        mat.parallax.rays = "CAMERA"
        bpy.ops.parallax.update()
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == original


def test_optimize_for_scene_operator(scene):
    mat = scene["mat"]
    mat.parallax.layers = 128
    with override(scene):
        bpy.ops.parallax.apply()
        assert bpy.ops.parallax.optimize_scene(budget=0.5) == {"FINISHED"}
    got = api.settings(mat)
    assert got["layers"] < 128 or got["method"] != "pom"
    assert not properties.pending_changes(mat), "the panel shows what Optimize applied"
    cameras = [o for o in scene["scene"].objects if o.type == "CAMERA"]
    assert api.predict_error(mat, cameras, scene["scene"]).p95 <= 0.5
    bpy.data.objects.remove(scene["cam"])
    with override(scene):
        assert not bpy.ops.parallax.optimize_scene.poll()


def test_update_reports_api_errors_and_changes_nothing(scene):
    mat = scene["mat"]
    mat.parallax.units = "OBJECT"
    with override(scene):
        bpy.ops.parallax.apply()
        bpy.ops.parallax.true_displacement(enable=True, dicing_rate=0.0)
        before = api.snapshot(mat)
        mat.parallax.units = "UV"
        with pytest.raises(RuntimeError, match="true displacement is on and needs physical units"):
            bpy.ops.parallax.update()
    assert api.snapshot(mat) == before and api.settings(mat)["units"] == "OBJECT"


def test_refine_steps_follow_the_api_default_until_set(scene):
    s = scene["mat"].parallax
    for method, steps in api.DEFAULT_REFINE.items():
        s.method = method
        assert s.refine_steps == steps
    s.method = "secant"
    with override(scene):
        bpy.ops.parallax.apply()
    assert api.settings(scene["mat"])["refine_steps"] == api.DEFAULT_REFINE["secant"]
    s.refine_steps = 5
    s.method = "relief"
    assert s.refine_steps == 5  # the user's value stays


@pytest.mark.smoke
def test_true_displacement_operator_toggles_and_restores(scene):
    mat = scene["mat"]
    original = api.snapshot(mat)
    with override(scene):
        bpy.ops.parallax.apply()
        assert not bpy.ops.parallax.true_displacement.poll()
        with pytest.raises(RuntimeError, match="needs Object or World units"):
            bpy.ops.parallax.true_displacement()
        bpy.ops.parallax.remove()
        mat.parallax.units, mat.parallax.scale, mat.parallax.midlevel = "OBJECT", 0.1, 0.5
        bpy.ops.parallax.apply()
        applied = api.snapshot(mat)

        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        (button,) = layout.operators("parallax.true_displacement")
        assert button.values == {"enable": True, "dicing_rate": pytest.approx(1.0)}
        assert not button.layout_kwargs["depress"]
        assert layout.texts()["scale"] == "Scale (Displacement node)"

        assert bpy.ops.parallax.true_displacement(enable=True, dicing_rate=0.5) == {"FINISHED"}
        assert api.settings(mat)["true_displacement"]
        (mod,) = [m for m in scene["obj"].modifiers if m.name == api.DICING_MODIFIER]
        assert mat.displacement_method == "DISPLACEMENT"
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        (button,) = layout.operators("parallax.true_displacement")
        assert button.values["enable"] is False and button.layout_kwargs["depress"]

        assert bpy.ops.parallax.true_displacement(enable=False) == {"FINISHED"}
        assert not api.settings(mat)["true_displacement"]
        assert not scene["obj"].modifiers
        assert api.snapshot(mat) == applied
        bpy.ops.parallax.remove()
    assert api.snapshot(mat) == original


@pytest.mark.smoke
def test_apply_update_remove_round_trip_restores_exactly(scene):
    """Every control changed and applied through the operators, then Remove: the material as it was."""
    mat = scene["mat"]
    original, method = api.snapshot(mat), mat.displacement_method
    scene["obj"].data.uv_layers.new(name="Second")
    s = mat.parallax
    with override(scene):
        s.units, s.clip_edges = "OBJECT", True
        bpy.ops.parallax.apply()
        bpy.ops.parallax.true_displacement(enable=True, dicing_rate=1.0)
        s.method, s.adaptive, s.uv_map, s.midlevel = "relief", True, "Second", 0.5
        s.clip_edges, s.units = False, "WORLD"
        assert bpy.ops.parallax.update() == {"FINISHED"}
        got = api.settings(mat)
        assert (got["method"], got["adaptive"], got["uv_map"], got["units"]) == ("relief", True, "Second", "WORLD")
        assert got["true_displacement"] and not got["clip_edges"] and not properties.pending_changes(mat)
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == original
    assert not scene["obj"].modifiers and mat.displacement_method == method
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


def test_auto_layers_picks_the_fewest_within_budget(scene):
    mat = scene["mat"]
    s = mat.parallax
    s.scale, s.error_budget = 0.08, 0.3
    with override(scene):
        assert bpy.ops.parallax.auto_layers(all_cameras=False) == {"FINISHED"}
    n = s.layers
    assert api.settings(mat)["layers"] == n
    assert predict.predict(mat).p95 <= 0.3
    s.layers = n - 1
    assert predict.predict(mat).p95 > 0.3
    s.layers = n
    s.method, s.scale, s.error_budget = "steep", 0.2, 1e-3  # out of reach: 256 layers, a warning, applied
    with override(scene):
        assert bpy.ops.parallax.auto_layers() == {"FINISHED"}
    assert api.settings(mat)["layers"] == 256


def test_add_menu_adds_a_group_node(scene):
    screen = bpy.data.screens["Shading"]
    area = next(a for a in screen.areas if a.type == "NODE_EDITOR")
    space = area.spaces.active
    tree = scene["mat"].node_tree
    space.node_tree = tree
    menu = Recorder()

    class FakeMenu:
        layout = menu

    with override(scene, screen=screen, area=area, space_data=space):
        menus.PARALLAX_MT_add.draw(FakeMenu, bpy.context)
        assert menu.names("operator") == ["parallax.add_node"] * len(preferences.METHOD_ITEMS)
        count = len(tree.nodes)
        assert bpy.ops.parallax.add_node(method="relief") == {"FINISHED"}
    assert len(tree.nodes) == count + 1
    group = tree.nodes.active.node_tree
    spec = api.group_spec(group)
    assert (spec.method, spec.layers, spec.refine_steps) == ("relief", 32, api.DEFAULT_REFINE["relief"])
    assert spec.height.image == "tiles_height"
    assert group.interface.items_tree["Scale"].default_value == pytest.approx(preferences.Defaults.scale)
    with override(scene, screen=screen, area=area, space_data=space):
        assert bpy.ops.parallax.add_node(method="secant") == {"FINISHED"}
    assert api.group_spec(tree.nodes.active.node_tree).refine_steps == api.DEFAULT_REFINE["secant"]

    scene["obj"].data.materials[0] = textured_material("NoHeight", None)
    editor = override(scene, screen=screen, area=area, space_data=space, material=None)
    with editor, pytest.raises(RuntimeError, match="No height map known"):
        bpy.ops.parallax.add_node()
    with override(scene), pytest.raises(RuntimeError, match="Only in the Shader Editor"):
        bpy.ops.parallax.add_node()


def test_parallax_from_displacement_operator_adopts_the_node(scene):
    mat, image = scene["mat"], scene["image"]
    nt = mat.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.space = "WORLD"
    disp.inputs["Midlevel"].default_value = 0.25
    disp.inputs["Scale"].default_value = 0.03
    nt.links.new(tex.outputs["Color"], disp.inputs["Height"])
    with override(scene):
        assert not bpy.ops.parallax.from_displacement.poll(), "no Displacement node on the output yet"
        nt.links.new(disp.outputs[0], out.inputs["Displacement"])
        assert bpy.ops.parallax.from_displacement.poll()
        before = api.snapshot(mat)
        assert bpy.ops.parallax.from_displacement() == {"FINISHED"}
        s = mat.parallax
        assert (s.units, s.height_image, round(s.scale, 6), round(s.midlevel, 6)) == ("WORLD", image, 0.03, 0.25)
        assert properties.pending_changes(mat) is False, "the panel shows what is applied"
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == before


def _ramped_displacement(mat, image, name="Ramp"):
    """image > ColorRamp > Displacement on the Material Output: a height through a scalar node."""
    nt = mat.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.name = name
    ramp.color_ramp.elements[0].position = 0.3
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.inputs["Scale"].default_value = 0.04
    nt.links.new(tex.outputs["Color"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], disp.inputs["Height"])
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    nt.links.new(disp.outputs[0], out.inputs["Displacement"])


def test_apply_takes_a_height_through_scalar_nodes_as_batch_does(scene):
    """The panel detects a height through a ColorRamp by the API's rule, says so, and Apply takes it from
    the Displacement node (its generated chain group), as batch does with api.find_height's settings."""
    mat, image = scene["mat"], scene["image"]
    _ramped_displacement(mat, image)
    twin = mat.copy()  # the batch path, on an identical material
    before = api.snapshot(mat)
    with override(scene):
        labels = draw(panels.PARALLAX_PT_material, bpy.context).names("label")
        assert "Using the height through Ramp" in labels, labels
        assert properties.detect_height_image(mat) is None, "not the image alone: the ramp shapes it"
        assert bpy.ops.parallax.apply.poll()
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        assert api.snapshot(mat) != before
        found = api.find_height(twin)
        assert found.settings == {"from_displacement": True}
        api.apply(twin, **found.settings)
        ours, theirs = api.settings(mat), api.settings(twin)
        assert ours["height"] == theirs["height"] and ours["height"]["group"].startswith("Height Chain")
        assert (ours["units"], round(ours["scale"], 6)) == (theirs["units"], 0.04)
        assert mat.parallax.height_group.name == ours["height"]["group"]
        assert properties.pending_changes(mat) is False, "the panel shows what is applied"
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == before


@pytest.mark.smoke
def test_loop_setting_in_the_panel_and_update(scene):
    """The Loop control (layered methods only) starts from the version's default; switching it is a
    pending change that Update applies; on 4.x the panel says Repeat Zone cannot run."""
    mat = scene["mat"]
    with override(scene):
        assert mat.parallax.loop == api.default_loop()
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert "loop" in {name for _, name in layout.props()}
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        assert api.settings(mat)["loop"] == api.default_loop() and not properties.pending_changes(mat)
        mat.parallax.loop = "UNROLL" if api.zones_supported() else "ZONE"
        pending = properties.pending_changes(mat)
        if api.zones_supported():
            assert pending is True
            assert bpy.ops.parallax.update() == {"FINISHED"}
            assert api.settings(mat)["loop"] == "UNROLL" and not properties.pending_changes(mat)
        else:  # the panel shows the API's message as the pending change's error, and a warning
            assert "needs Blender 5.0" in pending
            layout = draw(panels.PARALLAX_PT_material, bpy.context)
            assert any("need Blender 5.0" in text for text in layout.names("label"))
            before = api.snapshot(mat)
            with pytest.raises(RuntimeError, match="needs Blender 5.0 or later"):
                bpy.ops.parallax.update()
            assert api.snapshot(mat) == before and api.settings(mat)["loop"] == "UNROLL"
        mat.parallax.method = "parallax"
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert "loop" not in {name for _, name in layout.props()}


@pytest.mark.skipif(not api.zones_supported(), reason="per-pixel zone counts need Blender 5.0")
def test_engine_layers_in_the_panel(scene):
    """Engine Layers shows with adaptive layers in a Repeat Zone; Per Engine applies the EEVEE output,
    going back to Same is a pending change that Update applies; hidden, it counts as Same."""
    mat = scene["mat"]
    s = mat.parallax
    with override(scene):
        s.adaptive, s.min_layers, s.max_layers, s.loop = True, 4, 16, "ZONE"
        assert "engine_layers" in {name for _, name in draw(panels.PARALLAX_PT_material, bpy.context).props()}
        s.engine_layers = "DYNAMIC"
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        assert api.settings(mat)["engine_layers"] == "DYNAMIC" and not properties.pending_changes(mat)
        targets = sorted(n.target for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
        assert targets == ["CYCLES", "EEVEE"]
        s.engine_layers = "SAME"
        assert properties.pending_changes(mat) is True
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert api.settings(mat)["engine_layers"] == "SAME" and not properties.pending_changes(mat)
        s.engine_layers, s.adaptive = "DYNAMIC", False  # hidden with fixed layers: Update keeps SAME
        assert "engine_layers" not in {name for _, name in draw(panels.PARALLAX_PT_material, bpy.context).props()}
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert api.settings(mat)["engine_layers"] == "SAME" and not properties.pending_changes(mat)
