"""Real files break things demo scenes never show: linked and override materials, renamed and colliding
images, numbers of other types, hand edits of the generated nodes, textures inside user groups. Each
case is built here as a user's file would have it.

What it checks (the manual's test page is generated from these docstrings):

Linked and override materials refused with nothing changed; renamed height images (update, true displacement,
a scale change with it on); an appended material with a colliding image name; image copies; integral numbers
of any type; bad numbers refused before anything is built (`apply` and `build_group` alike); float32 range; a
renamed Parallax node; deleted internal and parallax groups; textures inside user groups reported; the height
detection rule; `apply_or_update` idempotent.
"""

import blendfiles
import bpy
import numpy as np
import pytest

from parallax_addon import api, scenes


@pytest.fixture
def plane(fresh):
    return scenes.plane()


def _generated():
    return sorted(g.name for g in bpy.data.node_groups if g.get("px_kind"))


def _sampler_images(group):
    """The images the group's height reads actually sample (the pointers, whatever the names say)."""
    found, todo, seen = set(), [group], set()
    while todo:
        tree = todo.pop()
        if tree.name_full in seen:
            continue
        seen.add(tree.name_full)
        for node in tree.nodes:
            if node.bl_idname == "ShaderNodeTexImage":
                found.add(node.image)
            elif node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
                todo.append(node.node_tree)
    return found


# --------------------------------------------------------------------------------------------------
# Linked and override materials


def _library(tmp_path):
    """lib.blend: a material 'LibMat' with an unlinked height image, on a plane."""
    scenes.reset()
    obj = scenes.plane("LibPlane")
    blendfiles.with_unlinked_height("LibMat", blendfiles.height_image(tmp_path, "lib_h", blendfiles.field(1)), obj)
    return blendfiles.save(tmp_path / "lib.blend")


@pytest.mark.smoke
def test_linked_material_is_refused_and_nothing_changes(tmp_path):
    lib = _library(tmp_path)
    scenes.reset()
    obj = scenes.plane()
    with bpy.data.libraries.load(lib, link=True) as (src, dst):
        dst.materials = ["LibMat"]
    mat = dst.materials[0]
    obj.data.materials.append(mat)
    height = bpy.data.images["lib_h"]
    before, groups = api.snapshot(mat), _generated()
    with pytest.raises(api.ParallaxError, match="linked from .*make it local"):
        api.apply(mat, height=height)
    with pytest.raises(api.ParallaxError, match="linked"):
        api.apply_or_update(mat, height=height)
    assert api.snapshot(mat) == before and _generated() == groups and not api.has_record(mat)
    for call in (api.update, api.remove, api.use_true_displacement):
        with pytest.raises(api.ParallaxError):  # a clear error, never a raw AttributeError
            call(mat)
    mat.make_local()  # the fix the message names
    local = bpy.data.materials["LibMat", None]
    assert api.apply_or_update(local, height=height)[0] == "applied"


def test_library_override_is_refused(tmp_path):
    lib = _library(tmp_path)
    scenes.reset()
    with bpy.data.libraries.load(lib, link=True) as (src, dst):
        dst.materials = ["LibMat"]
    override = dst.materials[0].override_create(remap_local_usages=True)
    assert override is not None and override.override_library is not None
    with pytest.raises(api.ParallaxError, match="library override"):
        api.apply(override, height=bpy.data.images["lib_h"])
    assert not api.has_record(override)


# --------------------------------------------------------------------------------------------------
# Images by datablock, not by name


@pytest.mark.smoke
def test_renamed_height_image_keeps_update_and_true_displacement_working(plane, tmp_path):
    image = blendfiles.height_image(tmp_path, "h", blendfiles.field(2))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=8, units="OBJECT", scale=0.05)
    image.name = "renamed"
    api.update(mat, layers=12)
    assert api.settings(mat)["layers"] == 12 and api.settings(mat)["height"]["image"] == "renamed"
    api.use_true_displacement(mat, True)
    api.update(mat, scale=0.07)  # switches the Displacement path off and on again
    s = api.settings(mat)
    assert s["true_displacement"] and s["scale"] == pytest.approx(0.07)
    disp = mat.node_tree.nodes["Parallax Displacement"]
    assert disp.inputs["Scale"].default_value == pytest.approx(0.07)
    assert mat.node_tree.nodes["Material Output"].inputs["Displacement"].links[0].from_node == disp
    assert _sampler_images(api.parallax_node(mat).node_tree) == {image}


