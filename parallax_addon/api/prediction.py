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

Curved meshes (physical units): the displaced shell curves away from the tangent plane, so the flat
exact hit would promise an accuracy that no flat trace reaches there. Where the smooth normals bend
(their surface gradient per face, from the mesh's corner normals, as node_groups.curved measures it),
the reference is instead the hit under the curved surface (numpy_parallax.trace with bend, relief with
REFERENCE_LAYERS layers and REFERENCE_STEPS bisections: the second-order model that the curved trace
follows, converged), and the settings are traced flat or, with curvature, curved; Prediction.curved
says which reference was used. In UV units curvature is not modelled (the flat hit is the reference).

Shadow: the settings' shadow (numpy_parallax.shadow from the traced hit, toward the Sun the settings
follow) against the exact shadow ray from the exact hit (numpy_parallax.exact_shadow): Prediction.shadow
is the mean difference (for HARD, the fraction of points lit where they should be dark or the reverse),
and Prediction.reads counts the shadow's reads per point, as the Normal output's.

Evaluated with the base meshes (modifiers are not applied), flat face normals for the frames (smooth
shading bends the frames the group sees a little) and at most MAX_POINTS points, so one
prediction takes well under a second. Results are cached until the inputs change.
"""

import time
from types import SimpleNamespace

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .. import chain_numpy, max_mip, pixels
from .. import numpy_parallax as npx
from .._deps import node_groups
from . import height_chain, kinds
from . import shadow as shadows
from .errors import ParallaxError, count, positive

LAYERED = node_groups.LAYERED

MAX_POINTS = 1024
MAX_POINTS_LIMIT = 1 << 18  # the samples' memory and time grow with it
REFERENCE_LAYERS = 256  # the curved reference: relief under the curved surface, converged
REFERENCE_STEPS = 12
FLAT_BEND = 1e-9  # |K| and |M| (per unit of Scale) below this everywhere: a flat surface
MIN_SEEN_COS = 0.05  # points seen within ~3 degrees of grazing are left out: no parallax method holds there
LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256)
_cache = {}


class Prediction:
    """mean / p95 texel error over n points, or the reason nothing could be predicted; reads: height
    reads per shading point (trace, Normal output, shadow); curved: the reference was the hit under the
    mesh's curved surface (not the flat one); shadow: the mean shadow difference from the exact shadow
    ray (NaN without a shadow); note: what the prediction leaves out, or ""."""

    def __init__(self, summary=None, reason="", seconds=0.0, reads=0, curved=False, shadow=float("nan"), note=""):
        summary = summary or {}
        self.mean = summary.get("mean", float("nan"))
        self.p95 = summary.get("p95", float("nan"))
        self.n = summary.get("n", 0)
        self.reason = reason
        self.seconds = seconds
        self.reads = reads
        self.curved = curved
        self.shadow = shadow
        self.note = note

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
    space), a mask of the triangles that use `material` and the world corner normals (T, 3, 3: the
    smooth normals the curvature comes from), for one mesh object."""
    mesh = obj.data
    if len(mesh.loop_triangles) == 0 and len(mesh.polygons):
        mesh.calc_loop_triangles()
    layer = _uv_layer(mesh, uv_map)
    n = len(mesh.loop_triangles)
    if layer is None or n == 0:
        return None
    verts, loops = np.empty(n * 3, np.int32), np.empty(n * 3, np.int32)
    normals, mat_index = np.empty(n * 3, np.float32), np.empty(n, np.int32)
    corner = np.empty(n * 9, np.float32)
    mesh.loop_triangles.foreach_get("split_normals", corner)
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
    smooth = _unit(corner.reshape(n, 3, 3).astype(np.float64) @ np.linalg.inv(m[:3, :3]))  # per corner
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
    return p, t_uv, frames, grads, directions, mine, smooth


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
        p, t_uv, frames, grads, directions, mine, smooth = (np.concatenate(x) for x in zip(*parts))
        flat = p.reshape(-1, 3)
        bvh = BVHTree.FromPolygons(flat.tolist(), np.arange(len(flat)).reshape(-1, 3).tolist(), all_triangles=True)
        return p, t_uv, frames, grads, directions, mine, smooth, bvh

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


