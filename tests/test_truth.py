"""Parallax against the real thing: Cycles true displacement (adaptive subdivision, 0.5 px).

What it checks (the manual's test page is generated from these docstrings):

POM 32 layers vs Cycles true displacement (adaptive, 0.5 px), smooth map, 35 degrees: mean UV error at most
0.05 texel (measured 0.0007); the numpy exact hit agrees with the displacement render to the same level (it is
the oracle for sweeps).
"""

import pytest
from harness import RES, Rig, smooth_field

from parallax_addon import api, scenes
from parallax_addon import numpy_parallax as npx

SCALE = 0.06  # UV units; the plane is 2 units wide, so the relief is 0.12 units deep


@pytest.fixture(scope="module")
def truth():
    rig = Rig(elevation=35, resolution=96)
    image, values = rig.image("smooth", smooth_field())
    uv0, cover = rig.uv0()
    view = rig.view()
    pom_uv, _ = rig.group_output(api.build_group(method="pom", layers=32, height=image), SCALE)
    rig.plane.data.materials.clear()
    rig.plane.data.materials.append(scenes.displaced_material("true", image, SCALE * 2.0))
    api.adaptive_subdivision(rig.plane, 0.5)
    from parallax_addon import render

    px, _ = render.render_array(rig.scene)
    true_uv = px[..., :2].reshape(-1, 2)
    both = cover & (px[..., 3].reshape(-1) > 0.5)
    return dict(values=values, uv0=uv0, view=view, pom=pom_uv, true=true_uv, both=both)


@pytest.mark.slow
def test_pom32_matches_true_displacement(truth):
    b = truth["both"]
    stats = npx.error_summary(npx.texel_error(truth["pom"][b], truth["true"][b], (RES, RES)))
    assert stats["mean"] <= 0.05, stats


@pytest.mark.slow
def test_exact_numpy_hit_is_the_displacement_oracle(truth):
    b = truth["both"]
    hit, _ = npx.exact_hit(truth["uv0"][b], truth["view"][b], npx.HeightField(truth["values"]), SCALE)
    stats = npx.error_summary(npx.texel_error(hit, truth["true"][b], (RES, RES)))
    assert stats["mean"] <= 0.02 and stats["p99"] <= 0.2, stats
