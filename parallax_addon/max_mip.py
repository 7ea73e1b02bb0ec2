"""Maximum mipmap (quadtree) traversal in numpy: the pyramid bake, the trace and an exact reference.

Imports no bpy. Tevs, Ihrke and Seidel 2008 ("Maximum mipmaps for fast, accurate, and scalable dynamic
height field rendering") and Drobot 2010 ("Quadtree displacement mapping with height blending"), as
measured in shared/reference/max_mip_study.md. Depth is normalised as in numpy_parallax (0 the top of the
relief, 1 the deepest point) and the map tiles (REPEAT).

The bilinear height field is a grid of patches between texel centres: in texel coordinates
x = u W - 0.5, y = v H - 0.5 the patch of cell (i, j) spans [i, i + 1] x [j, j + 1] with the depths of
texels (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1) at its corners. The atlas (H, 1.5 W, RGBA float32,
read with Closest) holds level 0 at (0, 0): each texel the four corner depths of its patch, so one read
gives the exact patch; level k >= 1 (cells of S = 2^k texels) at (W, H - 2H / S): each texel the smallest
depth over the block's (S + 1)^2 corner samples in all four channels, the shallowest point of the surface
over the block (the shared border row and column included: without them the pyramid misses features).

The trace carries an integer cell index (stepping +-1 across a boundary, the child clamped into its parent
on descent: floor(p / S) strands rays on boundaries) and the cell size S as floats, so each loop step is
plain float32 arithmetic a node graph repeats: read the node; if the ray leaves the cell above the node's
top plane, step to the neighbour (and up a level where it crosses the parent's boundary well above the
plane); otherwise move down to the plane and descend, or at a leaf solve the patch's quadratic. A pixel
whose ray has hit idles. After the loop, a short layered search and secant steps on [t, 1] (the study's
hybrid tail) take the rays that have not converged: their t is a guaranteed lower bound of the hit.
"""

import numpy as np

from .ray_math import Result, as_inputs, offset_vector, per_point, refine

F32 = np.float32
TOP_SIZE = 32  # the coarsest level's cells (texels): the study's start level 5
TAIL_LAYERS = 4  # the tail's layered search over [t, 1], before its secant steps
DEFAULT_TAIL_REFINE = 3  # the tail's secant steps: 4 layers + 3 secant + the first read = 8 reads
MIN_STEP = F32(1e-6)  # texels per unit depth: a zero direction component would never leave its cell
# The tests' and the README's budgets (study: p99 0 at 24 + 8 on every map at 20 degrees, 40 + 8 at 10).
DEFAULT_STEPS = 24


# --------------------------------------------------------------------------------------------------
# The pyramid


def top_size(w, h):
    """The coarsest level's cell size: TOP_SIZE, or less on maps smaller than 32 texels."""
    return int(min(TOP_SIZE, w, h))


def check_size(w, h):
    """'' if a (W, H) map can be baked (both sides powers of two, at least 2), else why not."""
    for name, n in (("width", w), ("height", h)):
        if n < 2 or n & (n - 1):
            return "the {} ({} px) is not a power of two of at least 2 px".format(name, n)
    return ""


