"""The distance switch (lod_distance): a hard switch, so every pixel is exactly the traced surface or
exactly the flat one, traced nearer than the threshold, flat beyond it, and at the threshold the flat
surface is within the pixel budget of the relief.

What it checks (the manual's test page is generated from these docstrings):

The distance switch (above) and its threshold formula (it halves with the resolution).
"""

import math

import bpy
import numpy as np
import pytest
from harness import uv_material

from parallax_addon import api, render, scenes
from parallax_addon.api import lod

BUDGET = 0.5
DEPTH = 0.04  # metres (World units)


def _floor():
    scene = scenes.reset()
    render.configure(scene, resolution=(64, 64))
    floor = scenes.plane("Floor", size=40.0, uv_corners=[(0, 0), (20, 0), (20, 20), (0, 20)])
    scenes.camera(elevation=15, azimuth=10, distance=6.0, lens=35)
    mat = uv_material("Floor", floor)
    rng = np.random.default_rng(6)
    height = scenes.float_image("height", 0.5 + 0.5 * np.sin(np.arange(64)[None, :] / 3.0) * rng.random((64, 1)))
    api.apply(mat, height=height, method="pom", layers=8, units="WORLD", scale=DEPTH)
    return scene, mat


def _distance(scene, mat):
    """Each pixel's distance to the camera, as Camera Data > View Distance gives it."""
    probe = mat.copy()
    nt = probe.node_tree
    emit = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeEmission")
    nt.links.new(nt.nodes.new("ShaderNodeCameraData").outputs["View Distance"], emit.inputs["Color"])
    obj = bpy.data.objects["Floor"]
    obj.data.materials[0] = probe
    try:
        return render.render_array(scene)[0][..., 0]
    finally:
        obj.data.materials[0] = mat


def test_threshold_from_the_camera_and_resolution(fresh):
    scene, mat = _floor()
    cam = scene.camera
    f = 0.5 * 64 / math.tan(0.5 * cam.data.angle)
    assert lod.focal_pixels(scene, cam) == pytest.approx(f)
    assert api.lod_distance(mat, BUDGET) == pytest.approx(DEPTH * f / BUDGET)
    scene.render.resolution_percentage = 50  # half the pixels: the relief fades out twice as near
    assert api.lod_distance(mat, BUDGET) == pytest.approx(DEPTH * f / BUDGET / 2)
    api.update(mat, units="UV", scale=0.01)
    with pytest.raises(api.ParallaxError, match="UV units"):
        api.lod_distance(mat)
    with pytest.raises(api.ParallaxError, match="lod_distance"):
        api.update(mat, lod_distance=-1.0)


def test_hard_switch_at_the_threshold_within_budget(fresh):
    scene, mat = _floor()
    node = api.parallax_node(mat)
    traced = render.render_array(scene)[0][..., :2]
    node.inputs["Parallax"].default_value = 0.0
    flat = render.render_array(scene)[0][..., :2]
    node.inputs["Parallax"].default_value = 1.0
    dist = _distance(scene, mat)
    threshold = api.lod_distance(mat, BUDGET)
    covered = dist > 0
    assert dist[covered].min() < 0.7 * threshold and dist[covered].max() > 1.5 * threshold, "straddle it"
    api.update(mat, lod_distance=threshold)
    assert api.settings(mat)["lod_distance"] == pytest.approx(threshold)
    got = render.render_array(scene)[0][..., :2]
    is_traced = (got == traced).all(axis=-1)
    is_flat = (got == flat).all(axis=-1)
    differ = covered & ~(traced == flat).all(axis=-1)
    assert (is_traced | is_flat)[covered].all(), "a pixel mixes the two sides: the switch is not hard"
    assert differ.sum() > 500
    assert is_traced[differ & (dist < threshold * 0.999)].all()
    assert is_flat[differ & (dist > threshold * 1.001)].all()
    # Beyond the threshold the flat surface is within the budget of the relief, on screen: the UV
    # difference mapped back to pixels through the flat UV's screen Jacobian (finite differences).
    jac = np.stack([flat[:-1, 1:] - flat[:-1, :-1], flat[1:, :-1] - flat[:-1, :-1]], axis=-1)  # d uv / d (x, y)
    diff = (traced - flat)[:-1, :-1]
    ok = np.abs(np.linalg.det(jac)) > 1e-12
    shift = np.full(diff.shape[:2], np.inf)
    shift[ok] = np.linalg.norm(np.linalg.solve(jac[ok], diff[ok][..., None])[..., 0], axis=-1)
    shift_px = shift
    far = (dist[:-1, :-1] > threshold) & covered[1:, 1:] & covered[:-1, :-1]
    near_band = far & (dist[:-1, :-1] < 1.3 * threshold)
    assert near_band.sum() > 20
    assert shift_px[far].max() <= BUDGET, shift_px[far].max()
    assert shift_px[covered[:-1, :-1] & (dist[:-1, :-1] < 0.5 * threshold)].max() > BUDGET, "the relief shows near"
    api.update(mat, lod_distance=0)
    assert api.settings(mat)["lod_distance"] is None and "Parallax Flat" not in mat.node_tree.nodes
