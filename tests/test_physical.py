"""Physical depth: the node groups' frame in Displacement-node units, against geometry and numpy.

The plane here is the hard case of issue 3: non-uniform object scale, rotation, and UVs stretched 2:1,
rotated and mirrored, or tiled 0..20.

What it checks (the manual's test page is generated from these docstrings):

The surface view against the geometry (stretched 2:1 + rotated, mirrored, tiled 0..20 UVs; non-uniform scale
and rotated objects; Object and World space; 70 and 25 degrees): p99 relative error below 2e-4. The whole
group in Object units against numpy fed with that geometry. POM 64 in physical units against
`api.use_true_displacement` at 0.5 px on a non-uniformly scaled plane with stretched, rotated UVs and on a 40
m floor tiled 20 times: mean at most 0.05 texel (measured 0.002-0.004), and against the exact numpy hit on
every pixel: at most 0.02. On the floor the displacement comparison is over pixels where 0.5 px dicing
resolves the map (micro-polygons of at most 4 texels): further out a 0.5 px micro-polygon spans tens of texels
and the displacement render, not parallax, is off (parallax stays within 0.003 texel of the exact hit on every
row; the displacement render drifts to 0.5 texel mean near the far edge). The switch is reversible to the
snapshot and follows `api.update`.
"""

import math

import numpy as np
import pytest
from harness import Rig, analytic_surface_view, smooth_field

from node_groups import parts
from parallax_addon import api
from parallax_addon import numpy_parallax as npx


def affine_corners(stretch=(2.0, 1.0), angle=30.0, tiles=1.0, mirror=False, origin=(0.1, -0.2)):
    """UV corners (order of scenes.plane) of an affine map: scaled, rotated, optionally mirrored."""
    a = math.radians(angle)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    m = rot @ np.diag(stretch) * tiles
    if mirror:
        m = m @ np.diag([-1.0, 1.0])
    return [tuple(np.asarray(origin) + m @ np.array(c, float)) for c in ((0, 0), (1, 0), (1, 1), (0, 1))]


CASES = {
    "stretched_rotated": dict(uv_corners=affine_corners(), scale=(1.6, 0.7, 2.5), rotation=(0.2, -0.3, 0.5)),
    "mirrored": dict(uv_corners=affine_corners(mirror=True, angle=-50), scale=(0.8, 1.3, 1.0), rotation=(0, 0.4, 1.0)),
    "tiled": dict(uv_corners=affine_corners(stretch=(1, 1), angle=0, tiles=20.0, origin=(0, 0)), scale=(1, 1, 1)),
}


@pytest.mark.parametrize("units", ["OBJECT", "WORLD"])
@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("elevation", [70, 25])
def test_surface_view_matches_geometry(case, units, elevation):
    rig = Rig(elevation=elevation, azimuth=25, resolution=48, **CASES[case])
    uv0, cover = rig.uv0()

    def connect(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = parts.surface_view(units)
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node.outputs["View"]

    got, _ = rig.show(connect)
    want = analytic_surface_view(rig, uv0, units)
    assert cover.sum() > 200
    rel = np.linalg.norm(got[cover] - want[cover], axis=1) / np.linalg.norm(want[cover], axis=1)
    assert np.percentile(rel, 99) < 2e-4, (rel.mean(), rel.max())


@pytest.mark.parametrize("method,layers", [("pom", 32), ("relief", 16), ("parallax", None), ("pom", "adaptive")])
def test_physical_trace_matches_numpy(method, layers):
    """The whole group in OBJECT units against numpy fed with the geometry's view vector (and, for
    adaptive layers, the cosine to the normal, which physical units no longer carry in V.z)."""
    from parallax_addon.bench import geometry

    rig = Rig(elevation=35, azimuth=25, resolution=64, **CASES["stretched_rotated"])
    image, values = rig.image("smooth", smooth_field())
    uv0, cover = rig.uv0()
    depth, midlevel = 0.08, 0.5
    adaptive = layers == "adaptive"
    counts = dict(adaptive=True, min_layers=4, max_layers=24) if adaptive else dict(layers=layers or 1)
    group = api.build_group(method=method, height=image, units="OBJECT", **counts)
    uv, _ = rig.group_output(group, depth, reference=1.0 - midlevel)
    view, cos = geometry.plane_surface_view(rig.plane, rig.camera, uv0, "OBJECT", with_cos=True)
    assert not adaptive or abs(view[cover, 2] - cos[cover]).max() > 0.1, "z must differ from cos here"
    numpy_counts = dict(min_layers=4, max_layers=24, cos=cos[cover]) if adaptive else dict(layers=layers)
    want = npx.trace(
        method,
        uv0[cover],
        view[cover],
        npx.HeightField(values),
        depth,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
        reference=1.0 - midlevel,
        **numpy_counts,
    )
    err = npx.texel_error(uv[cover], want.uv, values.shape[::-1])
    moved = npx.texel_error(uv0[cover], want.uv, values.shape[::-1])
    assert moved.mean() > 1.0, "the relief must move the UVs for this check to mean anything"
    assert np.percentile(err, 99) < 0.02, npx.error_summary(err)


def _uv_probe_material(name):
    """A material that emits its UV, read through a Texture Coordinate node as a user would wire it."""
    from parallax_addon import scenes

    return scenes.emission_material(name, lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])