def cast(material, cam, scene, fx, fy, uv_map="", units="UV"):
    """(uv (N, 2), view (N, 3), cos (N,), index (N,)) where the rays through camera-frame coordinates
    fx, fy (0..1) first hit the material; index says which ray each hit belongs to. view is the group's:
    the tangent-space view for UV units, the surface view for OBJECT / WORLD; cos is the cosine between
    the direction to the camera and the face normal (what adaptive layer counts use)."""
    hits = _cast(material, cam, scene, fx, fy, uv_map, units)
    return hits["uv"], hits["view"], hits["cos"], hits["index"]


def _cast(material, cam, scene, fx, fy, uv_map, units):
    """cast() as a dict, with per hit `frame` (N, 3, 3: the rows that take a world vector into the
    trace's frame, view = frame @ incoming; for the light) and `bend` (K, M per unit of Scale, (N,)
    each, numpy_parallax.surface_bend from the smooth normals' gradient; None in UV units) and `dist`
    (N,: each hit's distance from the camera, what Camera Data > View Distance gives)."""
    nothing = dict(
        uv=np.zeros((0, 2)),
        view=np.zeros((0, 3)),
        cos=np.zeros(0),
        index=np.zeros(0, int),
        frame=np.zeros((0, 3, 3)),
        dist=np.zeros(0),
    )
    nothing["bend"] = None if units == "UV" else (np.zeros(0), np.zeros(0))
    _, geo = _geometry(material, scene, uv_map)
    if geo is None:
        return nothing
    p, t_uv, frames, grads, directions, mine, smooth, bvh = geo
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
        frame = frames[tris]
        view = np.einsum("nij,nj->ni", frame, incoming)  # in the face's tangent frame
        bend = None
    else:
        w = directions[tris, 0 if units == "WORLD" else 1]
        view = npx.surface_view(incoming, grads[tris, 0], grads[tris, 1], normal, w)
        frame = np.stack(npx.surface_frame(grads[tris, 0], grads[tris, 1], normal, w), axis=1)
        jacobian = _normal_gradient(p[tris], smooth[tris], hits)
        bend = npx.surface_bend(incoming, normal, w, jacobian)[:2]
    dist = np.linalg.norm(hits - origins[index], axis=1)
    return dict(uv=uv, view=view, cos=cos, index=index, frame=frame, bend=bend, dist=dist)


