"""A height through scalar nodes before the Displacement node (issue 17): the chain is read, rebuilt as a
generated height group, evaluated in numpy, traced, and switched to true displacement; what cannot be
followed is refused by name."""

import bpy
import numpy as np
import pytest
from harness import Rig, smooth_field

from parallax_addon import api, chain_numpy, render, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.api import height_chain, prediction, reading
from parallax_addon.bench import geometry

DEPTH, MIDLEVEL = 0.08, 0.5
STRETCHED = dict(uv_corners=[(0.1, -0.2), (1.83, 0.8), (1.33, 1.67), (-0.4, 0.67)], scale=(1.6, 0.7, 2.5))


def _ramp(t, s):
    node = t.nodes.new("ShaderNodeValToRGB")
    node.color_ramp.elements[0].position = 0.25
    node.color_ramp.elements[1].position = 0.85
    node.color_ramp.elements.new(0.5).color = (0.7, 0.7, 0.7, 1.0)
    t.links.new(s, node.inputs["Fac"])
    return node.outputs["Color"]


def _math(op, b):
    def build(t, s):
        node = t.nodes.new("ShaderNodeMath")
        node.operation = op
        node.inputs[1].default_value = b
        t.links.new(s, node.inputs[0])
        return node.outputs[0]

    return build


def _map_range(t, s):
    node = t.nodes.new("ShaderNodeMapRange")
    node.inputs["From Min"].default_value, node.inputs["From Max"].default_value = 0.2, 0.9
    node.inputs["To Min"].default_value, node.inputs["To Max"].default_value = 0.1, 0.95
    t.links.new(s, node.inputs["Value"])
    return node.outputs["Result"]


def _invert(t, s):
    node = t.nodes.new("ShaderNodeInvert")
    node.inputs["Fac"].default_value = 0.8
    t.links.new(s, node.inputs["Color"])
    return node.outputs["Color"]


def _clamp(t, s):
    node = t.nodes.new("ShaderNodeClamp")
    node.inputs["Min"].default_value, node.inputs["Max"].default_value = 0.35, 0.7
    t.links.new(s, node.inputs["Value"])
    return node.outputs["Result"]


def _separate_green(t, s):
    """Separate Color's Green through a Reroute and a Value-fed Multiply: a chain, not a plain channel."""
    sep = t.nodes.new("ShaderNodeSeparateColor")
    t.links.new(s, sep.inputs["Color"])
    reroute = t.nodes.new("NodeReroute")
    t.links.new(sep.outputs["Green"], reroute.inputs[0])
    value = t.nodes.new("ShaderNodeValue")
    value.outputs[0].default_value = 1.3
    mul = t.nodes.new("ShaderNodeMath")
    mul.operation = "MULTIPLY"
    t.links.new(reroute.outputs[0], mul.inputs[0])
    t.links.new(value.outputs[0], mul.inputs[1])
    return mul.outputs[0]


def _bw_map_range(t, s):
    """RGB to BW (luminance of all three channels) into a smooth-stepped Map Range."""
    bw = t.nodes.new("ShaderNodeRGBToBW")
    t.links.new(s, bw.inputs["Color"])
    node = t.nodes.new("ShaderNodeMapRange")
    node.interpolation_type = "SMOOTHSTEP"
    node.inputs["From Min"].default_value, node.inputs["From Max"].default_value = 0.3, 0.8
    t.links.new(bw.outputs["Val"], node.inputs["Value"])
    return node.outputs["Result"]


def _curves(t, s):
    curve = t.nodes.new("ShaderNodeFloatCurve")
    curve.mapping.curves[0].points.new(0.5, 0.3)
    rgb = t.nodes.new("ShaderNodeRGBCurve")
    rgb.mapping.curves[3].points.new(0.4, 0.6)
    t.links.new(s, curve.inputs["Value"])
    t.links.new(curve.outputs[0], rgb.inputs["Color"])
    gamma = t.nodes.new("ShaderNodeGamma")
    gamma.inputs["Gamma"].default_value = 1.4
    t.links.new(rgb.outputs[0], gamma.inputs["Color"])
    return gamma.outputs[0]


CHAINS = {
    "ramp": _ramp,
    "multiply": _math("MULTIPLY", 0.9),
    "power": _math("POWER", 2.2),
    "map_range": _map_range,
    "invert": _invert,
    "clamp": _clamp,
    "separate_green": _separate_green,
    "bw_map_range": _bw_map_range,
    "curves_gamma": _curves,
}


