"""The max-mip method as node groups: Cycles against numpy (max_mip.trace over the same atlas), both
loops; what apply / update / remove do with the atlas; the settings it refuses."""

import bpy
import numpy as np
import pytest
from harness import RES, Rig, principled_material, smooth_field, steep_field

import node_groups
from node_groups import max_mip as mm_nodes
from parallax_addon import api, max_mip, relief_maps, scenes
from parallax_addon import numpy_parallax as npx

SCALE = 0.08
LOOPS = ("UNROLL", "ZONE") if api.zones_supported() else ("UNROLL",)
CASES = [(n, r, loop) for n, r in ((6, 0), (24, 3)) for loop in LOOPS]


@pytest.fixture(scope="module", params=(20, 45), ids=lambda e: f"elev{e}")
def rig(request):
    r = Rig(elevation=request.param, resolution=64)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {
        "steep": r.image("steep", steep_field()),
        "smooth": r.image("smooth", smooth_field()),
        "ridges": r.image("ridges", relief_maps.ridges()[::2, ::2].copy()),  # 128 px thin ridges
    }
    return r


@pytest.mark.parametrize("field", ("steep", "smooth", "ridges"))
@pytest.mark.parametrize("steps,refine,loop", CASES, ids=[f"{n}+{r}-{loop}" for n, r, loop in CASES])
def test_max_mip_group_matches_numpy(rig, field, steps, refine, loop):
    image, values = rig.images[field]
    group = api.build_group("maxmip", steps, image, refine_steps=refine, loop=loop)
    uv, depth = rig.group_output(group, SCALE, reference=0.25)
    c = rig.cover
    heights = npx.HeightField(values)
    expected = rig.trace("maxmip", heights, SCALE, layers=steps, refine_steps=refine, reference=0.25)
    stats = npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))
    assert stats["p99"] <= 1e-3, stats
    assert np.percentile(np.abs(depth[c] - expected.depth), 99) <= 1e-4
    assert np.abs(uv[c] - rig.uv[c]).max() > 2.0 / RES, "the trace moved the UVs"
    info = {}
    max_mip.trace(rig.uv[c], rig.v[c], max_mip.field_of(heights), SCALE, steps, refine, 0.25, info=info)
    if steps >= 24:  # the test exercises the traversal's hits, not only its tail
        assert info["done"].mean() > 0.5, info["done"].mean()


