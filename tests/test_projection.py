"""Parallax on Object / Generated coordinates (Flat projection, through a Mapping) and on Box-projected
Image Textures: the numpy mirror of Cycles' Box mapping, renders against true displacement of the
material's own Displacement node, remove() exact, and the refusals (64 px, 1 sample).

What is checked: Object / Generated (Flat) and Box traces against numpy's POM of each projection, and
the Box blend against Cycles' Box texture (1e-6); renders against the file's own Displacement as true
displacement; `batch` with no hints (exit 0, and 1 on Window coordinates); `use_true_displacement` on
Flat and Box projections and back; refusals with nothing changed; `remove()` exact."""

import math

import numpy as np
import pytest
from harness import smooth_field, steep_field

from parallax_addon import api, render, scenes
from parallax_addon import projection_math as pm

RES = 64


def _scene():
    scene = scenes.reset()
    render.configure(scene, resolution=(RES, RES))
    scene.render.film_transparent = True
    return scene


def _tilted_plane(tilt):
    """A 2 m plane whose mesh (not object) is tilted about x, so the projection axis z is off its normal."""
    obj = scenes.plane(size=2.0)
    c, s = math.cos(math.radians(tilt)), math.sin(math.radians(tilt))
    for v in obj.data.vertices:
        v.co.y, v.co.z = v.co.y * c, v.co.y * s
    obj.data.update()
    return obj


def _cube(split=False):
    """A rotated cube; split=True gives each face its own vertices. Cycles displaces along the smooth
    vertex normal, so on shared vertices true displacement swells the faces toward the corners and its
    Box height blends axes across them at Blend > 0 (measured: 1128 of 2091 pixels change with Blend
    0.2), while the parallax follows the face normal it shades with."""
    import bmesh
    import bpy

    bpy.ops.mesh.primitive_cube_add(size=1.6)
    obj = bpy.context.active_object
    obj.rotation_euler = (0.0, 0.0, 0.3)
    if split:
        bm = bmesh.new()
        bm.from_mesh(obj.data)
        bmesh.ops.split_edges(bm, edges=bm.edges[:])
        bm.to_mesh(obj.data)
        bm.free()
    return obj


def _images():
    albedo = scenes.float_image("albedo", steep_field(64) * 0.6 + 0.4 * smooth_field(64)[::-1])
    return albedo, scenes.float_image("height", smooth_field(64))


