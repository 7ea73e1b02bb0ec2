"""The add-on's UI: registration, panels (drawn into a recording layout), operators through bpy.ops with
context overrides, the Add menu, preferences and the camera-view error prediction."""

import math

import bpy
import numpy as np
import pytest

import parallax_addon
from parallax_addon import api, numpy_parallax, scenes
from parallax_addon.ui import (
    menus,
    operators,
    panels,
    predict,
    preferences,
    properties,
    registration,
)


@pytest.fixture(scope="module", autouse=True)
def addon():
    parallax_addon.register()
    yield
    parallax_addon.unregister()


def height_values(n=64):
    yy, xx = np.mgrid[0:n, 0:n] / n
    return (0.5 + 0.4 * np.sin(xx * 2 * math.pi * 3) * np.cos(yy * 2 * math.pi * 2)).astype(np.float32)


def textured_material(name="Bricks", image=None):
    """A Principled material whose base colour is an Image Texture reading `image` with no vector link."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    tree = mat.node_tree
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tree.links.new(tex.outputs["Color"], tree.nodes["Principled BSDF"].inputs["Base Color"])
    return mat


@pytest.fixture
def scene(fresh):
    """A plane with a textured material, its height image and a camera 35 degrees above it."""
    obj = scenes.plane()
    image = scenes.float_image("tiles_height", height_values())
    mat = textured_material("Tiles", image)
    obj.data.materials.append(mat)
    cam = scenes.camera(elevation=35.0)
    return {"obj": obj, "mat": mat, "image": image, "cam": cam, "scene": fresh}


def override(s, **extra):
    ctx = {"object": s["obj"], "active_object": s["obj"], "selected_objects": [s["obj"]], "material": s["mat"]}
    ctx.update(extra)
    return bpy.context.temp_override(**ctx)


# --------------------------------------------------------------------------------------------------
# A recording stand-in for UILayout


class Recorder:
    """Records prop / prop_search / operator / label calls of a draw(); sub-layouts share the log."""

    def __init__(self, log=None):
        object.__setattr__(self, "log", [] if log is None else log)

    def __setattr__(self, name, value):
        assert name in bpy.types.UILayout.bl_rna.properties, f"layout has no attribute {name!r}"

    def _child(self, *args, **kwargs):
        return Recorder(self.log)

    column = row = box = split = column_flow = grid_flow = _child

    def prop(self, data, name, **kwargs):
        self._check("prop", kwargs)
        self.log.append(("prop", data, name))
        if "text" in kwargs:
            self.log.append(("text", name, kwargs["text"]))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        self._check("prop_search", kwargs)
        self.log.append(("prop", data, name))
        self.log.append(("search", search_data, search_name))

    def operator(self, idname, **kwargs):
        self._check("operator", kwargs)
        module, name = idname.split(".")
        assert getattr(bpy.types, f"{module.upper()}_OT_{name}", None) is not None, f"no operator {idname}"
        props = OperatorProps(getattr(getattr(bpy.ops, module), name).get_rna_type(), kwargs)
        self.log.append(("operator", idname, props))
        return props

    def label(self, text="", **kwargs):
        self._check("label", kwargs)
        self.log.append(("label", text, None))

    def separator(self, **kwargs):
        pass

    def menu(self, idname, **kwargs):
        self._check("menu", kwargs)
        assert getattr(bpy.types, idname, None) is not None, f"no menu {idname}"
        self.log.append(("menu", idname, None))

    @staticmethod
    def _check(function, kwargs):
        """Every keyword is a parameter of that UILayout function, every icon a real one."""
        parameters = bpy.types.UILayout.bl_rna.functions[function].parameters
        for key in kwargs:
            assert key in parameters, f"UILayout.{function} has no parameter {key!r}"
        if "icon" in kwargs:
            icons = parameters["icon"].enum_items.keys()
            assert kwargs["icon"] in icons, f"unknown icon {kwargs['icon']!r}"

    def props(self):
        return [(data, name) for kind, data, name in self.log if kind == "prop"]

    def names(self, kind):
        return [data if kind != "prop" else name for k, data, name in self.log if k == kind]

    def texts(self):
        """{property name: the text= it was drawn with}."""
        return {name: text for kind, name, text in self.log if kind == "text"}

    def operators(self, idname):
        """The OperatorProps of every button for `idname`, in drawing order."""
        return [props for kind, name, props in self.log if kind == "operator" and name == idname]


class OperatorProps:
    """The properties a draw() sets on an operator button, checked against the operator's own."""

    def __init__(self, rna, layout_kwargs):
        object.__setattr__(self, "rna", rna)
        object.__setattr__(self, "layout_kwargs", layout_kwargs)
        object.__setattr__(self, "values", {})

    def __setattr__(self, name, value):
        assert name in self.rna.properties, f"operator {self.rna.identifier} has no property {name!r}"
        self.values[name] = value


