"""The UV density of the meshes that use a material, measured from the meshes: UV area against world
area over the faces with that material (engines.surface turns it into units per metre)."""

import bpy
import numpy as np

from .. import engines


def measure(material, uv_map="", texture_width=None):
    """engines.surface(...) for every mesh object whose faces use `material`, or None when none does.
    metres_per_u / metres_per_v: the area-weighted lengths of dP/du and dP/dv; object_metres_per_u / _v
    the same in the mesh's own coordinates (before the object's transform: HDRP's primitive size).
    object_scale is the area-weighted world depth of a unit Object-space displacement (N . W, with
    W = M normalize(M^T N), as Cycles scales object-space displacement)."""
    uv_total = world_total = scale_sum = u_sum = v_sum = u_obj_sum = v_obj_sum = 0.0
    for obj in bpy.data.objects:
        if obj.type != "MESH" or obj.library is not None:
            continue
        slots = [i for i, slot in enumerate(obj.material_slots) if slot.material == material]
        if not slots:
            continue
        mesh = obj.data
        uv_layer = mesh.uv_layers.get(uv_map) if uv_map else mesh.uv_layers.active
        if uv_layer is None:
            continue
        matrix = np.array(obj.matrix_world, dtype=np.float64)
        uv_a, world_a, scale_a, u_a, v_a, u_obj, v_obj = _areas(mesh, uv_layer, slots, matrix)
        uv_total += uv_a
        world_total += world_a
        scale_sum += scale_a
        u_sum += u_a
        v_sum += v_a
        u_obj_sum += u_obj
        v_obj_sum += v_obj
    if world_total <= 0 or uv_total <= 0:
        return None
    return engines.surface(
        uv_total,
        world_total,
        texture_width,
        object_scale=scale_sum / world_total,
        metres_per_u=u_sum / world_total,
        metres_per_v=v_sum / world_total,
        object_metres_per_u=u_obj_sum / world_total,
        object_metres_per_v=v_obj_sum / world_total,
    )


def _areas(mesh, uv_layer, slots, matrix):
    mesh.calc_loop_triangles()
    n = len(mesh.loop_triangles)
    if n == 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    loops = np.empty(n * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", loops)
    index = np.empty(n, dtype=np.int64)
    mesh.loop_triangles.foreach_get("material_index", index)
    keep = np.isin(index, slots)
    loops = loops.reshape(n, 3)[keep]
    verts = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", verts)
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    co_obj = co.reshape(-1, 3)
    co = co_obj @ matrix[:3, :3].T + matrix[:3, 3]
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float64)
    uv_layer.data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    p = co[verts[loops]]  # (tris, 3 corners, xyz)
    t = uv[loops]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    world = 0.5 * np.linalg.norm(cross, axis=1)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    normal = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-30)
    m3 = matrix[:3, :3]
    w = normal @ m3  # M^T N, as rows
    w /= np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-30)
    w = w @ m3.T  # M normalize(M^T N)
    factor = np.abs(np.sum(normal * w, axis=1))
    # dP/du and dP/dv per triangle: [P1 - P0, P2 - P0] = J [t1 - t0, t2 - t0]; degenerate UVs skipped
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-12
    safe = np.where(ok, det, 1.0)[:, None]
    w_ok = np.where(ok, world, 0.0)

    def per_uv(q):  # the area-weighted |dq/du| and |dq/dv| summed over the triangles
        d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
        dqdu = (d1 * e2[:, 1:2] - d2 * e1[:, 1:2]) / safe
        dqdv = (d2 * e1[:, 0:1] - d1 * e2[:, 0:1]) / safe
        return float((np.linalg.norm(dqdu, axis=1) * w_ok).sum()), float((np.linalg.norm(dqdv, axis=1) * w_ok).sum())

    per_u, per_v = per_uv(p)
    per_u_obj, per_v_obj = per_uv(co_obj[verts[loops]])
    return float(uv_area.sum()), float(world.sum()), float((factor * world).sum()), per_u, per_v, per_u_obj, per_v_obj
