"""Parallax mapping in numpy: the oracle the node groups are tested against, and the engine for sweeps.

Imports no bpy. Every function is vectorised over N shading points and works in float32 with the same
operation order as the node groups, so that a fixed-layer `steep` or `pom` agrees with the tutorial's
GLSL (and with Cycles) to float precision.

Conventions (shared with the node groups):
- `uv` is (N, 2) texture coordinates; `view` is (N, 3) the unit tangent-space vector from the surface
  toward the viewer (x along +U, y along +V, z along the normal).
- Depth is normalised: 0 is the top of the relief, 1 the deepest point. `scale` is the relief depth in UV
  units (the tutorial's heightScale). `reference` is the depth of the polygon's plane inside the relief:
  0 means the polygon is the top (the tutorial), 0.5 that half the relief sinks and half rises.
- The ray is parametrised by its depth t below the top plane: uv(t) = uv_start - P * t, with
  P = V.xy / max(V.z, MIN_VIEW_Z) * scale and uv_start = uv + P * reference (the floor bounds the shift at
  grazing and silhouette views; node_groups.spec.MIN_VIEW_Z says why).
- Physical units: `view` is instead `surface_view(...)`, the view vector in the dual basis of
  (dP/du, dP/dv, W) with W the displacement per unit of Scale; `scale` is then the Displacement node's
  Scale and `reference` is 1 - Midlevel. Adaptive layer counts take the cosine to the normal as `cos`.
"""

import numpy as np

from . import cone_maps, max_mip
from ._deps import node_groups  # the vocabulary only (node_groups.spec is pure Python, no bpy)
from .ray_math import F32, Result, as_inputs, offset_vector, per_point, refine, safe_div, sample_image
from .ray_math import MIN_VIEW_Z as MIN_VIEW_Z  # the oracle's floor, named here too (tests, docs)

METHODS = node_groups.METHODS
INTERPOLATIONS = node_groups.spec.INTERPOLATIONS
EXTENSIONS = node_groups.spec.EXTENSIONS
MAX_SHIFT_RATIO = node_groups.spec.MAX_SHIFT_RATIO


# --------------------------------------------------------------------------------------------------
# Height field sampling (mirrors Cycles' CPU image lookup)


class HeightField:
    """A height image as the node groups read it: one channel, depth or height convention, clamped.

    `values` is the (H, W) channel as stored (row 0 at v = 0). With `convention="HEIGHT"` 1 is the top
    of the relief; with `"DEPTH"` 0 is. `invert` flips either. The sampled depth is clamped to [0, 1].
    """

    def __init__(self, values, convention="HEIGHT", invert=False, interpolation="Linear", extension="REPEAT"):
        self.values = np.ascontiguousarray(values, dtype=F32)
        if self.values.ndim != 2:
            raise ValueError(f"height values must be a 2D array, got shape {self.values.shape}")
        if convention not in ("HEIGHT", "DEPTH"):
            raise ValueError(f"convention must be 'HEIGHT' or 'DEPTH', got {convention!r}")
        self.interpolation = interpolation
        self.extension = extension
        flip = (convention == "HEIGHT") != bool(invert)
        # depth = raw * a + b, the same multiply-add the sampler node group does.
        self.a, self.b = (F32(-1.0), F32(1.0)) if flip else (F32(1.0), F32(0.0))

    @property
    def size(self):
        h, w = self.values.shape
        return np.array([w, h], dtype=np.float64)

    def __call__(self, uv):
        return clamp_depth(self.unclamped(uv))

    def unclamped(self, uv):
        """The depth before the clamp to [0, 1], as the layer march's sampler reads it."""
        raw = sample_image(self.values, uv, self.interpolation, self.extension)
        return (raw * self.a + self.b).astype(F32)


