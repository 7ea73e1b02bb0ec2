"""Relaxed cone step maps (Policarpo and Oliveira, GPU Gems 3, ch. 18) in numpy: the bake and the trace.

Imports no bpy. Depth is normalised as in numpy_parallax (0 the top of the relief, 1 the deepest point) and
the map tiles (REPEAT). The cone ratio is stored in UV units per unit of normalised depth, so one map serves
every relief scale: the trace's ray moves |P| UV per unit of depth (P = V.xy / V.z * scale).

The relaxed cone of texel s (apex at its surface point, opening upward) is the widest one such that a ray
from the top plane that stays inside it enters the solid at most once before reaching s. On texel samples:
c_s = min(max_ratio, min |e - s| / (d_s - d_e)) over the texels e shallower than s that are hidden from the
top-plane point above s, i.e. the segment from (s, 0) to (e, d_e) passes inside the solid. The segment is
sampled at its chain of texels (`chain`: the rounded points of the digital line from s to e, each the
rounded (k-1)/k point of the next), and it is inside at a sample m when |m| / |e| * d_e >= d_m.
The cap bounds the search: a texel r UV away constrains a ratio of at least r / d_s >= r, so only offsets
closer than max_ratio matter. Then each cone is replaced by the minimum over its 3x3 neighbourhood, so that
bilinear filtering of the cone channel never widens a cone (the study's guard).
"""

import numpy as np

from .ray_math import Result, as_inputs, offset_vector, per_point, safe_div, sample_image

F32 = np.float32
MAX_RATIO = 0.1  # UV per unit depth: at 20 degrees and 0.04 UV of relief a capped step still halves the gap
# The bake searches this many rings of texels exactly and bounds the rest from below (far_bound): exact up
# to 320 px maps (the cap reaches 32 rings there); at 2048 px, exact within 1/64 UV. The error cost of
# the bound is measured in `bench --numpy` ("cone, bound beyond 1/64 UV").
EXACT_RADIUS = 32


class Cancelled(Exception):
    """The bake's progress callback asked it to stop."""


