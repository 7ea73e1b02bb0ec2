"""What every numpy trace shares (numpy_parallax, cone_maps, max_mip): image sampling as Cycles' CPU
lookup does it, input shaping, Blender's safe divide, the offset vector P, the Result and the bracket
refinement. Imports no bpy and none of the tracers, so each of them imports it without a cycle;
numpy_parallax's conventions (its docstring) hold here."""

import numpy as np

from ._deps import node_groups  # the vocabulary only (node_groups.spec is pure Python, no bpy)

INTERPOLATIONS = node_groups.spec.INTERPOLATIONS
EXTENSIONS = node_groups.spec.EXTENSIONS
F32 = np.float32
LUMINANCE = (0.2126, 0.7152, 0.0722)  # Blender's colour to float (the L channel), Rec. 709 weights
MIN_VIEW_Z = F32(node_groups.spec.MIN_VIEW_Z)  # V.z is floored here before P's divide, as in the groups


def _wrap(i, n, extension):
    """Texel indices and a validity mask for one axis, per Blender's extension modes."""
    if extension == "REPEAT":
        return np.mod(i, n), None
    if extension == "EXTEND":
        return np.clip(i, 0, n - 1), None
    if extension == "MIRROR":
        m = np.abs(i + (i < 0)) % (2 * n)
        return np.where(m >= n, 2 * n - m - 1, m), None
    if extension == "CLIP":
        return np.clip(i, 0, n - 1), (i >= 0) & (i < n)
    raise ValueError(f"unknown extension {extension!r}; use one of {EXTENSIONS}")


def _bspline_weights(f):
    """Cubic B-spline weights, as Cycles uses for Cubic and Smart interpolation."""
    w0 = (1.0 / 6.0) * (f * (f * (-f + 3.0) - 3.0) + 1.0)
    w1 = (1.0 / 6.0) * (f * f * (3.0 * f - 6.0) + 4.0)
    w2 = (1.0 / 6.0) * (f * (f * (-3.0 * f + 3.0) + 3.0) + 1.0)
    w3 = (1.0 / 6.0) * (f * f * f)
    return (w0, w1, w2, w3)


def sample_image(data, uv, interpolation="Linear", extension="REPEAT"):
    """Sample a (H, W) float array at uv (N, 2); row 0 is v = 0, as in Blender's pixel buffers."""
    data = np.asarray(data, dtype=F32)
    h, w = data.shape
    u = np.asarray(uv[..., 0], dtype=F32)
    v = np.asarray(uv[..., 1], dtype=F32)

    def texel(ix, iy):
        jx, okx = _wrap(ix, w, extension)
        jy, oky = _wrap(iy, h, extension)
        val = data[jy, jx]
        if okx is not None:
            val = np.where(okx & oky, val, F32(0.0))
        return val

    if interpolation == "Closest":
        return texel(np.floor(u * w).astype(np.int64), np.floor(v * h).astype(np.int64))
    x = u * F32(w) - F32(0.5)
    y = v * F32(h) - F32(0.5)
    fx, fy = np.floor(x), np.floor(y)
    tx, ty = (x - fx).astype(F32), (y - fy).astype(F32)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    if interpolation == "Linear":
        return (F32(1) - ty) * ((F32(1) - tx) * texel(ix, iy) + tx * texel(ix + 1, iy)) + ty * (
            (F32(1) - tx) * texel(ix, iy + 1) + tx * texel(ix + 1, iy + 1)
        )
    if interpolation in ("Cubic", "Smart"):
        wx, wy = _bspline_weights(tx), _bspline_weights(ty)
        out = np.zeros_like(tx)
        for j in range(4):
            row = np.zeros_like(tx)
            for i in range(4):
                row = row + wx[i] * texel(ix + i - 1, iy + j - 1)
            out = out + wy[j] * row
        return out.astype(F32)
    raise ValueError(f"unknown interpolation {interpolation!r}; use one of {INTERPOLATIONS}")


def as_inputs(uv, view):
    uv = np.asarray(uv, dtype=F32).reshape(-1, 2)
    view = np.asarray(view, dtype=F32).reshape(-1, 3)
    if uv.shape[0] != view.shape[0]:
        raise ValueError(f"uv has {uv.shape[0]} points but view has {view.shape[0]}")
    return uv, view


def per_point(value, n):
    """A setting given once or per point (N,), as float32 shaped to broadcast over (N, k) arrays."""
    value = np.asarray(value, dtype=F32)
    if value.ndim == 0:
        return value
    if value.shape != (n,):
        raise ValueError(f"a per-point setting must have shape ({n},), got {value.shape}")
    return value[:, None]


def offset_vector(view, scale, limited=False):
    """P: the UV shift from the top of the relief to its bottom along the view ray. V.z is floored at
    MIN_VIEW_Z (Math Maximum, which like fmax ignores a NaN), then divides as Vector Math Divide does
    (0 per component where the divisor is 0), so |P| <= |V.xy| * MAX_SHIFT_RATIO * scale."""
    vxy = view[:, :2]
    scale = per_point(scale, view.shape[0])
    if limited:
        return (vxy * scale).astype(F32)
    return (safe_div(vxy, np.fmax(view[:, 2:3], MIN_VIEW_Z)) * scale).astype(F32)


class Result:
    """Displaced UV (N, 2), depth at the hit (N,), mask (N,: inside the UV square, and for curved
    traces inside the relief's shell) and texture reads per point."""

    def __init__(self, uv, depth, reads, inside=None):
        self.uv = uv.astype(F32)
        self.depth = depth.astype(F32)
        self.reads = int(reads)
        square = (self.uv >= 0.0) & (self.uv <= 1.0)
        self.mask = (square[:, 0] & square[:, 1]).astype(F32)
        self.inside = None if inside is None else np.asarray(inside, F32)  # curved: 0 where the ray left the shell
        if inside is not None:
            self.mask = (self.mask * self.inside).astype(F32)


def refine(depth_at, uv_start, p, t_a, g_a, t_b, g_b, steps, kind):
    """Shrink the bracket [a above, b below] by bisection (relief) or regula falsi (secant)."""
    neg_p = (-p).astype(F32)
    for _ in range(steps):
        if kind == "relief":
            t_m = ((t_a + t_b) * F32(0.5)).astype(F32)
        else:
            w = np.clip(safe_div(g_a, g_a - g_b), 0.0, 1.0).astype(F32)
            t_m = ((t_b - t_a) * w + t_a).astype(F32)
        uv_m = (neg_p * t_m[:, None] + uv_start).astype(F32)
        g_m = (t_m - depth_at(uv_m)).astype(F32)
        above = g_m < 0
        t_a, g_a = np.where(above, t_m, t_a), np.where(above, g_m, g_a)
        t_b, g_b = np.where(above, t_b, t_m), np.where(above, g_b, g_m)
    w = np.clip(safe_div(g_a, g_a - g_b), 0.0, 1.0).astype(F32)
    t_f = ((t_b - t_a) * w + t_a).astype(F32)
    return (neg_p * t_f[:, None] + uv_start).astype(F32), t_f


def safe_div(a, b, dtype=F32):
    """Blender's Math Divide (and Vector Math Divide, per component): 0 where the divisor is 0."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype), np.asarray(b, dtype))
    return np.divide(a, b, out=np.zeros(a.shape, dtype), where=b != 0)