class TiledHeightField(HeightField):
    """A UDIM height as the node groups read it: each read clamped into the tiles' rectangle
    (node_groups.parts.clamp_to_tiles), then sampled in the tile floor(u), floor(v) at the UV less the
    tile's corner, with the image's interpolation and extension inside that tile (as Cycles does: a
    bilinear read by a tile's edge wraps or extends within the tile, like the user's own textures).

    `tiles` maps (tile u, tile v) -> (H, W) values (tile 1001 is (0, 0)); they must fill `rect`
    (u0, v0, u1, v1). `size` is the first tile's, as the Normal output's step takes it."""

    def __init__(self, tiles, rect, convention="HEIGHT", invert=False, interpolation="Linear", extension="REPEAT"):
        u0, v0, u1, v1 = (int(x) for x in rect)
        missing = [(u, v) for v in range(v0, v1) for u in range(u0, u1) if (u, v) not in tiles]
        if missing:
            raise ValueError(f"tiles {missing} of the rectangle {rect} are missing")
        first = tiles[(u0, v0)]
        super().__init__(first, convention, invert, interpolation, extension)
        self.tiles = {k: np.ascontiguousarray(v, dtype=F32) for k, v in tiles.items()}
        self.lo = np.array([u0, v0], dtype=F32)
        self.hi = np.array([u1, v1], dtype=F32) - F32(node_groups.spec.TILE_EDGE)

    def bound_uv(self, uv):
        """A UV clamped into the tiles (Vector Math Maximum then Minimum, in float32)."""
        return np.minimum(np.maximum(np.asarray(uv, F32), self.lo), self.hi).astype(F32)

    def unclamped(self, uv):
        uv = self.bound_uv(uv)
        cell = np.floor(uv).astype(np.int64)
        local = (uv - cell.astype(F32)).astype(F32)
        raw = np.zeros(uv.shape[:-1], dtype=F32)
        for (tu, tv), values in self.tiles.items():
            here = (cell[..., 0] == tu) & (cell[..., 1] == tv)
            if np.any(here):
                raw[here] = sample_image(values, local[here], self.interpolation, self.extension)
        return (raw * self.a + self.b).astype(F32)


def clamp_depth(depth):
    """A depth clamped to [0, 1] (node_groups.parts.clamp_depth)."""
    return np.clip(depth, F32(0.0), F32(1.0)).astype(F32)


# --------------------------------------------------------------------------------------------------
# The methods


def surface_view(incoming, grad_u, grad_v, normal, w):
    """The physical-units view vector (N, 3), as node_groups.parts.surface_view computes it.

    incoming: unit vectors toward the viewer; grad_u, grad_v: the world surface gradients of u and v
    (UV units per metre); normal: the geometric normal; w: the displacement per unit of Scale
    (the normal for World space, M @ normalize(M.T @ N) for Object space)."""
    dot = lambda a, b: np.einsum("ij,ij->i", np.asarray(a, np.float64), np.asarray(b, np.float64))
    vz = safe_div(dot(incoming, normal), dot(normal, w), dtype=np.float64)  # Math Divide: x / 0 = 0
    vx = dot(incoming, grad_u) - dot(grad_u, w) * vz
    vy = dot(incoming, grad_v) - dot(grad_v, w) * vz
    return np.stack([vx, vy, vz], axis=1).astype(F32)


def layer_count(view, layers=None, min_layers=None, max_layers=None, cos=None):
    """Fixed layers, or the tutorial's angle-adaptive mix(max, min, max(cos, 0)) as float32; `cos`
    (the cosine between view and normal) defaults to V.z, which it is in UV units."""
    n = view.shape[0]
    if layers is not None:
        return np.full(n, F32(layers))
    f = np.maximum(view[:, 2] if cos is None else np.asarray(cos, F32).reshape(-1), F32(0.0))
    return (F32(max_layers) * (F32(1.0) - f) + F32(min_layers) * f).astype(F32)


def unroll_count(layers=None, min_layers=None, max_layers=None):
    """How many layer steps the node group unrolls."""
    return int(layers) if layers is not None else int(np.ceil(max_layers))


def dynamic_count(n_layers, steps):
    """The per-pixel step count of a dynamic group (EEVEE's loop): min(ceil(n) + 1, steps). A step is
    active while its layer is above the surface, t < d <= 1, and after ceil(n) steps t = ceil(n) / n >= 1
    up to float32 rounding, which the one more step covers: the steps it leaves out change nothing."""
    n_layers = np.asarray(n_layers, F32)
    return np.minimum(np.ceil(n_layers) + F32(1.0), F32(steps)).astype(np.int64)


