"""The safe cone method (cone_maps: strict cones plus the max-mip skip inside each cell, one fetch a step;
no bpy): the strict bake equals the pair-by-pair reference, the cell channel never rises above the
surface's minimum over a cell, no step of the guarded trace passes the exact first hit, and on one-texel
ridges (where relaxed cones step over the ridge) its p95 error falls far below the unguarded figure."""

import numpy as np
import pytest

from parallax_addon import cone_maps as cm
from parallax_addon import max_mip, relief_maps
from parallax_addon import numpy_parallax as npx

F = np.float32
SCALE = 0.08


def _rays(count, elevation, seed):
    rng = np.random.default_rng(seed)
    e, az = np.radians(elevation), rng.uniform(0, 2 * np.pi, count)
    view = np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(count, np.sin(e))], 1)
    return rng.uniform(0, 1, (count, 2)).astype(F), view.astype(F)


@pytest.mark.parametrize("shape, seed", [((16, 16), 1), ((12, 20), 2)], ids=["16", "12x20"])
def test_strict_bake_equals_brute_force(shape, seed):
    d = np.random.default_rng(seed).uniform(0, 1, shape).astype(F)
    d[d < 0.33] = 0.0
    fast = cm.relaxed_cone_map(d, max_ratio=0.3, strict=True, tile=53)
    assert np.array_equal(fast, cm.relaxed_cone_map_brute(d, max_ratio=0.3, strict=True))
    assert (fast <= cm.relaxed_cone_map(d, max_ratio=0.3) + 1e-7).all(), "a strict cone is never wider"
    assert (fast < cm.relaxed_cone_map(d, max_ratio=0.3)).any(), "and narrower somewhere on this map"


def test_cell_channel_never_above_the_cells_surface():
    depth = max_mip.depth_of(relief_maps.fbm(32, 6, seed=4))
    channel = cm.cell_channel(depth, 4)
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 1, (20000, 2)).astype(F)
    read = npx.sample_image(channel, uv, "Linear", "REPEAT")
    cell = np.floor((uv * 32 - 0.5) / 4).astype(int) % 8
    level = cm.cell_minimum(depth, 4)
    assert (read <= level[cell[:, 1], cell[:, 0]] + 1e-6).all()
    # The cell minimum itself is the surface's: no bilinear point of the map lies above it in its cell.
    surface = npx.sample_image(depth, uv, "Linear", "REPEAT")
    assert (surface >= level[cell[:, 1], cell[:, 0]] - 1e-6).all()
    assert np.isclose(surface - level[cell[:, 1], cell[:, 0]], 0, atol=0.02).any(), "tight somewhere"


def test_cell_minimum_refuses_a_size_it_cannot_split():
    with pytest.raises(ValueError, match="multiples of 4 px"):
        cm.cell_minimum(np.zeros((30, 32), F), 4)


class _Recording(cm.ConeField):
    """A ConeField that keeps every point it is asked for."""

    def __call__(self, uv):
        self.seen.append(np.array(uv, np.float64))
        return super().__call__(uv)


def _fetch_depths(field, uv, view, reads):
    """Each ray's fetched depths t in order (N, reads), and whether each fetch landed inside."""
    field.seen = []
    cm.cone_trace(uv, view, field, SCALE, reads)
    p = npx.offset_vector(view, SCALE).astype(np.float64)
    t = np.stack([((uv - at) * p).sum(1) / (p * p).sum(1) for at in field.seen], 1)
    d = np.stack([npx.sample_image(field.depth, at.astype(F), "Linear", "REPEAT") for at in field.seen], 1)
    return t, t >= d - 1e-6


def _passed_the_hit(field, uv, view, reads, exact_t):
    """Per ray: whether a fetch before the first one inside the solid lies past the exact first hit."""
    t, inside = _fetch_depths(field, uv, view, reads)
    first = np.where(inside.any(1), inside.argmax(1), reads)
    before = np.arange(reads)[None, :] <= first[:, None]  # the fetches up to and including the first inside
    return ((t > exact_t[:, None] + 2e-3) & before).any(1)


def test_no_guarded_step_passes_the_first_hit_where_relaxed_ones_do():
    values = relief_maps.thin_ridges(128, period=16)
    depth = max_mip.depth_of(values)
    uv, view = _rays(1024, 20, 3)
    _, exact_t = max_mip.exact_hit(uv, view, depth, SCALE)
    strict = cm.relaxed_cone_map(depth, exact_radius=cm.EXACT_RADIUS, strict=True)
    guarded = _Recording(depth, strict, cell=cm.cell_channel(depth))
    relaxed = _Recording(depth, cm.relaxed_cone_map(depth, exact_radius=cm.EXACT_RADIUS))
    assert _passed_the_hit(guarded, uv, view, 24, exact_t).mean() == 0.0
    assert _passed_the_hit(relaxed, uv, view, 24, exact_t).mean() > 0.1, "the check sees the relaxed skips"


def test_thin_ridges_p95_far_below_the_unguarded_figure():
    values = relief_maps.thin_ridges(256)
    heights = npx.HeightField(values)
    uv, view = _rays(768, 20, 7)
    exact, _ = max_mip.exact_hit(uv, view, max_mip.depth_of(values), SCALE)
    err = {}
    for guard in (False, True):
        r = npx.trace("cone", uv, view, heights, SCALE, layers=24, cone_guard=guard)
        assert r.reads == 24
        err[guard] = npx.error_summary(npx.texel_error(r.uv, exact, (256, 256)))
    # Study (2048 rays): relaxed 9.65 / 34.2 mean / p95, guarded 0.33 / 0.11.
    assert err[False]["p95"] > 10.0, err
    assert err[True]["p95"] < 0.5, err
    assert err[True]["mean"] < err[False]["mean"] / 10, err


def test_guard_is_finite_on_axis_aligned_and_vertical_rays():
    values = relief_maps.fbm(64, 6, seed=2)
    heights = npx.HeightField(values)
    view = np.array([[1, 0, 0.3], [0, -1, 0.3], [0, 0, 1], [-1, 0, 0.0], [0.6, 0.8, 1e-4], [0.6, -0.8, -0.2]], F)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    uv = np.array([[0.5, 0.5], [0.25, 0.0], [0.125, 0.875], [0.0, 0.0], [0.9, 0.1], [0.9999, 0.0001]], F)
    r = npx.trace("cone", uv, view, heights, SCALE, layers=32, cone_guard=True)
    assert np.isfinite(r.uv).all() and np.isfinite(r.depth).all()
    assert (r.depth >= 0).all() and (r.depth <= 1).all()
    shift = np.linalg.norm(npx.offset_vector(view, SCALE), axis=1)  # V.z < 0 and edge-on: floored V.z
    assert (np.linalg.norm(r.uv - uv, axis=1) <= shift * 1.0001 + 1e-7).all(), "within the shift bound"
    exact, _ = max_mip.exact_hit(uv[:3], view[:3], max_mip.depth_of(values), SCALE)
    assert npx.texel_error(r.uv[:3], exact, (64, 64)).max() < 0.05


def test_bake_guarded_is_the_traced_field():
    values = relief_maps.fbm(32, 6, seed=9)
    depth, cone, cell = cm.bake_guarded(values)
    field = cm.field_of(npx.HeightField(values), guard=True)
    assert np.array_equal(depth, field.depth) and np.array_equal(cone, field.cone)
    assert np.array_equal(cell, field.cell)
    with pytest.raises(ValueError, match="multiples of 4 px"):
        cm.bake_guarded(np.zeros((32, 30), F))
