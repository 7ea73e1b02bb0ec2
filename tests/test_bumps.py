"""Bump triplication: a Bump whose Height depends on the traced UV is reported by settings() (and the
batch report), and fix_bumps() replaces it by the group's Normal output; remove() restores the
snapshot; a Bump of another map is refused. apply's default (bumps="REPLACE") takes a Bump of the
height out of the shading by itself: the group's Normal in its place, or the normal map it was layered
on; bumps="KEEP" leaves it (the fix_bumps path)."""

import contextlib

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
    node = api.apply(mat, height=height, method="pom", layers=8, scale=0.05, rays=rays, bumps="KEEP")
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


@pytest.mark.parametrize("layered", [False, True])
def test_apply_replaces_a_bump_of_the_height(fresh, layered):
    """Default bumps="REPLACE": what read the Bump reads the relief's normal (the group's Normal output,
    shading_normal turned on), or, for a Bump layered on a normal map, that normal map; the Bump of
    another source stays; remove() restores the snapshot; shading_normal=False is refused with the fix."""
    mat, height = _material()
    nt = mat.node_tree
    if layered:
        normal_map = nt.nodes.new("ShaderNodeNormalMap")
        normal_map.name = "Normal Map"
        nt.links.new(normal_map.outputs["Normal"], nt.nodes["Bump"].inputs["Normal"])
    before = api.snapshot(mat)
    snap = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="bumps='KEEP'") if not layered else contextlib.nullcontext():
        api.apply(mat, height=height, method="pom", layers=8, scale=0.05, shading_normal=False)
        api.remove(mat)
    assert api.snapshot(mat) == snap
    node = api.apply(mat, height=height, method="pom", layers=8, scale=0.05)
    s = api.settings(mat)
    assert s["replaced_bumps"] == ["Bump"] and s["traced_bumps"] == []
    source = nt.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node
    assert source == (nt.nodes["Normal Map"] if layered else node)
    assert s["shading_normal"] is (not layered)
    assert nt.nodes["Principled BSDF"].inputs["Coat Normal"].links[0].from_node.name == "Noise Bump"
    if not layered:  # turning the Normal output off gives the Bump back
        api.update(mat, shading_normal=False)
        assert nt.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node.name == "Bump"
        assert api.settings(mat)["replaced_bumps"] == []
    api.remove(mat)
    assert api.snapshot(mat) == before