def _image(name="h", res=64):
    """An RGB float image: red the smooth field, green a shifted copy, blue its inverse."""
    f = smooth_field(res)
    rgba = np.stack([f, np.roll(f, res // 4, axis=1), 1.0 - f, np.ones_like(f)], axis=2).astype(np.float32)
    image = bpy.data.images.new(name, res, res, alpha=True, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    return image, rgba


def _material(image, chain, name="m", emit_uv=True):
    """A material as a user lays it out: Texture Coordinate UV > Image Texture > chain > Displacement
    (Object, midlevel 0.5) > Material Output; the surface emits the UV (emit_uv) so a render reads
    where each pixel lands on the texture."""
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    coords = nt.nodes.new("ShaderNodeTexCoord")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = "Height Map"
    tex.image = image
    nt.links.new(coords.outputs["UV"], tex.inputs["Vector"])
    disp = nt.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Scale"].default_value, disp.inputs["Midlevel"].default_value = DEPTH, MIDLEVEL
    nt.links.new(CHAINS[chain](nt, tex.outputs["Color"]), disp.inputs["Height"])
    nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    if emit_uv:
        emit = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], emit.inputs["Color"])
        nt.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


def _displacement(mat):
    return next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeDisplacement")


@pytest.fixture(scope="module")
def rig():
    r = Rig(elevation=35, azimuth=25, resolution=64, **STRETCHED)
    r.uv, r.cover = r.uv0()
    return r


def test_group_and_numpy_reproduce_each_chain(rig):
    """Per chain: the user's own nodes rendered, the generated group rendered, and chain_numpy on the
    image's samples agree (exact readback)."""
    image, rgba = _image()
    worst = {}
    for chain in CHAINS:
        mat = _material(image, chain, emit_uv=False)
        disp = _displacement(mat)
        _node, _channel, found = height_chain.read_height(disp, "")
        assert found is not None, chain
        group = found.ensure()
        # Both read the value through a float node, as the parallax group and a Displacement node do.
        own, _ = rig.show(lambda t, k=chain: _as_float(t, CHAINS[k](t, _texture(t, image).outputs["Color"])))
        got, _ = rig.show(lambda t, g=group: _as_float(t, _group_node(t, g).outputs[0]))
        want = chain_numpy.ChainField(found.description, rgba).heights(rig.uv[rig.cover])
        c = rig.cover
        worst[chain] = (np.abs(got[c, 0] - own[c, 0]).max(), np.abs(want - own[c, 0]).max(), np.ptp(own[c, 0]))
    for chain, (group_err, numpy_err, spread) in worst.items():
        assert spread > 0.2, (chain, spread)  # the chain shapes a real relief
        assert group_err < 1e-5, (chain, group_err)
        assert numpy_err < 2e-4, (chain, numpy_err)


def _as_float(tree, socket):
    node = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(socket, node.inputs[0])
    return node.outputs[0]


def _group_node(tree, group):
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs[0])
    return node


def _texture(tree, image):
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    return node


def _render_uv(rig, mat):
    rig.plane.data.materials.clear()
    rig.plane.data.materials.append(mat)
    px, _ = render.render_array(rig.scene)
    return px[..., :2].reshape(-1, 2), px[..., 3].reshape(-1) > 0.5


@pytest.mark.parametrize(
    "chain", ["ramp", "multiply", "power", "map_range", "invert", "clamp", "separate_green", "bw_map_range"]
)
def test_parallax_on_a_chain_matches_numpy(rig, chain):
    image, rgba = _image("h_" + chain)
    mat = _material(image, chain, "trace_" + chain)
    api.apply(mat, from_displacement=True, method="pom", layers=16)
    s = api.settings(mat)
    assert s["height"]["group"].startswith("Height Chain (h_{})".format(chain)), s["height"]
    assert (s["units"], s["scale"], s["midlevel"]) == ("OBJECT", pytest.approx(DEPTH), pytest.approx(MIDLEVEL))
    uv, covered = _render_uv(rig, mat)
    c = rig.cover & covered
    view = geometry.plane_surface_view(rig.plane, rig.camera, rig.uv, "OBJECT")
    field = chain_numpy.ChainField(height_chain.chain_of(bpy.data.node_groups[s["height"]["group"]]), rgba)
    want = npx.trace("pom", rig.uv[c], view[c], field, DEPTH, layers=16, reference=1.0 - MIDLEVEL)
    err = npx.texel_error(uv[c], want.uv, (64, 64))
    moved = npx.texel_error(rig.uv[c], want.uv, (64, 64))
    assert moved.mean() > 0.5, "the relief must move the UVs for this check to mean anything"
    assert np.percentile(err, 99) < 0.02, npx.error_summary(err)


def test_a_chain_into_a_bump_alone_is_the_height_and_matches_numpy(rig):
    """No Displacement: the Map Range chain feeds a Bump. Detection takes the chain (not the bare image),
    the Bump gives way to the relief's normal, and the traced UVs match numpy on the chain's heights."""
    image, rgba = _image("h_bump")
    mat = _material(image, "map_range", "bump_only")
    nt = mat.node_tree
    disp = _displacement(mat)
    chain_out = disp.inputs["Height"].links[0].from_socket
    nt.nodes.remove(disp)
    bump, bsdf = nt.nodes.new("ShaderNodeBump"), nt.nodes.new("ShaderNodeBsdfPrincipled")
    nt.links.new(chain_out, bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    found = api.find_height(mat)
    assert (found.how, found.through) == ("bump", [chain_out.node.name]), (found.how, found.through)
    api.apply(mat, **found.settings, method="pom", layers=16, units="OBJECT", scale=DEPTH, midlevel=MIDLEVEL)
    s = api.settings(mat)
    assert s["height"]["group"].startswith("Height Chain (h_bump)") and s["replaced_bumps"] == [bump.name]
    uv, covered = _render_uv(rig, mat)
    c = rig.cover & covered
    view = geometry.plane_surface_view(rig.plane, rig.camera, rig.uv, "OBJECT")
    field = chain_numpy.ChainField(height_chain.chain_of(bpy.data.node_groups[s["height"]["group"]]), rgba)
    want = npx.trace("pom", rig.uv[c], view[c], field, DEPTH, layers=16, reference=1.0 - MIDLEVEL)
    assert npx.texel_error(rig.uv[c], want.uv, (64, 64)).mean() > 0.5, "the relief must move the UVs"
    err = npx.texel_error(uv[c], want.uv, (64, 64))
    assert np.percentile(err, 99) < 0.02, npx.error_summary(err)


def test_chain_behind_a_mapping_and_reroute_matches_numpy(rig):
    """Node Wrangler's layout with a chain: UV > Mapping (scale 2, offset) > Reroute > the height
    texture > Map Range > Displacement, the surface reading the same Reroute. The trace goes behind
    the Mapping, the generated group samples the mapped vector, and the render matches numpy traced
    in mapped space (the view's u and v parts scale with the Mapping)."""
    image, rgba = _image("h_mapped")
    mat = _material(image, "map_range", "mapped", emit_uv=False)
    nt = mat.node_tree
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (2.0, 2.0, 1.0)
    mapping.inputs["Location"].default_value = (0.1, 0.3, 0.0)
    reroute = nt.nodes.new("NodeReroute")
    nt.links.new(nt.nodes["Texture Coordinate"].outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs[0], reroute.inputs[0])
    nt.links.new(reroute.outputs[0], nt.nodes["Height Map"].inputs["Vector"])
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(reroute.outputs[0], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    api.apply(mat, from_displacement=True, method="pom", layers=16)
    assert api.parallax_node(mat).inputs["UV"].links[0].from_node == mapping
    uv, covered = _render_uv(rig, mat)
    c = rig.cover & covered
    mapped = (rig.uv[c] * 2.0 + np.array([0.1, 0.3])).astype(np.float32)
    view = geometry.plane_surface_view(rig.plane, rig.camera, rig.uv, "OBJECT")[c] * np.float32([2, 2, 1])
    field = chain_numpy.ChainField(
        height_chain.chain_of(bpy.data.node_groups[api.settings(mat)["height"]["group"]]), rgba
    )
    want = npx.trace("pom", mapped, view, field, DEPTH, layers=16, reference=1.0 - MIDLEVEL)
    assert npx.texel_error(mapped, want.uv, (64, 64)).mean() > 0.5, "the relief must move the UVs"
    err = npx.texel_error(uv[c], want.uv, (64, 64))
    assert np.percentile(err, 99) < 0.02, npx.error_summary(err)
    before_remove = nt.nodes["Height Map"].inputs["Vector"].links[0].from_node
    assert before_remove in (reroute, mapping), before_remove.name  # the displacement keeps the mapped vector


@pytest.mark.slow
def test_chain_parallax_within_half_of_flat_against_its_own_displacement(rig):
    """The file's own Displacement (through its ColorRamp) rendered as true displacement is the truth;
    parallax from that node comes within half of the flat render's error, and use_true_displacement
    renders the same chain (the generated group) as the file's own nodes do."""
    image, _ = _image("h_truth")
    mat = _material(image, "ramp", "truth")
    mat.displacement_method = "DISPLACEMENT"
    dicing = api.adaptive_subdivision(rig.plane, 0.5)
    true_uv, true_cover = _render_uv(rig, mat)
    rig.plane.modifiers.remove(dicing)
    api.apply(mat, from_displacement=True, method="pom", layers=32)
    uv, covered = _render_uv(rig, mat)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    ours_uv, ours_cover = _render_uv(rig, mat)
    api.use_true_displacement(mat, False)
    both = rig.cover & covered & true_cover & ours_cover
    size = (64, 64)
    err = npx.texel_error(uv[both], true_uv[both], size).mean()
    flat = npx.texel_error(rig.uv[both], true_uv[both], size).mean()
    same = npx.texel_error(ours_uv[both], true_uv[both], size).mean()
    assert flat > 0.5, flat  # without parallax the UVs are off: the check has teeth
    assert err <= 0.5 * flat, (err, flat)
    assert same <= 0.05, same  # the generated group displaces as the user's chain does


def test_remove_restores_and_identical_chains_share_one_group(fresh):
    image, _ = _image()
    a, b = _material(image, "map_range", "a"), _material(image, "map_range", "b")
    before = api.snapshot(a)
    groups_before = set(bpy.data.node_groups.keys())
    api.apply(a, from_displacement=True, method="pom", layers=8)
    api.apply(b, from_displacement=True, method="pom", layers=8)
    chains = [g for g in bpy.data.node_groups if height_chain.chain_of(g) is not None]
    assert len(chains) == 1, [g.name for g in chains]
    # the user's height texture stays on the untraced UV (for true displacement), not the group's
    assert a.node_tree.nodes["Height Map"].inputs["Vector"].links[0].from_node != api.parallax_node(a)
    api.update(a, layers=12, method="relief")  # a rebuild keeps the chain group as the height
    assert (api.settings(a)["height"]["group"], api.settings(a)["layers"]) == (chains[0].name, 12)
    api.remove(a)
    assert api.snapshot(a) == before
    assert chains[0].name in bpy.data.node_groups, "b still uses it"
    api.remove(b)
    assert set(bpy.data.node_groups.keys()) == groups_before, "the generated groups are purged"


def test_true_displacement_reads_the_chain_and_remove_is_exact(fresh):
    """use_true_displacement drives the output by the chain's generated group (not the bare image), at
    the traced UV; remove() with it still on puts back the user's Displacement, its chain and the
    displacement method exactly, and purges the group."""
    image, _ = _image()
    plane = scenes.plane()
    mat = _material(image, "invert")
    plane.data.materials.append(mat)
    before, method = api.snapshot(mat), mat.displacement_method
    groups_before = set(bpy.data.node_groups.keys())
    api.apply(mat, from_displacement=True, method="pom", layers=8)
    group = bpy.data.node_groups[api.settings(mat)["height"]["group"]]
    api.use_true_displacement(mat, True, dicing_rate=1.0)
    nt = mat.node_tree
    out = nt.nodes["Material Output"].inputs["Displacement"].links[0].from_node
    assert out.name == "Parallax Displacement" and out.space == "OBJECT"
    assert (out.inputs["Scale"].default_value, out.inputs["Midlevel"].default_value) == pytest.approx((DEPTH, MIDLEVEL))
    readers = [n for n in nt.nodes if n.bl_idname == "ShaderNodeGroup" and n.node_tree == group]
    assert len(readers) == 1 and readers[0].name.startswith("Parallax Displacement"), [n.name for n in readers]
    assert readers[0].inputs[0].links[0].from_node == api.parallax_node(mat).inputs["UV"].links[0].from_node
    assert plane.modifiers.get("Parallax Dicing") is not None
    api.remove(mat)
    assert api.snapshot(mat) == before and mat.displacement_method == method
    assert not plane.modifiers and set(bpy.data.node_groups.keys()) == groups_before


def test_the_bare_image_of_a_chain_is_refused(fresh):
    """height= the image a Displacement reads through a ColorRamp would drop the ramp silently: refused
    with the way out, nothing changed; an image no chain reads is still taken."""
    image, _ = _image()
    mat = _material(image, "ramp")
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match=r"reads 'h' through 'Color Ramp'.*from_displacement=True"):
        api.apply(mat, height=image, units="OBJECT", scale=DEPTH)
    assert api.snapshot(mat) == before
    other, _ = _image("other")
    api.apply(mat, height=other)
    assert api.settings(mat)["height"]["image"] == "other"


def test_a_bump_of_the_chain_gives_way_to_the_relief_normal(fresh):
    """The ramped height also feeds a Bump into the shader's Normal (a common layout): the Bump gives way
    to the group's Normal output, which reads the chain; remove() relinks it."""
    image, _ = _image()
    mat = _material(image, "ramp", emit_uv=False)
    nt = mat.node_tree
    ramp = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeValToRGB")
    bump, bsdf = nt.nodes.new("ShaderNodeBump"), nt.nodes.new("ShaderNodeBsdfPrincipled")
    nt.links.new(ramp.outputs["Color"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    nt.links.new(bsdf.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    before = api.snapshot(mat)
    api.apply(mat, **api.find_height(mat).settings)
    s = api.settings(mat)
    assert s["replaced_bumps"] == [bump.name] and s["shading_normal"], s["replaced_bumps"]
    assert s["height"]["group"].startswith("Height Chain")
    assert bsdf.inputs["Normal"].links[0].from_node == api.parallax_node(mat)
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_scale_and_midlevel_from_value_nodes(fresh):
    image, _ = _image()
    mat = _material(image, "clamp")
    nt = mat.node_tree
    disp = _displacement(mat)
    value = nt.nodes.new("ShaderNodeValue")
    value.outputs[0].default_value = 0.12
    reroute = nt.nodes.new("NodeReroute")
    nt.links.new(value.outputs[0], reroute.inputs[0])
    nt.links.new(reroute.outputs[0], disp.inputs["Scale"])
    settings, _ = reading.from_displacement(nt)
    assert settings["scale"] == pytest.approx(0.12)
    mul = nt.nodes.new("ShaderNodeMath")
    nt.links.new(mul.outputs[0], disp.inputs["Midlevel"])
    with pytest.raises(api.ParallaxError, match=r"Midlevel is fed by 'Math'.*Value node"):
        reading.from_displacement(nt)


@pytest.mark.parametrize(
    "insert,match",
    [
        ("ShaderNodeTexNoise", r"'Noise Texture'.*procedural texture"),
        ("ShaderNodeNewGeometry", r"'Geometry'.*per-object or per-point"),
        ("ShaderNodeAttribute", r"'Attribute'.*per-object or per-point"),
        ("ShaderNodeTexCoord", r"'Texture Coordinate[.\d]*'.*coordinates, which change"),
        ("group", r"'Group'.*node group: ungroup it"),
        ("second_texture", r"two textures, 'Height Map' and 'Second'"),
        ("driver", r"'Math' in the height chain is driven"),
        ("udim", r"reads 'h_udim', a UDIM: parallax follows scalar nodes only on a still image"),
    ],
)
def test_what_the_chain_cannot_follow_is_refused_by_name(fresh, insert, match):
    image, _ = _image()
    mat = _material(image, "multiply")
    nt = mat.node_tree
    math = nt.nodes["Math"]
    if insert == "second_texture":
        other = nt.nodes.new("ShaderNodeTexImage")
        other.name = "Second"
        other.image = _image("h2")[0]
        nt.links.new(other.outputs["Color"], math.inputs[1])
    elif insert == "group":
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = bpy.data.node_groups.new("Users Group", "ShaderNodeTree")
        node.node_tree.interface.new_socket("Value", in_out="OUTPUT", socket_type="NodeSocketFloat")
        nt.links.new(node.outputs[0], math.inputs[1])
    elif insert == "udim":
        nt.nodes["Height Map"].image = bpy.data.images.new("h_udim", 8, 8, tiled=True)
    elif insert == "driver":
        fcurve = math.inputs[1].driver_add("default_value")
        fcurve.driver.expression = "0.5"
    else:
        node = nt.nodes.new(insert)
        nt.links.new(
            node.outputs[1 if insert in ("ShaderNodeNewGeometry", "ShaderNodeTexCoord") else 0], math.inputs[1]
        )
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match=match):
        api.apply(mat, from_displacement=True)
    assert api.snapshot(mat) == before
    assert not [g for g in bpy.data.node_groups if height_chain.chain_of(g) is not None], "nothing built"


def test_prediction_and_detection_see_the_chain(fresh):
    image, _ = _image()
    plane = scenes.plane()
    scenes.camera(elevation=40, azimuth=20, distance=2.0, lens=50)
    mat = _material(image, "ramp")
    plane.data.materials.append(mat)
    found = api.find_height(mat)
    assert (found.how, found.height.name) == ("displacement", "Height Map")
    ramp = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeValToRGB")
    assert found.through == [ramp.name] and found.settings == {"from_displacement": True}
    from parallax_addon.ui import properties

    assert properties.detect_height_image(mat) is None, "the panel must not apply the image without its ramp"
    api.apply(mat, from_displacement=True, method="pom", layers=8)
    p = api.predict_error(mat)
    assert p.ok, p.reason
    group = bpy.data.node_groups[api.settings(mat)["height"]["group"]]
    assert prediction.quick_reason(group, [bpy.context.scene.camera]) == ""


def test_batch_applies_a_chain_and_fails_what_it_cannot_follow(fresh, tmp_path):
    """The batch command with no hints, as a pipeline runs it: the ramped height is applied (its chain
    group saved in the output), so is a ramp feeding a Bump alone, the one mixing in a Noise Texture
    fails with the node named, and the exit status says so; the failed material is saved as it was."""
    import json

    import blendfiles
    from test_batch import batch

    blendfiles.scene_with_camera()
    height = blendfiles.height_image(tmp_path, "chain_h", blendfiles.field(5))
    ramped = blendfiles.with_displacement("Ramped", height, scenes.plane("Ramped"))
    nt = ramped.node_tree
    tex = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeTexImage")
    nt.links.new(_ramp(nt, tex.outputs["Color"]), _displacement(ramped).inputs["Height"])
    noisy = blendfiles.with_displacement("Noisy", height, scenes.plane("Noisy", location=(0, 0, -5)))
    nt = noisy.node_tree
    tex = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeTexImage")
    mix = _math("ADD", 0.0)(nt, tex.outputs["Color"])
    nt.links.new(nt.nodes.new("ShaderNodeTexNoise").outputs[0], mix.node.inputs[1])
    nt.links.new(mix, _displacement(noisy).inputs["Height"])
    bumped = blendfiles.material("Bumped", scenes.plane("Bumped", location=(0, 0, -10)))
    nt = bumped.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = height
    bump = nt.nodes.new("ShaderNodeBump")
    nt.links.new(_ramp(nt, tex.outputs["Color"]), bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], nt.nodes["Principled BSDF"].inputs["Normal"])
    untouched = api.snapshot(noisy)
    path = blendfiles.save(tmp_path / "chains.blend")
    code, err = batch(path, "--out", tmp_path / "out", "--layers", "8")
    assert code == 1, err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    got = {m["material"]: m for m in report["files"][0]["materials"]}
    assert got["Ramped"]["status"] == "applied", got["Ramped"]
    assert got["Ramped"]["reason"].endswith("height from its Displacement node through Color Ramp"), got["Ramped"]
    assert got["Bumped"]["status"] == "applied" and got["Bumped"]["settings"]["height"].startswith("Height Chain")
    assert got["Noisy"]["status"] == "failed" and "'Noise Texture'" in got["Noisy"]["reason"], got["Noisy"]
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "out" / "chains.blend"), load_ui=False, use_scripts=False)
    assert api.snapshot(bpy.data.materials["Noisy"]) == untouched, "a failed material is left as it was"
    group = bpy.data.node_groups[api.settings(bpy.data.materials["Ramped"])["height"]["group"]]
    assert height_chain.chain_of(group)["nodes"][-1]["type"] == "ShaderNodeValToRGB"
