"""A subset through EEVEE (software OpenGL here): the same groups compile, 64 layers included, and
match the numpy implementation within half-float readback precision."""

import numpy as np
import pytest

from harness import RES, Rig, steep_field, smooth_field
from parallax_addon import api, render
from parallax_addon import numpy_parallax as npx

pytestmark = pytest.mark.eevee
SCALE = 0.06
HALF_UV = 2.0**-11  # half-float spacing for values in [0.5, 1): EEVEE's Combined pass precision


@pytest.fixture(scope="module")
def rig():
    r = Rig(elevation=35)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {"steep": r.image("steep", steep_field()), "smooth": r.image("smooth", smooth_field())}
    render.configure(r.scene, engine="EEVEE", resolution=(64, 64))
    r.scene.render.film_transparent = True
    return r


# On the steep map the checks use Closest: the GPU's bilinear filter (llvmpipe here) quantises its
# weights to 8 bits, which moves a wall's height by up to ~0.003 and flips layer decisions on ~14% of
# pixels. That is the texture unit, not the group; Closest isolates the group's arithmetic.
CASES = [("pom", 64, "smooth", "Linear"), ("secant", 16, "steep", "Closest"), ("steep", 8, "steep", "Closest")]


@pytest.mark.parametrize("method,layers,field,interp", CASES)
def test_eevee_matches_numpy(rig, method, layers, field, interp):
    image, values = rig.images[field]
    group = api.build_group(method=method, layers=layers, height=image, interpolation=interp)
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = npx.trace(method, rig.uv[c], rig.v[c], npx.HeightField(values, interpolation=interp), SCALE,
                         layers=layers, refine_steps=api.DEFAULT_REFINE.get(method, 0))
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)  # the Combined pass clamps negatives
    err_uv = np.abs(uv[c][inside] - expected.uv[inside]).max(axis=1)
    assert uv[c][inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.percentile(err_uv, 95) <= 2 * HALF_UV, np.percentile(err_uv, [50, 95, 99])
    assert np.median(err_uv) <= HALF_UV
