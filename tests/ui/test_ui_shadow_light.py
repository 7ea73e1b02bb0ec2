"""The shadow's Light input follows its Sun through the add-on's handlers: a moved Sun (depsgraph
update) and an animated one (frame change), with no driver and no script in the file."""

import bpy
import numpy as np
from mathutils import Vector

from parallax_addon import api, scenes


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