def _probe_plane():
    """A plane wearing a UV-emitting material, and a small height image: (plane, material, image)."""
    from parallax_addon import scenes

    plane = scenes.plane()
    mat = _uv_probe_material("m")
    plane.data.materials.append(mat)
    return plane, mat, scenes.float_image("h", smooth_field(16))


def _parallax_vs_displacement(rig, values, image, depth, midlevel, layers=64):
    """Render the same material with parallax and with api.use_true_displacement (0.5 px dicing).

    Returns UV error stats where the dicing resolves the height map, the same with no parallax, and
    parallax against the exact numpy intersection on every pixel. Far away on a grazing floor a 0.5 px
    micro-polygon spans tens of texels: there displacement, not parallax, is the one that is off
    (measured: parallax stays within 0.003 texel of the exact hit on every row of the floor).
    "Resolved" means micro-polygons of at most 4 texels, a tenth of the test map's shortest wavelength."""
    from parallax_addon import render

    mat = _uv_probe_material("probe")
    rig.plane.data.materials.append(mat)
    api.apply(mat, height=image, method="pom", layers=layers, units="OBJECT", scale=depth, midlevel=midlevel)
    px, _ = render.render_array(rig.scene)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    tx, _ = render.render_array(rig.scene)
    api.use_true_displacement(mat, False)
    size = values.shape[::-1]
    uv0 = rig.uv0()[0].reshape(px.shape[0], px.shape[1], 2)
    both = (px[..., 3] > 0.5) & (tx[..., 3] > 0.5)
    resolved = both & (npx.texel_footprint(uv0, size) * 0.5 <= 4.0)
    assert resolved.sum() > 0.3 * both.sum()
    err = npx.texel_error(px[..., :2][resolved], tx[..., :2][resolved], size)
    flat = npx.texel_error(uv0[resolved], tx[..., :2][resolved], size)
    view = analytic_surface_view(rig, uv0[both], "OBJECT")
    hit, _ = npx.exact_hit(uv0[both], view, npx.HeightField(values), depth, reference=1.0 - midlevel)
    exact = npx.texel_error(px[..., :2][both], hit, size)
    return npx.error_summary(err), npx.error_summary(flat), npx.error_summary(exact)


@pytest.mark.slow
def test_pom64_physical_matches_true_displacement_on_stretched_scaled_plane():
    rig = Rig(elevation=35, azimuth=25, resolution=96, **CASES["stretched_rotated"])
    image, values = rig.image("smooth", smooth_field())
    stats, flat, exact = _parallax_vs_displacement(rig, values, image, depth=0.08, midlevel=0.5)
    assert flat["mean"] > 1.0, flat  # without parallax the UVs are off by texels: the check has teeth
    assert stats["mean"] <= 0.05, stats
    assert exact["mean"] <= 0.02, exact


