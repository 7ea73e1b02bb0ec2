"""The scripting API: apply/remove restore exactly, groups are shared and rebuilt in place, and bad
input raises a clear error and changes nothing.

What it checks (the manual's test page is generated from these docstrings):

Apply/remove restores a serialised snapshot exactly, sharing, in-place rebuilds, bad input refused with
nothing changed, procedural height groups.

A group built with `api.build_group` survives another material's apply, update and remove (calls purge only
the groups they orphaned).
"""

import bpy
import numpy as np
import pytest

import node_groups
from parallax_addon import api, scenes


@pytest.fixture
def material(fresh):
    """A Principled material with an albedo read by implicit UV and a roughness map through Mapping."""
    plane = scenes.plane()
    mat = bpy.data.materials.new("Bricks")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    albedo = nt.nodes.new("ShaderNodeTexImage")
    albedo.name = "Albedo"
    albedo.image = scenes.float_image("albedo", np.random.default_rng(1).random((16, 16)))
    nt.links.new(albedo.outputs[0], bsdf.inputs["Base Color"])
    coords = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    rough = nt.nodes.new("ShaderNodeTexImage")
    rough.image = albedo.image
    nt.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs[0], rough.inputs["Vector"])
    nt.links.new(rough.outputs[0], bsdf.inputs["Roughness"])
    noise = nt.nodes.new("ShaderNodeTexNoise")  # reads Generated coordinates, must stay untouched
    nt.links.new(noise.outputs[0], bsdf.inputs["Metallic"])
    plane.data.materials.append(mat)
    mat["height"] = scenes.float_image("height", np.random.default_rng(2).random((16, 16))).name
    return mat


def _height(mat):
    return bpy.data.images[mat["height"]]


def test_apply_routes_uv_readers_and_remove_restores_exactly(material):
    before = api.snapshot(material)
    node = api.apply(material, height=_height(material), method="pom", layers=16, clip_edges=True)
    targets = {link.to_node.name for link in node.outputs["UV"].links}
    assert targets == {"Albedo", "Mapping"}
    assert not material.node_tree.nodes["Noise Texture"].inputs["Vector"].is_linked
    assert node.outputs["Mask"].links[0].to_node.bl_idname == "ShaderNodeMixShader"
    assert api.snapshot(material) != before
    api.remove(material)
    assert api.snapshot(material) == before
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")], "unused groups are purged"


def test_identical_settings_share_one_group(material):
    other = material.copy()
    a = api.apply(material, height=_height(material), layers=24)
    b = api.apply(other, height=_height(material), layers=24)
    assert a.node_tree == b.node_tree
    assert not [g.name for g in bpy.data.node_groups if g.name[-4:-3] == "." and g.name[-3:].isdigit()]


def test_update_rebuilds_in_place_and_scale_only_sets_a_value(material):
    node = api.apply(material, height=_height(material), layers=8)
    group = node.node_tree
    api.update(material, scale=0.2)
    assert node.node_tree == group and node.inputs["Scale"].default_value == pytest.approx(0.2)
    api.update(material, layers=64)
    assert node.node_tree == group, "a sole user's group is rebuilt in place"
    assert api.group_spec(group).layers == 64 and group.name.startswith("Parallax POM 64")
    assert node.outputs["UV"].is_linked and node.inputs["UV"].is_linked, "links survive the rebuild"
    api.update(material, method="secant")
    assert api.settings(material)["refine_steps"] == api.DEFAULT_REFINE["secant"]


def test_update_of_a_shared_group_leaves_other_materials_alone(material):
    other = material.copy()
    api.apply(material, height=_height(material), layers=8)
    api.apply(other, height=_height(material), layers=8)
    api.update(material, layers=12)
    assert api.settings(other)["layers"] == 8 and api.settings(material)["layers"] == 12


def test_group_records_settings_and_version(material):
    group = api.build_group(method="relief", layers=10, height=_height(material))
    spec = api.group_spec(group)
    assert (spec.method, spec.layers, spec.refine_steps) == ("relief", 10, 6)
    assert node_groups.is_current(group) and group["px_version"] == node_groups.GROUP_VERSION


@pytest.mark.parametrize(
    "bad, words",
    [
        ({"layers": 0}, "layers"),
        ({"layers": 257}, "layers"),
        ({"scale": float("nan")}, "scale"),
        ({"height": None}, "height"),
        ({"uv_map": "Missing"}, "UV map"),
        ({"method": "cone_step"}, "method"),
        ({"channel": "X"}, "channel"),
        ({"adaptive": True, "min_layers": 40, "max_layers": 8}, "min_layers"),
    ],
)
def test_bad_input_raises_and_changes_nothing(material, bad, words):
    before = api.snapshot(material)
    groups = len(bpy.data.node_groups)
    kwargs = {"height": _height(material), **bad}
    with pytest.raises(api.ParallaxError, match=words):
        api.apply(material, **kwargs)
    assert api.snapshot(material) == before
    assert len(bpy.data.node_groups) == groups
    assert "px_state" not in material


def test_mesh_without_uv_map_is_refused(fresh):
    mesh = bpy.data.meshes.new("NoUV")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("NoUV", mesh)
    bpy.context.scene.collection.objects.link(obj)
    mat = bpy.data.materials.new("M")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    mesh.materials.append(mat)
    image = scenes.float_image("h", np.zeros((4, 4)))
    with pytest.raises(api.ParallaxError, match="no UV map"):
        api.apply(mat, height=image)


def test_apply_twice_and_remove_without_apply_are_refused(material):
    api.apply(material, height=_height(material))
    with pytest.raises(api.ParallaxError, match="already has parallax"):
        api.apply(material, height=_height(material))
    api.remove(material)
    with pytest.raises(api.ParallaxError, match="no parallax"):
        api.remove(material)


def test_procedural_height_group(material):
    src = bpy.data.node_groups.new("Waves", "ShaderNodeTree")
    src.interface.new_socket("UV", in_out="INPUT", socket_type="NodeSocketVector")
    src.interface.new_socket("Height", in_out="OUTPUT", socket_type="NodeSocketFloat")
    gi, go = src.nodes.new("NodeGroupInput"), src.nodes.new("NodeGroupOutput")
    wave = src.nodes.new("ShaderNodeTexWave")
    src.links.new(gi.outputs[0], wave.inputs["Vector"])
    src.links.new(wave.outputs["Fac"], go.inputs[0])
    node = api.apply(material, height=src, method="steep", layers=8)
    assert api.group_spec(node.node_tree).height.group == "Waves"


def test_a_built_group_survives_another_materials_remove(material):
    """remove() and update() purge only the groups they orphaned, not one a script built for later."""
    kept = api.build_group(method="relief", layers=12, height=_height(material))
    parts = [n.node_tree.name for n in kept.nodes if n.bl_idname == "ShaderNodeGroup"]
    assert kept.users == 0 and parts
    api.apply(material, height=_height(material), method="pom", layers=8)
    api.update(material, layers=9)
    api.remove(material)
    assert bpy.data.node_groups.get(kept.name) == kept
    assert all(bpy.data.node_groups.get(name) is not None for name in parts)
    assert not [g for g in bpy.data.node_groups if node_groups.is_generated(g) and g.users == 0 and g != kept]
