"""Predicted parallax error for the views a camera has of a material, from the numpy oracle. The core
the UI (ui/predict.py: the panel's settings) and the API (predict_error, smallest_layers: the applied
settings, for the batch command) share; `s` below is any object with the settings as attributes
(method, layers, adaptive, min_layers, max_layers, refine_steps, units, scale, reference, channel,
convention, invert, interpolation, extension, uv_map).

Rays are cast from the camera through a jittered grid over the part of the frame the material covers
(mathutils BVH over the meshes that use it; other objects do not occlude). At each hit the camera
direction is taken into the face's tangent frame, built from the mesh's UV derivatives (tangent along +U,
bitangent along +V with its sign, as the Normal Map node returns them), giving the same (uv, view) pairs
the node group sees. With physical units (Object / World) the view is instead the group's surface view
(numpy_parallax.surface_view): the direction in the dual basis of the face's UV gradients and the
Displacement node's direction, so that Scale is the Displacement node's. numpy_parallax.trace with the
settings is compared with numpy_parallax.exact_hit on the height image's pixels; the result is the texel
error's mean and 95th percentile.

Evaluated with the base meshes (modifiers are not applied), flat face normals (smooth shading bends
the frames the group sees a little) and at most MAX_POINTS points, so one
prediction takes well under a second. Results are cached until the inputs change.
"""

import time
from types import SimpleNamespace

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .. import numpy_parallax as npx
from .. import scenes
from .._deps import node_groups

LAYERED = node_groups.LAYERED

MAX_POINTS = 1024
MIN_VIEW_Z = 0.05  # points seen within ~3 degrees of grazing are left out: no parallax method holds there
LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256)
_cache = {}


class Prediction:
    """mean / p95 texel error over n points, or the reason nothing could be predicted."""

    def __init__(self, summary=None, reason="", seconds=0.0):
        summary = summary or {}
        self.mean = summary.get("mean", float("nan"))
        self.p95 = summary.get("p95", float("nan"))
        self.n = summary.get("n", 0)
        self.reason = reason
        self.seconds = seconds

    @property
    def ok(self):
        return not self.reason


def clear_cache():
    _cache.clear()


def _memo(key, compute):
    if key not in _cache:
        if len(_cache) > 64:
            _cache.clear()
        _cache[key] = compute()
    return _cache[key]


# --------------------------------------------------------------------------------------------------
# Geometry: triangles of the material in world space, with UVs and tangent frames


def _mesh_key(obj):
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    slots = tuple(s.material.name if s.material else "" for s in obj.material_slots)
    return (obj.name, tuple(map(tuple, obj.matrix_world)), mesh.name, hash(co.tobytes()), len(mesh.polygons), slots)


def _uv_layer(mesh, uv_map):
    if uv_map:
        return mesh.uv_layers.get(uv_map)
    return next((layer for layer in mesh.uv_layers if layer.active_render), mesh.uv_layers.active)


def _triangles(obj, material, uv_map):
    """World positions (T, 3, 3), UVs (T, 3, 2), frames (T, 3, 3: tangent, bitangent, normal), surface
    gradients of u and v (T, 2, 3), displacement directions per unit of Scale (T, 2, 3: World, Object
    space) and a mask of the triangles that use `material`, for one mesh object."""
    mesh = obj.data
    if len(mesh.loop_triangles) == 0 and len(mesh.polygons):
        mesh.calc_loop_triangles()
    layer = _uv_layer(mesh, uv_map)
    n = len(mesh.loop_triangles)
    if layer is None or n == 0:
        return None
    verts, loops = np.empty(n * 3, np.int32), np.empty(n * 3, np.int32)
    normals, mat_index = np.empty(n * 3, np.float32), np.empty(n, np.int32)
    mesh.loop_triangles.foreach_get("vertices", verts)
    mesh.loop_triangles.foreach_get("loops", loops)
    mesh.loop_triangles.foreach_get("normal", normals)
    mesh.loop_triangles.foreach_get("material_index", mat_index)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    layer.data.foreach_get("uv", uv)

    m = np.array(obj.matrix_world, np.float64)
    world = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    p = world[verts].reshape(n, 3, 3)
    t_uv = uv.reshape(-1, 2)[loops].reshape(n, 3, 2).astype(np.float64)
    normal = _unit(normals.reshape(n, 3) @ np.linalg.inv(m[:3, :3]))  # normals transform by M^-T
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t_uv[:, 1] - t_uv[:, 0], t_uv[:, 2] - t_uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)[:, None]
    tangent_raw = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det  # dP/du
    bitangent_raw = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det  # dP/dv
    tangent = _unit(tangent_raw - normal * np.sum(tangent_raw * normal, axis=1, keepdims=True))
    sign = np.where(np.sum(np.cross(normal, tangent) * bitangent_raw, axis=1) < 0, -1.0, 1.0)
    frames = np.stack([tangent, np.cross(normal, tangent) * sign[:, None], normal], axis=1)
    # Gradients of u and v along the face: the dual basis of (dP/du, dP/dv, N), rows of its inverse.
    basis = np.stack([tangent_raw, bitangent_raw, normal], axis=2)
    basis[~ok] = np.eye(3)
    grads = np.linalg.inv(basis)[:, :2]
    # Object space displaces along M @ normalize(M^T N) per unit of Scale (parts.surface_view).
    w_object = _unit(normal @ m[:3, :3]) @ m[:3, :3].T
    directions = np.stack([normal, w_object], axis=1)
    slots = [s.material for s in obj.material_slots]
    ours = np.array([i < len(slots) and slots[i] == material for i in range(max(len(slots), 1))])
    mine = ours[np.clip(mat_index, 0, len(ours) - 1)] & ok
    return p, t_uv, frames, grads, directions, mine