def _march(depth_at, uv_start, p, n_layers, steps, read_last=True, counts=None, unclamped=True):
    """The tutorial's layer loop, unrolled to `steps` and carrying its state forward.

    Each step is active while the current layer is above the surface (t < d); an inactive step leaves
    the state unchanged, so the loop behaves as if it had stopped. `counts` (N,): each point runs only
    its own number of steps (a dynamic group's per-pixel loop), the rest inactive. With a fixed count
    (unclamped=True) it reads unclamped depths (a HeightField's `unclamped`, as the groups' march does)
    and clamps the d and prev it returns; adaptive counts read clamped, as their groups do.
    """
    read = getattr(depth_at, "unclamped", depth_at) if unclamped else depth_at
    ld = (F32(1.0) / n_layers).astype(F32)
    neg_delta = (-(p / n_layers[:, None])).astype(F32)
    uv = uv_start.copy()
    t = np.zeros_like(ld)
    d = read(uv)
    prev = np.zeros_like(ld)
    reads = 1
    for k in range(steps):
        active = ((t < d) if counts is None else (t < d) & (k < counts)).astype(F32)
        prev = np.where(active > 0, d, prev).astype(F32)
        uv = (neg_delta * active[:, None] + uv).astype(F32)
        t = (ld * active + t).astype(F32)
        if read_last or k < steps - 1:
            d = read(uv)
            reads += 1
    return uv, t, clamp_depth(d), clamp_depth(prev), ld, neg_delta, reads


def trace(method, uv, view, depth_at, scale, **options):
    """Run one parallax method (_trace); over a UDIM (a depth_at with bound_uv: TiledHeightField) the
    traced UV is clamped into the tiles as the group clamps it, and the mask taken from that UV."""
    result = _trace(method, uv, view, depth_at, scale, **options)
    bound = getattr(depth_at, "bound_uv", None)
    if bound is None:
        return result
    return Result(bound(result.uv), result.depth, result.reads, result.inside)


