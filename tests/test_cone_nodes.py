"""The cone method as node groups: Cycles against numpy (cone_maps.cone_trace over the baked image), both
loops; what apply / update / remove do with the cone image; the settings it refuses.

What it checks (the manual's test page is generated from these docstrings):

The cone method through Cycles against `cone_maps.cone_trace` over the baked image (1, 8, 24 steps, both
loops, steep and smooth maps, 20 and 45 degrees, reference 0.25): p99 at most 1e-4 texel (measured about
8e-6), depth p99 1e-4; 256 steps fit the SVM stack; zone equals unrolled (p99 1e-4 texel, the same flattened
node count, one zone's nodes at any step count); `apply` bakes and wires the cone image and `remove` restores
the material exactly and removes it; `settings()` never bakes, `update` rebakes changed pixels, switching
method removes the unused image; the unsupported settings refused with nothing changed.
"""

import bpy
import numpy as np
import pytest
from harness import RES, Rig, principled_material, smooth_field, steep_field

import node_groups
from node_groups import node_counts
from parallax_addon import api, cone_maps, scenes
from parallax_addon import numpy_parallax as npx

SCALE = 0.06
LOOPS = ("UNROLL", "ZONE") if api.zones_supported() else ("UNROLL",)
CASES = [(n, loop) for n in (1, 8, 24) for loop in LOOPS]


@pytest.fixture(scope="module", params=(20, 45), ids=lambda e: f"elev{e}")
def rig(request):
    r = Rig(elevation=request.param, resolution=48)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {"steep": r.image("steep", steep_field()), "smooth": r.image("smooth", smooth_field())}
    return r


@pytest.mark.parametrize("field", ("steep", "smooth"))
@pytest.mark.parametrize("steps,loop", CASES, ids=[f"{n}-{loop}" for n, loop in CASES])
def test_cone_group_matches_numpy(rig, field, steps, loop):
    image, values = rig.images[field]
    group = api.build_group("cone", steps, image, loop=loop)
    uv, depth = rig.group_output(group, SCALE, reference=0.25)
    c = rig.cover
    expected = rig.trace("cone", npx.HeightField(values), SCALE, layers=steps, reference=0.25)
    stats = npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))
    assert stats["p99"] <= 1e-4, stats
    assert np.percentile(np.abs(depth[c] - expected.depth), 99) <= 1e-4
    assert np.abs(uv[c] - rig.uv[c]).max() > 2.0 / RES, "the trace moved the UVs"


@pytest.mark.parametrize("loop", LOOPS)
def test_256_steps_fit_the_svm_stack(rig, loop):
    """An overflow renders nothing (UV 0): the reader picks its channels with dot products, since a
    Separate XYZ's unused output per step overflowed the stack at 256 steps."""
    image, values = rig.images["smooth"]
    uv, _ = rig.group_output(api.build_group("cone", 256, image, loop=loop), SCALE)
    c = rig.cover
    expected = rig.trace("cone", npx.HeightField(values), SCALE, layers=256)
    assert npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))["p99"] <= 1e-4


@pytest.mark.skipif(len(LOOPS) < 2, reason="shader repeat zones need Blender 5.0")
def test_zone_equals_unrolled_and_stays_one_size(rig):
    image, _ = rig.images["steep"]
    zone, unrolled = (api.build_group("cone", 40, image, loop=loop) for loop in ("ZONE", "UNROLL"))
    assert node_counts(zone)[1] == node_counts(unrolled)[1]  # Cycles unrolls the zone into as many nodes
    assert len(zone.nodes) == len(api.build_group("cone", 2, image, loop="ZONE").nodes)
    (uv_z, d_z), (uv_u, d_u) = rig.group_output(zone, SCALE), rig.group_output(unrolled, SCALE)
    c = rig.cover
    assert npx.error_summary(npx.texel_error(uv_z[c], uv_u[c], (RES, RES)))["p99"] <= 1e-4
    assert np.abs(d_z[c] - d_u[c]).max() <= 1e-5


@pytest.fixture
def material(fresh):
    scenes.plane()
    mat = principled_material("Rough")
    mat["height"] = scenes.float_image("height", np.random.default_rng(2).random((24, 24))).name
    return mat


