"""The cone method through EEVEE (software OpenGL here): both loops compile and match cone_maps.cone_trace
within half-float readback precision (the Combined pass), as the other methods do.

What it checks (the manual's test page is generated from these docstrings):

(eevee) both loops against numpy, within half-float readback with Closest, half a texel at p95 with Linear
(the GPU's 8-bit filter weights).
"""

import numpy as np
import pytest
from harness import eevee_rig

from parallax_addon import api
from parallax_addon import numpy_parallax as npx

pytestmark = pytest.mark.eevee
SCALE = 0.06
HALF_UV = 2.0**-11  # half-float spacing for values in [0.5, 1)
LOOPS = ("UNROLL", "ZONE") if api.zones_supported() else ("UNROLL",)
# Closest isolates the group's arithmetic: the GPU's bilinear filter (llvmpipe here) quantises its weights
# to 8 bits, and a cone step follows the filtered cone ratio, so with Linear a few rays end on another
# step (measured on the smooth map: median 0.04 texel, p95 0.23, p99 1.5 of a 128 px map): checked
# there against a bound of half a texel at p95.
CASES = [(16, "smooth", "Closest"), (24, "steep", "Closest"), (16, "smooth", "Linear")]
TEXEL = 1.0 / 128


@pytest.fixture(scope="module")
def rig():
    return eevee_rig(elevation=25)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("steps,field,interp", CASES)
def test_eevee_cone_matches_numpy(rig, steps, field, interp, loop):
    image, values = rig.images[field]
    group = api.build_group("cone", steps, image, interpolation=interp, loop=loop)
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace("cone", npx.HeightField(values, interpolation=interp), SCALE, layers=steps)
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)  # the Combined pass clamps negatives
    err = np.abs(uv[c][inside] - expected.uv[inside]).max(axis=1)
    assert uv[c][inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.abs(expected.uv - rig.uv[c]).max() > 0.01, "the trace moved the UVs"
    bound = 2 * HALF_UV if interp == "Closest" else 0.5 * TEXEL
    assert np.percentile(err, 95) <= bound, np.percentile(err, [50, 95, 99])
    assert np.median(err) <= HALF_UV