def _trace(
    method,
    uv,
    view,
    depth_at,
    scale,
    layers=None,
    min_layers=None,
    max_layers=None,
    refine_steps=0,
    reference=0.0,
    cos=None,
    bend=None,
    dynamic=False,
    cone_guard=False,
):
    """Run one parallax method; `depth_at(uv) -> depth` is a HeightField or any vectorised callable.
    dynamic=True (adaptive layers, flat trace): each point marches only dynamic_count(n) steps, as the
    dynamic group's per-pixel loop does in EEVEE.
    bend=(K, M), per point and per unit of scale (surface_bend), traces below the curved surface
    (node_groups.curved); K = M = 0 gives exactly the flat trace.
    `scale` and `reference` are one value or one per point (N,), as a group's linked inputs are (one
    value only with bend). cone_guard: the cone method's safe variant (cone_maps.cone_trace)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; use one of {METHODS}")
    uv, view = as_inputs(uv, view)
    limited = method == "offset_limited"
    p = offset_vector(view, scale, limited=limited)
    if bend is not None:
        ref = F32(reference)  # the curved trace takes one reference plane for every point
        if method not in node_groups.LAYERED:
            raise ValueError("bend needs a layered method {}, got {!r}".format(node_groups.LAYERED, method))
        if dynamic:
            raise ValueError("dynamic is for the flat trace; the curved one is unrolled only")
        n = layer_count(view, layers, min_layers, max_layers, cos)
        steps = unroll_count(layers, min_layers, max_layers)
        return _trace_curved(method, depth_at, uv, p, scale, ref, n, steps, int(refine_steps), bend)
    if method == "cone":  # its own field: the cone map baked from the height field's pixels
        field = cone_maps.field_of(depth_at, guard=cone_guard)
        return cone_maps.cone_trace(uv, view, field, scale, layers, reference)
    if method == "maxmip":  # its own field: the pyramid baked from the height field's pixels
        field = max_mip.field_of(depth_at)
        return max_mip.trace(uv, view, field, scale, layers, refine_steps, reference)
    ref = per_point(reference, uv.shape[0])
    if method in ("parallax", "offset_limited"):
        d = depth_at(uv)
        return Result((uv - p * (d[:, None] - ref)).astype(F32), d, 1)

    uv_start = (p * ref + uv).astype(F32)
    n = layer_count(view, layers, min_layers, max_layers, cos)
    steps = unroll_count(layers, min_layers, max_layers)
    counts = None
    if dynamic:
        if layers is not None:
            raise ValueError("dynamic needs adaptive layers (min_layers, max_layers), not layers={}".format(layers))
        counts = dynamic_count(n, steps)
    if method == "steep":
        uv_s, t, _, _, _, _, reads = _march(
            depth_at, uv_start, p, n, steps, read_last=False, counts=counts, unclamped=layers is not None
        )
        return Result(uv_s, t, reads)
    uv_s, t, d, prev, ld, neg_delta, reads = _march(
        depth_at, uv_start, p, n, steps, counts=counts, unclamped=layers is not None
    )
    if method == "pom":
        prev_uv = (uv_s - neg_delta).astype(F32)
        after = (d - t).astype(F32)
        before = ((prev - t) + ld).astype(F32)
        weight = np.clip(safe_div(after, after - before), 0.0, 1.0).astype(F32)
        one_minus = (F32(1.0) - weight).astype(F32)
        out = (prev_uv * weight[:, None] + uv_s * one_minus[:, None]).astype(F32)
        depth = ((t - ld) * weight + t * one_minus).astype(F32)
        return Result(out, depth, reads)
    # relief / secant: bracket between the layer above the hit and the hit layer.
    t_a = (t - ld).astype(F32)
    g_a = (t_a - prev).astype(F32)
    g_b = (t - d).astype(F32)
    out, depth = refine(depth_at, uv_start, p, t_a, g_a, t, g_b, int(refine_steps), method)
    return Result(out, depth, reads + int(refine_steps))


def _trace_curved(method, depth_at, uv, p, scale, ref, n_layers, steps, refine_steps, bend):
    """trace() below the curved surface, op for op as node_groups.curved (see its docstring)."""
    k, m = (np.asarray(x, F32).reshape(-1) for x in bend)
    k = (k * F32(scale)).astype(F32)
    neg_k = (k * F32(-1.0)).astype(F32)
    neg_pm = (p * ((m * F32(scale)) * F32(-1.0))[:, None]).astype(F32)
    sq = lambda x: ((x - ref) * (x - ref)).astype(F32)
    bent = lambda uv_, q_: (neg_pm * q_[:, None] + uv_).astype(F32)
    start = (p * ref + uv).astype(F32)
    length = curved_ray_length(k)
    ld = (length / n_layers).astype(F32)
    neg_delta = ((p / n_layers[:, None]) * (length * F32(-1.0))[:, None]).astype(F32)
    uv_s, t = start.copy(), np.zeros_like(ld)
    prev = np.zeros_like(ld)
    q = np.full_like(ld, ref * ref)
    d = depth_at(bent(start, q))
    reads = 1
    for _ in range(steps):
        below = (q * neg_k + t).astype(F32)
        active = (below < d).astype(F32)
        prev = np.where(active > 0, d, prev).astype(F32)
        uv_s = (neg_delta * active[:, None] + uv_s).astype(F32)
        t = (ld * active + t).astype(F32)
        q = sq(t)
        d = depth_at(bent(uv_s, q))
        reads += 1
    inside = F32(1.0) - ((q * neg_k + t).astype(F32) < d).astype(F32)  # 0: the ray left the shell
    if method == "steep":
        return Result(bent(uv_s, q), t, reads, inside)  # the last read feeds the mask
    if method == "pom":
        prev_uv = (uv_s - neg_delta).astype(F32)
        below = (q * neg_k + t).astype(F32)
        after = (d - below).astype(F32)
        before = (neg_k * (q - sq((t - ld).astype(F32))) + ((prev - below) + ld)).astype(F32)
        weight = np.clip(safe_div(after, after - before), 0.0, 1.0).astype(F32)
        one_minus = (F32(1.0) - weight).astype(F32)
        out = (prev_uv * weight[:, None] + uv_s * one_minus[:, None]).astype(F32)
        depth = ((t - ld) * weight + t * one_minus).astype(F32)
        return Result(bent(out, sq(depth)), depth, reads, inside)
    t_a = (t - ld).astype(F32)
    g_a = ((sq(t_a) * neg_k + t_a) - prev).astype(F32)
    t_b = t
    g_b = ((q * neg_k + t) - d).astype(F32)
    neg_p = (-p).astype(F32)
    for _ in range(refine_steps):
        if method == "relief":
            t_m = ((t_a + t_b) * F32(0.5)).astype(F32)
        else:
            w = np.clip(safe_div(g_a, g_a - g_b), 0.0, 1.0).astype(F32)
            t_m = ((t_b - t_a) * w + t_a).astype(F32)
        q_m = sq(t_m)
        d_m = depth_at(bent((neg_p * t_m[:, None] + start).astype(F32), q_m))
        g_m = ((q_m * neg_k + t_m) - d_m).astype(F32)
        above = g_m < 0
        t_a, g_a = np.where(above, t_m, t_a), np.where(above, g_m, g_a)
        t_b, g_b = np.where(above, t_b, t_m), np.where(above, g_b, g_m)
    w = np.clip(safe_div(g_a, g_a - g_b), 0.0, 1.0).astype(F32)
    t_f = ((t_b - t_a) * w + t_a).astype(F32)
    return Result(bent((neg_p * t_f[:, None] + start).astype(F32), sq(t_f)), t_f, reads + refine_steps, inside)


def curved_ray_length(k):
    """node_groups.curved.ray_length: min(2 / (1 + sqrt(max(1 - 4k, 0))), 0.5 / max(k, 1/4))."""
    k = np.asarray(k, F32)
    root = np.sqrt(np.maximum((k * F32(-4.0) + F32(1.0)).astype(F32), F32(0.0))).astype(F32)
    return np.minimum(F32(2.0) / (F32(1.0) + root), F32(0.5) / np.maximum(k, F32(0.25))).astype(F32)


def surface_bend(incoming, true_normal, w, jacobian):
    """(K, M, kappa) per point, as node_groups.curved.surface_bend: jacobian (N, 3, 3) holds the
    surface gradients of the smooth world normal's components as rows."""
    f = lambda x: np.asarray(x, np.float64)
    dot = lambda a, b: np.einsum("ij,ij->i", a, b)
    incoming, ng, w = (np.broadcast_to(f(x), np.shape(f(incoming))) for x in (incoming, true_normal, w))
    n_w = dot(ng, w)
    vz = dot(incoming, ng) / n_w
    vt = incoming - vz[:, None] * w
    kk = dot(vt, np.einsum("nij,nj->ni", f(jacobian), vt))
    kappa = kk / dot(vt, vt)
    return kk / (vz * vz * n_w * 2.0), kappa * n_w, kappa