@pytest.mark.slow
def test_pom64_physical_matches_true_displacement_on_tiled_floor():
    from parallax_addon import render, scenes

    scene = scenes.reset()
    render.configure(scene, resolution=(96, 96))
    scene.render.film_transparent = True
    rig = Rig.__new__(Rig)  # the floor scene, with the Rig's probes
    rig.scene = scene
    rig.plane = scenes.plane(
        "Floor", size=40.0, uv_corners=affine_corners(stretch=(1, 1), angle=0, tiles=20.0, origin=(0, 0))
    )
    rig.camera = scenes.camera(elevation=18, azimuth=10, distance=7.0, lens=35)
    image, values = rig.image("smooth", smooth_field())
    stats, flat, exact = _parallax_vs_displacement(rig, values, image, depth=0.06, midlevel=1.0)
    assert flat["mean"] > 1.0, flat
    assert stats["mean"] <= 0.05, stats
    assert exact["mean"] <= 0.02, exact  # up to the horizon, where displacement no longer resolves


def test_true_displacement_switch_is_reversible_and_follows_updates(fresh):
    import bpy

    plane, mat, image = _probe_plane()
    before = api.snapshot(mat)
    api.apply(mat, height=image, layers=16, units="OBJECT", scale=0.1, midlevel=0.5)
    applied = api.snapshot(mat)
    api.use_true_displacement(mat, True, dicing_rate=1.0)
    disp = mat.node_tree.nodes["Parallax Displacement"]
    assert mat.displacement_method == "DISPLACEMENT" and disp.space == "OBJECT"
    assert disp.inputs["Midlevel"].default_value == pytest.approx(0.5)
    assert api.parallax_node(mat).inputs["Parallax"].default_value == 0.0
    assert plane.modifiers[-1].name == api.DICING_MODIFIER
    assert api.settings(mat)["true_displacement"]
    api.update(mat, scale=0.2, layers=8)  # the displacement node follows
    assert mat.node_tree.nodes["Parallax Displacement"].inputs["Scale"].default_value == pytest.approx(0.2)
    assert plane.modifiers[-1].name == api.DICING_MODIFIER
    api.update(mat, scale=0.1, layers=16)
    api.use_true_displacement(mat, False)
    assert api.snapshot(mat) == applied and not plane.modifiers
    api.use_true_displacement(mat, True)
    api.remove(mat)  # straight from displacement mode
    assert api.snapshot(mat) == before and mat.displacement_method == "BUMP"
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


def test_physical_units_bad_input_names_the_fix(fresh):
    plane, mat, image = _probe_plane()
    with pytest.raises(api.ParallaxError, match="not both"):
        api.apply(mat, height=image, units="WORLD", reference=0.2, midlevel=0.5)
    with pytest.raises(api.ParallaxError, match="invert=True"):
        api.apply(mat, height=image, units="WORLD", scale=-0.1)
    with pytest.raises(api.ParallaxError, match="units"):
        api.apply(mat, height=image, units="METRES")
    before = api.snapshot(mat)
    assert api.STATE_PROP not in mat, "a failed apply changes nothing"
    api.apply(mat, height=image, units="UV")
    with pytest.raises(api.ParallaxError, match="units='OBJECT'"):
        api.use_true_displacement(mat, True)
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_groups_from_an_older_version_are_rebuilt_before_use(fresh):
    """A .blend saved before the Parallax input existed: the first API call brings the group up to date."""
    plane, mat, image = _probe_plane()
    node = api.apply(mat, height=image, units="OBJECT", scale=0.1)
    group = node.node_tree
    group["px_version"] = 1
    group.interface.remove(group.interface.items_tree["Parallax"])
    assert "Parallax" not in node.inputs
    api.use_true_displacement(mat, True)
    assert node.node_tree == group and node.inputs["Parallax"].default_value == 0.0
    assert node.inputs["Scale"].default_value == pytest.approx(0.1), "values survive the rebuild"


