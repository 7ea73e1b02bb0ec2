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

F32 = np.float32
MAX_RATIO = 0.1  # UV per unit depth: at 20 degrees and 0.04 UV of relief a capped step still halves the gap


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


def relaxed_cone_map(depth, max_ratio=MAX_RATIO, guard=True, chunk=1 << 16):
    """Cone ratios (H, W) float32 of a depth map (H, W) in [0, 1], vectorised over texels in chunks.

    Rings of offsets are visited outward; for each texel the segment's inside test is carried from the
    ring before (`hide`: the smallest d_m / |m| along the offset's chain), and a texel drops out once the
    ring's distance alone rules out anything narrower than its cone."""
    depth = np.ascontiguousarray(depth, dtype=F32)
    h, w = depth.shape
    flat = depth.ravel()
    cone = np.empty(h * w, F32)
    rings = int(np.ceil(float(max_ratio) * max(w, h)))
    for start in range(0, h * w, chunk):
        idx = np.arange(start, min(start + chunk, h * w))
        cone[idx] = _bake_chunk(flat, idx // w, idx % w, h, w, rings, F32(max_ratio))
    cone = cone.reshape(h, w)
    return guard_min(cone) if guard else cone


def _bake_chunk(flat, ys, xs, h, w, rings, max_ratio):
    d_s = flat[ys * w + xs]
    best = np.full(d_s.shape, max_ratio, F32)
    live = np.arange(d_s.size)  # texels still open, indices into this chunk
    hide = {}  # offset -> smallest d_m / |m| along its chain, per live texel
    for k in range(1, rings + 1):
        live = live[F32(k / max(w, h)) < best[live] * d_s[live]]
        if live.size == 0:
            break
        # The live texels' rows, columns, depths and cones, gathered once per ring.
        yl, xl, dl, bl = ys[live], xs[live], d_s[live], best[live]
        new = {}
        for dx, dy in _ring(k):
            dist = F32(np.hypot(dx / w, dy / h))
            d_e = flat[((yl + dy) % h) * w + (xl + dx) % w]
            if k == 1:
                block = np.full(live.size, np.inf, F32)
            else:
                px, py = parent(dx, dy)
                pd = flat[((yl + py) % h) * w + (xl + px) % w]
                block = np.minimum(hide[(px, py)], pd / F32(np.hypot(px / w, py / h)))
            new[(dx, dy)] = block
            hidden = (d_e / dist >= block) & (d_e < dl)
            ratio = dist / np.where(hidden, dl - d_e, F32(1.0))
            bl = np.where(hidden, np.minimum(bl, ratio), bl)
        best[live] = bl
        # Keep only the rows of the texels that the next ring still needs.
        keep = F32((k + 1) / max(w, h)) < bl * dl
        hide = {o: v[keep] for o, v in new.items()}
        live = live[keep]
    return best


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
        from .numpy_parallax import sample_image

        return (
            sample_image(self.depth, uv, self.interpolation, "REPEAT"),
            sample_image(self.cone, uv, self.interpolation, "REPEAT"),
        )


def cone_trace(uv, view, field, scale, reads, reference=0.0):
    """The cone method: `reads` fetches of a ConeField (each gives depth and cone ratio). Until a fetch
    lands inside the solid (t >= depth) each one steps to the edge of the fetched texel's cone,
    dt = c (d - t) / (|P| + c); after that each fetch halves the bracket [last above, first inside], and
    the result is the secant point of the final bracket (or, if no fetch landed inside, the depth the last
    fetch read). Returns numpy_parallax.Result."""
    from .numpy_parallax import Result, _as_inputs, _safe_div, offset_vector

    uv, view = _as_inputs(uv, view)
    p = offset_vector(view, scale)
    neg_p = (-p).astype(F32)
    plen = np.sqrt((p[:, 0] * p[:, 0] + p[:, 1] * p[:, 1]).astype(F32)).astype(F32)
    start = (p * F32(reference) + uv).astype(F32)
    zero = np.zeros(uv.shape[0], F32)
    t, t_a, g_a, t_b, g_b, found, d = zero, zero, zero, zero, zero, zero, zero
    for _ in range(int(reads)):
        d, c = field((neg_p * t[:, None] + start).astype(F32))
        g = (t - d).astype(F32)
        above = (g < F32(0.0)).astype(F32)
        found = np.maximum(found, F32(1.0) - above)
        t_a, g_a = np.where(above > 0, t, t_a), np.where(above > 0, g, g_a)
        t_b, g_b = np.where(above > 0, t_b, t), np.where(above > 0, g_b, g)
        step = (_safe_div(c, (plen + c).astype(F32)) * (d - t)).astype(F32)
        t = np.where(found > 0, ((t_a + t_b) * F32(0.5)).astype(F32), (t + step).astype(F32))
    w = np.clip(_safe_div(g_a, (g_a - g_b).astype(F32)), 0.0, 1.0).astype(F32)
    # No fetch inside: the steps were closing in on a surface they never cross (a flat top shrinks the gap
    # geometrically), so end on the last fetched depth, as plain parallax would from there.
    t_f = np.where(found > 0, ((t_b - t_a) * w + t_a).astype(F32), np.maximum(d, t_a))
    return Result((neg_p * t_f[:, None] + start).astype(F32), t_f, int(reads))


def bake(field_values, convention="HEIGHT", invert=False, max_ratio=MAX_RATIO):
    """(depth, cone) of a stored height channel (H, W): depth as HeightField reads it at texel centres."""
    values = np.asarray(field_values, F32)
    flip = (convention == "HEIGHT") != bool(invert)
    depth = np.clip(F32(1.0) - values if flip else values, F32(0.0), F32(1.0)).astype(F32)
    return depth, relaxed_cone_map(depth, max_ratio=max_ratio)
