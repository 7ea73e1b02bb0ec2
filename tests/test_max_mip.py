"""The max-mip (quadtree) method in numpy (parallax_addon.max_mip, no bpy): the pyramid bounds every block
from above, the exact reference agrees with numpy_parallax's, the traversal converges to the exact first
hit, and the 32 / 48 read budgets meet the issue's goals on its maps (p99 <= 0.05 texel)."""

import numpy as np
import pytest

from parallax_addon import max_mip as mm
from parallax_addon import numpy_parallax as npx
from parallax_addon import relief_maps as rm

F = np.float32
SCALE = 0.08


def _rays(count, elevation, seed=0):
    rng = np.random.default_rng(seed)
    e, az = np.radians(elevation), rng.uniform(0, 2 * np.pi, count)
    view = np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(count, np.sin(e))], 1)
    return rng.uniform(0, 1, (count, 2)).astype(F), view.astype(F)


def _field(values):
    return mm.field_of(npx.HeightField(values))


def test_pyramid_bounds_each_block_with_its_border():
    depth = np.random.default_rng(3).uniform(0, 1, (16, 32)).astype(F)  # not square: per-axis levels
    atlas = mm.bake(depth)
    h, w = depth.shape
    assert atlas.shape == (16, 48, 4)
    np.testing.assert_array_equal(atlas[2, 31], [depth[2, 31], depth[2, 0], depth[3, 31], depth[3, 0]])  # wraps
    size = 2
    while size <= mm.top_size(w, h):
        ox, oy = mm.level_origin(size, w, h)
        for by in range(h // size):
            for bx in range(w // size):
                ys = np.arange(by * size, by * size + size + 1) % h  # the shared border row and column
                xs = np.arange(bx * size, bx * size + size + 1) % w
                assert (atlas[oy + by, ox + bx] == depth[np.ix_(ys, xs)].min()).all(), (size, bx, by)
        size *= 2


def test_maps_that_are_not_powers_of_two_are_refused():
    assert "width (24 px)" in mm.check_size(24, 32)
    with pytest.raises(ValueError, match="power of two"):
        mm.bake(np.zeros((32, 24), F))


def test_exact_reference_agrees_with_the_dense_march():
    values = rm.sine(64, cycles=2)  # smooth: the quarter-texel march with bisection finds every hit
    uv, view = _rays(512, 30, seed=4)
    hits, _ = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    march, _ = npx.exact_hit(uv, view, npx.HeightField(values), SCALE, texel_size=(64, 64))
    assert np.percentile(npx.texel_error(hits, march, (64, 64)), 99.5) < 1e-3


@pytest.mark.parametrize("name", ["fbm6", "boxes", "ridges"])
def test_traversal_converges_to_the_exact_hit(name):
    values = rm.MAPS[name](64)
    uv, view = _rays(1024, 15, seed=1)
    info = {}
    r = mm.trace(uv, view, _field(values), SCALE, steps=160, info=info)
    assert info["done"].all(), "every ray converges within 160 reads on a 64 px map"
    exact, _ = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    err = npx.texel_error(r.uv, exact, (64, 64))
    assert err.max() < 2e-3, err.max()


def test_special_rays_stay_finite_and_exact():
    values = rm.fbm(64, 6, seed=5)
    f = _field(values)
    uv = np.array([[0.5, 0.5], [0.0, 0.0], [0.999, 0.25], [17.5 / 64, 3.5 / 64], [0.25, 0.999]] * 6, F)
    views = [
        (0, 0, 1),  # vertical: both components 0
        (1, 0, 0.2),  # a zero y component
        (0, -1, 0.3),  # a zero x component
        (0.7, 0.7, 0.1),  # on cell diagonals
        (-0.6, 0.8, 0.0),  # edge-on
        (0.6, -0.8, -0.2),  # below the surface
    ]
    view = np.repeat(np.array(views, F), 5, axis=0)
    view[:, :3] /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-9)
    r = mm.trace(uv, view, f, SCALE, steps=400)
    assert np.isfinite(r.uv).all() and np.isfinite(r.depth).all()
    shift = np.linalg.norm(r.uv - uv, axis=1)
    assert (shift <= SCALE * npx.MAX_SHIFT_RATIO * (1 + 1e-4)).all()
    exact, _ = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    assert npx.texel_error(r.uv, exact, (64, 64)).max() < 2e-3


def test_rays_across_the_seam_see_the_tiling_map():
    values = rm.boxes(64, seed=2)
    uv = np.stack([np.full(64, 0.01), np.linspace(0, 1, 64, endpoint=False)], 1).astype(F)
    view = np.tile(np.array([[0.9, 0.2, np.sin(np.radians(15))]], F), (64, 1))  # the ray runs toward u < 0
    r = mm.trace(uv, view, _field(values), SCALE, steps=200)
    assert (r.uv[:, 0] < 0).mean() > 0.3, "the check needs rays that cross the seam"
    exact, _ = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    assert npx.texel_error(r.uv, exact, (64, 64)).max() < 2e-3


# The goals: p99 <= 0.05 texel against the exact hit, 0.08 UV of relief, 256 px maps.
# Misses, measured (README, numpy_exact_goals.md): sine at 10 degrees, fBm at 1024 px (20 and 10 degrees).
GOALS_20 = [("fbm6", 256), ("fbm8", 256), ("boxes", 256), ("bricks", 256), ("ridges", 256), ("sine", 256)]
GOALS_20 += [("fbm6", 512)]
GOALS_10 = [("fbm6", 256), ("fbm8", 256), ("boxes", 256), ("bricks", 256), ("ridges", 256)]


@pytest.mark.parametrize(
    "name, size, elevation, reads",
    [(n, s, 20, 32) for n, s in GOALS_20] + [(n, s, 10, 48) for n, s in GOALS_10],
)
def test_goal_p99(name, size, elevation, reads):
    values = rm.MAPS[name](size)
    uv, view = _rays(2048, elevation, seed=7)
    steps = reads - mm.tail_reads()
    r = mm.trace(uv, view, _field(values), SCALE, steps=steps)
    assert r.reads == reads
    exact, _ = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    p99 = np.percentile(npx.texel_error(r.uv, exact, (size, size)), 99)
    assert p99 <= 0.05, p99


def test_an_unconverged_ray_holds_a_lower_bound_of_the_hit():
    values = rm.sine(256)
    uv, view = _rays(1024, 20, seed=8)
    f = _field(values)
    p = npx.offset_vector(view, SCALE)
    ray = mm.ray_constants(uv, p, f.w, f.h)
    state = mm.initial_state(ray[0], ray[1], f.top)
    for _ in range(12):
        state = mm.step(f, state, ray)
    assert (state[4] == 0).mean() > 0.1, "12 reads leave rays unconverged"
    _, exact_t = mm.exact_hit(uv, view, mm.depth_of(values), SCALE)
    assert (state[0] <= exact_t + 1e-5).all()  # conservative: never past the first hit