def layout_material(coord="Object", projection="FLAT", blend=0.0, mapping=True, depth=0.08, midlevel=0.5):
    """What an artist builds: Texture Coordinate > coord (> Mapping) > an albedo and a height Image
    Texture, the height into a Displacement node (Object space), the albedo emitted (only where the
    texture lands is compared)."""
    import bpy

    albedo_img, height_img = _images()
    mat = bpy.data.materials.new("Layout")
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    vector = nt.nodes.new("ShaderNodeTexCoord").outputs[coord]
    if mapping:
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.inputs["Scale"].default_value = (1.5, 1.5, 1.5)
        mp.inputs["Rotation"].default_value = (0.0, 0.0, 0.4)
        mp.inputs["Location"].default_value = (0.1, -0.2, 0.0)
        nt.links.new(vector, mp.inputs["Vector"])
        vector = mp.outputs[0]
    textures = []
    for name, image in (("Albedo", albedo_img), ("Height", height_img)):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.name = name
        tex.image = image
        tex.projection = projection
        tex.projection_blend = blend
        nt.links.new(vector, tex.inputs["Vector"])
        textures.append(tex)
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Scale"].default_value = depth
    disp.inputs["Midlevel"].default_value = midlevel
    nt.links.new(textures[1].outputs["Color"], disp.inputs["Height"])
    nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(textures[0].outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    mat.displacement_method = "DISPLACEMENT"
    return mat


def _errors(scene, obj, mat, **kwargs):
    """(flat, parallax) mean abs albedo error against true displacement (0.5 px dicing) of the
    material's own Displacement node, over the pixels both cover; and the parallax render."""
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    disp_link = out.inputs["Displacement"].links[0]
    disp_node = disp_link.from_node
    mat.node_tree.links.remove(disp_link)
    flat, _ = render.render_array(scene)
    mat.node_tree.links.new(disp_node.outputs[0], out.inputs["Displacement"])
    before = api.snapshot(mat)
    api.apply(mat, from_displacement=True, **kwargs)
    traced, _ = render.render_array(scene)
    api.remove(mat)
    assert api.snapshot(mat) == before, "remove() restores the material exactly"
    api.adaptive_subdivision(obj, 0.5)
    true, _ = render.render_array(scene)
    obj.modifiers.clear()
    both = (flat[..., 3] > 0.5) & (true[..., 3] > 0.5) & (traced[..., 3] > 0.5)
    err = lambda px: float(np.abs(px[..., 0][both] - true[..., 0][both]).mean())
    return err(flat), err(traced), traced


# -- the numpy mirror of Cycles' Box mapping ----------------------------------------------------------


def test_box_mirror_matches_cycles_box_texture(fresh):
    """numpy box_sample on the rendered Object coordinate and object normal = Cycles' Box texture, and
    the node weights = numpy's, on a smooth rotated, non-uniformly scaled sphere (every zone)."""
    import bpy

    from node_groups import projection as groups

    scene = _scene()
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, radius=0.8)
    obj = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    obj.rotation_euler, obj.scale = (0.3, 0.2, 0.5), (1.0, 1.3, 0.9)
    scenes.camera(elevation=30, azimuth=20, distance=4.0)
    values = smooth_field(32)
    image = scenes.float_image("h", values)

    def show(connect):
        mat = scenes.emission_material("probe", connect)
        obj.data.materials.clear()
        obj.data.materials.append(mat)
        px, _ = render.render_array(scene)
        return px[..., :3].reshape(-1, 3), px[..., 3].reshape(-1) > 0.5

    co, cover = show(lambda t: t.nodes.new("ShaderNodeTexCoord").outputs["Object"])
    normal, _ = show(lambda t: t.nodes.new("ShaderNodeTexCoord").outputs["Normal"])
    for blend in (0.0, 0.2):

        def box(t, blend=blend):
            tex = t.nodes.new("ShaderNodeTexImage")
            tex.image, tex.projection, tex.projection_blend = image, "BOX", blend
            t.links.new(t.nodes.new("ShaderNodeTexCoord").outputs["Object"], tex.inputs["Vector"])
            return tex.outputs["Color"]

        def weights(t, blend=blend):
            node = t.nodes.new("ShaderNodeGroup")
            node.node_tree = groups.box_weights(blend)
            t.links.new(t.nodes.new("ShaderNodeTexCoord").outputs["Normal"], node.inputs["Normal"])
            comb = t.nodes.new("ShaderNodeCombineXYZ")
            for k in range(3):
                t.links.new(node.outputs[k], comb.inputs[k])
            return comb.outputs[0]

        got, _ = show(box)
        want = pm.box_sample(values, co[cover], normal[cover], blend)
        assert np.abs(got[cover, 0] - want).max() < 1e-6
        w = pm.box_weights(normal[cover], blend)
        assert np.array_equal(show(weights)[0][cover], w), "the node weights are Cycles' bit for bit"
        mixed = (w > 0).sum(axis=1) > 1
        assert mixed.any() == (blend > 0), "Blend 0.2 mixes axes somewhere on the sphere, Blend 0 nowhere"


def test_box_weights_zones_sum_to_one():
    rng = np.random.default_rng(3)
    n = rng.normal(size=(5000, 3)).astype(np.float32)
    for blend in (0.0, 0.2, 1.0):
        w = pm.box_weights(n, blend)
        assert np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0, atol=1e-6)
    axis = pm.box_weights(np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], np.float32), 0.2)
    assert axis.tolist() == [[0, 0, 1], [1, 0, 0]]


# -- planar: Flat projection of Object / Generated coordinates ---------------------------------------


@pytest.mark.parametrize("coord,tilt", [("Generated", 35.0), ("Object", 0.0), ("Object", 35.0)])
def test_planar_projection_against_true_displacement(fresh, coord, tilt):
    scene = _scene()
    obj = _tilted_plane(tilt)
    scenes.camera(elevation=40, azimuth=25, distance=3.0)
    flat, traced, px = _errors(scene, obj, layout_material(coord), method="pom", layers=32)
    assert np.isfinite(px).all()
    assert traced <= 0.5 * flat, (flat, traced)


def test_planar_projection_is_finite_and_flat_on_edge_on_faces(fresh):
    """On a cube under a z projection the side faces are edge-on to the axis: their coordinate's
    gradient along the face vanishes in one direction, and the trace must stay finite."""
    scene = _scene()
    obj = _cube()
    scenes.camera(elevation=25, azimuth=35, distance=4.0)
    mat = layout_material("Object", mapping=False)
    obj.data.materials.append(mat)
    api.apply(mat, from_displacement=True, method="pom", layers=16)
    px, _ = render.render_array(scene)
    assert np.isfinite(px).all()
    assert api.settings(mat)["projection"] == "FLAT"