def reads_per_point(method, layers=None, min_layers=None, max_layers=None, refine_steps=0):
    """Texture reads per shading point of a method's node group (the same count `trace` does)."""
    steps = 0 if method not in node_groups.spec.STEPPED else unroll_count(layers, min_layers, max_layers)
    return node_groups.reads_per_point(method, steps, refine_steps)


# --------------------------------------------------------------------------------------------------
# Shading normal: the relief's normal at the traced UV


def normal_step(depth_at, procedural=node_groups.spec.PROCEDURAL_NORMAL_STEP):
    """The difference step (du, dv) the Normal output uses: half a texel of a HeightField."""
    size = getattr(depth_at, "size", None)
    return (procedural, procedural) if size is None else (0.5 / size[0], 0.5 / size[1])


def relief_normal(uv, depth_at, scale, a, b, c, step=None):
    """World normal (N, 3) of the relief at `uv` (the traced UV), as node_groups.parts.relief_normal:
    normalize(c + scale * (d_u depth * a + d_v depth * b)), the derivatives by central differences
    `step` apart. (a, b, c) is the frame's dual basis: tangent_frame(...) in UV units,
    surface_frame(...) in physical units. Four depth reads."""
    uv = np.asarray(uv, F32).reshape(-1, 2)
    su, sv = normal_step(depth_at) if step is None else step
    a, b, c = (np.broadcast_to(np.asarray(x, F32), (uv.shape[0], 3)) for x in (a, b, c))
    derivs = []
    for k, off in enumerate((np.array([su, 0.0], F32), np.array([0.0, sv], F32))):
        diff = (depth_at((uv + off).astype(F32)) - depth_at((uv - off).astype(F32))).astype(F32)
        derivs.append((diff * F32(0.5 / (su if k == 0 else sv))).astype(F32))
    slope = (b * derivs[1][:, None] + a * derivs[0][:, None]).astype(F32)
    n = (slope * F32(scale) + c).astype(np.float64)
    return (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(F32)


def tangent_frame(tangent, bitangent, normal):
    """The UV units' (a, b, c): the world tangent, signed bitangent and normal themselves."""
    return tuple(np.asarray(x, np.float64) for x in (tangent, bitangent, normal))


def surface_frame(grad_u, grad_v, normal, w):
    """The physical units' (a, b, c), as node_groups.parts.surface_frame: c = N / (N.W) and
    a, b = grad u, grad v less their W component along c, so that (a, b, c) is the dual basis of
    (dP/du, dP/dv, W) (N: the shading normal; on a flat face the true one)."""
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)[:, None]
    grad_u, grad_v, normal, w = np.broadcast_arrays(
        *(np.atleast_2d(np.asarray(x, np.float64)) for x in (grad_u, grad_v, normal, w))
    )
    c = normal / dot(normal, w)
    return grad_u - c * dot(grad_u, w), grad_v - c * dot(grad_v, w), c