@pytest.mark.smoke
def test_appended_material_with_a_colliding_image_name_never_shares_a_group(tmp_path):
    # library: its own image "h" and a material with parallax reading it
    scenes.reset()
    obj = scenes.plane("LibPlane")
    (tmp_path / "lib").mkdir()
    lib_image = blendfiles.height_image(tmp_path / "lib", "h", blendfiles.field(3))
    lib_mat = blendfiles.with_unlinked_height("Appended", lib_image, obj)
    api.apply(lib_mat, height=lib_image, layers=8)
    lib = blendfiles.save(tmp_path / "lib.blend")
    # the user's file: another image also named "h", with other pixels
    scenes.reset()
    obj = scenes.plane()
    own = blendfiles.height_image(tmp_path, "h", blendfiles.field(4))
    mine = blendfiles.with_unlinked_height("Mine", own, obj)
    with bpy.data.libraries.load(lib, link=False) as (src, dst):
        dst.materials = ["Appended"]
    appended = dst.materials[0]
    assert sorted(i.name for i in bpy.data.images if i.name.startswith("h")) == ["h", "h.001"]
    node = api.apply(mine, height=own, layers=8)
    theirs = api.parallax_node(appended).node_tree
    assert node.node_tree != theirs
    assert _sampler_images(node.node_tree) == {own}
    assert _sampler_images(theirs) == {bpy.data.images["h.001"]}
    assert api.settings(appended)["height"]["image"] == "h.001"
    assert api.settings(mine)["height"]["image"] == "h"


# --------------------------------------------------------------------------------------------------
# Numbers of any type, validation before building


@pytest.mark.parametrize("layers", [17.0, np.float64(17.0), np.int64(17), np.int32(17)])
def test_integral_numbers_of_any_type_are_accepted(plane, layers):
    image = scenes.float_image("h", blendfiles.field(5))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=layers, adaptive=False)
    assert api.settings(mat)["layers"] == 17 and isinstance(api.settings(mat)["layers"], int)
    api.update(mat, max_layers=np.int64(24), min_layers=8.0, adaptive=True)
    assert (api.settings(mat)["min_layers"], api.settings(mat)["max_layers"]) == (8, 24)
    assert not [g for g in bpy.data.node_groups if g.get("px_kind") and g.users == 0]


@pytest.mark.parametrize(
    "bad, words",
    [
        ({"layers": 17.5}, "whole number"),
        ({"layers": np.float64("nan")}, "whole number"),
        ({"layers": True}, "whole number"),
        ({"refine_steps": "3", "method": "relief"}, "whole number"),
        ({"scale": float("nan")}, "finite"),
        ({"scale": -0.1}, "negative"),
        ({"scale": 1e39}, "32-bit float"),
        ({"midlevel": 1e39, "units": "OBJECT"}, "32-bit float"),
    ],
)
def test_bad_numbers_are_refused_before_anything_is_built(plane, bad, words):
    image = scenes.float_image("h", blendfiles.field(6))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    before, groups = api.snapshot(mat), len(bpy.data.node_groups)
    with pytest.raises(api.ParallaxError, match=words):
        api.apply(mat, height=image, **bad)
    if "midlevel" not in bad:
        with pytest.raises(api.ParallaxError, match=words):
            api.build_group(height=image, **bad)  # build_group agrees with apply
    assert api.snapshot(mat) == before and len(bpy.data.node_groups) == groups


def test_scale_above_float32_is_refused_by_update(plane):
    image = scenes.float_image("h", blendfiles.field(6))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=4)
    with pytest.raises(api.ParallaxError, match="32-bit float"):
        api.update(mat, scale=3.5e38)
    assert api.settings(mat)["scale"] == pytest.approx(0.05)


# --------------------------------------------------------------------------------------------------
# Hand edits


def test_renamed_parallax_node_is_still_found_and_removed(plane):
    image = scenes.float_image("h", blendfiles.field(7))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    before = api.snapshot(mat)
    node = api.apply(mat, height=image, layers=4)
    node.name = "My relief"
    assert api.parallax_node(mat) == node
    api.update(mat, layers=6)
    assert api.settings(mat)["layers"] == 6
    api.remove(mat)
    assert "My relief" not in mat.node_tree.nodes
    assert api.snapshot(mat) == before and _generated() == []


