"""Image Texture projections in numpy: Flat on any vector and Cycles' Box mapping (no bpy).

Box (Cycles `svm_node_tex_image_box`, kernel/svm/image.h): the object-space shading normal N picks
per-axis weights from |N| / (|N.x| + |N.y| + |N.z|) and the Blend value (seven zones: one axis near
each face direction, two along the cube's edges, three at its corners), and each axis reads the image
at its own 2D coordinates from the vector `co`, flipped so no face shows the image mirrored:
    X: (N.x < 0 ? 1 - co.y : co.y, co.z)
    Y: (N.y > 0 ? 1 - co.x : co.x, co.z)
    Z: (N.z > 0 ? 1 - co.y : co.y, co.x)
The parallax of a Box texture traces each axis's coordinates as a planar (Flat) projection and blends
the three traced samples with these weights (node_groups/projection.py builds the same in nodes).
"""

import numpy as np

from .numpy_parallax import sample_image

F32 = np.float32
AXES = "XYZ"


def _safe_div(a, b):
    """Blender's Math Divide: x / 0 = 0 (the node copy must never make a NaN)."""
    a, b = np.asarray(a, F32), np.asarray(b, F32)
    return np.where(b != 0, a / np.where(b != 0, b, F32(1)), F32(0)).astype(F32)


def box_weights(normal, blend):
    """(N, 3) float32 weights of the X, Y and Z projections for object-space normals (N, 3), as Cycles
    computes them (zones tested in its order; a zero Blend outside every corner falls back to X)."""
    n = np.abs(np.asarray(normal, F32))
    n = n * (F32(1) / (n[:, 0] + n[:, 1] + n[:, 2]))[:, None]  # Cycles' `N /= s` multiplies by 1 / s
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    blend = F32(blend)
    limit = F32(0.5) * (F32(1) + blend)
    one = F32(1)
    w = np.zeros_like(n)
    todo = np.ones(len(n), bool)

    def take(mask, wx, wy, wz):
        nonlocal todo
        m = todo & mask
        w[m] = np.stack([np.broadcast_to(c, x.shape) for c in (wx, wy, wz)], axis=1)[m]
        todo = todo & ~mask

    zero = np.zeros_like(x)
    take((x > limit * (x + y)) & (x > limit * (x + z)), one + zero, zero, zero)
    take((y > limit * (x + y)) & (y > limit * (y + z)), zero, one + zero, zero)
    take((z > limit * (x + z)) & (z > limit * (y + z)), zero, zero, one + zero)
    if blend > 0:
        low = F32(0.5) * (one - blend)
        sat = lambda v: np.clip(v, F32(0), one).astype(F32)
        wxy = sat((_safe_div(x, x + y) - low) / blend)
        take(z < (one - limit) * (y + x), wxy, one - wxy, zero)
        wyz = sat((_safe_div(y, y + z) - low) / blend)
        take(x < (one - limit) * (y + z), zero, wyz, one - wyz)
        wxz = sat((_safe_div(x, x + z) - low) / blend)
        take(y < (one - limit) * (x + z), wxz, zero, one - wxz)
        corner = lambda c: ((F32(2) - limit) * c + (limit - one)) / (F32(2) * limit - one)
        take(np.ones_like(todo), corner(x), corner(y), corner(z))
    else:
        take(np.ones_like(todo), one + zero, zero, zero)
    return w.astype(F32)


def box_coords(co, normal):
    """The three projections' 2D coordinates (3, N, 2) for vectors `co` and object-space normals."""
    co, normal = np.asarray(co, F32), np.asarray(normal, F32)
    cx, cy, cz = co[:, 0], co[:, 1], co[:, 2]
    one = F32(1)
    u_x = np.where(normal[:, 0] < 0, one - cy, cy)
    u_y = np.where(normal[:, 1] > 0, one - cx, cx)
    u_z = np.where(normal[:, 2] > 0, one - cy, cy)
    return np.stack([np.stack([u_x, cz], 1), np.stack([u_y, cz], 1), np.stack([u_z, cx], 1)]).astype(F32)


def flat_coords(co):
    """Flat projection: the image reads the vector's x and y."""
    return np.asarray(co, F32)[:, :2]


def box_blend(samples, weights):
    """sum_k weights[:, k] * samples[k] in Cycles' order (zero weights add an exact zero).
    samples: (3, N) or (3, N, C)."""
    samples = np.asarray(samples, F32)
    w = np.asarray(weights, F32)
    if samples.ndim == 3:
        w = w[:, :, None]
    out = np.zeros_like(samples[0])
    for k in range(3):
        out = out + w[:, k] * samples[k]
    return out.astype(F32)


def box_sample(data, co, normal, blend, interpolation="Linear", extension="REPEAT"):
    """What a Box-projected Image Texture of the (H, W) array `data` returns (N,)."""
    uvs = box_coords(co, normal)
    samples = [sample_image(data, uvs[k], interpolation, extension) for k in range(3)]
    return box_blend(samples, box_weights(normal, blend))