def _normal_gradient(tri, corner, points):
    """(N, 3, 3): the surface gradients (rows) of the components of the unit smooth normal at `points`
    on triangles `tri` (N, 3, 3) whose corner normals are `corner` (N, 3, 3), interpolated linearly as
    renderers do before normalising."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    face = _unit(np.cross(e1, e2))
    dual = np.linalg.inv(np.stack([e1, e2, face], axis=2))[:, :2]  # rows: gradients of the barycentrics
    raw = np.einsum("nk,nj->nkj", corner[:, 1] - corner[:, 0], dual[:, 0]) + np.einsum(
        "nk,nj->nkj", corner[:, 2] - corner[:, 0], dual[:, 1]
    )
    bary = np.einsum("nij,nj->ni", dual, points - tri[:, 0])
    n = corner[:, 0] * (1 - bary.sum(axis=1))[:, None] + corner[:, 1] * bary[:, :1] + corner[:, 2] * bary[:, 1:]
    length = np.linalg.norm(n, axis=1)
    unit = n / length[:, None]
    project = np.eye(3)[None] - np.einsum("ni,nj->nij", unit, unit)
    return np.einsum("nij,njk->nik", project, raw) / length[:, None, None]


def view_samples(material, cam, scene, uv_map="", max_points=MAX_POINTS, seed=0, units="UV"):
    """(key, samples): samples is (uv (N, 2), view (N, 3), cos (N,)) as cast() gives them, at up to
    max_points of the material's pixels that `cam` sees (jittered grid over the frame), or None; key
    names them in the cache."""
    key, got = samples(material, cam, scene, uv_map, max_points, seed, units)
    return key, None if got is None else (got["uv"], got["view"], got["cos"])


def samples(material, cam, scene, uv_map="", max_points=MAX_POINTS, seed=0, units="UV"):
    """(key, samples) as view_samples, samples a dict with _cast()'s keys (uv, view, cos, frame, bend,
    dist) and `pixels`: how many pixels of the render the material covers (hits over rays times the
    frame area the grid spans)."""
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
        hits = _cast(material, cam, scene, fx, fy, uv_map, units)
        r = scene.render
        frame_px = r.resolution_x * r.resolution_y * (r.resolution_percentage / 100.0) ** 2
        pixels = len(hits["uv"]) / len(fx) * float(np.prod(hi - lo)) * frame_px
        keep = np.flatnonzero(hits["cos"] >= MIN_SEEN_COS)
        if len(keep) > max_points:
            keep = keep[np.sort(rng.choice(len(keep), max_points, replace=False))]
        if not len(keep):
            return None
        out = {k: hits[k][keep] for k in ("uv", "view", "cos", "frame", "dist")}
        out["bend"] = None if hits["bend"] is None else tuple(x[keep] for x in hits["bend"])
        out["pixels"] = pixels
        return out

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


def height_field(
    image, channel="R", convention="HEIGHT", invert=False, interpolation="Linear", extension="REPEAT", frame=None
):
    """numpy_parallax.HeightField over one channel of `image`'s pixels: for a UDIM a TiledHeightField
    over all its tiles, for a sequence the pixels of frame file `frame` (default: the one the scene's
    current frame shows, sequence_frame)."""
    if image.source == "SEQUENCE" and frame is None:
        frame = sequence_frame(image, bpy.context.scene)
    key = ("pixels", image_key(image), channel, frame)
    tiled = image.source == "TILED"

    def values():
        if tiled:
            return pixels.tile_channels(image, channel)
        if image.source == "SEQUENCE":
            return pixels.frame_channel(image, frame, channel)
        return pixels.image_channel(image, channel)

    def field():
        got = _memo(key, values)
        if tiled:
            rect = node_groups.spec.tile_rect(node_groups.image_files.tile_rect(image))
            return npx.TiledHeightField(got, rect, convention, invert, interpolation, extension)
        return npx.HeightField(got, convention, invert, interpolation, extension)

    # One field object per settings: the cone method's cone map is baked on it once (cone_maps.field_of).
    return _memo(("field", key, convention, invert, interpolation, extension), field)


def chain_field(group):
    """chain_numpy.ChainField of a generated height-chain group (api/height_chain.py): the chain on
    the image's interpolated samples, as the render runs it."""
    chain, image = height_chain.chain_of(group), height_chain.chain_image(group)
    props = chain["nodes"][[n["type"] for n in chain["nodes"]].index("ShaderNodeTexImage")]["props"]

    def field():
        w, h = image.size
        buf = np.empty(w * h * image.channels, np.float32)
        image.pixels.foreach_get(buf)
        px = buf.reshape(h, w, image.channels)
        if image.channels != 4:  # as Blender hands them to the node: grey or RGB, alpha 1
            rgb = px[..., :1].repeat(3, axis=2) if image.channels < 3 else px[..., :3]
            px = np.concatenate([rgb, np.ones((h, w, 1), np.float32)], axis=2)
        return chain_numpy.ChainField(chain, px, props["interpolation"], props["extension"])

    return _memo(("chain", group.get("px_key"), image_key(image)), field)


