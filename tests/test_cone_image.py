"""api.cone_image: the baked (depth, cone) image of a height image is packed float data that survives a
save and reload bit for bit, is reused while the height pixels are unchanged, and is rebaked in place when
they change; bad input is refused before anything is made."""

import bpy
import numpy as np
import pytest

from parallax_addon import api, cone_maps, scenes


def _height(values):
    image = scenes.float_image("height", values)
    mat = bpy.data.materials.new("uses both")  # users, so that both images are saved
    mat.node_tree.nodes.new("ShaderNodeTexImage").image = image
    return image, mat


def test_bake_is_packed_kept_and_rebaked(fresh, tmp_path):
    values = np.random.default_rng(0).uniform(0, 1, (24, 24)).astype(np.float32)
    height, mat = _height(values)
    cone = api.cone_image(height)
    mat.node_tree.nodes.new("ShaderNodeTexImage").image = cone
    depth, ratios = cone_maps.bake(values)
    assert cone.packed_file is not None and cone.is_float and cone.colorspace_settings.name == "Non-Color"
    np.testing.assert_array_equal(scenes.image_channel(cone, "R"), depth)
    np.testing.assert_array_equal(scenes.image_channel(cone, "G"), ratios)

    path = str(tmp_path / "cones.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    height, cone = bpy.data.images["height"], bpy.data.images["height Cone"]
    np.testing.assert_array_equal(scenes.image_channel(cone, "G"), ratios)
    stamp = cone[api.cones.HASH_PROP]
    assert api.cone_image(height) == cone and cone[api.cones.HASH_PROP] == stamp  # unchanged: reused
    assert len(bpy.data.images) == 2

    rgba = np.zeros((24, 24, 4), np.float32)
    rgba[..., 0], rgba[..., 3] = 1.0 - values, 1.0
    height.pixels.foreach_set(rgba.ravel())  # the height map changed: the same image, rebaked
    assert api.cone_image(height) == cone and cone[api.cones.HASH_PROP] != stamp
    np.testing.assert_array_equal(scenes.image_channel(cone, "G"), cone_maps.bake(1.0 - values)[1])
    np.testing.assert_allclose(scenes.image_channel(cone, "R"), values, atol=1e-7)
    assert len(bpy.data.images) == 2
    other = api.cone_image(height, convention="DEPTH")  # other settings: another image
    assert other != cone and len(bpy.data.images) == 3
    np.testing.assert_array_equal(scenes.image_channel(other, "R"), 1.0 - values)


def test_bad_input_is_refused(fresh):
    height, _ = _height(np.zeros((8, 8), np.float32))
    with pytest.raises(api.ParallaxError, match="must be an image"):
        api.cone_image(bpy.data.materials[0])
    with pytest.raises(api.ParallaxError, match="channel='X'"):
        api.cone_image(height, channel="X")
    assert len(bpy.data.images) == 1