def test_a_deleted_internal_group_is_rebuilt(plane):
    image = scenes.float_image("h", blendfiles.field(8))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    node = api.apply(mat, height=image, layers=20)
    sampler = next(g for g in bpy.data.node_groups if g.name.startswith(".PX Height"))
    bpy.data.node_groups.remove(sampler)
    empty = [
        g.name
        for g in bpy.data.node_groups
        if any(n.bl_idname == "ShaderNodeGroup" and n.node_tree is None for n in g.nodes)
    ]
    assert empty, "deleting it leaves empty group nodes"
    api.update(mat, scale=0.06)
    assert all(
        n.node_tree is not None for g in bpy.data.node_groups for n in g.nodes if n.bl_idname == "ShaderNodeGroup"
    )
    assert _sampler_images(node.node_tree) == {image}
    # a second material asking for the same settings gets the repaired group, not a broken one
    bpy.data.node_groups.remove(next(g for g in bpy.data.node_groups if g.name.startswith(".PX Height")))
    other = blendfiles.with_unlinked_height("Other", image, plane)
    assert _sampler_images(api.apply(other, height=image, layers=20).node_tree) == {image}


def test_a_deleted_parallax_group_is_refused_clearly(plane):
    image = scenes.float_image("h", blendfiles.field(8))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    node = api.apply(mat, height=image, layers=4)
    bpy.data.node_groups.remove(node.node_tree)
    with pytest.raises(api.ParallaxError, match="deleted or replaced; run api.remove"):
        api.update(mat, layers=8)
    api.remove(mat)
    assert not api.has_record(mat)


# --------------------------------------------------------------------------------------------------
# Textures inside the user's node groups


def test_textures_inside_a_user_group_are_reported(plane):
    image = scenes.float_image("h", blendfiles.field(9))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    group = bpy.data.node_groups.new("Dirt", "ShaderNodeTree")
    group.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    tex = group.nodes.new("ShaderNodeTexImage")
    tex.name = "Dirt Map"
    tex.image = blendfiles.colour_image("dirt")
    out = group.nodes.new("NodeGroupOutput")
    group.links.new(tex.outputs[0], out.inputs[0])
    user = mat.node_tree.nodes.new("ShaderNodeGroup")
    user.node_tree = group
    before = api.snapshot(group)
    api.apply(mat, height=image, layers=4)
    assert api.settings(mat)["unrouted"] == ["Dirt/Dirt Map"]
    assert api.snapshot(group) == before, "the user's group (maybe shared) is not edited"


# --------------------------------------------------------------------------------------------------
# Height detection and idempotent set-up


