"""api.optimize on a scene with two materials at different distances: the near one gets the cheapest
settings that meet the budget (fewer reads than it had), the far one is switched flat (it never shows
at a size that matters), apply=False changes nothing."""

import bpy
import numpy as np
import pytest
from harness import uv_material

from parallax_addon import api, render, scenes
from parallax_addon.api import prediction

BUDGET = 0.5


def _scene():
    scene = scenes.reset()
    render.configure(scene, resolution=(128, 128))
    scenes.camera(elevation=35, azimuth=0, distance=3.0, lens=50)
    near = scenes.plane("Near", size=2.0)
    far = scenes.plane("Far", size=20.0, location=(0.0, 55.0, -20.0))
    y, x = (np.mgrid[0:256, 0:256] + 0.5) / 256  # 256 texels over the 2 m plane: the walls shift by several
    walls = ((x * 4) % 1.0 > 0.2) & ((y * 4) % 1.0 > 0.2)  # raised squares: one read is not enough
    height = scenes.float_image("height", np.where(walls, 0.9, 0.15))
    mats = {}
    for obj in (near, far):
        mat = bpy.data.materials.new(obj.name)
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
        tex.image = height
        mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
        obj.data.materials.append(mat)
        api.apply(mat, height=height, method="pom", layers=64, units="WORLD", scale=0.04)
        mats[obj.name] = mat
    return scene, mats


def test_optimize_two_materials_at_two_distances(fresh):
    scene, mats = _scene()
    before = {name: api.snapshot(m) for name, m in mats.items()}
    dry = api.optimize(scene, budget_texels=BUDGET, apply=False)
    assert {name: api.snapshot(m) for name, m in mats.items()} == before, "apply=False changes nothing"
    reports = {r["material"]: r for r in api.optimize(scene, budget_texels=BUDGET)}
    assert reports == {r["material"]: r for r in dry}
    near, far = reports["Near"], reports["Far"]
    threshold = api.lod_distance(mats["Near"], 0.5, scene)
    assert not near["parallax_off"] and near["lod_distance"] == pytest.approx(threshold)
    assert near["p95"] <= BUDGET and near["reads_after"] < near["reads_before"] == 65
    got = api.settings(mats["Near"])
    assert near["after"]["method"] in ("pom", "secant")
    assert (got["method"], got["layers"]) == (near["after"]["method"], near["after"]["layers"])
    cameras = [o for o in scene.objects if o.type == "CAMERA"]
    assert api.predict_error(mats["Near"], cameras, scene).p95 <= BUDGET
    if near["after"]["layers"] > 1:  # the fewest: one layer fewer misses
        api.update(mats["Near"], layers=near["after"]["layers"] - 1)
        assert api.predict_error(mats["Near"], cameras, scene).p95 > BUDGET
    assert far["parallax_off"] and far["reads_after"] == 0 and far["reads_saved"] == 65
    assert api.settings(mats["Far"])["lod_distance"] < 1e-3
    with pytest.raises(api.ParallaxError, match="budget_texels"):
        api.optimize(scene, budget_texels=0)


def test_the_far_material_renders_flat(fresh):
    scene, mats = _scene()
    bpy.data.objects["Near"].hide_render = True
    node = api.parallax_node(mats["Far"])
    traced = render.render_array(scene)[0]
    node.inputs["Parallax"].default_value = 0.0
    flat = render.render_array(scene)[0]
    node.inputs["Parallax"].default_value = 1.0
    assert (flat[..., 3] > 0).sum() > 100, "the far plane is in the frame"
    api.optimize(scene, budget_texels=BUDGET)
    np.testing.assert_array_equal(render.render_array(scene)[0], flat)
    assert np.abs(traced - flat).max() < 0.05, "and flat was already within the budget there"


def _long_floor():
    """A floor from 2 m to about 26 m ahead of a camera 1.7 m up, one material (UV emission), POM 64."""
    scene = scenes.reset()
    render.configure(scene, resolution=(96, 96))
    floor = scenes.plane("Floor", size=24.0, location=(0.0, 14.0, 0.0), uv_corners=[(0, 0), (6, 0), (6, 6), (0, 6)])
    cam = scenes.camera(elevation=8.0, azimuth=0.0, distance=12.0, target=(0.0, 10.0, 0.0), lens=35)
    cam.data.clip_end = 200
    mat = uv_material("Floor", floor)
    y, x = (np.mgrid[0:128, 0:128] + 0.5) / 128
    walls = ((x * 4) % 1.0 > 0.2) & ((y * 4) % 1.0 > 0.2)
    height = scenes.float_image("height", np.where(walls, 0.9, 0.15))
    api.apply(mat, height=height, method="pom", layers=64, units="WORLD", scale=0.04)
    return scene, mat


