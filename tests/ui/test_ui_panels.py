"""The Parallax panels, drawn into a recording layout: controls bound to real properties, variants, cost."""

import bpy
import pytest
from ui_support import assert_bound, draw, override

from parallax_addon import api
from parallax_addon.ui import panels, preferences, properties

# --------------------------------------------------------------------------------------------------
# Panels

CONTROLS = {
    "method",
    "units",
    "layers",
    "scale",
    "reference",
    "dicing_rate",
    "height_source",
    "height_image",
    "channel",
    "convention",
    "invert",
    "uv_map",
    "clip_edges",
    "rays",
    "error_budget",
}


@pytest.mark.smoke
def test_material_panel_binds_real_properties(scene):
    with override(scene):
        assert panels.PARALLAX_PT_material.poll(bpy.context)
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert "Predicted error: press Predict" in layout.names("label")  # draw() computes nothing
        assert bpy.ops.parallax.predict_error() == {"FINISHED"}
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
    assert_bound(layout)
    names = {name for _, name in layout.props()}
    assert CONTROLS <= names
    assert "refine_steps" not in names and "midlevel" not in names  # POM has no refinement; UV units
    assert layout.texts()["scale"] == "Depth (UV)"
    assert set(layout.names("operator")) == {
        "parallax.apply",
        "parallax.auto_layers",
        "parallax.true_displacement",
        "parallax.predict_error",
    }
    labels = " ".join(layout.names("label"))
    assert "Texture reads per point: 33" in labels
    assert "Predicted error (Camera): mean" in labels


def test_panel_variants(scene):
    s = scene["mat"].parallax
    s.method, s.adaptive, s.min_layers, s.max_layers = "relief", True, 4, 24
    group = bpy.data.node_groups.new("Procedural height", "ShaderNodeTree")
    with override(scene):
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        names = {name for _, name in layout.props()}
        assert {"min_layers", "max_layers", "refine_steps"} <= names and "layers" not in names
        assert f"Texture reads per point: {24 + 1 + s.refine_steps}" in layout.names("label")

        s.height_source, s.height_group = "GROUP", group
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert_bound(layout)
        names = {name for _, name in layout.props()}
        assert "height_group" in names and "height_image" not in names
        assert any("needs a height image" in text for text in layout.names("label"))


def test_panel_after_apply_shows_cost_and_buttons(scene):
    with override(scene):
        bpy.ops.parallax.apply()
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert_bound(layout)
        assert {"parallax.update", "parallax.remove"} <= set(layout.names("operator"))
        nodes = [t for t in layout.names("label") if t.startswith("Nodes:")]
        assert nodes, layout.names("label")
        unique, expanded = panels.node_counts(api.parallax_node(scene["mat"]).node_tree)
        assert 0 < unique < expanded  # nested groups counted, expanded more than once
        scene["mat"].parallax.layers = 9
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert "Settings changed: press Update" in layout.names("label")


def test_panel_physical_units_show_midlevel(scene):
    s = scene["mat"].parallax
    for units, scale_text, depth_control in (
        ("UV", "Depth (UV)", "reference"),
        ("OBJECT", "Scale (Displacement node)", "midlevel"),
        ("WORLD", "Scale (Displacement node)", "midlevel"),
    ):
        s.units = units
        with override(scene):
            layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert_bound(layout)
        names = [name for _, name in layout.props()]
        assert depth_control in names and ({"reference", "midlevel"} - {depth_control}).isdisjoint(names)
        assert layout.texts()["scale"] == scale_text
    s.reference = 0.2
    assert s.midlevel == pytest.approx(0.8)
    s.midlevel = 0.1
    assert s.reference == pytest.approx(0.9) and "px_midlevel" not in s  # stored once, as the reference


def test_units_tooltips_say_what_scale_means():
    items = properties.ParallaxMaterialSettings.bl_rna.properties["units"].enum_items
    assert [i.identifier for i in items] == ["UV", "OBJECT", "WORLD"]
    assert "UV units" in items["UV"].description
    assert "Displacement node in Object space" in items["OBJECT"].description
    assert "World space" in items["WORLD"].description and "scene units" in items["WORLD"].description


def test_preferences_and_material_share_one_definition():
    prefs = preferences.ParallaxPreferences.bl_rna.properties
    material = properties.ParallaxMaterialSettings.bl_rna.properties
    fields = ("type", "name", "description", "subtype")
    for name in preferences.SHARED:
        p, m = prefs[name], material[name]
        assert [getattr(p, f) for f in fields] == [getattr(m, f) for f in fields], name
        if p.type in ("INT", "FLOAT"):
            assert (p.hard_min, p.hard_max, p.soft_max) == (m.hard_min, m.hard_max, m.soft_max), name
        if p.type == "ENUM":
            assert p.enum_items.keys() == m.enum_items.keys(), name
        default = getattr(preferences.Defaults, name)
        assert p.default == default if p.type == "ENUM" else p.default == pytest.approx(default), name
    assert "refine_steps" not in prefs  # its default is the method's: api.DEFAULT_REFINE


def test_shader_editor_panel(scene):
    screen = bpy.data.screens["Shading"]
    area = next(a for a in screen.areas if a.type == "NODE_EDITOR")
    space = area.spaces.active
    space.node_tree = scene["mat"].node_tree
    with override(scene, screen=screen, area=area, space_data=space):
        assert panels.PARALLAX_PT_shader_editor.poll(bpy.context)
        layout = draw(panels.PARALLAX_PT_shader_editor, bpy.context)
    assert_bound(layout)
    assert CONTROLS <= {name for _, name in layout.props()}
    assert panels.PARALLAX_PT_shader_editor.bl_category == "Parallax"


def test_reads_match_the_spec(scene):
    s = scene["mat"].parallax
    for method in ("parallax", "steep", "pom", "relief", "secant"):
        s.method = method
        spec = api.make_spec(**properties.spec_kwargs(scene["mat"]))
        assert panels.reads_per_point(s) == spec.reads