def parent(dx, dy):
    """The previous texel of the digital line from (0, 0) to (dx, dy): its rounded (k-1)/k point, k the
    Chebyshev length. Rounds half away from zero so that the chain is symmetric under sign flips."""
    k = max(abs(dx), abs(dy))

    def r(a):
        q = abs(a) * (k - 1)
        return int(np.sign(a)) * ((2 * q + k) // (2 * k))

    return r(dx), r(dy)


def chain(dx, dy):
    """The texels strictly between (0, 0) and (dx, dy) on the digital line, nearest to the far end first."""
    out = []
    p = parent(dx, dy)
    while max(abs(p[0]), abs(p[1])) > 0:
        out.append(p)
        p = parent(*p)
    return out


def _ring(k):
    """The offsets at Chebyshev distance k (k >= 1)."""
    r = np.arange(-k, k + 1)
    top = [(x, k) for x in r] + [(x, -k) for x in r]
    sides = [(k, y) for y in r[1:-1]] + [(-k, y) for y in r[1:-1]]
    return top + sides


def relaxed_cone_map(depth, max_ratio=MAX_RATIO, guard=True, exact_radius=None, tile=1 << 12, progress=None):
    """Cone ratios (H, W) float32 of a depth map (H, W) in [0, 1].

    Offsets are visited ring by ring (Chebyshev distance k texels) up to `exact_radius` (None: every ring
    the cap can reach, the exact map), vectorised over a ring's offsets and a tile of texels (small
    enough that a ring's arrays stay in cache). Each offset
    carries its segment's hidden test from its parent on the ring before (`horizon`: the smallest d_m / |m|
    along its chain, itself included), and a texel drops out once the ring's distance alone rules out
    anything narrower than its cone. Beyond `exact_radius` each ring k only bounds the cone from below
    (far_bound): never wider than the exact map, so a step never skips the surface.
    progress(fraction): called after each tile; a true return stops the bake (Cancelled)."""
    depth = np.ascontiguousarray(depth, dtype=F32)
    h, w = depth.shape
    n = max(w, h)
    rings = int(np.ceil(float(max_ratio) * n))
    near = rings if exact_radius is None else min(rings, int(exact_radius))
    cap = F32(max_ratio)
    table = _ring_table(near, w, h)
    pad = np.pad(depth, near, mode="wrap").ravel()  # a ring's gather is one index shift, no wrapping
    pw = w + 2 * near
    cone = np.empty(h * w, F32)
    flat = depth.ravel()
    for start in range(0, h * w, tile):
        idx = np.arange(start, min(start + tile, h * w))
        base = ((idx // w + near) * pw + idx % w + near).astype(np.int32)
        cone[idx] = _bake_tile(pad, pw, base, flat[idx], table, n, cap)
        if progress is not None and progress(min(start + tile, h * w) / (h * w)):
            raise Cancelled("the cone bake was stopped")
    cone = cone.reshape(h, w)
    # Ring k can narrow only the cones with k / n < cone * depth: no ring beyond the widest of those.
    last = min(rings, int(np.ceil(float((cone * depth).max()) * n)) + 1)
    if near < last:
        cone = np.minimum(cone, far_bound(depth, near, last, cap))
    return guard_min(cone) if guard else cone


def _ring_table(rings, w, h):
    """Per ring k = 1..rings: offsets (dx, dy), their UV distances and the index of each one's parent in
    the ring before (None for k = 1: nothing lies between a texel and its neighbours)."""
    table, before = [], None
    for k in range(1, rings + 1):
        offsets = _ring(k)
        dx = np.array([o[0] for o in offsets])
        dy = np.array([o[1] for o in offsets])
        dist = np.hypot(dx / w, dy / h).astype(F32)
        up = None if before is None else np.array([before[parent(*o)] for o in offsets])
        table.append((dx, dy, dist, up))
        before = {o: i for i, o in enumerate(offsets)}
    return table


def _bake_tile(pad, pw, base, d_s, table, n, cap):
    best = np.full(d_s.shape, cap, F32)
    live = np.arange(d_s.size)  # texels still open, indices into this tile
    horizon = None  # (ring offsets, live texels): the smallest d_m / |m| along each offset's chain
    for k, (dx, dy, dist, up) in enumerate(table, 1):
        keep = F32(k / n) < best[live] * d_s[live]
        if not keep.all():
            live = live[keep]
            horizon = None if horizon is None else horizon[:, keep]
        if live.size == 0:
            break
        d_e = np.take(pad, base[live][None, :] + (dy * pw + dx).astype(np.int32)[:, None])
        slope = d_e / dist[:, None]
        if horizon is None:  # ring 1: nothing lies between, so nothing is hidden yet
            horizon = slope
            continue
        block = horizon[up]
        hidden = slope >= block
        horizon = np.minimum(block, slope, out=block)
        # The gap d_s - d_e where e is hidden and shallower, else 0, whose ratio dist / 0 is inf.
        gap = np.subtract(d_s[live], d_e, out=d_e)
        np.maximum(gap, F32(0.0), out=gap)
        np.multiply(gap, hidden, out=gap)
        with np.errstate(divide="ignore"):
            ratio = np.divide(dist[:, None], gap, out=gap)
        best[live] = np.minimum(best[live], ratio.min(axis=0))
    return best


def far_bound(depth, first, rings, cap):
    """A lower bound on every cone constraint from rings first+1..rings: a texel e on ring k is at least
    k / max(W, H) UV away and no shallower than the shallowest texel within k (a square minimum filter),
    so its ratio |e| / (d_s - d_e) is at least k / max(W, H) / (d_s - that minimum); hidden or not.
    Rounding is monotone in float32, so the bound holds for the float ratios too."""
    h, w = depth.shape
    n = max(w, h)
    shallowest = depth
    for _ in range(first):
        shallowest = _min3x3(shallowest)
    out = np.full(depth.shape, cap, F32)
    for k in range(first + 1, rings + 1):
        shallowest = _min3x3(shallowest)
        gap = depth - shallowest
        bound = F32(k / n) / np.where(gap > 0, gap, F32(1.0))
        out = np.minimum(out, np.where(gap > 0, bound, cap))
    return out


def _min3x3(a):
    a = np.minimum(np.minimum(a, np.roll(a, 1, axis=0)), np.roll(a, -1, axis=0))
    return np.minimum(np.minimum(a, np.roll(a, 1, axis=1)), np.roll(a, -1, axis=1))


def guard_min(cone):
    """Each texel's cone as the minimum over its 3x3 neighbourhood (wrapping), against bilinear widening."""
    out = cone.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out = np.minimum(out, np.roll(cone, (dy, dx), axis=(0, 1)))
    return out


def relaxed_cone_map_brute(depth, max_ratio=MAX_RATIO, guard=True):
    """The same cone map pair by pair (every texel against every other, each chain walked): the reference
    for small images."""
    depth = np.asarray(depth, F32)
    h, w = depth.shape
    cone = np.full((h, w), F32(max_ratio))
    offsets = [(dx, dy) for dy in range(-(h // 2), h - h // 2) for dx in range(-(w // 2), w - w // 2)]
    for y in range(h):
        for x in range(w):
            d_s = depth[y, x]
            for dx, dy in offsets:
                if dx == 0 and dy == 0:
                    continue
                d_e = depth[(y + dy) % h, (x + dx) % w]
                if not d_e < d_s:
                    continue
                dist = F32(np.hypot(dx / w, dy / h))
                inside = any(
                    d_e / dist >= depth[(y + my) % h, (x + mx) % w] / F32(np.hypot(mx / w, my / h))
                    for mx, my in chain(dx, dy)
                )
                if inside:
                    cone[y, x] = min(cone[y, x], dist / (d_s - d_e))
    return guard_min(cone) if guard else cone


# --------------------------------------------------------------------------------------------------
# The trace: one loop of fetches, cone steps until one lands inside the solid, then bisection


class ConeField:
    """A baked (depth, cone) pair sampled as the node group's one RGBA fetch reads it (REPEAT)."""

    def __init__(self, depth, cone, interpolation="Linear"):
        self.depth = np.ascontiguousarray(depth, F32)
        self.cone = np.ascontiguousarray(cone, F32)
        self.interpolation = interpolation

    @property
    def size(self):
        h, w = self.depth.shape
        return np.array([w, h], dtype=np.float64)

    def __call__(self, uv):
        """(depth, cone) at uv (N, 2)."""
        return (
            sample_image(self.depth, uv, self.interpolation, "REPEAT"),
            sample_image(self.cone, uv, self.interpolation, "REPEAT"),
        )


def field_of(heights):
    """The ConeField of a numpy_parallax.HeightField (its depth at texel centres and their cone map, as
    api.cone_image bakes them), baked once per field and kept on it."""
    cached = getattr(heights, "_cone_field", None)
    if cached is None:
        if not hasattr(heights, "values"):
            raise ValueError("the cone method needs a HeightField (an image's pixels), got {!r}".format(heights))
        depth = np.clip(heights.values * heights.a + heights.b, F32(0.0), F32(1.0)).astype(F32)
        cached = heights._cone_field = ConeField(depth, relaxed_cone_map(depth, exact_radius=EXACT_RADIUS))
        cached.interpolation = heights.interpolation
    return cached


def cone_trace(uv, view, field, scale, reads, reference=0.0):
    """The cone method: `reads` fetches of a ConeField (each gives depth and cone ratio). Until a fetch
    lands inside the solid (t >= depth) each one steps to the edge of the fetched texel's cone,
    dt = c (d - t) / (|P| + c); after that each fetch halves the bracket [last above, first inside], and
    the result is the secant point of the final bracket (or, if no fetch landed inside, the depth the last
    fetch read). Returns numpy_parallax.Result."""
    uv, view = as_inputs(uv, view)
    p = offset_vector(view, scale)
    neg_p = (-p).astype(F32)
    plen = np.sqrt((p[:, 0] * p[:, 0] + p[:, 1] * p[:, 1]).astype(F32)).astype(F32)
    start = (p * per_point(reference, uv.shape[0]) + uv).astype(F32)
    zero = np.zeros(uv.shape[0], F32)
    t, t_a, g_a, t_b, g_b, found, d = zero, zero, zero, zero, zero, zero, zero
    for _ in range(int(reads)):
        d, c = field((neg_p * t[:, None] + start).astype(F32))
        g = (t - d).astype(F32)
        above = (g < F32(0.0)).astype(F32)
        found = np.maximum(found, F32(1.0) - above)
        t_a, g_a = np.where(above > 0, t, t_a), np.where(above > 0, g, g_a)
        t_b, g_b = np.where(above > 0, t_b, t), np.where(above > 0, g_b, g)
        step = (safe_div(c, (plen + c).astype(F32)) * (d - t)).astype(F32)
        t = np.where(found > 0, ((t_a + t_b) * F32(0.5)).astype(F32), (t + step).astype(F32))
    w = np.clip(safe_div(g_a, (g_a - g_b).astype(F32)), 0.0, 1.0).astype(F32)
    # No fetch inside: the steps were closing in on a surface they never cross (a flat top shrinks the gap
    # geometrically), so end on the last fetched depth, as plain parallax would from there.
    t_f = np.where(found > 0, ((t_b - t_a) * w + t_a).astype(F32), np.maximum(d, t_a))
    return Result((neg_p * t_f[:, None] + start).astype(F32), t_f, int(reads))


def bake(
    field_values, convention="HEIGHT", invert=False, max_ratio=MAX_RATIO, exact_radius=EXACT_RADIUS, progress=None
):
    """(depth, cone) of a stored height channel (H, W): depth as HeightField reads it at texel centres.
    exact_radius: see relaxed_cone_map (None: the exact map at any size); progress: as there."""
    values = np.asarray(field_values, F32)
    flip = (convention == "HEIGHT") != bool(invert)
    depth = np.clip(F32(1.0) - values if flip else values, F32(0.0), F32(1.0)).astype(F32)
    return depth, relaxed_cone_map(depth, max_ratio=max_ratio, exact_radius=exact_radius, progress=progress)