def test_the_baked_atlas_is_the_numpy_bake(rig):
    image, values = rig.images["ridges"]
    group = api.build_group("maxmip", 8, image)
    atlas = node_groups.max_mip_image_of(api.group_spec(group).height)
    assert tuple(atlas.size) == (RES * 3 // 2, RES) and not atlas.use_half_precision
    assert atlas.alpha_mode == "CHANNEL_PACKED"  # EEVEE would premultiply the fourth corner into the others
    px = np.empty(atlas.size[0] * atlas.size[1] * 4, np.float32)
    atlas.pixels.foreach_get(px)
    expected = max_mip.bake(max_mip.depth_of(values))
    np.testing.assert_array_equal(px.reshape(expected.shape), expected)
    assert node_groups.is_intact(group)
    assert api.group_spec(group).reads == 8 + max_mip.tail_reads(3)
    assert node_groups.spec.MAX_MIP_TAIL_LAYERS == max_mip.TAIL_LAYERS
    assert (mm_nodes.TOP_SIZE, np.float32(mm_nodes.MIN_STEP)) == (max_mip.TOP_SIZE, max_mip.MIN_STEP)


@pytest.fixture
def material(fresh):
    scenes.plane()
    mat = principled_material("Rough")
    mat["height"] = scenes.float_image("height", np.random.default_rng(2).random((32, 32))).name
    return mat


def _atlases():
    return [i for i in bpy.data.images if i.get(api.pyramids.OF_PROP)]


def test_apply_bakes_update_rebakes_and_remove_restores_exactly(material):
    height = bpy.data.images[material["height"]]
    before = api.snapshot(material)
    node = api.apply(material, height=height, method="maxmip", layers=16)
    (atlas,) = _atlases()
    settings = api.settings(material)
    assert (settings["method"], settings["layers"], settings["refine_steps"]) == ("maxmip", 16, 3)
    assert node.node_tree.name.startswith("Parallax Max Mip 16 +3")
    stamp = atlas[api.pyramids.HASH_PROP]
    flipped = 1.0 - scenes.image_channel(height)
    rgba = np.repeat(flipped[..., None], 4, axis=2)
    rgba[..., 3] = 1.0
    height.pixels.foreach_set(rgba.ravel())
    api.settings(material)  # a read: no bake
    assert atlas[api.pyramids.HASH_PROP] == stamp
    api.update(material, scale=0.02)  # a write: the atlas follows the new pixels
    assert _atlases() == [atlas] and atlas[api.pyramids.HASH_PROP] != stamp
    api.remove(material)
    assert api.snapshot(material) == before
    assert not _atlases(), "the atlas nothing reads any more is removed with its groups"
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


@pytest.mark.parametrize(
    "options,message",
    [
        ({"adaptive": True}, "does not support adaptive"),
        ({"curvature": True, "units": "OBJECT"}, "does not support curvature"),
        ({"extension": "EXTEND"}, "needs extension 'REPEAT'"),
        ({"interpolation": "Closest"}, "solves the bilinear patches of Linear"),
    ],
)
def test_settings_it_cannot_combine_are_refused(material, options, message):
    height = bpy.data.images[material["height"]]
    with pytest.raises(api.ParallaxError, match=message):
        api.build_group("maxmip", 16, height, **options)


def test_a_map_that_is_not_a_power_of_two_is_refused(fresh):
    image = scenes.float_image("odd", np.random.default_rng(3).random((24, 32)))
    with pytest.raises(api.ParallaxError, match=r"power-of-two height image.*the height \(24 px\)"):
        api.build_group("maxmip", 16, image)
    assert not _atlases()


def test_switching_from_the_cone_method_to_max_mip_and_back_purges_each_image(material):
    """update() from cone to maxmip to pom: each switch removes the baked image only the old group read
    (the purge once touched the cone image it had just removed: ReferenceError)."""
    height = bpy.data.images[material["height"]]
    before = api.snapshot(material)
    api.apply(material, height=height, method="cone", layers=12)
    cones = [i for i in bpy.data.images if i.get(api.cones.OF_PROP)]
    assert len(cones) == 1
    api.update(material, method="maxmip", layers=8)
    assert not [i for i in bpy.data.images if i.get(api.cones.OF_PROP)] and len(_atlases()) == 1
    api.update(material, method="cone", layers=12)
    assert not _atlases() and len([i for i in bpy.data.images if i.get(api.cones.OF_PROP)]) == 1
    api.update(material, method="pom", layers=16)
    assert not _atlases() and not [i for i in bpy.data.images if i.get(api.cones.OF_PROP)]
    api.remove(material)
    assert api.snapshot(material) == before


def test_the_options_that_combine_with_it_round_trip(material):
    """Shading normal, hard shadow, clip, rays, object units, a reference plane and a distance band all
    build with max-mip; settings() reads them back and remove() restores the material exactly."""
    height = bpy.data.images[material["height"]]
    scenes.sun(elevation=30, azimuth=40, energy=1.0)
    scenes.camera(elevation=30)
    before = api.snapshot(material)
    options = dict(shading_normal=True, shadow="HARD", clip_edges=True, rays="CAMERA", units="OBJECT")
    api.apply(material, height=height, method="maxmip", layers=12, scale=0.05, reference=0.5, **options)
    got = api.settings(material)
    assert {k: got[k] for k in options} == options and (got["method"], got["reference"]) == ("maxmip", 0.5)
    spec = api.group_spec(api.parallax_node(material).node_tree)
    assert spec.reads == 12 + 8 + 4 + 8, "traversal and tail, the normal's 4 reads, the shadow's 8 steps"
    api.update(material, lod_distance=20.0, band={"distance": 5.0, "side": "far", "method": "maxmip", "layers": 4})
    assert api.settings(material)["band"]["method"] == "maxmip" and len(_atlases()) == 1
    api.remove(material)
    assert api.snapshot(material) == before and not _atlases()
