"""The numpy module on its own (no bpy): the tutorial's GLSL loop, transcribed literally, gives the
same answer as the vectorised unroll; the exact intersection is exact where it can be checked.

What it checks (the manual's test page is generated from these docstrings):

Also checks V.z = 0 and V.z < 0 for every method with floating-point errors raised, per-point scale and
reference against one call each, and that the unclamped march traces a float map spanning -1 to 2 bit for bit
as one that clamps every read (every layered method, 1-32 layers, both conventions).
"""

import numpy as np
import pytest

from parallax_addon import numpy_parallax as npx

F = np.float32


def tutorial(method, uv, view, depth_at, scale, num_layers):
    """The tutorial's ParallaxMapping() for one fragment, float32, as written (while loop and all)."""
    layer_depth = F(1.0) / F(num_layers)
    current = F(0.0)
    p = view[:2] / view[2] * F(scale)
    delta = p / F(num_layers)
    tex = uv.copy()
    value = depth_at(tex[None])[0]
    steps = 0
    while current < value and steps < num_layers:  # the unrolled loop stops after its last layer
        tex = tex - delta
        value = depth_at(tex[None])[0]
        current = current + layer_depth
        steps += 1
    if method == "steep":
        return tex
    prev = tex + delta
    after = value - current
    before = depth_at(prev[None])[0] - current + layer_depth
    weight = after / (after - before)
    return prev * weight + tex * (F(1.0) - weight)


@pytest.fixture
def field():
    rng = np.random.default_rng(7)
    return npx.HeightField(rng.random((32, 32)).astype(F), convention="DEPTH")


@pytest.mark.parametrize("method", ["steep", "pom"])
@pytest.mark.parametrize("layers", [1, 4, 10, 32])
def test_unrolled_loop_is_the_tutorials(field, method, layers):
    rng = np.random.default_rng(layers)
    n = 400
    uv = rng.random((n, 2)).astype(F)
    view = rng.normal(size=(n, 3))
    view[:, 2] = np.abs(view[:, 2]) + 0.1
    view = (view / np.linalg.norm(view, axis=1, keepdims=True)).astype(F)
    got = npx.trace(method, uv, view, field, 0.1, layers=layers).uv
    want = np.array([tutorial(method, uv[i], view[i], field, 0.1, layers) for i in range(n)])
    # POM re-reads the previous layer in the tutorial; the unroll carries it: identical in float32.
    np.testing.assert_allclose(got, want, atol=2e-6)


def test_exact_hit_on_a_flat_field_is_analytic():
    flat = npx.HeightField(np.full((8, 8), 0.25, F), convention="DEPTH")
    uv = np.array([[0.5, 0.5], [0.2, 0.7]], F)
    view = np.array([[0.3, 0.1, 0.9], [-0.5, 0.2, 0.6]], F)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    hit, depth = npx.exact_hit(uv, view, flat, 0.1)
    expected = uv - view[:, :2] / view[:, 2:3] * 0.1 * 0.25
    np.testing.assert_allclose(hit, expected, atol=1e-6)
    np.testing.assert_allclose(depth, 0.25, atol=1e-9)


def test_refinement_converges_on_the_exact_hit():
    y, x = (np.mgrid[0:64, 0:64] + 0.5) / 64
    field = npx.HeightField(0.5 + 0.4 * np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y))
    rng = np.random.default_rng(3)
    uv = rng.random((500, 2)).astype(F)
    view = np.stack([rng.normal(size=500) * 0.5, rng.normal(size=500) * 0.5, np.ones(500)], axis=1)
    view = (view / np.linalg.norm(view, axis=1, keepdims=True)).astype(F)
    exact, _ = npx.exact_hit(uv, view, field, 0.05)
    errs = {}
    for method, steps in [("steep", 0), ("pom", 0), ("relief", 8), ("secant", 4)]:
        r = npx.trace(method, uv, view, field, 0.05, layers=16, refine_steps=steps)
        errs[method] = npx.error_summary(npx.texel_error(r.uv, exact, field.size))["mean"]
    assert errs["pom"] < errs["steep"]
    assert errs["relief"] < errs["pom"] and errs["secant"] < errs["pom"], errs