def _unit(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(length > 0, length, 1.0)


def _geometry(material, scene, uv_map):
    objects = [
        o
        for o in scene.objects
        if o.type == "MESH" and o.visible_get() and any(s.material == material for s in o.material_slots)
    ]
    key = ("geometry", material.name, scene.name, uv_map, tuple(_mesh_key(o) for o in objects))

    def compute():
        parts = [t for t in (_triangles(o, material, uv_map) for o in objects) if t is not None]
        if not parts:
            return None
        p, t_uv, frames, grads, directions, mine = (np.concatenate(x) for x in zip(*parts))
        flat = p.reshape(-1, 3)
        bvh = BVHTree.FromPolygons(flat.tolist(), np.arange(len(flat)).reshape(-1, 3).tolist(), all_triangles=True)
        return p, t_uv, frames, grads, directions, mine, bvh

    return key, _memo(key, compute)


# --------------------------------------------------------------------------------------------------
# Camera rays


def _camera_key(scene, cam):
    d = cam.data
    return (
        cam.name,
        tuple(map(tuple, cam.matrix_world)),
        d.type,
        d.lens,
        d.ortho_scale,
        d.sensor_fit,
        d.sensor_width,
        d.sensor_height,
        d.shift_x,
        d.shift_y,
        d.clip_start,
        d.clip_end,
        scene.render.resolution_x,
        scene.render.resolution_y,
        scene.render.pixel_aspect_x,
        scene.render.pixel_aspect_y,
    )


def _frame_coords(cam, scene, points):
    """Camera-frame coordinates (x, y in [0, 1] inside the frame) and depth of world points (N, 3)."""
    m = np.array(cam.matrix_world.normalized().inverted(), np.float64)
    local = points @ m[:3, :3].T + m[:3, 3]
    corners = np.array([tuple(v) for v in cam.data.view_frame(scene=scene)[:3]], np.float64)
    depth = -local[:, 2]
    if cam.data.type == "ORTHO":
        xy = local[:, :2]
    else:
        xy = local[:, :2] / np.where(depth > 1e-9, depth, 1e-9)[:, None]
        corners = corners / -corners[:, 2:3]
    lo = np.array([corners[2, 0], corners[1, 1]])
    hi = np.array([corners[1, 0], corners[0, 1]])
    return (xy - lo) / (hi - lo), depth


def _rays(cam, scene, fx, fy):
    """World ray origins and unit directions through frame coordinates fx, fy."""
    m = np.array(cam.matrix_world.normalized(), np.float64)
    c = np.array([tuple(v) for v in cam.data.view_frame(scene=scene)[:3]], np.float64)
    local = c[2] + fx[:, None] * (c[1] - c[2]) + fy[:, None] * (c[0] - c[1])
    if cam.data.type == "ORTHO":
        origins = np.column_stack([local[:, :2], np.zeros(len(fx))]) @ m[:3, :3].T + m[:3, 3]
        dirs = np.tile(-m[:3, 2], (len(fx), 1))
    else:
        origins = np.tile(m[:3, 3], (len(fx), 1))
        dirs = local @ m[:3, :3].T
    return origins, _unit(dirs)


def cast(material, cam, scene, fx, fy, uv_map="", units="UV", distances=False):
    """(uv (N, 2), view (N, 3), cos (N,), index (N,)) where the rays through camera-frame coordinates
    fx, fy (0..1) first hit the material; index says which ray each hit belongs to. view is the group's:
    the tangent-space view for UV units, the surface view for OBJECT / WORLD; cos is the cosine between
    the direction to the camera and the face normal (what adaptive layer counts use). With distances,
    a fifth array: each hit's distance from the camera (Camera Data > View Distance)."""
    nothing = np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, int)
    nothing += (np.zeros(0),) if distances else ()
    _, geo = _geometry(material, scene, uv_map)
    if geo is None:
        return nothing
    p, t_uv, frames, grads, directions, mine, bvh = geo
    origins, dirs = _rays(cam, scene, np.asarray(fx, np.float64), np.asarray(fy, np.float64))
    hits, tris, index = [], [], []
    far = cam.data.clip_end
    for k, (o, d) in enumerate(zip(origins, dirs)):
        loc, _, tri, _ = bvh.ray_cast(Vector(o), Vector(d), far)
        if tri is not None and mine[tri]:
            hits.append(loc)
            tris.append(tri)
            index.append(k)
    if not hits:
        return nothing
    tris, index = np.array(tris), np.array(index)
    hits = np.array(hits, np.float64)
    uv = _barycentric_uv(p[tris], t_uv[tris], hits)
    incoming = -dirs[index]  # toward the camera
    normal = frames[tris, 2]
    cos = np.sum(incoming * normal, axis=1)
    if units == "UV":
        view = np.einsum("nij,nj->ni", frames[tris], incoming)  # in the face's tangent frame
    else:
        w = directions[tris, 0 if units == "WORLD" else 1]
        view = npx.surface_view(incoming, grads[tris, 0], grads[tris, 1], normal, w)
    if distances:
        return uv, view, cos, index, np.linalg.norm(hits - origins[index], axis=1)
    return uv, view, cos, index