# --------------------------------------------------------------------------------------------------
# Self-shadowing: the relief's shadow on the traced hit


def light_view(light, a, b, c):
    """The light vector (world, toward the light; (3,) or (N, 3)) in the trace's frame: (L.a, L.b, L.c)
    with (a, b, c) the frame's dual basis ((N, 3) each: tangent_frame in UV units, surface_frame in
    physical ones), as the Shadow output computes it."""
    a, b, c = (np.atleast_2d(np.asarray(x, np.float64)) for x in (a, b, c))
    light = np.broadcast_to(np.asarray(light, np.float64), a.shape)
    return np.stack([np.einsum("ij,ij->i", light, x) for x in (a, b, c)], axis=1).astype(F32)


def shadow(uv, depth, light, depth_at, scale, steps, mode="HARD", softness=20.0):
    """The Shadow output (N,) of node_groups.shadow, op for op: from the hit (uv (N, 2), depth (N,):
    the trace's UV and Depth) march `steps` equal steps up to the top of the relief toward `light`
    ((N, 3) in the trace's frame, light_view), keeping the largest (ray depth - relief depth) x
    falloff. HARD: 1 - (that > SHADOW_BIAS); SOFT: 1 - clamp(softness x that) with a falloff from 1 to
    1/steps (Tatarchuk 2006). 0 where the light is below the surface. `steps` more reads."""
    uv = np.asarray(uv, F32).reshape(-1, 2)
    t = np.asarray(depth, F32).reshape(-1)
    lv = np.asarray(light, F32).reshape(-1, 3)
    p = offset_vector(lv, scale)  # L.z floored at MIN_VIEW_Z, as the view's V.z
    ld = (t * F32(1.0 / steps)).astype(F32)
    delta = (p * ld[:, None]).astype(F32)
    fd = F32(1.0 / steps) if mode == "SOFT" else F32(0.0)
    occ = np.zeros_like(t)
    f = np.ones_like(t)
    for _ in range(int(steps)):
        uv = (uv + delta).astype(F32)
        t = (t - ld).astype(F32)
        above = ((t - depth_at(uv)).astype(F32) * f).astype(F32)
        occ = np.maximum(occ, above)
        f = (f - fd).astype(F32)
    if mode == "HARD":
        lit = (F32(1.0) - (occ > F32(node_groups.spec.SHADOW_BIAS)).astype(F32)).astype(F32)
    else:
        lit = (F32(1.0) - np.clip((occ * F32(softness)).astype(F32), F32(0.0), F32(1.0))).astype(F32)
    return (lit * (lv[:, 2] > 0).astype(F32)).astype(F32)