def _cone_images():
    return [i for i in bpy.data.images if i.get(api.cones.OF_PROP)]


def test_apply_bakes_and_wires_the_cone_image_and_remove_restores_exactly(material):
    height = bpy.data.images[material["height"]]
    before = api.snapshot(material)
    node = api.apply(material, height=height, method="cone", layers=16)
    (cone,) = _cone_images()
    values = scenes.image_channel(height)
    np.testing.assert_array_equal(scenes.image_channel(cone, "G"), cone_maps.bake(values)[1])
    read = [g for g in bpy.data.node_groups if g.get("px_kind") == "cone_reader"]
    assert [n.image for n in read[0].nodes if n.bl_idname == "ShaderNodeTexImage"] == [cone]
    assert node.node_tree.name == "Parallax Cone 16{} (height)".format(" Zone" if len(LOOPS) > 1 else "")
    settings = api.settings(material)
    assert (settings["method"], settings["layers"], settings["refine_steps"]) == ("cone", 16, 0)
    assert api.group_spec(node.node_tree).reads == 16
    api.remove(material)
    assert api.snapshot(material) == before
    assert not _cone_images(), "the cone image nothing reads any more is removed with its groups"
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


def test_reads_never_bake_and_update_rebakes_changed_pixels(material):
    height = bpy.data.images[material["height"]]
    api.apply(material, height=height, method="cone", layers=8)
    (cone,) = _cone_images()
    stamp = cone[api.cones.HASH_PROP]
    flipped = 1.0 - scenes.image_channel(height)
    rgba = np.repeat(flipped[..., None], 4, axis=2)
    rgba[..., 3] = 1.0
    height.pixels.foreach_set(rgba.ravel())
    api.settings(material)  # a read: no bake
    assert cone[api.cones.HASH_PROP] == stamp
    api.update(material, scale=0.02)  # a write: the cone image follows the new pixels
    assert _cone_images() == [cone] and cone[api.cones.HASH_PROP] != stamp
    np.testing.assert_array_equal(scenes.image_channel(cone, "G"), cone_maps.bake(flipped)[1])
    api.update(material, method="pom")  # the cone image goes with the last group that read it
    assert not _cone_images()
    api.update(material, method="cone", layers=12)
    assert len(_cone_images()) == 1 and api.settings(material)["layers"] == 12


@pytest.mark.parametrize(
    "options, words",
    [
        (dict(adaptive=True), "not support adaptive"),
        (dict(units="OBJECT", curvature=True), "not support curvature"),
        (dict(shadow="HARD"), "not support shadow"),
        (dict(refine_steps=4), "refine_steps"),
        (dict(extension="EXTEND"), "REPEAT"),
        (dict(interpolation="Cubic"), "Linear or Closest"),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_unsupported_settings_are_refused_before_anything_changes(material, options, words):
    height = bpy.data.images[material["height"]]
    before, images = api.snapshot(material), len(bpy.data.images)
    with pytest.raises(api.ParallaxError, match=words):
        api.apply(material, height=height, method="cone", layers=8, **options)
    assert api.snapshot(material) == before and len(bpy.data.images) == images


def test_a_node_group_height_is_refused(material):
    group = bpy.data.node_groups.new("Procedural", "ShaderNodeTree")
    group.interface.new_socket("UV", in_out="INPUT", socket_type="NodeSocketVector")
    group.interface.new_socket("Height", in_out="OUTPUT", socket_type="NodeSocketFloat")
    with pytest.raises(api.ParallaxError, match="needs a height image"):
        api.apply(material, height=group, method="cone", layers=8)


def test_a_deleted_cone_image_is_baked_again_on_the_next_write(material):
    height = bpy.data.images[material["height"]]
    node = api.apply(material, height=height, method="cone", layers=8)
    bpy.data.images.remove(_cone_images()[0])
    assert not node_groups.is_intact(node.node_tree)  # its reader reads no image: rebuilt on the next write
    api.settings(material)  # a read: still nothing baked
    assert not _cone_images()
    api.update(material, scale=0.03)
    (cone,) = _cone_images()
    read = [g for g in bpy.data.node_groups if g.get("px_kind") == "cone_reader"]
    assert len(read) == 1 and [n.image for n in read[0].nodes if n.bl_idname == "ShaderNodeTexImage"] == [cone]