def test_optimize_gives_far_points_a_cheaper_band(fresh):
    """The far part of one material gets a cheaper config than the near part, behind a hard switch:
    each pixel renders exactly as its band's config alone renders it; the prediction says both meet
    the budget and the time saved is predicted in seconds."""
    from test_lod import _distance

    scene, mat = _long_floor()
    (report,) = api.optimize(scene, budget_texels=BUDGET)
    band, lod = report["band"], report["lod_distance"]
    assert band is not None and 0 < band["distance"] < lod
    assert report["band_reads"] < report["reads_after"] < report["reads_before"]
    got = api.settings(mat)
    assert got["band"] == band and got["lod_distance"] == pytest.approx(lod)
    assert report["p95"] <= BUDGET and report["band_p95"] <= BUDGET
    cameras = [o for o in scene.objects if o.type == "CAMERA"]
    s, height = prediction.applied(mat)
    s.method, s.layers, s.refine_steps = band["method"], band["layers"], band["refine_steps"]
    own = (0.0, band["distance"]) if band["side"] == "near" else (band["distance"], lod)
    assert prediction.predict(mat, s, height, cameras, scene, within=own).p95 <= BUDGET
    assert report["seconds_saved"] > 0
    banded = render.render_array(scene)[0][..., :2]
    api.update(mat, band=None, lod_distance=0)
    dist = _distance(scene, mat)  # without the twins: their Emission nodes would take the probe's link
    near = render.render_array(scene)[0][..., :2]
    api.update(mat, **{k: band[k] for k in ("method", "layers", "refine_steps")})
    far = render.render_array(scene)[0][..., :2]
    covered = dist > 0
    differ = covered & ~(near == far).all(axis=-1)
    sides = (far, near) if band["side"] == "near" else (near, far)
    for lo, hi, want in ((0.0, band["distance"], sides[0]), (band["distance"], lod, sides[1])):
        inside = differ & (dist > lo * 1.001) & (dist < hi * 0.999)
        assert inside.sum() > 10, (lo, hi)
        assert (banded == want).all(axis=-1)[inside].all(), "a pixel is not its band's config"


def test_optimize_counts_the_shadows_reads(fresh):
    """A shadow's steps are reads every candidate keeps: in reads_before and reads_after alike, so the
    saving is the trace's alone."""
    scene, mats = _scene()
    scenes.sun(elevation=30, azimuth=200)
    api.update(mats["Near"], shadow="HARD", shadow_steps=12)
    near = next(r for r in api.optimize(scene, budget_texels=BUDGET, apply=False) if r["material"] == "Near")
    assert near["reads_before"] == 65 + 12, near
    trace = api.build_group(
        method=near["after"]["method"],
        layers=near["after"]["layers"],
        refine_steps=near["after"]["refine_steps"],
        height=bpy.data.images["height"],
    )
    assert near["reads_after"] == api.group_spec(trace).reads + 12


def test_optimize_keeps_a_curved_trace_layered(fresh):
    """With curvature (which needs layers) plain parallax is no candidate, even where one read meets the
    budget: update() would refuse it."""
    render.configure(fresh, resolution=(64, 64))
    scenes.camera(elevation=35, azimuth=0, distance=3.0, lens=50)
    plane = scenes.plane("Near", size=2.0)
    image = scenes.float_image("h", 0.5 + 0.02 * np.random.default_rng(0).random((64, 64)))  # one read does
    mat = bpy.data.materials.new("Curved")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    mat.node_tree.nodes.new("ShaderNodeTexImage").image = image
    plane.data.materials.append(mat)
    api.apply(mat, height=image, method="pom", layers=32, units="WORLD", scale=0.05)
    flat = api.optimize(fresh, budget_texels=BUDGET, apply=False)[0]
    assert flat["after"]["method"] == "parallax", "without curvature one read is the cheapest"
    api.update(mat, curvature=True)
    (report,) = api.optimize(fresh, budget_texels=BUDGET)
    assert report["after"]["method"] in ("pom", "secant") and api.settings(mat)["curvature"]
