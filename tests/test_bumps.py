"""Bump triplication: a Bump whose Height depends on the traced UV is reported by settings() (and the
batch report), and fix_bumps() replaces it by the group's Normal output; remove() restores the
snapshot; a Bump of another map is refused."""

import bpy
import numpy as np
import pytest

from parallax_addon import api, scenes


def _material(bump_image=None):
    mat = bpy.data.materials.new("Bumped")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    height = scenes.float_image("height", np.random.default_rng(9).random((16, 16)))
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name, tex.image = "Height Texture", bump_image or height
    bump = nt.nodes.new("ShaderNodeBump")
    bump.name = "Bump"
    nt.links.new(tex.outputs["Color"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], nt.nodes["Principled BSDF"].inputs["Normal"])
    plain = nt.nodes.new("ShaderNodeBump")  # reads a procedural texture: no UV, not traced
    plain.name = "Noise Bump"
    nt.links.new(nt.nodes.new("ShaderNodeTexNoise").outputs[0], plain.inputs["Height"])
    nt.links.new(plain.outputs["Normal"], nt.nodes["Principled BSDF"].inputs["Coat Normal"])
    scenes.plane().data.materials.append(mat)
    return mat, height


@pytest.mark.parametrize("rays", ["ALL", "CAMERA"])
def test_detected_fixed_and_restored(fresh, rays):
    mat, height = _material()
    before = api.snapshot(mat)
    node = api.apply(mat, height=height, method="pom", layers=8, scale=0.05, rays=rays)
    assert api.settings(mat)["traced_bumps"] == ["Bump"]
    assert api.fix_bumps(mat) == ["Bump"]
    nt = mat.node_tree
    assert nt.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node == node
    assert nt.nodes["Principled BSDF"].inputs["Coat Normal"].links[0].from_node.name == "Noise Bump"
    assert api.settings(mat)["traced_bumps"] == [] and api.settings(mat)["shading_normal"]
    with pytest.raises(api.ParallaxError, match="no Bump"):
        api.fix_bumps(mat)
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_a_bump_of_another_map_is_refused(fresh):
    other = scenes.float_image("detail", np.random.default_rng(10).random((16, 16)))
    mat, height = _material(bump_image=other)
    api.apply(mat, height=height, method="pom", layers=8, scale=0.05)
    assert api.settings(mat)["traced_bumps"] == ["Bump"]  # it reads the traced UV all the same
    snap = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="'Bump'.*another height"):
        api.fix_bumps(mat)
    assert api.snapshot(mat) == snap