def test_sampling_modes_match_blender_conventions():
    data = np.arange(16, dtype=F).reshape(4, 4)
    centre = np.array([[0.125, 0.125]], F)  # texel (0, 0) centre
    for interp in ("Closest", "Linear"):
        assert npx.sample_image(data, centre, interp)[0] == 0.0
    outside = np.array([[-0.125, 0.125]], F)  # one texel left of the image
    assert npx.sample_image(data, outside, "Linear", "REPEAT")[0] == 3.0
    assert npx.sample_image(data, outside, "Linear", "EXTEND")[0] == 0.0
    assert npx.sample_image(data, outside, "Linear", "MIRROR")[0] == 0.0
    assert npx.sample_image(data, outside, "Linear", "CLIP")[0] == 0.0
    with pytest.raises(ValueError, match="interpolation"):
        npx.sample_image(data, centre, "Fancy")


def test_numpy_module_imports_no_bpy():
    import subprocess
    import sys

    code = "import sys; sys.modules['bpy'] = None; import parallax_addon.numpy_parallax, node_groups.spec"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=__file__.rsplit("/tests/", 1)[0])


@pytest.mark.parametrize("method", npx.METHODS)
def test_edge_on_and_below_the_plane_are_finite(field, method):
    """V.z = 0 (edge-on) and V.z < 0 (a silhouette's smooth normal turned away): finite, and the shift
    is that of a view MIN_VIEW_Z above the surface (the groups floor V.z the same way)."""
    view = np.array([[1.0, 0.0, 0.0], [0.6, -0.8, 0.0], [0.6, 0.0, -0.8], [0.0, 0.0, -1.0]], F)
    uv = np.full((4, 2), 0.3, F)
    with np.errstate(all="raise"):  # no division by zero, no invalid operation anywhere
        r = npx.trace(method, uv, view, field, 0.1, layers=8, refine_steps=3, reference=0.5)
    assert np.isfinite(r.uv).all() and np.isfinite(r.depth).all()
    p = npx.offset_vector(view, 0.1, limited=method == "offset_limited")
    if method != "offset_limited":
        np.testing.assert_allclose(p, view[:, :2] / npx.MIN_VIEW_Z * F(0.1), rtol=1e-6)
        assert np.hypot(*p.T).max() <= npx.MAX_SHIFT_RATIO * 0.1 * (1 + 1e-6)
        shift = np.hypot(*(r.uv - uv).T)
        assert (shift <= np.hypot(*p.T) * (0.5 + 1 / 8) * (1 + 1e-5)).all(), "at most |P| (ref 0.5 + a layer)"


def test_per_point_scale_and_reference_equal_one_call_each(field):
    rng = np.random.default_rng(5)
    uv = rng.random((6, 2)).astype(F)
    view = np.array([[0.3, 0.2, 0.93]] * 6, F)
    scale = np.array([0.0, 0.01, 0.05, 0.1, 0.5, 1.0], F)
    ref = np.array([0.0, 0.2, 0.5, 0.7, 1.0, 0.5], F)
    both = npx.trace("secant", uv, view, field, scale, layers=8, refine_steps=3, reference=ref)
    for i in range(6):
        one = npx.trace(
            "secant", uv[i : i + 1], view[i : i + 1], field, scale[i], layers=8, refine_steps=3, reference=ref[i]
        )
        assert (both.uv[i] == one.uv[0]).all() and both.depth[i] == one.depth[0]


@pytest.mark.parametrize("method", ["steep", "pom", "relief", "secant"])
def test_the_unclamped_march_equals_the_clamped_one(method):
    """The march reads unclamped depths and clamps what it ends with (parts.height_sampler): with a
    fixed layer count T stays below 1, so even a float map far outside [0, 1] traces bit for bit as
    a march that clamps every read (the bound __call__ has no `unclamped`)."""
    rng = np.random.default_rng(3)
    for convention in ("HEIGHT", "DEPTH"):
        field = npx.HeightField((rng.random((24, 24)) * 3.0 - 1.0).astype(F), convention=convention)
        assert (field.unclamped(rng.random((64, 2))) > 1).any() and (field.unclamped(rng.random((64, 2))) < 0).any()
        uv = rng.random((4000, 2)).astype(F)
        view = np.column_stack([rng.normal(size=(4000, 2)), rng.uniform(0.05, 1.0, 4000)]).astype(F)
        for layers in (1, 3, 8, 32):
            a = npx.trace(method, uv, view, field, 0.1, layers=layers, refine_steps=3)
            b = npx.trace(method, uv, view, field.__call__, 0.1, layers=layers, refine_steps=3)
            np.testing.assert_array_equal(a.uv, b.uv)
            np.testing.assert_array_equal(a.depth, b.depth)
