"""The shadow's Light input follows its Sun through the add-on's handlers: a moved Sun (depsgraph
update) and an animated one (frame change), with no driver and no script in the file.

What it checks (the manual's test page is generated from these docstrings):

The handlers keep the Light input on a moved and an animated Sun; the panel's Shadow settings apply, show a
pending change and update.
"""

import bpy
import numpy as np
from mathutils import Vector
from ui_support import assert_bound, draw, override

from parallax_addon import api, scenes
from parallax_addon.ui import panels, properties


def _toward(sun):
    return np.array(sun.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0)))


def test_light_follows_a_moved_and_an_animated_sun(scene):
    sun = scenes.sun(elevation=40, azimuth=60)
    node = api.apply(scene["mat"], height=scene["image"], method="pom", layers=8, shadow="HARD")
    light = lambda: np.array(node.inputs["Light"].default_value)
    assert np.allclose(light(), _toward(sun), atol=1e-6)
    sun.rotation_euler.x += 0.4
    bpy.context.view_layer.update()  # the depsgraph handler runs
    assert np.allclose(light(), _toward(sun), atol=1e-6)
    sun.keyframe_insert("rotation_euler", frame=1)
    sun.rotation_euler.z += 1.0
    sun.keyframe_insert("rotation_euler", frame=10)
    for frame in (10, 4, 1):
        scene["scene"].frame_set(frame)  # the frame-change handler runs
        assert np.allclose(light(), _toward(sun), atol=1e-6), frame
    assert scene["mat"].node_tree.animation_data is None  # no driver on the material


def test_panel_settings_apply_and_update_the_shadow(scene):
    sun = scenes.sun()
    mat = scene["mat"]
    s = mat.parallax
    s.shadow, s.shadow_steps, s.shadow_softness, s.shadow_light = "SOFT", 6, 9.0, sun
    assert panels.reads_per_point(s) == 33 + 6  # pom 32 and the shadow's reads
    with override(scene):
        assert bpy.ops.parallax.apply() == {"FINISHED"}
    got = api.settings(mat)
    assert (got["shadow"], got["shadow_steps"], got["shadow_softness"], got["light"]) == ("SOFT", 6, 9.0, "Sun")
    assert not properties.pending_changes(mat)
    s.shadow_softness = 4.0
    assert properties.pending_changes(mat) is True
    s.shadow = "NONE"
    with override(scene):
        assert bpy.ops.parallax.update() == {"FINISHED"}
    assert api.settings(mat)["shadow"] is None and not properties.pending_changes(mat)
    assert "Parallax Shadow" not in mat.node_tree.nodes
    s.shadow = "SOFT"
    with override(scene):
        layout = draw(panels.PARALLAX_PT_material, bpy.context)
    assert_bound(layout)
    assert {"shadow", "shadow_steps", "shadow_softness", "shadow_light"} <= {name for _, name in layout.props()}