def _displaced_principled(image):
    """A material the way artists set up displacement: albedo and a height map on the UV, the height
    through a Displacement node (Object space, midlevel 0.5, scale 0.08)."""
    import bpy

    mat = bpy.data.materials.new("Displaced")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    albedo = nt.nodes.new("ShaderNodeTexImage")
    albedo.name = "Albedo"
    albedo.image = image
    nt.links.new(albedo.outputs["Color"], nt.nodes["Principled BSDF"].inputs["Base Color"])
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = "Height"
    tex.image = image
    tex.interpolation = "Cubic"
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.inputs["Midlevel"].default_value = 0.5
    disp.inputs["Scale"].default_value = 0.08
    nt.links.new(tex.outputs["Color"], disp.inputs["Height"])
    nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    return mat


def test_apply_from_an_existing_displacement_node(fresh):
    from parallax_addon import scenes

    plane = scenes.plane()
    image = scenes.float_image("h", smooth_field(16))
    mat = _displaced_principled(image)
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    node = api.apply(mat, from_displacement=True, method="pom", layers=16)
    s = api.settings(mat)
    assert (s["units"], s["height"]["image"], s["height"]["interpolation"]) == ("OBJECT", "h", "Cubic")
    assert s["scale"] == pytest.approx(0.08) and s["midlevel"] == pytest.approx(0.5)
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert not out.inputs["Displacement"].is_linked, "parallax replaces the displacement"
    assert node.outputs["UV"].links[0].to_node.name == "Albedo"
    assert not mat.node_tree.nodes["Height"].inputs["Vector"].is_linked, "the height map keeps its own UV"
    api.use_true_displacement(mat, True)
    ours = mat.node_tree.nodes["Parallax Displacement"]
    assert (ours.space, ours.inputs["Scale"].default_value) == ("OBJECT", pytest.approx(0.08))
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_apply_from_displacement_explains_what_it_cannot_read(fresh):
    plane, mat, image = _probe_plane()
    with pytest.raises(api.ParallaxError, match="not fed by a Displacement node"):
        api.apply(mat, from_displacement=True)
    mat = _displaced_principled(image)
    plane.data.materials.append(mat)
    mapping = mat.node_tree.nodes.new("ShaderNodeMapping")
    mat.node_tree.links.new(mapping.outputs[0], mat.node_tree.nodes["Height"].inputs["Vector"])
    with pytest.raises(api.ParallaxError, match="nothing linked to its Vector"):
        api.apply(mat, from_displacement=True)
    mat.node_tree.nodes.remove(mapping)
    with pytest.raises(api.ParallaxError, match="drop them"):
        api.apply(mat, from_displacement=True, height=image)
    assert api.STATE_PROP not in mat


def test_surface_view_follows_a_mapping_node_in_front_of_the_group():
    """The frame is the surface gradient of whatever UV is plugged in: through a Mapping node that
    scales U by 2 and V by 3, grad u and grad v scale with it."""
    from parallax_addon.bench import geometry

    rig = Rig(elevation=35, azimuth=25, resolution=48, **CASES["stretched_rotated"])
    uv0, cover = rig.uv0()

    def connect(tree):
        mapping = tree.nodes.new("ShaderNodeMapping")
        mapping.inputs["Scale"].default_value = (2.0, 3.0, 1.0)
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], mapping.inputs["Vector"])
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = parts.surface_view("WORLD")
        tree.links.new(mapping.outputs[0], node.inputs["UV"])
        return node.outputs["View"]

    got, _ = rig.show(connect)
    p0, u0, jac, grad, normal = geometry.plane_frame(rig.plane)
    pts = p0 + (uv0.astype(np.float64) - u0) @ jac.T
    inc = np.array(rig.camera.matrix_world.translation) - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    n = len(pts)
    tile = lambda v: np.broadcast_to(v, (n, 3))
    want = npx.surface_view(inc, tile(2.0 * grad[0]), tile(3.0 * grad[1]), tile(normal), tile(normal))
    rel = np.linalg.norm(got[cover] - want[cover], axis=1) / np.linalg.norm(want[cover], axis=1)
    assert np.percentile(rel, 99) < 2e-4, (rel.mean(), rel.max())