class FakePanel:
    def __init__(self, panel_cls):
        self.layout = Recorder()
        self.material_of = panel_cls.material_of


def draw(panel_cls, context):
    fake = FakePanel(panel_cls)
    panel_cls.draw(fake, context)
    return fake.layout


def assert_bound(layout):
    for data, name in layout.props():
        assert data.bl_rna.properties.get(name) is not None, f"{type(data).__name__} has no property {name!r}"
    for kind, data, name in layout.log:
        if kind == "search":
            assert data.bl_rna.properties.get(name) is not None


# --------------------------------------------------------------------------------------------------
# Registration


@pytest.mark.smoke
def test_registered():
    for module in (preferences, properties, operators, menus, panels):
        for cls in module.CLASSES:
            assert cls.is_registered, cls
    assert "parallax" in bpy.types.Material.bl_rna.properties
    assert menus._draw_entry in menus.host_menu().draw._draw_funcs
    for cls in operators.CLASSES:
        assert cls.bl_options >= {"REGISTER", "UNDO"}, cls
        module, name = cls.bl_idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        assert cls.__doc__ and rna.description == cls.__doc__ and "\n" not in cls.__doc__, cls  # the tooltip


def test_preferences_id_is_the_addon_root():
    # Source checkout: parallax_addon is top-level and its own root; installed: bl_ext.<repo>.<id>.
    assert preferences.ADDON_ID == "parallax_addon"
    assert preferences.ParallaxPreferences.bl_idname == preferences.ADDON_ID


def test_registration_failure_rolls_back(monkeypatch):
    parallax_addon.unregister()
    try:

        class PARALLAX_PT_broken(bpy.types.Panel):
            bl_label = "Broken"  # no bl_space_type: register_class raises

            def draw(self, context):
                pass

        monkeypatch.setattr(panels, "CLASSES", panels.CLASSES + (PARALLAX_PT_broken,))
        with pytest.raises(AttributeError, match="bl_space_type"):
            registration.register()
        assert not hasattr(bpy.types, "PARALLAX_OT_apply")
        assert "parallax" not in bpy.types.Material.bl_rna.properties
        assert menus._draw_entry not in menus.host_menu().draw._draw_funcs
    finally:
        monkeypatch.undo()
        parallax_addon.register()
    assert bpy.types.PARALLAX_OT_apply.is_registered


def test_settings_follow_preferences_until_set(scene):
    addon = bpy.context.preferences.addons.new()
    addon.module = preferences.ADDON_ID
    try:
        prefs = preferences.get()
        assert isinstance(prefs, preferences.ParallaxPreferences)
        prefs.layers, prefs.method, prefs.scale = 12, "relief", 0.08
        s = scene["mat"].parallax
        assert (s.layers, s.method) == (12, "relief") and s.scale == pytest.approx(0.08)
        s.layers = 40
        prefs.layers = 20
        assert s.layers == 40 and s.method == "relief"
    finally:
        bpy.context.preferences.addons.remove(addon)
    assert preferences.get() is preferences.Defaults
    assert scene["mat"].parallax.method == preferences.Defaults.method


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


# --------------------------------------------------------------------------------------------------
# Prediction


def test_view_samples_are_tangent_space_views(scene):
    """UVs rotated a quarter turn: +U runs along world -Y and +V along world +X."""
    obj = scenes.plane("Rotated", uv_corners=[(1, 0), (1, 1), (0, 1), (0, 0)], location=(0, 0, 0))
    scene["obj"].hide_viewport = True  # keep it out of the way (visible_get)
    mat = textured_material("Rot", scene["image"])
    obj.data.materials.append(mat)
    cam = scene["cam"]
    _, (uv, view, cos) = predict.view_samples(mat, cam, scene["scene"], max_points=200)
    assert 100 <= len(uv) <= 200
    assert np.allclose(np.linalg.norm(view, axis=1), 1, atol=1e-6) and np.allclose(cos, view[:, 2])
    # Recover the world point from the rotated UVs: u = (1 - y) / 2, v = (x + 1) / 2 on the 2x2 plane.
    world = np.column_stack([2 * uv[:, 1] - 1, 1 - 2 * uv[:, 0], np.zeros(len(uv))])
    toward = np.array(cam.location)[None] - world
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    expected = np.column_stack([-toward[:, 1], toward[:, 0], toward[:, 2]])  # (I.T, I.B, I.N), T = -Y, B = +X
    assert np.allclose(view, expected, atol=1e-5)
    # Everything sampled is inside the camera frame.
    xy, _ = predict._frame_coords(cam, scene["scene"], world)
    assert (xy >= -1e-6).all() and (xy <= 1 + 1e-6).all()


