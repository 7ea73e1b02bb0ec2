"""Every method, rendered through Cycles with exact readback, equals the numpy implementation per pixel.

What it checks (the manual's test page is generated from these docstrings):

All six methods through Cycles with exact EXR readback, at view elevations 15, 35, 70 degrees, on a smooth and
a steep-walled map, at 1, 8, 32, 128 layers, against `numpy_parallax.trace` per pixel: p99 at most 0.01 texel
(measured: about 1e-5). Adaptive layers with a 0.5 reference plane, and 256 layers.
"""

import numpy as np
import pytest
from harness import RES, Rig, smooth_field, steep_field

from parallax_addon import api
from parallax_addon import numpy_parallax as npx

SCALE = 0.06
LAYERS = (1, 8, 32, 128)
CASES = [("parallax", 1), ("offset_limited", 1)] + [
    (m, n) for m in ("steep", "pom", "relief", "secant") for n in LAYERS
]
FIELDS = {"smooth": smooth_field, "steep": steep_field}


@pytest.fixture(scope="module", params=(15, 35, 70), ids=lambda e: f"elev{e}")
def rig(request):
    r = Rig(elevation=request.param)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {name: r.image(name, make()) for name, make in FIELDS.items()}
    assert r.cover.mean() > 0.5, "the plane should fill most of the frame"
    return r


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("method,layers", CASES, ids=[f"{m}-{n}" for m, n in CASES])
def test_group_matches_numpy(rig, field, method, layers):
    image, values = rig.images[field]
    group = api.build_group(method=method, layers=layers, height=image)
    uv, depth = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace(
        method,
        npx.HeightField(values),
        SCALE,
        layers=layers,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
    )
    err = npx.texel_error(uv[c], expected.uv, (RES, RES))
    stats = npx.error_summary(err)
    assert stats["p99"] <= 0.01, stats
    assert np.percentile(np.abs(depth[c] - expected.depth), 99) <= 1e-3


def test_adaptive_layers_and_reference_plane(rig):
    image, values = rig.images["steep"]
    group = api.build_group(method="pom", adaptive=True, min_layers=4, max_layers=24, height=image)
    uv, _ = rig.group_output(group, SCALE, reference=0.5)
    c = rig.cover
    expected = rig.trace("pom", npx.HeightField(values), SCALE, min_layers=4, max_layers=24, reference=0.5)
    assert npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))["p99"] <= 0.01


def test_256_layers_render(rig):
    """256 layers fit the SVM stack (an overflow renders black: UV would come back 0)."""
    image, values = rig.images["smooth"]
    group = api.build_group(method="pom", layers=256, height=image)
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace("pom", npx.HeightField(values), SCALE, layers=256)
    assert npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))["p99"] <= 0.01


@pytest.mark.parametrize("method,layers", [("steep", 32), ("relief", 8), ("pom", 128)])
def test_luminance_channel_equals_r_on_greyscale_maps(rig, method, layers):
    """Channel L (Blender's colour-to-float, one node fewer per read) is R on a greyscale map, also
    through the steep map's walls and at 128 layers (no extra SVM stack)."""
    image, values = rig.images["steep"]
    group = api.build_group(method=method, layers=layers, height=image, channel="L")
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace(
        method,
        npx.HeightField(values),
        SCALE,
        layers=layers,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
    )
    assert npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))["p99"] <= 0.01


def test_luminance_channel_of_a_colour_map(rig):
    """On a colour map, L is the luminance numpy's scenes.image_channel(..., "L") computes."""
    import bpy

    from parallax_addon import scenes

    values = smooth_field()
    h, w = values.shape
    image = bpy.data.images.new("colour_height", w, h, alpha=True, float_buffer=True, is_data=True)
    image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., 0], rgba[..., 1], rgba[..., 2] = values, 1.0 - values, 0.25
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    lum = scenes.image_channel(image, "L")
    assert np.abs(lum - values).max() > 0.1, "a colour map whose luminance is not its R"
    group = api.build_group(method="pom", layers=16, height=image, channel="L")
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace("pom", npx.HeightField(lum), SCALE, layers=16)
    assert npx.error_summary(npx.texel_error(uv[c], expected.uv, (RES, RES)))["p99"] <= 0.01