def view_samples(material, cam, scene, uv_map="", max_points=MAX_POINTS, seed=0, units="UV"):
    """(key, samples): samples is (uv (N, 2), view (N, 3), cos (N,)) as cast() gives them, at up to
    max_points of the material's pixels that `cam` sees (jittered grid over the frame), or None; key
    names them in the cache."""
    key, samples = view_samples_far(material, cam, scene, uv_map, max_points, seed, units)
    return key, None if samples is None else samples[:3]


def view_samples_far(material, cam, scene, uv_map="", max_points=MAX_POINTS, seed=0, units="UV"):
    """view_samples with two more: each sample's distance from the camera (N,), and how many pixels
    of the render the material covers (hits over rays times the frame area the grid spans)."""
    key, geo = _geometry(material, scene, uv_map)
    if geo is None:
        return key, None
    full_key = ("samples", key, _camera_key(scene, cam), max_points, seed, units, scene.render.resolution_percentage)

    def compute():
        p, mine = geo[0], geo[5]
        xy, depth = _frame_coords(cam, scene, p[mine].reshape(-1, 3))
        if not len(xy):
            return None
        if not (depth > cam.data.clip_start).all():
            lo, hi = np.zeros(2), np.ones(2)  # part of the material is behind the camera: use the whole frame
        else:
            lo, hi = np.clip(xy.min(axis=0), 0, 1), np.clip(xy.max(axis=0), 0, 1)
        if np.any(hi - lo <= 0):
            return None
        rng = np.random.default_rng(seed)
        count = 2 * max_points
        nx = max(1, round(np.sqrt(count * (hi[0] - lo[0]) / (hi[1] - lo[1]))))
        ny = max(1, count // nx)
        gx, gy = np.meshgrid(np.arange(nx), np.arange(ny))
        fx = lo[0] + (gx.ravel() + rng.random(gx.size)) / nx * (hi[0] - lo[0])
        fy = lo[1] + (gy.ravel() + rng.random(gy.size)) / ny * (hi[1] - lo[1])
        uv, view, cos, _, dist = cast(material, cam, scene, fx, fy, uv_map, units, distances=True)
        r = scene.render
        frame_px = r.resolution_x * r.resolution_y * (r.resolution_percentage / 100.0) ** 2
        pixels = len(uv) / len(fx) * float(np.prod(hi - lo)) * frame_px
        keep = cos >= MIN_VIEW_Z
        uv, view, cos, dist = uv[keep], view[keep], cos[keep], dist[keep]
        if len(uv) > max_points:
            pick = np.sort(rng.choice(len(uv), max_points, replace=False))
            uv, view, cos, dist = uv[pick], view[pick], cos[pick], dist[pick]
        return (uv, view, cos, dist, pixels) if len(uv) else None

    return full_key, _memo(full_key, compute)


def _barycentric_uv(tri, tri_uv, points):
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (np.sum(x * y, axis=1) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.sum(v2 * v0, axis=1), np.sum(v2 * v1, axis=1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return tri_uv[:, 0] * (1 - v - w)[:, None] + tri_uv[:, 1] * v[:, None] + tri_uv[:, 2] * w[:, None]


# --------------------------------------------------------------------------------------------------
# Height field and error


def image_key(image):
    """What identifies an image's pixels for the cache (pixel edits in place are not seen: clear_cache())."""
    return (image.name, tuple(image.size), image.channels, image.is_dirty, image.filepath, image.source)


def height_field(image, channel="R", convention="HEIGHT", invert=False, interpolation="Linear", extension="REPEAT"):
    """numpy_parallax.HeightField over one channel of `image`'s pixels."""
    key = ("pixels", image_key(image), channel)

    return npx.HeightField(
        _memo(key, lambda: scenes.image_channel(image, channel)), convention, invert, interpolation, extension
    )


def quick_reason(height, cameras):
    """Why no prediction can be made for `height` (the height source) and the cameras, from what costs
    nothing to check (the panel shows it), or ""."""
    if not isinstance(height, bpy.types.Image):
        return "prediction needs a height image (node-group heights cannot be read as pixels)"
    if height.size[0] == 0 or height.size[1] == 0:
        return "height image {!r} has no pixels".format(height.name)
    if not [c for c in cameras if c is not None and c.type == "CAMERA"]:
        return "the scene has no camera"
    return ""


def _inputs(material, s, height, cameras, scene, max_points):
    """(uv, view, cos, field, exact uv, cache key) for the material and cameras, or a reason string."""
    reason = quick_reason(height, cameras)
    if reason:
        return reason
    cameras = [c for c in cameras if c is not None and c.type == "CAMERA"]
    per_camera = max(64, max_points // len(cameras))
    keyed = [view_samples_far(material, c, scene, s.uv_map, per_camera, units=s.units) for c in cameras]
    keys = tuple(k for k, x in keyed if x is not None)
    samples = [x for _, x in keyed if x is not None]
    if not samples:
        return "no camera sees the material"
    uv = np.concatenate([x[0] for x in samples])
    view = np.concatenate([x[1] for x in samples])
    cos = np.concatenate([x[2] for x in samples])
    dist = np.concatenate([x[3] for x in samples])
    field = height_field(height, s.channel, s.convention, s.invert, s.interpolation, s.extension)
    exact_key = (
        "exact",
        keys,
        height.name,
        field.values.shape,
        image_key(height),
        s.channel,
        s.convention,
        s.invert,
        s.interpolation,
        s.extension,
        s.scale,
        s.reference,
    )
    exact = _memo(exact_key, lambda: npx.exact_hit(uv, view, field, s.scale, s.reference)[0])
    return uv, view, cos, field, exact, dist, exact_key


def _within(inputs, within):
    """The inputs of the samples whose distance from their camera is in [lo, hi) for within = (lo, hi)
    (None: all of them), or a reason string when there are none."""
    if within is None or isinstance(inputs, str):
        return inputs
    uv, view, cos, field, exact, dist, key = inputs
    lo, hi = within
    keep = (dist >= lo) & (dist < hi)
    if not keep.any():
        return "no point of the material is between {:.3g} and {:.3g} from a camera".format(lo, hi)
    return uv[keep], view[keep], cos[keep], field, exact[keep], dist[keep], key + (("within", lo, hi),)


def _error(inputs, method, layers, min_layers, max_layers, refine_steps, adaptive, scale, reference):
    uv, view, cos, field, exact = inputs[:5]
    result = npx.trace(
        method,
        uv,
        view,
        field,
        scale,
        layers=None if adaptive else layers,
        min_layers=min_layers if adaptive else None,
        max_layers=max_layers if adaptive else None,
        refine_steps=refine_steps,
        reference=reference,
        cos=cos,
    )
    return npx.error_summary(npx.texel_error(result.uv, exact, field.size))


def predict(material, s, height, cameras=None, scene=None, max_points=MAX_POINTS, within=None):
    """Prediction for the settings `s` and height source as the cameras (default: the scene camera) see
    the material; with `within` = (lo, hi), over the points lo to hi (excluded) from their camera only."""
    t0 = time.perf_counter()
    scene = scene or bpy.context.scene
    inputs = _inputs(material, s, height, [scene.camera] if cameras is None else cameras, scene, max_points)
    inputs = _within(inputs, within)
    if isinstance(inputs, str):
        return Prediction(reason=inputs)
    settings = (s.method, s.layers, s.min_layers, s.max_layers, s.refine_steps, s.adaptive, s.scale, s.reference)
    summary = _memo(("error", inputs[-1], settings), lambda: _error(inputs, *settings))
    return Prediction(summary, seconds=time.perf_counter() - t0)


def smallest_layers(material, s, height, budget, cameras=None, scene=None, max_points=MAX_POINTS, within=None):
    """(layers, Prediction, met): the fewest layers (max layers when adaptive) whose predicted p95 error is
    within `budget` texels; 256 with met=False if none is. `within`: as predict's."""
    scene = scene or bpy.context.scene
    if s.method not in LAYERED:
        return None, Prediction(reason="{} has no layers".format(s.method)), False
    inputs = _inputs(material, s, height, [scene.camera] if cameras is None else cameras, scene, max_points)
    inputs = _within(inputs, within)
    if isinstance(inputs, str):
        return None, Prediction(reason=inputs), False

    def p95(n):
        summary = _error(inputs, s.method, n, min(s.min_layers, n), n, s.refine_steps, s.adaptive, s.scale, s.reference)
        return summary["p95"], summary

    lower = 0
    for n in LADDER:
        err, summary = p95(n)
        if err <= budget:
            break
        lower = n
    else:
        return LADDER[-1], Prediction(summary), False
    upper, best = n, summary
    while upper - lower > 1:  # bisect between the last failing and the first passing rung
        mid = (lower + upper) // 2
        err, summary = p95(mid)
        if err <= budget:
            upper, best = mid, summary
        else:
            lower = mid
    return upper, Prediction(best), True


# --------------------------------------------------------------------------------------------------
# The API's form: the settings applied on the material


def applied(material):
    """(settings namespace, height datablock) of the parallax applied on `material` (api.settings)."""
    from . import groups, materials

    a = materials.settings(material)
    a.pop("unrouted")
    h = a.pop("height")
    s = SimpleNamespace(**a, **{k: h[k] for k in ("channel", "convention", "invert", "interpolation", "extension")})
    return s, groups.height_datablock(node_groups.HeightSource(**h))


def coverage(material, cam, scene, uv_map="", units="UV", max_points=MAX_POINTS):
    """(pixels, distances): how many pixels of `cam`'s render the material covers, and the distances
    of up to max_points samples of them from the camera; (0, empty) where the camera does not see it."""
    _, samples = view_samples_far(material, cam, scene, uv_map, max_points, units=units)
    if samples is None:
        return 0.0, np.zeros(0)
    return samples[4], samples[3]


def predict_error(material, cameras=None, scene=None, max_points=MAX_POINTS):
    """The predicted UV error (a Prediction: mean, p95 in texels, n points, or the reason there is none)
    of the parallax applied on `material`, as `cameras` (default: the scene camera) see it. Reads only."""
    s, height = applied(material)
    return predict(material, s, height, cameras, scene, max_points)


def smallest_layers_applied(material, budget, cameras=None, scene=None, max_points=MAX_POINTS):
    """(layers, Prediction, met): the fewest layers (max layers when adaptive) for which the parallax
    applied on `material` has a predicted p95 error within `budget` texels for `cameras` (default: every
    camera of the scene). Reads only; api.update(material, layers=...) sets it."""
    scene = scene or bpy.context.scene
    if cameras is None:
        cameras = [o for o in scene.objects if o.type == "CAMERA"]
    s, height = applied(material)
    return smallest_layers(material, s, height, budget, cameras, scene, max_points)