def _chain_reason(height):
    """Why a height-chain group cannot be predicted, or "" (also for any other height)."""
    chain = height_chain.chain_of(height) if isinstance(height, bpy.types.NodeTree) else None
    if chain is None:
        return ""
    image = height_chain.chain_image(height)
    if image is None or 0 in tuple(image.size):
        return "the height chain {!r} reads no image with pixels".format(height.name)
    why = chain_numpy.unsupported(chain)
    return "prediction does not model the height chain's {} (the render does)".format(why) if why else ""


def _field(height, s, frame=None):
    """The numpy height of the source `height` with the settings `s` (at the sequence frame `frame`),
    and its cache key."""
    if height_chain.chain_of(height) is not None:
        field = chain_field(height)
        return field, (height.name, height.get("px_key"), image_key(height_chain.chain_image(height)))
    field = height_field(height, s.channel, s.convention, s.invert, s.interpolation, s.extension, frame=frame)
    return field, (height.name, image_key(height), frame)


def sequence_frame(image, scene, source=None):
    """The frame file a sequence height reads at the scene's current frame: by the frame mapping of
    `source` (a HeightSource) or else of the user's Image Texture nodes showing it; None for other images."""
    if image.source != "SEQUENCE":
        return None
    if source is None or not source.frames:
        from . import groups

        source = node_groups.HeightSource(image=image.name, **groups.tiles_or_frames(image, None))
    files = node_groups.image_files
    return files.frame_number(
        scene.frame_current, source.frames, source.frame_start, source.frame_offset, source.cyclic
    )


def quick_reason(height, cameras):
    """Why no prediction can be made for `height` (the height source) and the cameras, from what costs
    nothing to check (the panel shows it), or ""."""
    if isinstance(height, bpy.types.NodeTree) and height_chain.chain_of(height) is not None:
        reason = _chain_reason(height)
        if reason:
            return reason
        height = height_chain.chain_image(height)
    if not isinstance(height, bpy.types.Image):
        return "prediction needs a height image (node-group heights cannot be read as pixels)"
    if height.source == "MOVIE":
        return "height image {!r} is a movie; use an image sequence".format(height.name)
    if height.source != "SEQUENCE" and (height.size[0] == 0 or height.size[1] == 0):  # a sequence loads per frame
        return "height image {!r} has no pixels".format(height.name)
    if not [c for c in cameras if c is not None and c.type == "CAMERA"]:
        return "the scene has no camera"
    return ""


def _projected(material):
    """Why nothing is predicted for a height on Object / Generated coordinates or in Box projection
    (applied or about to be): the samples follow the mesh's UV map, not the projection's frame."""
    from . import projection, record

    if material is None or material.node_tree is None:
        return ""
    try:
        if record.has_record(material):
            found = record.load(material).get("projection") or {}
            kind, origin = found.get("kind"), found.get("origin")
        else:
            found = projection.detect(material.node_tree)
            kind, origin = (found.kind, found.origin) if found is not None else (None, None)
    except ParallaxError:
        return ""
    if kind is None:
        return ""
    return (
        "the prediction samples the mesh's UV map, and this height reads {} coordinates{}; compare a "
        "render with api.use_true_displacement instead".format(origin, " in Box projection" if kind == "BOX" else "")
    )


