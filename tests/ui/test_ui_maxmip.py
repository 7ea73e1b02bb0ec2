"""The max-mip method in the UI: in the method menu, the panel shows its steps, its tail's secant steps
and its loop (no adaptive layers), Predict Error works for it, and Apply, Update and Remove do."""

import bpy
from ui_support import assert_bound, draw, override

from parallax_addon import api
from parallax_addon.ui import panels, properties, vocabulary


def test_max_mip_panel_fields_and_apply_update_remove(scene):
    mat = scene["mat"]
    s = mat.parallax
    assert "maxmip" in [item[0] for item in vocabulary.METHOD_ITEMS]
    s.method, s.layers, s.adaptive, s.refine_steps = "maxmip", 20, True, 2  # adaptive left on: ignored
    before = api.snapshot(mat)
    with override(scene):
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert_bound(layout)
        names = {name for _, name in layout.props()}
        assert {"layers", "loop", "refine_steps"} <= names
        assert names.isdisjoint({"adaptive", "min_layers"})
        assert layout.texts()["layers"] == "Steps"
        assert panels.reads_per_point(s) == api.make_spec(**properties.spec_kwargs(mat)).reads == 20 + 5 + 2
        images = len(bpy.data.images)
        assert bpy.ops.parallax.predict_error() == {"FINISHED"}  # numpy bakes in memory: nothing written
        assert len(bpy.data.images) == images and api.snapshot(mat) == before
        labels = " ".join(draw(panels.PARALLAX_PT_material, bpy.context).names("label"))
        assert "Predicted error (Camera): mean" in labels
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        got = api.settings(mat)
        assert (got["method"], got["layers"], got["refine_steps"]) == ("maxmip", 20, 2)
        s.layers = 12
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert api.settings(mat)["layers"] == 12 and not properties.pending_changes(mat)
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == before
    assert not [i for i in bpy.data.images if i.get(api.pyramids.OF_PROP)]


def test_predict_error_names_a_height_that_is_not_a_power_of_two(scene):
    mat = scene["mat"]
    scene["image"].scale(48, 64)  # the panel's height: 48 px wide
    mat.parallax.method = "maxmip"
    with override(scene):
        assert bpy.ops.parallax.predict_error() == {"FINISHED"}
        labels = " ".join(draw(panels.PARALLAX_PT_material, bpy.context).names("label"))
    assert "No error prediction: method 'maxmip' needs a power-of-two height image" in labels, labels
    assert "48 px" in labels
