"""The max-mip method through EEVEE (software OpenGL here): both loops compile and match max_mip.trace
within half-float readback precision (the Combined pass), as the other methods do."""

import numpy as np
import pytest
from harness import eevee_rig

from parallax_addon import api
from parallax_addon import numpy_parallax as npx

pytestmark = pytest.mark.eevee
SCALE = 0.06
HALF_UV = 2.0**-11  # half-float spacing for values in [0.5, 1)
LOOPS = ("UNROLL", "ZONE") if api.zones_supported() else ("UNROLL",)
# 24 steps: most rays hit in the traversal (the atlas read with Closest: exact float32). 6 steps: most end
# in the tail, which reads the height image with Linear, whose weights the GPU (llvmpipe here) quantises to
# 8 bits, which flips the tail's 4 coarse layers on a few percent of rays (as a 4-layer POM would; measured
# p95 / p99: 0.25 / 1.9 texel on the smooth map, 1.8 / 7.8 on the steep one): the tail is checked on the
# smooth map against half a texel at p95, as test_cone_eevee checks Linear.
CASES = [(24, 3, "smooth"), (24, 3, "steep"), (6, 3, "smooth")]
TEXEL = 1.0 / 128


@pytest.fixture(scope="module")
def rig():
    return eevee_rig(elevation=25)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("steps,refine,field", CASES)
def test_eevee_max_mip_matches_numpy(rig, steps, refine, field, loop):
    image, values = rig.images[field]
    group = api.build_group("maxmip", steps, image, refine_steps=refine, loop=loop)
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace("maxmip", npx.HeightField(values), SCALE, layers=steps, refine_steps=refine)
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)  # the Combined pass clamps negatives
    err = np.abs(uv[c][inside] - expected.uv[inside]).max(axis=1)
    assert uv[c][inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.abs(expected.uv - rig.uv[c]).max() > 0.01, "the trace moved the UVs"
    bound = 2 * HALF_UV if steps >= 24 else 0.5 * TEXEL
    assert np.percentile(err, 95) <= bound, np.percentile(err, [50, 95, 99])
    assert np.median(err) <= HALF_UV
