"""A subset through EEVEE (software OpenGL here): the same groups compile, 64 layers included, and
match the numpy implementation within half-float readback precision.

What it checks (the manual's test page is generated from these docstrings):

POM 64 (it compiles), secant 16, relief 32 and steep 8 through EEVEE against numpy with both loops (unrolled
and repeat zone), and adaptive POM as a zone, within half-float readback precision. On steep walls EEVEE's
bilinear filter (llvmpipe, 8-bit weights) moves heights by up to ~0.003 and flips layer decisions on ~14% of
pixels, so those cases use Closest.
"""

import numpy as np
import pytest
from harness import Rig, eevee_rig

from parallax_addon import api, render
from parallax_addon import numpy_parallax as npx

pytestmark = pytest.mark.eevee
SCALE = 0.06
HALF_UV = 2.0**-11  # half-float spacing for values in [0.5, 1): EEVEE's Combined pass precision


@pytest.fixture(scope="module")
def rig():
    return eevee_rig(elevation=35)


# On the steep map the checks use Closest: the GPU's bilinear filter (llvmpipe here) quantises its
# weights to 8 bits, which moves a wall's height by up to ~0.003 and flips layer decisions on ~14% of
# pixels. That is the texture unit, not the group; Closest isolates the group's arithmetic.
CASES = [
    ("pom", 64, "smooth", "Linear"),
    ("secant", 16, "steep", "Closest"),
    ("steep", 8, "steep", "Closest"),
    ("relief", 32, "steep", "Closest"),
]
# Repeat zones are real loops in EEVEE (unrolled in Cycles): both kinds against numpy.
LOOPS = ("UNROLL", "ZONE") if api.zones_supported() else ("UNROLL",)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("method,layers,field,interp", CASES)
def test_eevee_matches_numpy(rig, method, layers, field, interp, loop):
    image, values = rig.images[field]
    group = api.build_group(method=method, layers=layers, height=image, interpolation=interp, loop=loop)
    uv, _ = rig.group_output(group, SCALE)
    c = rig.cover
    expected = rig.trace(
        method,
        npx.HeightField(values, interpolation=interp),
        SCALE,
        layers=layers,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
    )
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)  # the Combined pass clamps negatives
    err_uv = np.abs(uv[c][inside] - expected.uv[inside]).max(axis=1)
    assert uv[c][inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.percentile(err_uv, 95) <= 2 * HALF_UV, np.percentile(err_uv, [50, 95, 99])
    assert np.median(err_uv) <= HALF_UV


@pytest.mark.skipif(not api.zones_supported(), reason="shader repeat zones need Blender 5.0")
def test_eevee_adaptive_zone_matches_numpy(rig):
    """Adaptive layers as a zone (a constant max_layers count, no-op steps past the per-pixel count).
    Before the tests that reset the file: the module's rig holds its images."""
    image, values = rig.images["steep"]
    group = api.build_group(
        method="pom", adaptive=True, min_layers=4, max_layers=24, height=image, interpolation="Closest", loop="ZONE"
    )
    uv, _ = rig.group_output(group, SCALE, reference=0.5)
    c = rig.cover
    expected = rig.trace(
        "pom",
        npx.HeightField(values, interpolation="Closest"),
        SCALE,
        min_layers=4,
        max_layers=24,
        reference=0.5,
    )
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)
    err_uv = np.abs(uv[c][inside] - expected.uv[inside]).max(axis=1)
    assert uv[c][inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.percentile(err_uv, 95) <= 2 * HALF_UV, np.percentile(err_uv, [50, 95, 99])


def test_eevee_surface_view_matches_geometry(fresh):
    """Physical units rest on the Bump node's surface gradient; EEVEE computes it with screen-space
    derivatives instead of ray differentials, and must agree with the geometry too."""
    from harness import analytic_surface_view
    from test_physical import CASES as PLANES

    from node_groups import parts

    r = Rig(elevation=35, azimuth=25, resolution=48, **PLANES["stretched_rotated"])
    uv0, cover = r.uv0()
    render.configure(r.scene, engine="EEVEE", resolution=(48, 48))
    r.scene.render.film_transparent = True
    offset = 16.0  # the Combined pass clamps negatives: shift the vector into positive range

    def connect(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = parts.surface_view("OBJECT")
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        add = tree.nodes.new("ShaderNodeVectorMath")
        add.operation = "ADD"
        add.inputs[1].default_value = (offset, offset, offset)
        tree.links.new(node.outputs["View"], add.inputs[0])
        return add.outputs[0]

    got, shown = r.show(connect)
    c = cover & shown
    want = analytic_surface_view(r, uv0, "OBJECT")
    err = np.abs(got[c] - offset - want[c])
    assert c.sum() > 200
    assert err.max() <= 4 * 2.0**-7, err.max()  # half-float spacing at 16-32 is 2^-6; rounding is half that
