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

Relaxed cones step over ridges one texel wide: on relief_maps.thin_ridges, 20 degrees, 0.08 UV, 24 reads,
p95 34 texels against the exact hit. The failing rays start beside a ridge and hit it within a few texels;
a ridge texel is the first contact of the segment from the top point above s, never hidden, so it never
narrows s's cone, and the step enters and leaves the ridge (two-texel ridges hide their second texel and
trace fine; sampling the chain at its 3x3 minimum does not help: measured, not kept). The safe variant
(field_of(guard=True), bake_guarded) takes strict cones (strict=True: every shallower texel constrains)
and a max-mip skip inside 4-texel cells, whichever steps further; both are conservative: p95 0.11
there, same reads, but slower where relaxed cones were right (bricks p99 0.05 -> 5.5 at 24 reads).
Figures and the variants that lost: scripts/cone_guard_study.py.
"""

from collections.abc import Callable
from typing import Any

import numpy as np

from .ray_math import Result, as_inputs, offset_vector, per_point, safe_div, sample_image

Array = np.ndarray

F32 = np.float32
MAX_RATIO = 0.1  # UV per unit depth: at 20 degrees and 0.04 UV of relief a capped step still halves the gap
# The bake searches this many rings of texels exactly and bounds the rest from below (far_bound): exact up
# to 320 px maps (the cap reaches 32 rings there); at 2048 px, exact within 1/64 UV. The error cost of
# the bound is measured in `bench --numpy` ("cone, bound beyond 1/64 UV").
EXACT_RADIUS = 32
# The guarded ("safe") cone method: strict cones plus the max-mip skip inside cells of this many texels
# (scripts/cone_guard_study.py --sizes 2,4,8: within a few hundredths of a texel mean of each other).
GUARD_CELL = 4
MIN_STEP = F32(1e-6)  # texels per unit depth: a zero direction component never leaves its cell


class Cancelled(Exception):
    """The bake's progress callback asked it to stop."""