# -- Box ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("split,blend,ratio", [(False, 0.0, 0.5), (True, 0.0, 0.3), (True, 0.2, 0.3)])
def test_box_on_a_cube_against_true_displacement(fresh, split, blend, ratio):
    """Measured (64 px): shared vertices, Blend 0: 0.37 of the flat error; split faces: 0.21 at Blend 0
    and 0.2 (shared vertices at Blend 0.2: 0.50, see _cube)."""
    scene = _scene()
    obj = _cube(split)
    scenes.camera(elevation=30, azimuth=35, distance=4.0)
    mat = layout_material("Object", "BOX", blend=blend)
    flat, traced, px = _errors(scene, obj, mat, method="pom", layers=32)
    assert np.isfinite(px).all()
    assert traced <= ratio * flat, (flat, traced)


def test_box_blend_on_a_bent_face_against_true_displacement(fresh):
    """A face tilted 40 degrees: Blend 0.2 mixes the Y and Z projections (0.28 / 0.72) there."""
    scene = _scene()
    obj = _tilted_plane(40.0)
    scenes.camera(elevation=45, azimuth=25, distance=3.0)
    mat = layout_material("Generated", "BOX", blend=0.2)
    flat, traced, px = _errors(scene, obj, mat, method="pom", layers=32)
    assert np.isfinite(px).all()
    assert traced <= 0.5 * flat, (flat, traced)


def test_box_record_settings_update_and_refusals(fresh):
    _scene()
    obj = _cube()
    mat = layout_material("Object", "BOX", blend=0.2)
    obj.data.materials.append(mat)
    before = api.snapshot(mat)
    for bad, word in (
        (dict(rays="CAMERA"), "rays"),
        (dict(engine_layers="DYNAMIC", adaptive=True, min_layers=4, max_layers=16), "engine_layers"),
        (dict(shadow="HARD"), "shadow"),
        (dict(clip_edges=True), "clip_edges"),
    ):
        with pytest.raises(api.ParallaxError, match=word):
            api.apply(mat, from_displacement=True, **bad)
        assert api.snapshot(mat) == before and not api.has_record(mat)
    node = api.apply(mat, from_displacement=True, method="pom", layers=8)
    s = api.settings(mat)
    assert (s["projection"], s["units"], s["layers"]) == ("BOX", "OBJECT", 8)
    assert s["scale"] == pytest.approx(0.08) and s["midlevel"] == pytest.approx(0.5)
    traces = [n for n in mat.node_tree.nodes if n.get("px_node") in ("parallax", "box")]
    assert len(traces) == 3 and {n.node_tree for n in traces} == {node.node_tree}
    api.update(mat, scale=0.05, layers=12)
    assert [n.inputs["Scale"].default_value for n in traces] == pytest.approx([0.05] * 3)
    assert {n.node_tree for n in traces} == {node.node_tree} and api.settings(mat)["layers"] == 12
    with pytest.raises(api.ParallaxError, match="rays"):
        api.update(mat, rays="CAMERA")
    api.remove(mat)
    assert api.snapshot(mat) == before
    assert not [g for g in __import__("bpy").data.node_groups if g.name.startswith(".PX Box")]


def _through_hsv(nt, tex):
    """The height's Value channel through a Separate Color in HSV mode into the Displacement node."""
    sep = nt.nodes.new("ShaderNodeSeparateColor")
    sep.mode = "HSV"
    nt.links.new(tex.outputs["Color"], sep.inputs[0])
    nt.links.new(sep.outputs[2], next(n for n in nt.nodes if n.bl_idname == "ShaderNodeDisplacement").inputs["Height"])


