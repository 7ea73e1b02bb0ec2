"""Relaxed cone step maps (parallax_addon.cone_maps, no bpy): the vectorised bake equals the pair-by-pair
reference, the guard never widens a cone, and the cone trace meets the issue's error goal at 20 degrees.

What it checks (the manual's test page is generated from these docstrings):

The bake against the brute force, the bounded bake never wider than it.

The cone bake equals the pair-by-pair reference exactly (16 px, 12x20 px, a 16 px fractal with plateaus;
chunks that split rows), the guard is the 3x3 minimum (wrapping), the digital line's chain, a trace over no
relief stays put and one over a flat floor ends on it, and at 20 degrees with 24 reads the cone trace is
within mean 0.1 / p95 0.5 texel of the exact hit on toybox and fbm_rough and has a lower p95 than POM at equal
reads.
"""

import numpy as np
import pytest

from parallax_addon import cone_maps as cm
from parallax_addon import numpy_parallax as npx
from parallax_addon.bench import numpy_sweep

F = np.float32


def _sparse(shape, seed):
    """Random depths with a third of the texels at the top: hidden texels, and cones of every width."""
    d = np.random.default_rng(seed).uniform(0, 1, shape).astype(F)
    d[d < 0.33] = 0.0
    return d


@pytest.mark.parametrize(
    "depth, max_ratio",
    [
        (_sparse((16, 16), 1), 0.3),
        (_sparse((12, 20), 2), 0.25),  # not square: distances in UV, wrapping per axis
        (np.clip(numpy_sweep.fbm(16, persistence=0.8, seed=3) * 3 - 1, 0, 1).astype(F), 0.4),  # plateaus, pits
    ],
    ids=["sparse16", "sparse12x20", "fbm16"],
)
def test_bake_equals_brute_force(depth, max_ratio):
    fast = cm.relaxed_cone_map(depth, max_ratio=max_ratio, guard=False, tile=53)  # tiles split rows
    brute = cm.relaxed_cone_map_brute(depth, max_ratio=max_ratio, guard=False)
    np.testing.assert_array_equal(fast, brute)
    assert (fast < F(max_ratio)).sum() >= 5, "the maps must constrain some cones, or the test checks only the cap"
    assert (fast == F(max_ratio)).any()  # and leave some at the cap (texels at the top)


def test_guard_is_the_3x3_minimum():
    depth = _sparse((16, 16), 4)
    raw = cm.relaxed_cone_map(depth, max_ratio=0.3, guard=False)
    guarded = cm.relaxed_cone_map(depth, max_ratio=0.3)
    assert (guarded <= raw).all()
    y, x = 5, 0  # wraps on x
    assert guarded[y, x] == raw[np.ix_([4, 5, 6], [15, 0, 1])].min()


def test_chain_is_the_digital_line():
    assert cm.chain(1, 1) == []
    assert cm.chain(4, 0) == [(3, 0), (2, 0), (1, 0)]
    assert cm.chain(-4, 2) == [(-3, 2), (-2, 1), (-1, 1)]
    assert cm.chain(3, -1) == [(2, -1), (1, -1)]  # halves round away from zero


def test_trace_without_relief_stays_and_a_flat_floor_is_exact():
    uv = np.array([[0.3, 0.6], [0.71, 0.2]], F)
    view = np.array([[0.6, 0.3, 0.5], [-0.8, 0.1, 0.3]], F)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    top = np.zeros((8, 8), F)
    r = cm.cone_trace(uv, view, cm.ConeField(top, cm.relaxed_cone_map(top)), 0.05, 8)
    np.testing.assert_array_equal(r.uv, uv)
    floor = np.full((8, 8), 0.5, F)  # depth 0.5 everywhere: the hit is at t = 0.5
    r = cm.cone_trace(uv, view, cm.ConeField(floor, cm.relaxed_cone_map(floor)), 0.05, 24)
    np.testing.assert_allclose(r.depth, 0.5, atol=1e-5)
    assert r.reads == 24


@pytest.mark.parametrize("name", ["toybox", "fbm_rough"])
def test_cone_trace_meets_the_goal_at_20_degrees(name):
    """mean <= 0.1 and p95 <= 0.5 texel with 24 reads against the exact hit, and ahead of POM at equal reads."""
    values = numpy_sweep.load(name)
    field = npx.HeightField(values)
    cones = cm.ConeField(*cm.bake(values))
    rng = np.random.default_rng(7)
    n, e = 1000, np.radians(20)
    az = rng.uniform(0, 2 * np.pi, n)
    view = np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(n, np.sin(e))], axis=1)
    uv = rng.uniform(0, 1, (n, 2))
    size = values.shape[::-1]
    exact, _ = npx.exact_hit(uv, view, field, numpy_sweep.SCALE, texel_size=size)
    cone = npx.error_summary(npx.texel_error(cm.cone_trace(uv, view, cones, numpy_sweep.SCALE, 24).uv, exact, size))
    pom = npx.trace("pom", uv, view, field, numpy_sweep.SCALE, layers=23)
    pom = npx.error_summary(npx.texel_error(pom.uv, exact, size))
    assert cone["mean"] <= 0.1 and cone["p95"] <= 0.5, cone
    assert cone["p95"] < pom["p95"], (cone, pom)


@pytest.mark.parametrize("seed", [5, 6])
def test_bounded_bake_is_never_wider_than_exact_and_close_to_it(seed):
    """Beyond exact_radius rings the bake only bounds cones from below (far_bound): never wider than the
    exact map (a wider cone lets a step skip the surface), equal where the exact search ended within the
    radius, and closer to exact the wider the exact part (measured on these maps: mean ratio 0.91-0.97
    at 6 rings of 20, 0.98-1.0 at 10)."""
    depth = (1 - numpy_sweep.fbm(64, 0.85, seed=seed)).astype(F)
    exact = cm.relaxed_cone_map(depth, max_ratio=0.3, guard=False)
    assert np.array_equal(cm.relaxed_cone_map(depth, max_ratio=0.3, guard=False, exact_radius=20), exact)
    ratios = []
    for radius in (2, 6, 10):
        bounded = cm.relaxed_cone_map(depth, max_ratio=0.3, guard=False, exact_radius=radius)
        assert (bounded <= exact).all()
        # a texel whose exact search ends within the radius (its cone times its depth under radius / 64
        # UV, the early exit) is baked exactly
        settled = exact * depth <= radius / 64
        assert np.array_equal(bounded[settled], exact[settled]) and settled.any()
        ratios.append(float((bounded / exact).mean()))
    assert (bounded < exact).any(), "the bound must act somewhere, or the test checks only the exact part"
    assert ratios[0] < ratios[1] < ratios[2] and ratios[1] >= 0.85, ratios
    guarded = cm.relaxed_cone_map(depth, max_ratio=0.3, exact_radius=6)
    assert (guarded <= cm.guard_min(exact)).all()