def test_find_height_follows_the_documented_rule(plane, tmp_path):
    h1 = blendfiles.height_image(tmp_path, "h1", blendfiles.field(10))
    h2 = blendfiles.height_image(tmp_path, "h2", blendfiles.field(11))
    shown = blendfiles.with_displacement("Disp", h1, plane)
    extra = shown.node_tree.nodes.new("ShaderNodeTexImage")
    extra.image = h2  # a Non-Color texture too, but the Displacement node wins
    found = api.find_height(shown)
    assert (found.how, found.height.image, found.settings) == ("displacement", h1, {"from_displacement": True})

    single = blendfiles.with_unlinked_height("Single", h1)
    found = api.find_height(single)
    assert found.how == "image" and found.height.image == h1 and found.candidates == ["h1"]

    normal = blendfiles.with_unlinked_height("Normal", h1)  # a Non-Color normal map feeds a colour input
    nt = normal.node_tree
    nmap, ntex = nt.nodes.new("ShaderNodeNormalMap"), nt.nodes.new("ShaderNodeTexImage")
    ntex.image = h2
    nt.links.new(ntex.outputs["Color"], nmap.inputs["Color"])
    assert api.find_height(normal).height.image == h1
    again = normal.node_tree.nodes.new("ShaderNodeTexImage")  # the normal map's image, unlinked here
    again.image = h2
    assert api.find_height(normal).candidates == ["h1"], "an image a colour input uses is never a height"

    twice = blendfiles.with_unlinked_height("Twice", h1)  # one image in two nodes is one candidate
    bump = twice.node_tree.nodes.new("ShaderNodeBump")
    second = twice.node_tree.nodes.new("ShaderNodeTexImage")
    second.image = h1
    twice.node_tree.links.new(second.outputs["Color"], bump.inputs["Height"])
    found = api.find_height(twice)
    assert found.how == "bump" and found.candidates == ["h1"], "a Bump's image (rule 2), one candidate"

    rough = blendfiles.with_unlinked_height("Rough", h1)  # a Non-Color map into Roughness is no height
    r = rough.node_tree.nodes.new("ShaderNodeTexImage")
    r.image = h2
    rough.node_tree.links.new(r.outputs["Color"], rough.node_tree.nodes["Principled BSDF"].inputs["Roughness"])
    assert api.find_height(rough).candidates == ["h1"]
    named = blendfiles.material("Named")  # unlinked: one named like a height settles it, one like AO is out
    for name in ("wall_ao", "wall_disp", "wall_rough"):
        t = named.node_tree.nodes.new("ShaderNodeTexImage")
        t.image = scenes.float_image(name, blendfiles.field(3))
    assert (api.find_height(named).how, api.find_height(named).height.image.name) == ("image", "wall_disp")

    both = blendfiles.with_unlinked_height("Both", h1)
    both.node_tree.nodes.new("ShaderNodeTexImage").image = h2
    found = api.find_height(both)
    assert found.how == "ambiguous" and found.height is None and "h1" in found.reason and "h2" in found.reason
    assert api.find_height(both, fallback=h2).height == h2, "a fallback among the candidates settles it"
    assert api.find_height(both, fallback=blendfiles.colour_image("x")).how == "ambiguous", "others do not"

    plain = blendfiles.material("Plain")
    assert api.find_height(plain).how == "none" and "no Displacement node" in api.find_height(plain).reason
    assert api.find_height(plain, fallback=h2).how == "fallback"


def test_apply_or_update_is_idempotent(plane):
    image = scenes.float_image("h", blendfiles.field(12))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    assert api.apply_or_update(mat, height=image, layers=8)[0] == "applied"
    groups, snap = _generated(), api.snapshot(mat)
    assert api.apply_or_update(mat, height=image, layers=8) == ("skipped", "parallax already has these settings")
    assert api.apply_or_update(mat, layers=8.0, scale=0.05)[0] == "skipped"
    assert _generated() == groups and api.snapshot(mat) == snap
    status, reason = api.apply_or_update(mat, layers=16, scale=0.1)
    assert status == "updated" and reason == "changed layers, scale"
    assert api.settings(mat)["layers"] == 16


def test_a_copied_image_gets_its_own_group(plane):
    image = scenes.float_image("h", blendfiles.field(13))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=4)
    copy = image.copy()  # carries the original's tag
    copy.pixels.foreach_set(np.zeros(len(copy.pixels), np.float32))
    other = blendfiles.with_unlinked_height("Other", copy, plane)
    node = api.apply(other, height=copy, layers=4)
    assert node.node_tree != api.parallax_node(mat).node_tree
    assert _sampler_images(node.node_tree) == {copy}
    assert _sampler_images(api.parallax_node(mat).node_tree) == {image}
    assert api.settings(mat)["height"]["image"] == "h"


def test_the_original_keeps_its_tag_when_used_after_a_copy(plane):
    image = scenes.float_image("h", blendfiles.field(13))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=4)
    copy = image.copy()
    other = blendfiles.with_unlinked_height("Other", image, plane)
    api.apply(other, height=image, layers=4)  # the original again: shares the first group
    assert api.parallax_node(other).node_tree == api.parallax_node(mat).node_tree
    third = blendfiles.with_unlinked_height("Third", copy, plane)
    assert _sampler_images(api.apply(third, height=copy, layers=4).node_tree) == {copy}
    assert api.settings(mat)["height"]["image"] == "h"


