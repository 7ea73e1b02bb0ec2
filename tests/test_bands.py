"""Distance bands (update(band=...)): a cheaper config from a view distance on, up to the distance
switch. Hard switches, so every pixel is exactly one of the three renders: the full config nearer than
the band, the band's config from there to lod_distance (or the other way round: side "near"), flat
beyond; turning them off or remove() restores the material.

What it checks (the manual's test page is generated from these docstrings):

A distance band on each side (far: the cheaper config from its distance to `lod_distance`; near: nearer than
it), every pixel exactly its band's config's own render (full, cheaper or flat), a change of the full config
keeps the band, `band=None` takes its nodes and group out and the material is as it was, bad bands refused
before any change.
"""

import bpy
import numpy as np
import pytest
from test_lod import _distance, _floor

from parallax_addon import api, render, scenes, snapshot


def test_three_bands_each_pixel_exactly_its_config(fresh):
    scene, mat = _floor()
    node = api.parallax_node(mat)
    full = render.render_array(scene)[0][..., :2]  # POM 8
    api.update(mat, method="pom", layers=2)
    cheap = render.render_array(scene)[0][..., :2]
    api.update(mat, method="pom", layers=8)
    node.inputs["Parallax"].default_value = 0.0
    flat = render.render_array(scene)[0][..., :2]
    node.inputs["Parallax"].default_value = 1.0
    dist = _distance(scene, mat)
    covered = dist > 0
    plain = snapshot.snapshot(mat)
    threshold = api.lod_distance(mat, 0.5)
    near = 0.5 * (dist[covered].min() + threshold)  # pixels on each side of both switches
    band = {"distance": near, "side": "far", "method": "pom", "layers": 2, "refine_steps": 0}
    differ = covered & ~(full == cheap).all(axis=-1) & ~(full == flat).all(axis=-1) & ~(cheap == flat).all(axis=-1)
    for side, first, second in (("far", full, cheap), ("near", cheap, full)):
        band["side"] = side
        api.update(mat, lod_distance=threshold, band=band)
        assert api.settings(mat)["band"] == band
        got = render.render_array(scene)[0][..., :2]
        for lo, hi, want in ((0.0, near, first), (near, threshold, second), (threshold, np.inf, flat)):
            inside = differ & (dist > lo * 1.001) & (dist < hi * 0.999)
            assert inside.sum() > 20, (lo, hi, inside.sum())
            assert (got == want).all(axis=-1)[inside].all(), "a pixel is not its band's config: the switch is not hard"
    # One group per config, the band's reading the same image; a change of the full config keeps the band.
    api.update(mat, layers=12)
    assert api.settings(mat)["band"] == band and api.settings(mat)["layers"] == 12
    band_node = mat.node_tree.nodes["Parallax Band"]
    assert api.group_spec(band_node.node_tree).layers == 2
    api.update(mat, band=None)
    assert api.settings(mat)["band"] is None
    assert not [n for n in mat.node_tree.nodes if n.name.startswith("Parallax Band")]
    assert not [g for g in bpy.data.node_groups if g.name.startswith("Parallax POM 2 ")], "the band's group purged"
    api.update(mat, layers=8, lod_distance=0)
    assert snapshot.snapshot(mat) == plain, "switches off: the material as it was"
    api.update(mat, lod_distance=threshold, band=band)
    api.remove(mat)
    assert not [n for n in mat.node_tree.nodes if n.name.startswith("Parallax")]
    assert not [g for g in bpy.data.node_groups if g.name.startswith("Parallax POM 2 ")]


def test_bad_bands_refused_before_anything_changes(fresh):
    scene, mat = _floor()
    threshold = api.lod_distance(mat, 0.5)
    api.update(mat, lod_distance=threshold)
    names = sorted(n.name for n in mat.node_tree.nodes)
    for band, match in (
        ({"distance": 2 * threshold, "method": "pom", "layers": 2}, "nearer"),
        ({"distance": -1.0, "method": "pom", "layers": 2}, "above 0"),
        ({"distance": 1.0, "method": "pom", "layers": 2, "steps": 3}, "no setting steps"),
        ("far", "dict"),
        ({"distance": 1.0, "method": "cone_step", "layers": 2}, "cone_step"),  # no such method
        ({"distance": 1.0, "side": "middle", "method": "pom", "layers": 2}, "side"),
    ):
        with pytest.raises(api.ParallaxError, match=match):
            api.update(mat, band=band)
        assert sorted(n.name for n in mat.node_tree.nodes) == names
    scenes.reset()