def test_frame_coords_match_world_to_camera_view(scene):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    cam = scene["cam"]
    cam.data.shift_x, cam.data.sensor_fit = 0.1, "VERTICAL"
    points = np.random.default_rng(1).uniform(-2, 2, (20, 3))
    for ortho in (False, True):
        cam.data.type = "ORTHO" if ortho else "PERSP"
        xy, depth = predict._frame_coords(cam, scene["scene"], points)
        want = np.array([tuple(world_to_camera_view(scene["scene"], cam, Vector(p))) for p in points])
        assert np.allclose(xy, want[:, :2], atol=1e-5) and np.allclose(depth, want[:, 2], atol=1e-5)


def test_prediction_matches_the_oracle_and_is_fast(scene):
    mat = scene["mat"]
    predict.clear_cache()
    result = predict.predict(mat)
    assert result.ok and result.n > 500 and result.seconds < 1.0
    assert 0 <= result.mean <= result.p95
    # The same points through numpy_parallax directly.
    _, (uv, view, _) = predict.view_samples(mat, scene["cam"], scene["scene"])
    field = numpy_parallax.HeightField(height_values())
    scale = mat.parallax.scale  # 0.05 as a float32
    exact, _ = numpy_parallax.exact_hit(uv, view, field, scale)
    got = numpy_parallax.trace("pom", uv, view, field, scale, layers=32)
    summary = numpy_parallax.error_summary(numpy_parallax.texel_error(got.uv, exact, field.size))
    assert summary["mean"] == pytest.approx(result.mean) and summary["p95"] == pytest.approx(result.p95)
    # More layers, less error.
    mat.parallax.layers = 4
    assert predict.predict(mat).p95 > result.p95


def test_prediction_in_physical_units(scene):
    """On the 2 x 2 plane with UVs 0-1, one UV unit is 2 object units: Object Scale 0.1 is UV depth 0.05.
    Scaled by 2, Object space scales with the object (still 0.05) and World space does not (0.025)."""
    mat = scene["mat"]
    s = mat.parallax
    s.scale, s.reference = 0.05, 0.25
    uv_units = predict.predict(mat)
    s.units, s.scale = "OBJECT", 0.1
    physical = predict.predict(mat)
    assert physical.ok and physical.mean == pytest.approx(uv_units.mean, rel=1e-4)
    assert physical.p95 == pytest.approx(uv_units.p95, rel=1e-4)
    s.units = "UV"
    assert predict.predict(mat).p95 > 1.5 * uv_units.p95  # 0.1 UV deep is another relief

    scene["obj"].scale = (2, 2, 2)
    bpy.context.view_layer.update()
    s.units, s.scale = "OBJECT", 0.1
    big = predict.predict(mat)
    s.units, s.scale = "UV", 0.05
    assert big.mean == pytest.approx(predict.predict(mat).mean, rel=1e-4)
    s.units, s.scale = "WORLD", 0.1
    world = predict.predict(mat)
    s.units, s.scale = "UV", 0.025
    assert world.mean == pytest.approx(predict.predict(mat).mean, rel=1e-4)


def test_prediction_reasons(scene):
    mat = scene["mat"]
    scene["scene"].camera = None
    assert predict.predict(mat).reason == "the scene has no camera"
    scene["scene"].camera = scene["cam"]
    scene["cam"].rotation_euler = (0, 0, 0)  # looking straight down from below the plane's side: nothing seen
    scene["cam"].location = (0, 0, -5)
    bpy.context.view_layer.update()
    assert predict.predict(mat).reason == "no camera sees the material"


@pytest.mark.parametrize("units", ["UV", "OBJECT", "WORLD"])
def test_view_vectors_match_the_node_group_in_cycles(fresh, units):
    """The one render here: the view vector the group traces along (.PX Tangent View, or .PX Surface View
    for physical units) as Cycles computes it equals the one predict.cast computes, on a rotated,
    non-uniformly scaled object with mirrored UVs, pixel by pixel."""
    from node_groups import parts
    from parallax_addon import render

    obj = scenes.plane(
        "Mirrored", uv_corners=[(1, 0), (0, 0), (0, 1), (1, 1)], rotation=(0.3, -0.2, 0.7), scale=(1.3, 0.8, 1.5)
    )
    cam = scenes.camera(elevation=40.0, azimuth=25.0, distance=3.2)
    view_group = parts.tangent_view("") if units == "UV" else parts.surface_view(units)

    def connect(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = view_group
        if units != "UV":
            tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node.outputs["View"]

    mat = scenes.emission_material("ViewOut", connect)
    obj.data.materials.append(mat)
    w, h = 24, 18
    render.configure(fresh, "CYCLES", resolution=(w, h))
    bpy.context.view_layer.update()
    pixels, _ = render.render_array(fresh)
    gx, gy = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    _, view, _, index = predict.cast(mat, cam, fresh, gx.ravel(), gy.ravel(), units=units)
    assert len(index) > 100
    got = pixels[..., :3].reshape(-1, 3)[index]
    assert np.abs(got - view).max() < 1e-4 * max(1.0, np.abs(view).max())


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
