"""Exact geometry of flat test surfaces (numpy, from an object's mesh and matrices), for checks that
must not trust the node groups: the tests and the benchmark's exact-hit column."""

import numpy as np

from .. import numpy_parallax as npx


def plane_frame(obj):
    """World geometry of a scenes.plane with affine UVs: (p0, u0, jac, grad, normal).

    jac (3x2) holds dP/du, dP/dv; grad (2x3) the surface gradients of u and v (the rows of the
    pseudo-inverse of jac), so grad @ (P - p0) + u0 is the UV of a world point P on the plane."""
    mesh = obj.data
    world = np.array(obj.matrix_world)
    verts = np.array([world @ np.array([*v.co, 1.0]) for v in mesh.vertices])[:, :3]
    uvl = mesh.uv_layers.active.data
    uvs = np.array([uvl[loop.index].uv for loop in mesh.loops], dtype=np.float64)
    idx = [loop.vertex_index for loop in mesh.loops]
    p0, p1, p3 = verts[idx[0]], verts[idx[1]], verts[idx[3]]
    u0 = uvs[0]
    duv = np.stack([uvs[1] - u0, uvs[3] - u0], axis=1)
    jac = np.stack([p1 - p0, p3 - p0], axis=1) @ np.linalg.inv(duv)
    grad = np.linalg.pinv(jac)
    normal = np.cross(p1 - p0, p3 - p0)
    return p0, u0, jac, grad, normal / np.linalg.norm(normal)


def plane_surface_view(obj, camera, uv0, units, with_cos=False):
    """The physical-units view vector (numpy_parallax.surface_view) per UV on a flat object with
    affine UVs, from its geometry and the camera alone: what the Surface View group must compute.
    with_cos=True also returns the cosine to the normal (the adaptive layer count's input)."""
    p0, u0, jac, grad, normal = plane_frame(obj)
    cam = np.array(camera.matrix_world.translation)
    pts = p0 + (uv0.astype(np.float64) - u0) @ jac.T
    inc = cam - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    m = np.array(obj.matrix_world)[:3, :3]
    if units == "WORLD":
        w = normal
    else:  # Cycles' Displacement node in Object space: M @ normalize(M^T @ N)
        n_obj = m.T @ normal
        w = m @ (n_obj / np.linalg.norm(n_obj))
    n = len(pts)
    tile = lambda v: np.broadcast_to(v, (n, 3))
    view = npx.surface_view(inc, tile(grad[0]), tile(grad[1]), tile(normal), tile(w))
    return (view, inc @ normal) if with_cos else view