def level_origin(size, w, h):
    """The atlas texel (x, y) where the level of cells `size` texels wide starts (size 1: level 0)."""
    return (0 if size == 1 else w), max(h - 2 * h // size, 0)


def bake(depth, top=None):
    """The atlas (H, 1.5 W, 4) float32 of a tiling depth map (H, W) in [0, 1] (powers of two)."""
    depth = np.ascontiguousarray(depth, F32)
    h, w = depth.shape
    problem = check_size(w, h)
    if problem:
        raise ValueError("max-mip needs a power-of-two map: " + problem)
    top = top_size(w, h) if top is None else int(top)
    atlas = np.zeros((h, w + w // 2, 4), F32)
    right = np.roll(depth, -1, axis=1)
    atlas[:, :w, 0], atlas[:, :w, 1] = depth, right
    atlas[:, :w, 2], atlas[:, :w, 3] = np.roll(depth, -1, axis=0), np.roll(right, -1, axis=0)
    # Level 1: the 3x3 corner samples of each 2x2 block; each level above: the 2x2 minimum of the one
    # below (the inclusive ranges of the four children cover the parent's).
    corner = atlas[:, :w].min(axis=2)  # per cell, its patch's shallowest corner
    size, level = 2, corner
    while size <= top:
        level = np.minimum(
            np.minimum(level[0::2, 0::2], level[0::2, 1::2]), np.minimum(level[1::2, 0::2], level[1::2, 1::2])
        )
        ox, oy = level_origin(size, w, h)
        atlas[oy : oy + h // size, ox : ox + w // size] = level[..., None]
        size *= 2
    return atlas


class MaxMipField:
    """A depth map's atlas and the depth field the tail reads (a numpy_parallax.HeightField or any
    vectorised uv -> depth callable on the same surface)."""

    def __init__(self, atlas, depth_at, w, h, top=None):
        self.atlas = np.ascontiguousarray(atlas, F32)
        self.depth_at = depth_at
        self.w, self.h = int(w), int(h)
        self.top = top_size(w, h) if top is None else int(top)

    @property
    def size(self):
        return np.array([self.w, self.h], dtype=np.float64)

    def read(self, u, v):
        """The atlas texel at atlas UV (u, v), as an Image Texture node with Closest interpolation."""
        ah, aw = self.atlas.shape[:2]
        x = np.clip(np.floor(u * F32(aw)).astype(np.int64), 0, aw - 1)
        y = np.clip(np.floor(v * F32(ah)).astype(np.int64), 0, ah - 1)
        return self.atlas[y, x]


def field_of(heights):
    """The MaxMipField of a numpy_parallax.HeightField (its texel depths, as api.max_mip_image bakes
    them), baked once per field and kept on it."""
    cached = getattr(heights, "_max_mip_field", None)
    if cached is None:
        if not hasattr(heights, "values"):
            raise ValueError("the max-mip method needs a HeightField (an image's pixels), got {!r}".format(heights))
        depth = np.clip(heights.values * heights.a + heights.b, F32(0.0), F32(1.0)).astype(F32)
        h, w = depth.shape
        cached = heights._max_mip_field = MaxMipField(bake(depth), heights, w, h)
    return cached


def depth_of(values, convention="HEIGHT", invert=False):
    """The depth (H, W) in [0, 1] of a stored height channel, as HeightField reads it at texel centres."""
    values = np.asarray(values, F32)
    flip = (convention == "HEIGHT") != bool(invert)
    return np.clip(F32(1.0) - values if flip else values, F32(0.0), F32(1.0)).astype(F32)


# --------------------------------------------------------------------------------------------------
# The trace, op for op as node_groups.max_mip builds it


def _div(a, b):
    """Blender's Math Divide: 0 where the divisor is 0."""
    a, b = np.broadcast_arrays(np.asarray(a, F32), np.asarray(b, F32))
    return np.divide(a, b, out=np.zeros(a.shape, F32), where=b != 0)


def _pick(flag, yes, no):
    """A Mix node's float blend by a 0/1 factor: exactly `yes` or `no`."""
    return np.where(flag > 0, yes, no).astype(F32)


def _f(x):
    return np.asarray(x, F32)


def ray_constants(start, p, w, h):
    """(S0X, S0Y, DX, DY, SX, SY, UX, UY, Reach): the ray in texel coordinates x = u W - 0.5 (its start,
    and texels per unit of depth with each component's magnitude at least MIN_STEP), the step signs
    (+1 / -1), whether it steps up each axis (1 / 0) and its largest component (the travel per unit depth
    that 'one cell of travel' is measured in)."""
    s0x = _f(_f(start[:, 0] * F32(w)) - F32(0.5))
    s0y = _f(_f(start[:, 1] * F32(h)) - F32(0.5))
    out, signs, ups, mags = [s0x, s0y], [], [], []
    for k, n in ((0, w), (1, h)):
        d = _f(p[:, k] * F32(-n))
        up = _f(F32(1.0) - _f(d < F32(0.0)))
        sign = _f(_f(up * F32(2.0)) - F32(1.0))
        mag = _f(np.maximum(np.abs(d), MIN_STEP))
        out.append(_f(mag * sign))
        signs.append(sign)
        ups.append(up)
        mags.append(mag)
    return (*out, *signs, *ups, _f(np.maximum(mags[0], mags[1])))


def initial_state(s0x, s0y, top):
    """(T, CX, CY, S, Done) at the top of the relief, in the top level's cell under the start."""
    top = F32(top)
    zero = np.zeros_like(s0x)
    return [zero, _f(np.floor(_f(s0x / top))), _f(np.floor(_f(s0y / top))), np.full_like(s0x, top), zero]


def step(field, state, ray):
    """One loop step (one atlas read): the state (T, CX, CY, S, Done) after it, op for op
    node_groups.max_mip.step_nodes. A pixel with Done = 1 keeps its state."""
    t, cx, cy, s, done = state
    s0x, s0y, dx, dy, sx, sy, ux, uy, reach = ray
    w, h = F32(field.w), F32(field.h)
    one = F32(1.0)
    # The node's atlas texel: the cell index wrapped to the level (floored modulo), at the level's origin.
    leaf = _f(s < F32(1.5))
    cells_x, cells_y = _f(w / s), _f(h / s)
    ix = _f(cx - _f(cells_x * np.floor(_f(cx / cells_x))))
    iy = _f(cy - _f(cells_y * np.floor(_f(cy / cells_y))))
    u = _f(_f(_f(_f(_f(one - leaf) * w) + ix) + F32(0.5)) / F32(1.5 * field.w))
    v = _f(_f(_f(np.maximum(_f(h - _div(F32(2.0) * h, s)), F32(0.0)) + iy) + F32(0.5)) / h)
    rgba = field.read(u, v)
    r, g, b, a = (_f(rgba[:, i]) for i in range(4))
    top = _f(np.minimum(np.minimum(r, g), np.minimum(b, a)))  # the node's shallowest depth
    # Where the ray leaves the cell: the exit plane's depth along each axis, the nearer one.
    tx = _f(_f(_f(_f(cx + ux) * s) - s0x) / dx)
    ty = _f(_f(_f(_f(cy + uy) * s) - s0y) / dy)
    exit_x = _f(one - _f(ty < tx))
    t_exit = _f(np.minimum(tx, ty))
    # Leaf: the ray against the bilinear patch from T on, g(tau) = C + B tau + A tau^2 (depth below it),
    # A = -e DX DY; its first root -2C / (B + sqrt(B^2 - 4AC)), accurate in float32 (the study).
    fx = _f(_f(_f(dx * t) + s0x) - cx)
    fy = _f(_f(_f(dy * t) + s0y) - cy)
    bu, bv = _f(g - r), _f(b - r)
    e = _f(_f(a - g) - bv)
    eu = _f(_f(e * fy) + bu)  # d depth / dx at (fx, fy)
    ev = _f(_f(e * fx) + bv)  # d depth / dy
    h0 = _f(_f(_f(eu * fx) + r) + _f(bv * fy))
    h1 = _f(_f(dx * eu) + _f(dy * ev))
    exy = _f(_f(e * dx) * dy)
    qb = _f(one - h1)
    qc = _f(t - h0)
    disc = _f(_f(_f(exy * F32(4.0)) * qc) + _f(qb * qb))
    den = _f(qb + np.sqrt(np.maximum(disc, F32(0.0))))
    tau = _div(_f(qc * F32(-2.0)), den)
    inside = _f(one - _f(qc < F32(0.0)))  # already at or below the patch
    span = _f(t_exit - t)
    root = _f(_f(_f(one - _f(disc < F32(0.0))) * _f(den > F32(0.0))) * _f(one - _f(tau > span)))
    hit = _f(leaf * np.maximum(inside, root))
    t_hit = _f(_f(np.maximum(tau, F32(0.0)) * _f(one - inside)) + t)
    # Inner node: down to its top plane and into the child there, unless the ray leaves above the plane.
    descend = _f(_f(one - leaf) * _f(one - _f(t_exit < top)))
    t_down = _f(np.maximum(t, top))
    half = _f(s * F32(0.5))
    lo_x, lo_y = _f(cx * F32(2.0)), _f(cy * F32(2.0))
    kx = _f(np.minimum(np.maximum(np.floor(_f(_f(_f(dx * t_down) + s0x) / half)), lo_x), _f(lo_x + one)))
    ky = _f(np.minimum(np.maximum(np.floor(_f(_f(_f(dy * t_down) + s0y) / half)), lo_y), _f(lo_y + one)))
    # Otherwise across the exit boundary; up a level where that crosses the parent's boundary at least
    # one cell of travel above the node's top plane (below the top level).
    nx = _f(_f(sx * exit_x) + cx)
    ny = _f(_f(sy * _f(one - exit_x)) + cy)
    px, py = np.floor(_f(nx * F32(0.5))), np.floor(_f(ny * F32(0.5)))
    crossed = np.abs(_f(_f(px - np.floor(_f(cx * F32(0.5)))) + _f(py - np.floor(_f(cy * F32(0.5))))))
    far = _f(one - _f(_f(_f(top - t_exit) * reach) < s))
    up = _f(_f(crossed * far) * _f(s < F32(field.top)))
    ax, ay, a_s = _pick(up, px, nx), _pick(up, py, ny), _pick(up, _f(s * F32(2.0)), s)
    t_across = _f(np.maximum(t_exit, t))
    # The next state: hit, descend or across; a done pixel idles.
    new_t = _pick(hit, t_hit, _pick(descend, t_down, t_across))
    new_cx = _pick(descend, kx, _pick(hit, cx, ax))
    new_cy = _pick(descend, ky, _pick(hit, cy, ay))
    new_s = _pick(descend, half, _pick(hit, s, a_s))
    bottom = _f(one - _f(new_t < one))
    new_t = _f(np.minimum(new_t, one))
    new_done = _f(np.maximum(hit, bottom))
    return [_pick(done, old, new) for old, new in zip(state, (new_t, new_cx, new_cy, new_s, new_done))]


def tail(depth_at, start, p, t_low, refine_steps=DEFAULT_TAIL_REFINE):
    """The hybrid tail from a lower bound t_low of the hit: read there, march TAIL_LAYERS equal layers
    down to depth 1, then `refine_steps` secant steps on the bracket. Returns the hit depth (N,)."""
    neg_p = _f(-p)
    at = lambda t_: _f(_f(t_[:, None] * neg_p) + start)
    ta = _f(t_low)
    ga = _f(ta - depth_at(at(ta)))
    found = _f(ga >= F32(0.0))
    tb = _pick(found, ta, np.ones_like(ta))
    gb = _pick(found, ga, np.zeros_like(ta))
    dt = _f(_f(F32(1.0) - ta) * F32(1.0 / TAIL_LAYERS))
    base = ta
    for j in range(1, TAIL_LAYERS + 1):
        tj = _f(_f(dt * F32(j)) + base)
        gj = _f(tj - depth_at(at(tj)))
        newly = _f(_f(F32(1.0) - found) * _f(gj >= F32(0.0)))
        still = _f(_f(F32(1.0) - found) * _f(F32(1.0) - newly))
        tb, gb = _pick(newly, tj, tb), _pick(newly, gj, gb)
        ta, ga = _pick(still, tj, ta), _pick(still, gj, ga)
        found = _f(np.maximum(found, newly))
    _, t_f = refine(depth_at, start, p, ta, ga, tb, gb, int(refine_steps), "secant")
    return t_f


def tail_reads(refine_steps=DEFAULT_TAIL_REFINE):
    return 1 + TAIL_LAYERS + int(refine_steps)


def trace(uv, view, field, scale, steps=DEFAULT_STEPS, refine_steps=DEFAULT_TAIL_REFINE, reference=0.0, info=None):
    """The max-mip method: `steps` traversal reads of the atlas, then the tail (tail_reads more reads of
    the depth field) for the rays that have not hit. Returns numpy_parallax.Result; `info` (a dict), if
    given, receives 'done' (N,) 1 where the traversal converged and 'converged_at' (N,) the read it did
    (steps + 1 where it did not)."""
    uv, view = as_inputs(uv, view)
    p = offset_vector(view, scale)
    start = _f(_f(p * per_point(reference, uv.shape[0])) + uv)
    ray = ray_constants(start, p, field.w, field.h)
    state = initial_state(ray[0], ray[1], field.top)
    converged_at = np.full(uv.shape[0], int(steps) + 1)
    for k in range(int(steps)):
        state = step(field, state, ray)
        if info is not None:
            converged_at = np.where((state[4] > 0) & (converged_at > steps), k + 1, converged_at)
    t, done = state[0], state[4]
    t_f = _pick(done, t, tail(field.depth_at, start, p, t, refine_steps))
    if info is not None:
        info.update(done=done, converged_at=converged_at)
    neg_p = _f(-p)
    return Result(_f(_f(t_f[:, None] * neg_p) + start), t_f, int(steps) + tail_reads(refine_steps))


# --------------------------------------------------------------------------------------------------
# The exact reference: every bilinear patch the ray crosses, its quadratic solved in float64


def exact_hit(uv, view, depth, scale, reference=0.0, max_cells=None):
    """First intersection (uv (N, 2), depth (N,)) of the view ray with the bilinear, tiling depth map
    `depth` (H, W), in float64: the ray walks the patches between texel centres cell by cell (a 2D DDA)
    and solves each patch's quadratic. V.z is floored as numpy_parallax.offset_vector floors it, so the
    reference traces the same ray the methods do."""
    uv, view = as_inputs(uv, view)
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    p = offset_vector(view, 1.0).astype(np.float64) * np.asarray(scale, np.float64).reshape(-1, 1)
    start = uv.astype(np.float64) + p * np.asarray(reference, np.float64).reshape(-1, 1)
    s0 = start * (w, h) - 0.5
    dirs = -p * (w, h)
    n = uv.shape[0]
    cell = np.floor(s0)
    t = np.zeros(n)
    hit_t = np.ones(n)
    todo = np.arange(n)
    limit = max_cells or int(np.max(np.abs(dirs).sum(axis=1), initial=0.0)) + 8
    for _ in range(limit):
        if todo.size == 0:
            break
        c, tt, dd, ss = cell[todo], t[todo], dirs[todo], s0[todo]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = c + (dd > 0)
            texit = np.where(dd != 0, (bound - ss) / dd, np.inf)
        t_exit = np.minimum(np.minimum(texit[:, 0], texit[:, 1]), 1.0)
        tau = _patch_root(d, c, ss + dd * tt[:, None] - c, dd, tt, t_exit - tt)
        found = np.isfinite(tau) | (t_exit >= 1.0)
        hit_t[todo[found]] = np.where(np.isfinite(tau[found]), tt[found] + tau[found], 1.0)
        keep = ~found
        axis = (texit[:, 1] < texit[:, 0]).astype(int)
        rows = np.flatnonzero(keep)
        step_sign = np.sign(dd[rows, axis[rows]])
        cell[todo[rows], axis[rows]] += np.where(step_sign == 0, 1.0, step_sign)
        t[todo[rows]] = t_exit[rows]
        todo = todo[keep]
    hit_t = np.minimum(hit_t, 1.0)
    return start - p * hit_t[:, None], hit_t


def _patch_root(d, cell, f0, dd, t0, span):
    """The smallest tau in [0, span] with t0 + tau >= the patch's depth along the ray, else inf."""
    h, w = d.shape
    i = cell[:, 0].astype(np.int64) % w
    j = cell[:, 1].astype(np.int64) % h
    d00, d10 = d[j, i], d[j, (i + 1) % w]
    d01, d11 = d[(j + 1) % h, i], d[(j + 1) % h, (i + 1) % w]
    bu, bv, e = d10 - d00, d01 - d00, d11 - d10 - d01 + d00
    fx, fy = f0[:, 0], f0[:, 1]
    h0 = d00 + bu * fx + bv * fy + e * fx * fy
    h1 = dd[:, 0] * (bu + e * fy) + dd[:, 1] * (bv + e * fx)
    qa, qb, qc = -e * dd[:, 0] * dd[:, 1], 1.0 - h1, t0 - h0
    out = np.full(qa.shape, np.inf)
    out[qc >= 0] = 0.0
    disc = qb * qb - 4 * qa * qc
    ok = (qc < 0) & (disc >= 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (qb + np.where(qb >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(qa != 0, q / qa, np.inf)
        r2 = np.where(q != 0, qc / q, np.inf)
    for r in (r1, r2):
        good = ok & np.isfinite(r) & (r >= 0) & (r <= span)
        out = np.where(good & (r < out), r, out)
    return out