def parent(dx: int, dy: int) -> tuple[int, int]:
    """The previous texel of the digital line from (0, 0) to (dx, dy): its rounded (k-1)/k point, k the
    Chebyshev length. Rounds half away from zero so that the chain is symmetric under sign flips."""
    k = max(abs(dx), abs(dy))

    def r(a: int) -> int:
        q = abs(a) * (k - 1)
        return int(np.sign(a)) * ((2 * q + k) // (2 * k))

    return r(dx), r(dy)


def chain(dx: int, dy: int) -> list[tuple[int, int]]:
    """The texels strictly between (0, 0) and (dx, dy) on the digital line, nearest to the far end first."""
    out = []
    p = parent(dx, dy)
    while max(abs(p[0]), abs(p[1])) > 0:
        out.append(p)
        p = parent(*p)
    return out


def _ring(k: int) -> list[tuple[int, int]]:
    """The offsets at Chebyshev distance k (k >= 1)."""
    r = np.arange(-k, k + 1)
    top = [(x, k) for x in r] + [(x, -k) for x in r]
    sides = [(k, y) for y in r[1:-1]] + [(-k, y) for y in r[1:-1]]
    return top + sides


def relaxed_cone_map(
    depth: Array,
    max_ratio: float = MAX_RATIO,
    guard: bool = True,
    exact_radius: int | None = None,
    tile: int = 1 << 12,
    progress: Callable[[float], Any] | None = None,
    strict: bool = False,
) -> Array:
    """Cone ratios (H, W) float32 of a depth map (H, W) in [0, 1].

    strict: the conservative cone instead (every shallower texel constrains it, hidden or not), which holds
    for rays starting anywhere on its axis: a step along it never crosses the surface.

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
        cone[idx] = _bake_tile(pad, pw, base, flat[idx], table, n, cap, strict)
        if progress is not None and progress(min(start + tile, h * w) / (h * w)):
            raise Cancelled("the cone bake was stopped")
    cone = cone.reshape(h, w)
    # Ring k can narrow only the cones with k / n < cone * depth: no ring beyond the widest of those.
    last = min(rings, int(np.ceil(float((cone * depth).max()) * n)) + 1)
    if near < last:
        cone = np.minimum(cone, far_bound(depth, near, last, cap))
    return guard_min(cone) if guard else cone


def _ring_table(rings: int, w: int, h: int) -> list[tuple[Array, Array, Array, Array | None]]:
    """Per ring k = 1..rings: offsets (dx, dy), their UV distances and the index of each one's parent in
    the ring before (None for k = 1: nothing lies between a texel and its neighbours)."""
    table: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]] = []
    before: dict[tuple[int, int], int] | None = None
    for k in range(1, rings + 1):
        offsets = _ring(k)
        dx = np.array([o[0] for o in offsets])
        dy = np.array([o[1] for o in offsets])
        dist = np.hypot(dx / w, dy / h).astype(F32)
        up = None if before is None else np.array([before[parent(*o)] for o in offsets])
        table.append((dx, dy, dist, up))
        before = {o: i for i, o in enumerate(offsets)}
    return table


def _bake_tile(
    pad: Array, pw: int, base: Array, d_s: Array, table: list, n: int, cap: float | np.floating, strict: bool = False
) -> Array:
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
        if strict:
            _narrow(best, live, d_s, d_e, dist, np.ones(d_e.shape, bool))
            continue
        slope = d_e / dist[:, None]
        if horizon is None:  # ring 1: nothing lies between, so nothing is hidden yet
            horizon = slope
            continue
        block = horizon[up]
        hidden = slope >= block
        horizon = np.minimum(block, slope, out=block)
        _narrow(best, live, d_s, d_e, dist, hidden)
    return best


def _narrow(best: Array, live: Array, d_s: Array, d_e: Array, dist: Array, hidden: Array) -> None:
    """best[live] narrowed by the ring's offsets: the gap d_s - d_e where e is hidden and shallower, else
    0, whose ratio dist / 0 is inf (d_e is overwritten)."""
    gap = np.subtract(d_s[live], d_e, out=d_e)
    np.maximum(gap, F32(0.0), out=gap)
    np.multiply(gap, hidden, out=gap)
    with np.errstate(divide="ignore"):
        ratio = np.divide(dist[:, None], gap, out=gap)
    best[live] = np.minimum(best[live], ratio.min(axis=0))


def far_bound(depth: Array, first: int, rings: int, cap: float | np.floating) -> Array:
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


def _min3x3(a: Array) -> Array:
    a = np.minimum(np.minimum(a, np.roll(a, 1, axis=0)), np.roll(a, -1, axis=0))
    return np.minimum(np.minimum(a, np.roll(a, 1, axis=1)), np.roll(a, -1, axis=1))


def guard_min(cone: Array) -> Array:
    """Each texel's cone as the minimum over its 3x3 neighbourhood (wrapping), against bilinear widening."""
    out = cone.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out = np.minimum(out, np.roll(cone, (dy, dx), axis=(0, 1)))
    return out


def relaxed_cone_map_brute(
    depth: Array, max_ratio: float = MAX_RATIO, guard: bool = True, strict: bool = False
) -> Array:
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
                inside = strict or any(
                    d_e / dist >= depth[(y + my) % h, (x + mx) % w] / F32(np.hypot(mx / w, my / h))
                    for mx, my in chain(dx, dy)
                )
                if inside:
                    cone[y, x] = min(cone[y, x], dist / (d_s - d_e))
    return guard_min(cone) if guard else cone


# --------------------------------------------------------------------------------------------------
# The trace: one loop of fetches, cone steps until one lands inside the solid, then bisection


class ConeField:
    """A baked (depth, cone) pair sampled as the node group's one RGBA fetch reads it (REPEAT). With
    `cell` (the guard's cell-minimum channel, cell_channel) the same fetch also gives a lower bound of the
    shallowest depth over the cell_size-texel cell holding the point."""

    def __init__(
        self,
        depth: Array,
        cone: Array,
        interpolation: str = "Linear",
        cell: Array | None = None,
        cell_size: int | None = None,
    ) -> None:
        self.depth = np.ascontiguousarray(depth, F32)
        self.cone = np.ascontiguousarray(cone, F32)
        self.interpolation = interpolation
        self.cell = None if cell is None else np.ascontiguousarray(cell, F32)
        self.cell_size = GUARD_CELL if cell_size is None else int(cell_size)

    @property
    def size(self) -> Array:
        h, w = self.depth.shape
        return np.array([w, h], dtype=np.float64)

    def __call__(self, uv: Array) -> tuple[Array, Array]:
        """(depth, cone) at uv (N, 2)."""
        return (
            sample_image(self.depth, uv, self.interpolation, "REPEAT"),
            sample_image(self.cone, uv, self.interpolation, "REPEAT"),
        )

    def cell_min(self, uv: Array) -> Array:
        """The cell channel at uv (N,): the same fetch's fourth channel."""
        return sample_image(self.cell, uv, self.interpolation, "REPEAT")


def cell_minimum(depth: Array, size: int | None = None) -> Array:
    """(H / S, W / S): the shallowest depth of the bilinear surface over each S-texel cell of patches
    (its (S + 1)^2 corner samples), as max_mip.bake's level of that cell size."""
    size = GUARD_CELL if size is None else int(size)
    h, w = depth.shape
    if h % size or w % size:
        raise ValueError("the cone guard needs a map whose sides are multiples of {} px, got {}x{}".format(size, w, h))
    corner = np.minimum(
        np.minimum(depth, np.roll(depth, -1, 1)), np.minimum(np.roll(depth, -1, 0), np.roll(depth, (-1, -1), (0, 1)))
    )
    return corner.reshape(h // size, size, w // size, size).min(axis=(1, 3)).astype(F32)


def cell_channel(depth: Array, size: int | None = None) -> Array:
    """Per texel, the smallest cell minimum its bilinear footprint can reach: texel i is read by points
    x in (i - 1, i + 1) (x = u W - 0.5, texel i's centre at x = i), so the cell minimum of the cell holding
    x = i, min-filtered over 3x3 texels. A bilinear read of it at any point is a convex blend of values
    each at most the minimum of the point's own cell: never above it."""
    size = GUARD_CELL if size is None else int(size)
    h, w = depth.shape
    level = cell_minimum(depth, size)
    return guard_min(np.repeat(np.repeat(level, size, 0), size, 1)[:h, :w])


def field_of(heights: Any, guard: bool = False) -> ConeField:
    """The ConeField of a numpy_parallax.HeightField (its depth at texel centres and their cone map, as
    api.cone_image bakes them), baked once per field and kept on it. guard: the safe cone method's field
    instead (strict cones and the cell-minimum channel)."""
    attr = "_cone_field_guarded" if guard else "_cone_field"
    cached = getattr(heights, attr, None)
    if cached is None:
        if not hasattr(heights, "values"):
            raise ValueError("the cone method needs a HeightField (an image's pixels), got {!r}".format(heights))
        depth = np.clip(heights.values * heights.a + heights.b, F32(0.0), F32(1.0)).astype(F32)
        if guard:
            cone = relaxed_cone_map(depth, exact_radius=EXACT_RADIUS, strict=True)
            cached = ConeField(depth, cone, cell=cell_channel(depth))
        else:
            cached = ConeField(depth, relaxed_cone_map(depth, exact_radius=EXACT_RADIUS))
        setattr(heights, attr, cached)
        cached.interpolation = heights.interpolation
    return cached


def cone_trace(uv: Any, view: Any, field: ConeField, scale: Any, reads: int, reference: Any = 0.0) -> "Result":
    """The cone method: `reads` fetches of a ConeField (each gives depth and cone ratio). Until a fetch
    lands inside the solid (t >= depth) each one steps to the edge of the fetched texel's cone,
    dt = c (d - t) / (|P| + c); after that each fetch halves the bracket [last above, first inside], and
    the result is the secant point of the final bracket (or, if no fetch landed inside, the depth the last
    fetch read). Returns numpy_parallax.Result.

    A field with a cell channel (field_of(guard=True)) is the safe cone method: its cones are strict, and
    each step is the longer of the strict cone step and the max-mip skip inside the point's cell (to where
    the ray leaves the cell if it leaves above the cell's minimum m, else down to m). Both are
    conservative, so no step crosses the surface and thin features are never skipped (thin_ridges: p95
    34 -> 0.1 texel at 24 reads), for about 16 more node operations a step and no more reads; where the
    relaxed cones were right (bricks, sine) it converges more slowly (scripts/cone_guard_study.py)."""
    uv, view = as_inputs(uv, view)
    p = offset_vector(view, scale)
    neg_p = (-p).astype(F32)
    plen = np.sqrt((p[:, 0] * p[:, 0] + p[:, 1] * p[:, 1]).astype(F32)).astype(F32)
    start = (p * per_point(reference, uv.shape[0]) + uv).astype(F32)
    zero = np.zeros(uv.shape[0], F32)
    t, t_a, g_a, t_b, g_b, found, d = zero, zero, zero, zero, zero, zero, zero
    guard = getattr(field, "cell", None) is not None
    if guard:
        h, w = field.depth.shape
        cells = _cell_ray(start, p, w, h, field.cell_size)
    for _ in range(int(reads)):
        at = (neg_p * t[:, None] + start).astype(F32)
        d, c = field(at)
        g = (t - d).astype(F32)
        above = (g < F32(0.0)).astype(F32)
        found = np.maximum(found, F32(1.0) - above)
        t_a, g_a = np.where(above > 0, t, t_a), np.where(above > 0, g, g_a)
        t_b, g_b = np.where(above > 0, t_b, t), np.where(above > 0, g_b, g)
        step = (safe_div(c, (plen + c).astype(F32)) * (d - t)).astype(F32)
        if guard:
            step = np.maximum(step, (_cell_clear(cells, t, field.cell_min(at)) - t).astype(F32))
        t = np.where(found > 0, ((t_a + t_b) * F32(0.5)).astype(F32), (t + step).astype(F32))
    w = np.clip(safe_div(g_a, (g_a - g_b).astype(F32)), 0.0, 1.0).astype(F32)
    # No fetch inside: the steps were closing in on a surface they never cross (a flat top shrinks the gap
    # geometrically), so end on the last fetched depth, as plain parallax would from there.
    t_f = np.where(found > 0, ((t_b - t_a) * w + t_a).astype(F32), np.maximum(d, t_a))
    return Result((neg_p * t_f[:, None] + start).astype(F32), t_f, int(reads))


def _cell_ray(start: Array, p: Array, w: int, h: int, size: int) -> tuple[Array, ...]:
    """(S0X, S0Y, DX, DY, UX, UY) in cell units: the ray's start in texel coordinates x = u W - 0.5 over
    the cell size, its travel per unit depth (each component's magnitude at least MIN_STEP, as max_mip's)
    and whether it moves up each axis (1 / 0)."""
    f, cell = F32, F32(size)
    out, ups = [], []
    for k, n in ((0, w), (1, h)):
        out.append(((start[:, k] * f(n) - f(0.5)) / cell).astype(f))
    for k, n in ((0, w), (1, h)):
        d = (p[:, k] * f(-n) / cell).astype(f)
        up = (d >= 0).astype(f)
        out.append((np.maximum(np.abs(d), MIN_STEP / cell) * (up * f(2.0) - f(1.0))).astype(f))
        ups.append(up)
    return (*out, *ups)


def _cell_clear(cells: tuple[Array, ...], t: Array, m: Array) -> Array:
    """The depth the ray is known clear of the surface to, from t: the exit of the cell holding its point
    if it leaves above the cell minimum m, else m (never less than t)."""
    s0x, s0y, dx, dy, ux, uy = cells
    tx = ((np.floor((dx * t + s0x).astype(F32)) + ux - s0x) / dx).astype(F32)
    ty = ((np.floor((dy * t + s0y).astype(F32)) + uy - s0y) / dy).astype(F32)
    return np.maximum(t, np.minimum(m, np.minimum(tx, ty))).astype(F32)


def bake(
    field_values: Any,
    convention: str = "HEIGHT",
    invert: bool = False,
    max_ratio: float = MAX_RATIO,
    exact_radius: int | None = EXACT_RADIUS,
    progress: Callable[[float], Any] | None = None,
) -> tuple[Array, Array]:
    """(depth, cone) of a stored height channel (H, W): depth as HeightField reads it at texel centres.
    exact_radius: see relaxed_cone_map (None: the exact map at any size); progress: as there."""
    values = np.asarray(field_values, F32)
    flip = (convention == "HEIGHT") != bool(invert)
    depth = np.clip(F32(1.0) - values if flip else values, F32(0.0), F32(1.0)).astype(F32)
    return depth, relaxed_cone_map(depth, max_ratio=max_ratio, exact_radius=exact_radius, progress=progress)


def bake_guarded(
    field_values: Any,
    convention: str = "HEIGHT",
    invert: bool = False,
    max_ratio: float = MAX_RATIO,
    exact_radius: int | None = EXACT_RADIUS,
    progress: Callable[[float], Any] | None = None,
) -> tuple[Array, Array, Array]:
    """(depth, strict cone, cell channel) of a stored height channel: the safe cone method's three channels
    (an RGBA image would hold them as R, G, B, read in one fetch). Needs sides that are multiples of
    GUARD_CELL px."""
    values = np.asarray(field_values, F32)
    flip = (convention == "HEIGHT") != bool(invert)
    depth = np.clip(F32(1.0) - values if flip else values, F32(0.0), F32(1.0)).astype(F32)
    cell = cell_channel(depth)  # first: a size it cannot split fails before the bake's time is spent
    cone = relaxed_cone_map(depth, max_ratio=max_ratio, exact_radius=exact_radius, progress=progress, strict=True)
    return depth, cone, cell