def _inputs(material, s, height, cameras, scene, max_points):
    """The points the cameras see and their reference hits, or a reason string: a dict with uv, view,
    cos, frame, bend ((K, M) or None), field, exact (uv), exact_depth, inside (points the reference
    ray does not leave the curved shell at), curved (the reference is the curved one) and key."""
    reason = _unpredictable(material, s, height, cameras)
    if reason:
        return reason
    cameras = [c for c in cameras if c is not None and c.type == "CAMERA"]
    per_camera = max(64, max_points // len(cameras))
    keyed = [samples(material, c, scene, s.uv_map, per_camera, units=s.units) for c in cameras]
    keys = tuple(k for k, x in keyed if x is not None)
    found = [x for _, x in keyed if x is not None]
    if not found:
        return "no camera sees the material"
    got = {k: np.concatenate([x[k] for x in found]) for k in ("uv", "view", "cos", "frame", "dist")}
    bend = None
    if all(x["bend"] is not None for x in found):
        bend = tuple(np.concatenate([x["bend"][i] for x in found]) for i in (0, 1))
    curved = bend is not None and max(float(np.max(np.abs(b), initial=0.0)) for b in bend) > FLAT_BEND
    frame = None
    if height_chain.chain_of(height) is None:  # a chain reads a still image (height_chain refuses others)
        try:
            frame = sequence_frame(height, scene, getattr(s, "source", None))
        except ParallaxError as err:
            return str(err)
    field, height_key = _field(height, s, frame)
    exact_key = (
        "exact",
        keys,
        height_key,
        field.values.shape,
        s.channel,
        s.convention,
        s.invert,
        s.interpolation,
        s.extension,
        s.scale,
        s.reference,
        curved,
    )
    exact, depth, inside = _memo(exact_key, lambda: _reference(got["uv"], got["view"], field, s, bend, curved))
    got.update(bend=bend, curved=curved, field=field, exact=exact, exact_depth=depth, inside=inside, key=exact_key)
    return got


def _unpredictable(material, s, height, cameras):
    """Why the error of `material` cannot be predicted, or "" (quick_reason, a projection, maxmip's size)."""
    reason = quick_reason(height, cameras) or _projected(material)
    if not reason and s.method == "maxmip":  # its pyramid is baked for power-of-two maps only
        problem = max_mip.check_size(*height.size)
        reason = "method 'maxmip' needs a power-of-two height image: " + problem if problem else ""
    return reason


def _reference(uv, view, field, s, bend, curved):
    """The reference hits (uv, depth, inside): the exact flat hit, or a fine curved relief trace."""
    if not curved:
        hit, depth = npx.exact_hit(uv, view, field, s.scale, s.reference)
        return hit, depth, np.ones(len(uv), bool)
    r = npx.trace(
        "relief",
        uv,
        view,
        field,
        s.scale,
        layers=REFERENCE_LAYERS,
        refine_steps=REFERENCE_STEPS,
        reference=s.reference,
        bend=bend,
    )
    return r.uv, r.depth, r.inside > 0.5  # rays that leave the shell: displacement shows no relief there


_PER_POINT = ("uv", "view", "cos", "frame", "dist", "exact", "exact_depth", "inside")


def _within(inputs, within):
    """The inputs of the points whose distance from their camera is in [lo, hi) for within = (lo, hi)
    (None: all of them), or a reason string when there are none."""
    if within is None or isinstance(inputs, str):
        return inputs
    lo, hi = within
    keep = (inputs["dist"] >= lo) & (inputs["dist"] < hi)
    if not keep.any():
        return "no point of the material is between {:.3g} and {:.3g} from a camera".format(lo, hi)
    out = dict(inputs)
    out.update({k: inputs[k][keep] for k in _PER_POINT})
    if inputs["bend"] is not None:
        out["bend"] = tuple(b[keep] for b in inputs["bend"])
    out["key"] = inputs["key"] + (("within", lo, hi),)
    return out


def _trace(inputs, method, layers, min_layers, max_layers, refine_steps, adaptive, scale, reference, curvature):
    """numpy_parallax.trace of the settings over the points (under the curved surface with curvature)."""
    adaptive = adaptive and method in LAYERED  # the cone method's steps are fixed
    return npx.trace(
        method,
        inputs["uv"],
        inputs["view"],
        inputs["field"],
        scale,
        layers=None if adaptive else layers,
        min_layers=min_layers if adaptive else None,
        max_layers=max_layers if adaptive else None,
        refine_steps=refine_steps,
        reference=reference,
        cos=inputs["cos"],
        bend=inputs["bend"] if curvature and inputs["bend"] is not None else None,
    )


def _error(inputs, *settings):
    result = _trace(inputs, *settings)
    ok = inputs["inside"]
    return npx.error_summary(npx.texel_error(result.uv[ok], inputs["exact"][ok], inputs["field"].size))


def _shadow_mode(s):
    mode = getattr(s, "shadow", None)
    return None if mode in (None, "", "NONE") else mode


def _curved_trace(s):
    """Whether the settings trace under the curved surface (as GroupSpec: physical units, layered)."""
    return bool(getattr(s, "curvature", False)) and s.units != "UV" and s.method in LAYERED


def reads(s):
    """Height reads per shading point of the settings `s`: the trace's, the Normal output's and the
    shadow's (GroupSpec.reads)."""
    mode = _shadow_mode(s)
    return node_groups.GroupSpec(
        method=s.method,
        layers=s.layers,
        adaptive=s.adaptive,
        min_layers=s.min_layers,
        max_layers=s.max_layers,
        refine_steps=s.refine_steps,
        shading_normal=bool(getattr(s, "shading_normal", False)),
        curvature=_curved_trace(s),
        shadow=mode or "",
        shadow_steps=s.shadow_steps if mode else 0,
    ).reads


def _sun(s, scene):
    """The Sun the settings' shadow follows: the panel's object, or the applied settings' name (""
    is the scene's strongest)."""
    light = getattr(s, "shadow_light", None)
    if light is not None:
        return light if light.type == "LIGHT" and light.data.type == "SUN" else None
    return shadows.sun_of(getattr(s, "light", "") or "", scene)


def _shadow(inputs, s, scene, settings):
    """(mean |shadow - exact shadow| over the points, note): the settings' shadow from the traced hit
    against the exact shadow ray from the reference hit, toward the Sun the settings follow."""
    mode = _shadow_mode(s)
    if not mode:
        return float("nan"), ""
    sun = _sun(s, scene)
    if sun is None:
        return float("nan"), "no Sun to shadow toward: the shadow is not predicted"
    light = tuple(round(x, 6) for x in shadows.direction(sun))
    softness = getattr(s, "shadow_softness", None)
    softness = node_groups.spec.DEFAULT_SHADOW_SOFTNESS if softness is None else float(softness)
    field, scale = inputs["field"], s.scale

    def compute():
        lv = np.einsum("nij,j->ni", inputs["frame"], np.asarray(light, np.float64))
        result = _trace(inputs, *settings)
        got = npx.shadow(result.uv, result.depth, lv, field, scale, s.shadow_steps, mode, softness)
        want = npx.exact_shadow(inputs["exact"], inputs["exact_depth"], lv, field, scale, texel_size=field.size)
        ok = inputs["inside"]
        return float(np.mean(np.abs(got[ok] - want[ok])))

    key = ("shadow", inputs["key"], settings, light, mode, s.shadow_steps, softness)
    return _memo(key, compute), ""


def _note(s, inputs):
    if getattr(s, "curvature", False) and s.units == "UV":
        return "curvature is not modelled in UV units: the prediction is for the flat trace against the flat hit"
    if inputs["curved"] and not _curved_trace(s):
        return "the mesh is curved and the trace flat: the error includes the tangent plane's"
    if inputs["curved"]:  # measured on the bench cylinder: p95 0.36 texel against 0.5 px displacement
        return "the curved trace against its own second-order model: that model's error is not included"
    return ""


def _settings(s):
    return (
        s.method,
        s.layers,
        s.min_layers,
        s.max_layers,
        s.refine_steps,
        s.adaptive,
        s.scale,
        s.reference,
        _curved_trace(s),
    )


def predict(material, s, height, cameras=None, scene=None, max_points=MAX_POINTS, within=None):
    """Prediction for the settings `s` and height source as the cameras (default: the scene camera) see
    the material; with `within` = (lo, hi), over the points lo to hi (excluded) from their camera only."""
    t0 = time.perf_counter()
    scene = scene or bpy.context.scene
    inputs = _inputs(material, s, height, [scene.camera] if cameras is None else cameras, scene, max_points)
    inputs = _within(inputs, within)
    if isinstance(inputs, str):
        return Prediction(reason=inputs, reads=reads(s))
    settings = _settings(s)
    summary = _memo(("error", inputs["key"], settings), lambda: _error(inputs, *settings))
    shadow, shadow_note = _shadow(inputs, s, scene, settings)
    note = "; ".join(x for x in (_note(s, inputs), shadow_note) if x)
    return Prediction(
        summary,
        seconds=time.perf_counter() - t0,
        reads=reads(s),
        curved=inputs["curved"],
        shadow=shadow,
        note=note,
    )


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
    curved = _curved_trace(s)

    def p95(n):
        settings = (s.method, n, min(s.min_layers, n), n, s.refine_steps, s.adaptive, s.scale, s.reference, curved)
        summary = _error(inputs, *settings)
        return summary["p95"], summary

    def found(summary):
        return Prediction(summary, curved=inputs["curved"], note=_note(s, inputs))

    lower = 0
    for n in LADDER:
        err, summary = p95(n)
        if err <= budget:
            break
        lower = n
    else:
        return LADDER[-1], found(summary), False
    upper, best = n, summary
    while upper - lower > 1:  # bisect between the last failing and the first passing rung
        mid = (lower + upper) // 2
        err, summary = p95(mid)
        if err <= budget:
            upper, best = mid, summary
        else:
            lower = mid
    return upper, found(best), True


# --------------------------------------------------------------------------------------------------
# The API's form: the settings applied on the material


def applied(material):
    """(settings namespace, height datablock) of the parallax applied on `material` (api.settings)."""
    from . import groups, materials

    a = materials.settings(material)
    a.pop("unrouted")
    h = a.pop("height")
    source = node_groups.HeightSource(**h)
    s = SimpleNamespace(**a, **{k: h[k] for k in ("channel", "convention", "invert", "interpolation", "extension")})
    s.source = source  # tiles and a sequence's frame mapping, as the group reads them
    return s, groups.height_datablock(source)


def coverage(material, cam, scene, uv_map="", units="UV", max_points=MAX_POINTS):
    """(pixels, distances): how many pixels of `cam`'s render the material covers, and the distances
    of up to max_points samples of them from the camera; (0, empty) where the camera does not see it."""
    _, got = samples(material, cam, scene, uv_map, max_points, units=units)
    if got is None:
        return 0.0, np.zeros(0)
    return got["pixels"], got["dist"]


def predict_error(material, cameras=None, scene=None, max_points=MAX_POINTS):
    """The predicted UV error (a Prediction: mean, p95 in texels, n points, or the reason there is none)
    of the parallax applied on `material`, as `cameras` (default: the scene camera) see it. Reads only."""
    cameras, scene = kinds.cameras_of(cameras), kinds.scene_of(scene)
    max_points = count("max_points", max_points, 1, MAX_POINTS_LIMIT)
    s, height = applied(material)
    return predict(material, s, height, cameras, scene, max_points)


def smallest_layers_applied(material, budget, cameras=None, scene=None, max_points=MAX_POINTS):
    """(layers, Prediction, met): the fewest layers (max layers when adaptive) for which the parallax
    applied on `material` has a predicted p95 error within `budget` texels for `cameras` (default: every
    camera of the scene). Reads only; api.update(material, layers=...) sets it."""
    budget = positive("budget", budget, 0.5)
    cameras, scene = kinds.cameras_of(cameras), kinds.scene_of(scene)
    max_points = count("max_points", max_points, 1, MAX_POINTS_LIMIT)
    if cameras is None:
        cameras = [o for o in scene.objects if o.type == "CAMERA"]
    s, height = applied(material)
    return smallest_layers(material, s, height, budget, cameras, scene, max_points)