@pytest.mark.parametrize(
    "build,word",
    [
        (lambda nt, tex: nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Window"], tex.inputs[0]), "Window"),
        (
            lambda nt, tex: nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Reflection"], tex.inputs[0]),
            "Reflection",
        ),
        (lambda nt, tex: nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Camera"], tex.inputs[0]), "Camera"),
        (lambda nt, tex: nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Normal"], tex.inputs[0]), "Normal"),
        (
            lambda nt, tex: nt.links.new(nt.nodes.new("ShaderNodeAttribute").outputs["Vector"], tex.inputs[0]),
            "Attribute",
        ),
        (lambda nt, tex: setattr(tex, "projection", "TUBE"), "Tube"),
        (lambda nt, tex: setattr(tex, "projection", "SPHERE"), "Sphere"),
    ],
)
def test_untraceable_coordinates_are_refused_by_name(fresh, build, word):
    mat = layout_material("Object")
    nt = mat.node_tree
    build(nt, nt.nodes["Height"])
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match=word):
        api.apply(mat, from_displacement=True)
    assert api.snapshot(mat) == before and not api.has_record(mat)


# -- renders against the numpy mirror (the trace of each planar projection, the Box blend) -----------


def _emit(scene, mat, socket):
    """Render `mat` emitting `socket` instead of its albedo: (H*W, 3) values and the coverage."""
    nt = mat.node_tree
    emit = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeEmission")
    old = emit.inputs["Color"].links[0].from_socket
    nt.links.new(socket, emit.inputs["Color"])
    px, _ = render.render_array(scene)
    nt.links.new(old, emit.inputs["Color"])
    return px[..., :3].reshape(-1, 3).astype(np.float64), px[..., 3].reshape(-1) > 0.5


def _mapping_affine(mat):
    """(L, t): the layout's Mapping (Point) as v -> L @ v + t."""
    from mathutils import Euler, Matrix

    mp = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeMapping")
    inp = mp.inputs
    full = Matrix.LocRotScale(
        inp["Location"].default_value, Euler(inp["Rotation"].default_value), inp["Scale"].default_value
    )
    full = np.array(full, np.float64)
    return full[:3, :3], full[:3, 3]


def _box_affine(axis, n_obj):
    """Per point (a (N, 2, 3), b (N, 2)): the Box mapping's 2D coordinates of axis `axis` as a @ v + b."""
    n = len(n_obj)
    a, b = np.zeros((n, 2, 3)), np.zeros((n, 2))
    flip = {0: n_obj[:, 0] < 0, 1: n_obj[:, 1] > 0, 2: n_obj[:, 2] > 0}[axis]
    u_of, v_of = {0: (1, 2), 1: (0, 2), 2: (1, 0)}[axis]
    a[:, 0, u_of] = np.where(flip, -1.0, 1.0)
    b[:, 0] = np.where(flip, 1.0, 0.0)
    a[:, 1, v_of] = 1.0
    return a, b


def _planar_trace(obj, camera, co, n_obj, a, b, field, depth, midlevel, layers):
    """numpy: the POM trace (OBJECT units) of the planar coordinates uv = a @ co + b (a: (N, 2, 3)
    on the Object coordinate co, b: (N, 2)), with the view vector from the geometry alone: the world
    gradients of u and v on each face, the face normal and Cycles' Object-space displacement direction."""
    from parallax_addon import numpy_parallax as npx

    m4 = np.array(obj.matrix_world, np.float64)
    m, inv = m4[:3, :3], np.linalg.inv(m4[:3, :3])
    pts = co @ m.T + m4[:3, 3]
    inc = np.array(camera.matrix_world.translation) - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    unit = n_obj / np.linalg.norm(n_obj, axis=1, keepdims=True)
    normal = unit @ inv  # M^-T n
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    w = unit @ m.T  # M @ normalize(M^T N): the object normal carried to the world
    grads = []
    for row in (0, 1):
        g = a[:, row] @ inv  # M^-T a: the world gradient of a @ co, then along the face
        grads.append(g - np.einsum("ij,ij->i", g, normal)[:, None] * normal)
    view = npx.surface_view(inc, grads[0], grads[1], normal, w)
    _planar_trace.view = view
    uv0 = np.einsum("nij,nj->ni", a, co) + b
    ref = 1.0 - midlevel
    got = npx.trace(
        "pom", uv0, view, field, depth, layers=layers, refine_steps=api.DEFAULT_REFINE.get("pom", 0), reference=ref
    )
    return uv0, got


@pytest.mark.parametrize("coord,depth", [("Object", 0.08), ("Generated", 0.2)])  # Generated: 1 unit across
def test_planar_trace_matches_numpy(fresh, coord, depth):
    """Object / Generated coordinates through a rotating, scaling Mapping on a tilted plane: the traced
    coordinate is numpy's POM of the mapped xy; for Object coordinates (which follow the displaced
    point) plus the relief's own offset (L @ N).xy * Scale * (Reference - Depth)."""
    from parallax_addon import numpy_parallax as npx

    scene = _scene()
    obj = _tilted_plane(35.0)
    cam = scenes.camera(elevation=40, azimuth=25, distance=3.0)
    midlevel = 0.5
    mat = layout_material(coord, depth=depth, midlevel=midlevel)
    obj.data.materials.append(mat)
    nt = mat.node_tree
    coords = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeTexCoord")
    lin, t = _mapping_affine(mat)
    api.apply(mat, from_displacement=True, method="pom", layers=32)
    # the geometry once apply() unlinked the Displacement (linked, Cycles displaces the mesh's vertices)
    co, cover = _emit(scene, mat, coords.outputs["Object"])
    n_obj, _ = _emit(scene, mat, coords.outputs["Normal"])
    traced, _ = _emit(scene, mat, nt.nodes["Albedo"].inputs["Vector"].links[0].from_socket)
    c = cover
    if coord == "Generated":  # the texture space: an affine map of the Object coordinate, fitted
        gen, _ = _emit(scene, mat, coords.outputs["Generated"])
        fit = np.linalg.lstsq(np.c_[co[c], np.ones(c.sum())], gen[c], rcond=None)[0]
        assert np.abs(np.c_[co[c], np.ones(c.sum())] @ fit - gen[c]).max() < 1e-5
        lin, t = lin @ fit[:3].T, lin @ fit[3] + t
    a = np.broadcast_to(lin[:2], (c.sum(), 2, 3))
    field = npx.HeightField(scenes.image_channel(nt.nodes["Height"].image, "L"))
    uv0, want = _planar_trace(
        obj, cam, co[c], n_obj[c], a, np.broadcast_to(t[:2], (c.sum(), 2)), field, depth, midlevel, 32
    )
    expected = want.uv.astype(np.float64)
    if coord == "Object":
        unit = n_obj[c] / np.linalg.norm(n_obj[c], axis=1, keepdims=True)
        expected += (unit @ lin.T)[:, :2] * (depth * ((1.0 - midlevel) - want.depth))[:, None]
    size = nt.nodes["Height"].image.size[:]
    err = npx.texel_error(traced[c, :2], expected, size)
    moved = npx.texel_error(uv0, expected, size)
    assert c.sum() > 1000 and moved.mean() > 0.5, "the relief must move the coordinates for this to mean anything"
    assert np.percentile(err, 99) < 2e-3 and err.max() < 0.02, npx.error_summary(err)


def test_box_material_matches_numpy(fresh):
    """Box projection (Object coordinates through the Mapping) on a rotated cube, three faces in view:
    each face's trace is numpy's POM of that face's Box coordinates, and the emitted albedo is the
    (smooth) albedo image read at numpy's traced coordinates of the face's axis (Blend 0)."""
    from parallax_addon import numpy_parallax as npx

    scene = _scene()
    obj = _cube()
    cam = scenes.camera(elevation=30, azimuth=35, distance=4.0)
    mat = layout_material("Object", "BOX", blend=0.0)
    obj.data.materials.append(mat)
    nt = mat.node_tree
    smooth = scenes.float_image("smooth albedo", smooth_field(64)[::-1].copy())
    nt.nodes["Albedo"].image = smooth
    albedo = scenes.image_channel(smooth, "R")
    coords = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeTexCoord")
    lin, t = _mapping_affine(mat)
    depth, midlevel = 0.08, 0.5
    node = api.apply(mat, from_displacement=True, method="pom", layers=32)
    co, cover = _emit(scene, mat, coords.outputs["Object"])  # undisplaced, as in the test above
    n_obj, _ = _emit(scene, mat, coords.outputs["Normal"])
    traces = [node] + [nt.nodes["Parallax {}".format(axis)] for axis in "YZ"]
    shown = render.render_array(scene)[0][..., :3].reshape(-1, 3)  # the Box blend of the three traced reads
    field = npx.HeightField(scenes.image_channel(nt.nodes["Height"].image, "L"))
    size = nt.nodes["Height"].image.size[:]
    dominant = np.argmax(np.abs(n_obj), axis=1)
    faces = 0
    for k in range(3):
        c = cover & (dominant == k)
        if c.sum() < 100:
            continue
        faces += 1
        traced, _ = _emit(scene, mat, traces[k].outputs["UV"])
        a, b = _box_affine(k, n_obj[c])
        a_co = a @ lin  # the axis's coordinates of the mapped vector, on the Object coordinate
        b_co = np.einsum("nij,j->ni", a, t) + b
        uv0, want = _planar_trace(obj, cam, co[c], n_obj[c], a_co, b_co, field, depth, midlevel, 32)
        err = npx.texel_error(traced[c, :2], want.uv, size)
        assert npx.texel_error(uv0, want.uv, size).mean() > 1.0, "the relief moves this face's coordinates"
        assert np.percentile(err, 99) < 2e-3 and err.max() < 0.02, (k, npx.error_summary(err))
        expected = npx.sample_image(albedo, want.uv.astype(np.float32))
        diff = np.abs(shown[c, 0] - expected)
        assert np.percentile(diff, 99) < 2e-3 and diff.mean() < 2e-4, (k, diff.mean(), diff.max())
    assert faces == 3, "three faces, three axes in view"


# -- batch, with no hints -----------------------------------------------------------------------------


def _layout_file(folder, stem, build_object, coord, projection="FLAT", blend=0.0, camera=None):
    """<stem>.blend: one object with a layout_material whose images are EXR files beside it."""
    import blendfiles
    import bpy

    scene = blendfiles.scene_with_camera()
    scene.render.film_transparent = True
    scenes.camera(**(camera or dict(elevation=40, azimuth=25, distance=3.0)))
    obj = build_object()
    mat = layout_material(coord, projection, blend)
    mat.name = stem
    nt = mat.node_tree
    for name, values in (
        ("Albedo", steep_field(64) * 0.6 + 0.4 * smooth_field(64)[::-1]),
        ("Height", smooth_field(64)),
    ):
        nt.nodes[name].image = blendfiles.height_image(folder, "{}_{}".format(stem, name.lower()), values)
    obj.data.materials.append(mat)
    bpy.data.orphans_purge()
    return blendfiles.save(folder / (stem + ".blend"))


def _albedo_errors(source, output):
    """(flat, parallax) mean abs albedo error against the source file's own Displacement as true
    displacement (0.5 px dicing): the source rendered flat and displaced, the batch output as saved."""
    import bpy

    def load(path):
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
        return bpy.context.scene, next(o for o in bpy.context.scene.objects if o.type == "MESH")

    scene, obj = load(source)
    mat = obj.data.materials[0]
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    link = out.inputs["Displacement"].links[0]
    disp = link.from_node
    mat.node_tree.links.remove(link)
    flat, _ = render.render_array(scene)
    mat.node_tree.links.new(disp.outputs[0], out.inputs["Displacement"])
    api.adaptive_subdivision(obj, 0.5)
    true, _ = render.render_array(scene)
    scene, obj = load(output)
    traced, _ = render.render_array(scene)
    both = (flat[..., 3] > 0.5) & (true[..., 3] > 0.5) & (traced[..., 3] > 0.5)
    err = lambda px: float(np.abs(px[..., 0][both] - true[..., 0][both]).mean())
    return err(flat), err(traced), traced


def test_batch_applies_projections_with_no_hints_and_fails_the_untraceable(fresh, tmp_path):
    import json

    from test_batch import batch, statuses

    src = tmp_path / "in"
    src.mkdir()
    files = {
        "object": _layout_file(src, "object", lambda: _tilted_plane(35.0), "Object"),
        "generated": _layout_file(src, "generated", lambda: _tilted_plane(35.0), "Generated"),
        "box": _layout_file(
            src, "box", _cube, "Object", "BOX", 0.0, camera=dict(elevation=30, azimuth=35, distance=4.0)
        ),
    }
    code, err = batch(*files.values(), "--out", tmp_path / "out")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert code == 0 and report["ok"] is True, err
    for stem, where in (("object", "Object coordinates"), ("generated", "Generated coordinates"), ("box", "Box")):
        assert statuses(report, stem) == {stem: "applied"}
        entry = next(f for f in report["files"] if f["input"].endswith(stem + ".blend"))["materials"][0]
        assert entry["height_found"] == "displacement" and where in entry["reason"], entry
        flat, traced, px = _albedo_errors(files[stem], tmp_path / "out" / (stem + ".blend"))
        assert np.isfinite(px).all() and traced <= 0.5 * flat, (stem, flat, traced)

    outputs = [tmp_path / "out" / (stem + ".blend") for stem in files]
    code, err = batch(*outputs, "--out", tmp_path / "again")
    report = json.loads((tmp_path / "again" / "report.json").read_text())
    assert code == 0, err
    assert [m["status"] for f in report["files"] for m in f["materials"]] == ["skipped"] * 3, (
        "a second run adds nothing"
    )

    import bpy

    bpy.ops.wm.open_mainfile(filepath=files["object"], load_ui=False, use_scripts=False)
    nt = bpy.data.materials["object"].node_tree
    window = nt.nodes.new("ShaderNodeTexCoord").outputs["Window"]
    nt.links.new(window, nt.nodes["Height"].inputs["Vector"])
    refused = str(src / "window.blend")
    bpy.ops.wm.save_as_mainfile(filepath=refused, check_existing=False)
    code, err = batch(refused, "--out", tmp_path / "out2")
    report = json.loads((tmp_path / "out2" / "report.json").read_text())
    entry = report["files"][0]["materials"][0]
    assert code == 1 and entry["status"] == "failed" and "Window" in entry["reason"], (code, entry)


@pytest.mark.parametrize("coord,projection", [("Object", "FLAT"), ("Generated", "FLAT"), ("Object", "BOX")])
def test_projection_switches_to_true_displacement_and_back(fresh, coord, projection):
    """use_true_displacement: the render is the material's own Displacement as true displacement (the
    height reads the untraced vector; Box: the Box texture's own blend), with the traces' depth after
    an update; off again the parallax render comes back; remove() exact, also with it on."""
    scene = _scene()
    obj = _tilted_plane(35.0) if projection == "FLAT" else _cube(split=True)
    scenes.camera(elevation=40, azimuth=25, distance=3.0 if projection == "FLAT" else 4.0)
    mat = layout_material(coord, projection)
    obj.data.materials.append(mat)
    before = api.snapshot(mat)
    api.adaptive_subdivision(obj, 0.5)
    own, _ = render.render_array(scene)
    obj.modifiers.clear()
    api.apply(mat, from_displacement=True, method="pom", layers=16)
    traced, _ = render.render_array(scene)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    assert api.settings(mat)["true_displacement"]
    switched, _ = render.render_array(scene)
    both = (own[..., 3] > 0.5) & (switched[..., 3] > 0.5)
    assert both.sum() > 0.9 * (own[..., 3] > 0.5).sum()
    diff = np.abs(switched[..., 0] - own[..., 0])[both]
    assert diff.mean() < 2e-3 and np.percentile(diff, 95) < 1e-2, (diff.mean(), diff.max())
    assert np.abs(switched[..., 0] - traced[..., 0])[both].mean() > 10 * diff.mean(), "the switch changed the render"
    api.use_true_displacement(mat, False)
    assert not obj.modifiers, "the dicing modifier goes with the switch"
    again, _ = render.render_array(scene)
    assert np.array_equal(again, traced)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    api.update(mat, scale=0.04)
    disp = mat.node_tree.nodes["Parallax Displacement"]
    assert disp.inputs["Scale"].default_value == pytest.approx(0.04)
    api.remove(mat)
    assert api.snapshot(mat) == before and not obj.modifiers


@pytest.mark.parametrize("projection", ["FLAT", "BOX"])
def test_bump_of_the_height_gives_way_to_the_relief_normal(fresh, projection):
    """A lit layout (Principled BSDF, its Normal from a Bump of the height, Displacement in Bump mode,
    Blender's default): the Bump gives way to the relief's normal, so no used Bump runs the traces
    three times; the lit render changes where the relief is; remove() exact; bumps='KEEP' keeps it."""
    import bpy

    scene = _scene()
    obj = _cube()
    scenes.camera(elevation=30, azimuth=35, distance=4.0)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (0.6, 0.2, 0.8)
    scene.collection.objects.link(sun)
    mat = layout_material("Object", projection)
    mat.displacement_method = "BUMP"
    nt = mat.node_tree
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    nt.links.new(nt.nodes["Albedo"].outputs["Color"], bsdf.inputs["Base Color"])
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = 0.08
    nt.links.new(nt.nodes["Height"].outputs["Color"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    obj.data.materials.append(mat)
    before = api.snapshot(mat)
    disp = out.inputs["Displacement"].links[0]
    nt.links.remove(disp)
    nt.links.remove(bsdf.inputs["Normal"].links[0])
    flat, _ = render.render_array(scene)  # no relief at all
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    nt.links.new(nt.nodes["Displacement"].outputs[0], out.inputs["Displacement"])
    assert api.snapshot(mat) == before

    api.apply(mat, from_displacement=True, method="pom", layers=16)
    s = api.settings(mat)
    assert s["replaced_bumps"] == [bump.name] and s["shading_normal"]
    assert not bump.outputs["Normal"].is_linked and bsdf.inputs["Normal"].is_linked
    assert s["traced_bumps"] == []
    lit, _ = render.render_array(scene)
    cover = (lit[..., 3] > 0.5) & (flat[..., 3] > 0.5)
    assert np.isfinite(lit).all()
    assert np.abs(lit[..., :3] - flat[..., :3])[cover].mean() > 0.01, "the lit render shows the relief"
    api.remove(mat)
    assert api.snapshot(mat) == before
    api.apply(mat, from_displacement=True, method="pom", layers=8, bumps="KEEP")
    kept = api.settings(mat)
    assert kept["replaced_bumps"] == [] and bump.outputs["Normal"].is_linked
    assert kept["traced_bumps"] == [bump.name], "a kept Bump of the traced height is reported (3x the traces)"
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_box_height_through_separate_color_channel(fresh):
    """A packed map (the height in green, Poly Haven's ARM style) through Separate Color into the
    Displacement node, Box on Generated coordinates: the trace reads that channel."""
    scene = _scene()
    obj = _cube(split=True)
    scenes.camera(elevation=30, azimuth=35, distance=4.0)
    mat = layout_material("Generated", "BOX")
    nt = mat.node_tree
    h = smooth_field(64)
    image = scenes.float_image("packed", h)
    rgba = np.stack([steep_field(64), h, 1.0 - h, np.ones_like(h)], axis=-1).astype(np.float32)
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    assert np.array_equal(scenes.image_channel(image, "G"), h.astype(np.float32))
    nt.nodes["Height"].image = image
    sep = nt.nodes.new("ShaderNodeSeparateColor")
    nt.links.new(nt.nodes["Height"].outputs["Color"], sep.inputs[0])
    nt.links.new(sep.outputs["Green"], nt.nodes["Displacement"].inputs["Height"])
    flat, traced, px = _errors(scene, obj, mat, method="pom", layers=32)
    assert np.isfinite(px).all() and traced <= 0.5 * flat, (flat, traced)
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    api.apply(mat, from_displacement=True)
    assert api.settings(mat)["height"]["channel"] == "G"


@pytest.mark.parametrize("space", ["OBJECT", "WORLD"])
@pytest.mark.parametrize("coord", ["Object", "Generated"])
@pytest.mark.parametrize("projection,ratio", [("FLAT", 0.1), ("BOX", 0.3)])
def test_rotated_scaled_object_in_both_spaces_against_true_displacement(fresh, space, coord, projection, ratio):
    """The object rotated and non-uniformly scaled, the Displacement node in Object or World space.
    Measured (64 px) parallax / flat error: Flat 0.006-0.024, Box 0.06-0.17."""
    scene = _scene()
    obj = _tilted_plane(35.0) if projection == "FLAT" else _cube(split=True)
    obj.rotation_euler, obj.scale = (0.2, -0.15, 0.5), (1.2, 0.8, 1.0)
    scenes.camera(elevation=40, azimuth=25, distance=3.5 if projection == "FLAT" else 4.5)
    mat = layout_material(coord, projection)
    mat.node_tree.nodes["Displacement"].space = space
    flat, traced, px = _errors(scene, obj, mat, method="pom", layers=32)
    assert np.isfinite(px).all() and traced <= ratio * flat, (flat, traced)


def _through_math(nt, tex):
    """height * 0.6 + 0.2 (Math Multiply Add) into the Displacement node."""
    m = nt.nodes.new("ShaderNodeMath")
    m.operation = "MULTIPLY_ADD"
    m.inputs[1].default_value, m.inputs[2].default_value = 0.6, 0.2
    nt.links.new(tex.outputs["Color"], m.inputs[0])
    nt.links.new(m.outputs[0], nt.nodes["Displacement"].inputs["Height"])


def _through_ramp(nt, tex):
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[1].position = 0.2, 0.9
    nt.links.new(tex.outputs["Color"], ramp.inputs[0])
    nt.links.new(ramp.outputs["Color"], nt.nodes["Displacement"].inputs["Height"])


@pytest.mark.parametrize("through", [_through_math, _through_ramp, _through_hsv])
@pytest.mark.parametrize("projection", ["FLAT", "BOX"])
def test_height_through_scalar_nodes_on_projections(fresh, through, projection):
    """A height shaped by Math, ColorRamp or an HSV Separate Color before the Displacement node, on
    Object coordinates: traced as the generated chain group (api/height_chain.py), within half of the
    flat error against the material's own Displacement; remove() exact."""
    scene = _scene()
    obj = _tilted_plane(35.0) if projection == "FLAT" else _cube(split=True)
    scenes.camera(elevation=40, azimuth=25, distance=3.0 if projection == "FLAT" else 4.0)
    mat = layout_material("Object", projection)
    through(mat.node_tree, mat.node_tree.nodes["Height"])
    # The HSV chain's group is deep on Cycles' SVM stack: Box at 24 layers (Flat at 128) no longer
    # compiles ("out of SVM stack space", the surface renders black); 16 fit.
    layers = 16 if through is _through_hsv else 32
    flat, traced, px = _errors(scene, obj, mat, method="pom", layers=layers)
    assert np.isfinite(px).all() and traced <= 0.5 * flat, (flat, traced)
    obj.data.materials.clear()
    obj.data.materials.append(mat)
    api.apply(mat, from_displacement=True, layers=8)
    assert api.settings(mat)["height"]["group"].startswith("Height Chain")
    with pytest.raises(api.ParallaxError, match="through"):  # the bare image would drop the chain
        api.remove(mat)
        api.apply(mat, height=mat.node_tree.nodes["Height"].image)


@pytest.mark.parametrize("projection", ["FLAT", "BOX"])
def test_prediction_refuses_projections_with_the_reason(fresh, projection):
    """The error prediction samples the mesh's UV map: for a projection it gives no numbers, so no
    auto layers (batch --auto-layers) are picked from the wrong frame, applied or not."""
    _scene()
    obj = _cube(split=True)
    scenes.camera(elevation=40, azimuth=25, distance=4.0)
    mat = layout_material("Object", projection)
    obj.data.materials.append(mat)
    api.apply(mat, from_displacement=True, layers=8)
    got = api.predict_error(mat)
    assert not got.ok and "Object coordinates" in got.reason and "UV map" in got.reason
    layers, why, _met = api.smallest_layers(mat, 0.5)
    assert layers is None and why.reason == got.reason