def test_apply_or_update_from_displacement_with_overrides(plane, tmp_path):
    image = blendfiles.height_image(tmp_path, "h", blendfiles.field(14))
    mat = blendfiles.with_displacement("D", image, plane, scale=0.1, midlevel=0.5)
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="midlevel"):  # refused after apply: rolled back
        api.apply_or_update(mat, from_displacement=True, midlevel=float("nan"), scale=0.3)
    assert api.snapshot(mat) == before and not api.has_record(mat) and _generated() == []
    status, reason = api.apply_or_update(mat, from_displacement=True, scale=0.3)
    s = api.settings(mat)
    assert status == "applied" and (s["units"], s["scale"], s["midlevel"]) == ("OBJECT", pytest.approx(0.3), 0.5)


def test_update_with_true_displacement_and_a_deleted_height_is_refused_whole(plane, tmp_path):
    image = blendfiles.height_image(tmp_path, "h", blendfiles.field(15))
    mat = blendfiles.with_unlinked_height("M", image, plane)
    api.apply(mat, height=image, layers=4, units="OBJECT", scale=0.05)
    api.use_true_displacement(mat, True)
    mat.node_tree.nodes.remove(mat.node_tree.nodes["Height"])
    bpy.data.images.remove(image)
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="gone from the file"):
        api.update(mat, scale=0.08)
    assert api.snapshot(mat) == before and api.settings(mat)["true_displacement"]
    assert mat.displacement_method == "DISPLACEMENT"


def test_a_group_whose_height_group_was_deleted_is_refused_and_blocks_nothing_else(plane):
    waves = bpy.data.node_groups.new("Waves", "ShaderNodeTree")
    waves.interface.new_socket("UV", in_out="INPUT", socket_type="NodeSocketVector")
    waves.interface.new_socket("Height", in_out="OUTPUT", socket_type="NodeSocketFloat")
    wave, out = waves.nodes.new("ShaderNodeTexWave"), waves.nodes.new("NodeGroupOutput")
    waves.links.new(wave.outputs["Fac"], out.inputs[0])
    mat = blendfiles.material("Procedural", plane)
    api.apply(mat, height=waves, method="steep", layers=4)
    bpy.data.node_groups.remove(waves)
    with pytest.raises(api.ParallaxError, match="'Waves' of 'Procedural' is gone"):
        api.update(mat, scale=0.1)
    assert api.settings(mat)["height"]["group"] == "Waves", "reads still work"
    image = scenes.float_image("h", blendfiles.field(16))
    other = blendfiles.with_unlinked_height("Other", image, plane)
    assert api.apply_or_update(other, height=image, layers=4)[0] == "applied"


def _untag(image):
    """Make the file look as if saved before images were tagged: no tag, groups record the name only."""
    import json

    del image["px_image_uid"]
    for group in bpy.data.node_groups:
        if "px_settings" in group:
            settings = json.loads(group["px_settings"])
            (settings.get("height") or settings).pop("image_uid", None)
            group["px_settings"] = json.dumps(settings, sort_keys=True)


def test_an_appended_material_from_an_older_file_keeps_reading_its_own_image(tmp_path):
    (tmp_path / "lib").mkdir()
    scenes.reset()
    lib_image = blendfiles.height_image(tmp_path / "lib", "h", blendfiles.field(17))
    lib_mat = blendfiles.with_unlinked_height("Appended", lib_image, scenes.plane("LibPlane"))
    api.apply(lib_mat, height=lib_image, layers=8, units="OBJECT", scale=0.05)
    _untag(lib_image)
    lib = blendfiles.save(tmp_path / "lib.blend")
    scenes.reset()
    obj = scenes.plane()
    own = blendfiles.height_image(tmp_path, "h", blendfiles.field(18))
    mine = blendfiles.with_unlinked_height("Mine", own, obj)
    with bpy.data.libraries.load(lib, link=False) as (src, dst):
        dst.materials = ["Appended"]
    appended = dst.materials[0]
    obj.data.materials.append(appended)
    theirs = bpy.data.images["h.001"]
    assert api.settings(appended)["height"]["image"] == "h.001", "the image it samples, not the recorded name"
    assert _sampler_images(api.apply(mine, height=own, layers=8).node_tree) == {own}
    api.update(appended, layers=12)
    assert _sampler_images(api.parallax_node(appended).node_tree) == {theirs}
    api.use_true_displacement(appended, True)
    disp_tex = [n for n in appended.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage" and "Displacement" in n.name]
    assert [n.image for n in disp_tex] == [theirs]
    assert _sampler_images(api.parallax_node(mine).node_tree) == {own}