def exact_shadow(uv, depth, light, depth_at, scale, texel_size=None, substeps=4):
    """Whether the straight ray from the hit toward `light` (trace frame) passes under the relief before
    it leaves the top (1 lit, 0 shadowed), marched at a quarter texel in float64: what true
    displacement's shadow ray sees of the relief (for the bench's reading of the step count)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    t0 = np.asarray(depth, np.float64).reshape(-1)
    lv = np.asarray(light, np.float64).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(lv[:, 2:3] > 0, lv[:, :2] / lv[:, 2:3], 0.0) * scale
    size = np.asarray(texel_size if texel_size is not None else getattr(depth_at, "size", (1024, 1024)))
    span = np.max(np.abs(p) * size, axis=1) * t0
    n = int(min(max(np.max(span, initial=0.0) * substeps, 16), 4000))
    lit = np.ones(uv.shape[0])
    for k in range(1, n + 1):
        s = t0 * k / n
        ray = t0 - s
        surf = depth_at((uv + p * s[:, None]).astype(F32)).astype(np.float64)
        lit = np.where(ray - surf > 1e-6, 0.0, lit)
    return (lit * (lv[:, 2] > 0)).astype(F32)


# --------------------------------------------------------------------------------------------------
# Ground truth: the first hit of the view ray with the height field


def exact_hit(uv, view, depth_at, scale, reference=0.0, texel_size=None, substeps=4, bisections=40):
    """First intersection of the view ray with the interpolated height field, in float64.

    Marches the ray at a quarter texel in UV (and at most 1/512 in depth), then bisects the first
    bracket. Returns (uv_hit (N, 2), depth (N,)). This is what true displacement shows.
    """
    uv, view = as_inputs(uv, view)
    uv = uv.astype(np.float64)
    view = view.astype(np.float64)
    p = view[:, :2] / view[:, 2:3] * scale
    uv_start = uv + p * reference
    size = np.asarray(texel_size if texel_size is not None else getattr(depth_at, "size", (1024, 1024)))
    span_texels = np.max(np.abs(p) * size, axis=1)
    steps = int(min(max(np.max(span_texels) * substeps, 512), 20000))

    def g(t, idx):
        return t - depth_at((uv_start[idx] - p[idx] * t[:, None]).astype(F32)).astype(np.float64)

    n = uv.shape[0]
    lo = np.zeros(n)
    hi = np.ones(n)  # depth <= 1, so the ray is below the field by t = 1 at the latest
    todo = np.flatnonzero(g(np.zeros(n), np.arange(n)) < 0)
    hi[np.setdiff1d(np.arange(n), todo)] = 0.0
    for k in range(1, steps + 1):
        if todo.size == 0:
            break
        t = np.full(todo.size, k / steps)
        hit = g(t, todo) >= 0
        lo[todo[hit]] = (k - 1) / steps
        hi[todo[hit]] = k / steps
        todo = todo[~hit]
    everyone = np.arange(n)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        below = g(mid, everyone) >= 0
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    return uv_start - p * hi[:, None], hi


# --------------------------------------------------------------------------------------------------
# Error metrics


def texel_error(uv_a, uv_b, size):
    """Per-point distance between two UV sets, in texels of a (W, H) texture."""
    d = (np.asarray(uv_a, np.float64) - np.asarray(uv_b, np.float64)) * np.asarray(size, np.float64)
    return np.hypot(d[..., 0], d[..., 1])


def error_summary(err):
    """mean / p95 / p99 / max of a texel-error array, ignoring NaN (pixels one side does not cover)."""
    err = np.asarray(err, np.float64).ravel()
    err = err[np.isfinite(err)]
    if err.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    return {
        "mean": float(err.mean()),
        "p95": float(np.percentile(err, 95)),
        "p99": float(np.percentile(err, 99)),
        "max": float(err.max()),
        "n": int(err.size),
    }


def texel_footprint(uv_image, size):
    """Texels per pixel of an (H, W, 2) UV render: the larger of the steps to the next pixel in x
    and y (NaN where a neighbour is missing). Where it exceeds 1 / dicing_rate, a true-displacement
    render undersamples the height map and stops being a reference."""
    uv = np.asarray(uv_image, np.float64) * np.asarray(size, np.float64)
    step = np.full(uv.shape[:2], np.nan)
    dx = np.hypot(*np.moveaxis(uv[:, 1:] - uv[:, :-1], -1, 0))
    dy = np.hypot(*np.moveaxis(uv[1:] - uv[:-1], -1, 0))
    step[:-1, :-1] = np.maximum(dx[:-1], dy[:, :-1])
    return step
