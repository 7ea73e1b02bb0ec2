"""The cone method in the UI: in the method menu from the vocabulary, the panel shows its steps and loop
(no adaptive layers, refinement or shadow), Predict Error works for it, and Apply, Update and Remove do.

What it checks (the manual's test page is generated from these docstrings):

The panel's fields for the method, Apply / Update / Remove with it.
"""

import bpy
from ui_support import assert_bound, draw, override

from parallax_addon import api
from parallax_addon.ui import panels, properties, vocabulary


def test_cone_panel_fields_and_apply_update_remove(scene):
    mat = scene["mat"]
    s = mat.parallax
    assert "cone" in [item[0] for item in vocabulary.METHOD_ITEMS]
    s.method, s.layers, s.adaptive, s.shadow, s.refine_steps = "cone", 20, True, "HARD", 5  # left on: ignored
    before = api.snapshot(mat)
    with override(scene):
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
        assert_bound(layout)
        names = {name for _, name in layout.props()}
        assert {"layers", "loop"} <= names
        assert names.isdisjoint({"adaptive", "min_layers", "refine_steps", "shadow", "shadow_steps", "curvature"})
        assert layout.texts()["layers"] == "Steps"
        assert "Texture reads per point: 20" in layout.names("label")
        assert panels.reads_per_point(s) == api.make_spec(**properties.spec_kwargs(mat)).reads == 20
        images = len(bpy.data.images)
        assert bpy.ops.parallax.predict_error() == {"FINISHED"}  # numpy bakes in memory: nothing written
        assert len(bpy.data.images) == images and api.snapshot(mat) == before
        labels = " ".join(draw(panels.PARALLAX_PT_material, bpy.context).names("label"))
        assert "Predicted error (Camera): mean" in labels
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        got = api.settings(mat)
        assert (got["method"], got["layers"], got["shadow"]) == ("cone", 20, None)
        assert not properties.pending_changes(mat)
        s.layers = 12
        assert properties.pending_changes(mat) is True
        assert bpy.ops.parallax.update() == {"FINISHED"}
        assert api.settings(mat)["layers"] == 12 and not properties.pending_changes(mat)
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert api.snapshot(mat) == before
    assert not [i for i in bpy.data.images if i.get(api.cones.OF_PROP)]
