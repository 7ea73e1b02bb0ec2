"""The Normal output (GroupSpec.shading_normal): the relief's world normal at the traced UV, rendered
through Cycles against numpy_parallax.relief_normal per pixel; off, groups are what they were; the API
wires it into the free BSDF Normal inputs and remove() takes it out again.

What it checks (the manual's test page is generated from these docstrings):

The Normal output through Cycles against `numpy_parallax.relief_normal` per pixel (UV units on rotated planes
with mirrored UVs, Object units under non-uniform scale, World units; POM, secant, relief; smooth and steep
maps; a procedural height group, with its fixed 1/1024 step): p99 at most 1e-3 (measured about 1e-6, 1e-5 for
the group), on planes where the relief tilts the normal by more than 2 degrees on at least a fifth of the
pixels; at texel centres it is a central-difference normal map's normal and between them the bilinear slope;
Parallax 0 passes the shading normal through; off, the settings, key and outputs are those of groups built
before the option; apply/update wire it into free shader Normal inputs only and remove restores the snapshot;
on the bench's lit close-up (96 px, secant 8+3) the height-only material lit by it is within 1 dB of the
normal-map material's PSNR against true displacement (bricks 45.2 against 45.3 dB, 34.5 with no normal; toybox
37.2 against 38.0).
"""

import bpy
import numpy as np
import pytest
from harness import Rig, principled_material, smooth_field, steep_field

from node_groups import spec as spec_module
from parallax_addon import api, render, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.bench import geometry, setups

FIELDS = {"smooth": smooth_field, "steep": steep_field}


def _render_outputs(rig, group, scale, parallax=1.0):
    """The group's traced UV and its Normal output, fed with the plane's UV."""

    def feed(tree, output):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.inputs["Scale"].default_value = scale
        node.inputs["Parallax"].default_value = parallax
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node.outputs[output]

    uv, cover = rig.show(lambda tree: feed(tree, "UV"))
    normal, _ = rig.show(lambda tree: feed(tree, "Normal"))
    return uv[:, :2], normal, cover


def _frame(rig, units):
    """(a, b, c) of the plane from its geometry alone, and its unit normal."""
    _, _, jac, grad, normal = geometry.plane_frame(rig.plane)
    if units == "UV":
        unit = lambda v: v / np.linalg.norm(v)
        return npx.tangent_frame(unit(jac[:, 0]), unit(jac[:, 1]), normal), normal
    m = np.array(rig.plane.matrix_world)[:3, :3]
    n_obj = m.T @ normal
    w = normal if units == "WORLD" else m @ (n_obj / np.linalg.norm(n_obj))
    return npx.surface_frame(grad[0], grad[1], normal, w), normal


CASES = [
    ("UV", "pom", 32, "steep", {"rotation": (0.3, 0.2, 0.5)}),
    ("UV", "secant", 8, "smooth", {"rotation": (0.0, 0.4, 1.0), "uv_corners": [(1, 0), (0, 0), (0, 1), (1, 1)]}),
    ("OBJECT", "pom", 32, "steep", {"rotation": (0.3, 0.2, 0.5), "scale": (1.0, 1.6, 0.7)}),
    ("WORLD", "relief", 8, "smooth", {"rotation": (0.2, 0.0, 0.3), "scale": (1.3, 0.8, 1.0)}),
    ("OBJECT", "cone", 16, "steep", {"rotation": (0.1, 0.3, 0.2)}),  # the cone method's UV, the same Normal
]


@pytest.mark.parametrize("units,method,layers,field,plane", CASES, ids=[f"{c[0]}-{c[1]}-{c[3]}" for c in CASES])
def test_normal_output_matches_numpy(units, method, layers, field, plane):
    rig = Rig(elevation=35, **plane)
    image, values = rig.image(field, FIELDS[field]())
    scale = 0.06 if units == "UV" else 0.08
    group = api.build_group(method=method, layers=layers, height=image, units=units, shading_normal=True)
    uv, normal, cover = _render_outputs(rig, group, scale)
    (a, b, c), flat = _frame(rig, units)
    expected = npx.relief_normal(uv[cover], npx.HeightField(values), scale, a, b, c)
    err = np.linalg.norm(normal[cover] - expected, axis=1)
    assert np.percentile(err, 99) <= 1e-3, np.percentile(err, 99)  # measured: about 1e-6
    tilt = np.degrees(np.arccos(np.clip(expected @ flat, -1.0, 1.0)))
    assert (tilt > 2.0).mean() > 0.2, "the relief should tilt the normal on much of the plane"


def test_normal_step_spans_one_texel_and_matches_a_central_difference_normal_map():
    """On a plane the UV-units normal at texel centres is the normal a central-difference normal map
    of the same relief stores (setups.normal_image's formula); between texel centres, the exact slope
    of the bilinear relief."""
    values = steep_field(32).astype(np.float32)
    field = npx.HeightField(values)
    assert npx.normal_step(field) == (0.5 / 32, 0.5 / 32)
    y, x = (np.mgrid[0:32, 0:32] + 0.5) / 32
    uv = np.stack([x.ravel(), y.ravel()], axis=1)
    scale = 0.05
    got = npx.relief_normal(uv, field, scale, (1, 0, 0), (0, 1, 0), (0, 0, 1))
    h = values.astype(np.float64)
    dx = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * 0.5 * 32 * scale
    dy = (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) * 0.5 * 32 * scale
    n = np.stack([-dx, -dy, np.ones_like(h)], axis=-1).reshape(-1, 3)  # height: 1 is the top, depth = 1 - h
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.abs(got - n).max() < 1e-5
    mid = np.array([[3.0, 5.5]]) / 32  # halfway between texel centres 2 and 3 along u
    slope = npx.relief_normal(mid, field, scale, (1, 0, 0), (0, 1, 0), (0, 0, 1))
    exact = -(h[5, 3] - h[5, 2]) * 32 * scale  # the bilinear relief's slope in that cell (depth = 1 - h)
    assert abs(slope[0, 0] / slope[0, 2] - exact) < 1e-3 * max(1.0, abs(exact))


def test_parallax_zero_passes_the_shading_normal_through():
    """At Parallax 0 (true displacement mode) the Normal output is the surface's own shading normal."""
    rig = Rig(elevation=35, rotation=(0.3, 0.2, 0.5))
    image, _ = rig.image("steep", steep_field())
    group = api.build_group(method="pom", layers=16, height=image, units="OBJECT", shading_normal=True)
    _, normal, cover = _render_outputs(rig, group, 0.08, parallax=0.0)
    _, flat = _frame(rig, "OBJECT")
    assert np.abs(normal[cover] - flat).max() < 1e-5


def test_option_off_leaves_groups_as_they_were(fresh):
    """Off (the default) the settings, their key and the outputs are those of groups built before the
    option existed, so stored groups are found and nothing is rebuilt."""
    image = scenes.float_image("h", smooth_field(16))
    plain = api.build_group(method="pom", layers=16, height=image)
    assert "shading_normal" not in plain["px_settings"]
    assert [s.name for s in plain.interface.items_tree if s.in_out == "OUTPUT"] == ["UV", "Depth", "Mask"]
    spec = api.group_spec(plain)
    assert spec.shading_normal is False and spec.reads == 17
    with_normal = api.build_group(method="pom", layers=16, height=image, shading_normal=True)
    assert with_normal != plain and api.group_spec(with_normal).reads == 17 + spec_module.NORMAL_READS
    assert [s.name for s in with_normal.interface.items_tree if s.in_out == "OUTPUT"][-1] == "Normal"
    assert with_normal.name.endswith("Normal (h)")
    with pytest.raises(api.ParallaxError, match="shading_normal must be True or False"):
        api.build_group(method="pom", layers=16, height=image, shading_normal=1)


def test_api_wires_free_normal_inputs_and_remove_restores(fresh):
    plane = scenes.plane()
    mat = principled_material("Height only")
    nt = mat.node_tree
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")  # a shader with its own normal map: left alone
    nmap = nt.nodes.new("ShaderNodeNormalMap")
    nt.links.new(nmap.outputs[0], diffuse.inputs["Normal"])
    bump = nt.nodes.new("ShaderNodeBump")  # not a shader: left alone
    plane.data.materials.append(mat)
    image = scenes.float_image("height", smooth_field(16))
    before = api.snapshot(mat)
    node = api.apply(mat, height=image, method="pom", layers=8, shading_normal=True)
    principled = nt.nodes["Principled BSDF"].inputs["Normal"]
    assert principled.is_linked and principled.links[0].from_socket == node.outputs["Normal"]
    assert diffuse.inputs["Normal"].links[0].from_node == nmap and not bump.inputs["Normal"].is_linked
    assert api.settings(mat)["shading_normal"] is True
    api.update(mat, shading_normal=False)
    assert not principled.is_linked and "Normal" not in node.outputs
    assert api.settings(mat)["shading_normal"] is False
    api.update(mat, shading_normal=True, layers=12)
    assert principled.links[0].from_socket == node.outputs["Normal"]
    api.remove(mat)
    assert api.snapshot(mat) == before


@pytest.mark.parametrize("asset", ["bricks", "toybox"])
def test_normal_output_lights_like_the_matching_normal_map(fresh, asset):
    """The issue's goal on the bench's lit close-up (96 px, secant 8+3): lit by the Normal output, the
    height-only material is within 1 dB of PSNR against true displacement of the same material with
    the matching normal map; without either it is far off (bricks)."""
    scene_def = setups.SCENES["closeup"]
    scene, obj = setups.build(scene_def, (96, 96))
    height = setups.load_height(asset)
    normal_map = setups.normal_image(height, scene_def, asset)
    mat = setups.lit_material("Bench", setups.albedo_for(height, asset), normal_map, height, scene_def)
    obj.data.materials.append(mat)
    api.update(mat, method="secant", layers=8, refine_steps=3)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    setups.set_normal_map(mat, False)
    reference, _ = render.render_array(scene)
    api.use_true_displacement(mat, False)
    setups.set_normal_map(mat, True)
    with_map, _ = render.render_array(scene)
    setups.use_group_normal(mat, True)
    with_group, _ = render.render_array(scene)
    setups.use_group_normal(mat, False)
    setups.set_normal_map(mat, False)
    flat, _ = render.render_array(scene)
    cover = (with_map[..., 3] > 0.5) & (reference[..., 3] > 0.5)
    psnr = lambda a: 20 * np.log10(1.0 / np.sqrt(np.mean((a[..., :3] - reference[..., :3])[cover] ** 2)))
    # measured: bricks 45.2 against 45.3 dB (no normal 34.5), toybox 37.2 against 38.0
    assert psnr(with_group) >= psnr(with_map) - 1.0, (psnr(with_group), psnr(with_map))
    if asset == "bricks":
        assert psnr(flat) < psnr(with_map) - 6.0, "the normal map should matter here"


@pytest.mark.eevee
def test_normal_output_in_eevee():
    """EEVEE computes the same Normal output (encoded as n / 2 + 1/2: its Combined pass clamps
    negatives), within half-float readback. Closest, as in test_nodes_eevee: the GPU's 8-bit bilinear
    weights flip layer decisions between the UV and the Normal render on a few pixels."""
    rig = Rig(elevation=35, rotation=(0.3, 0.2, 0.5))
    image, values = rig.image("smooth", smooth_field())
    group = api.build_group(method="pom", layers=32, height=image, shading_normal=True, interpolation="Closest")
    render.configure(rig.scene, engine="EEVEE", resolution=(64, 64))
    rig.scene.render.film_transparent = True

    def feed(tree, output, encode):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.inputs["Scale"].default_value = 0.06
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        if not encode:
            return node.outputs[output]
        half = tree.nodes.new("ShaderNodeVectorMath")
        half.operation = "MULTIPLY_ADD"
        tree.links.new(node.outputs[output], half.inputs[0])
        half.inputs[1].default_value = half.inputs[2].default_value = (0.5, 0.5, 0.5)
        return half.outputs[0]

    uv, cover = rig.show(lambda tree: feed(tree, "UV", False))
    encoded, _ = rig.show(lambda tree: feed(tree, "Normal", True))
    (a, b, c), _ = _frame(rig, "UV")
    expected = npx.relief_normal(uv[cover, :2], npx.HeightField(values, interpolation="Closest"), 0.06, a, b, c)
    err = np.linalg.norm(encoded[cover] * 2.0 - 1.0 - expected, axis=1)
    assert cover.mean() > 0.5 and np.percentile(err, 99) < 0.01, np.percentile(err, 99)  # measured 0.004


def test_normal_output_of_a_procedural_height():
    """A node-group height has no texels: the difference step is PROCEDURAL_NORMAL_STEP, and the
    Normal output matches numpy's with that step."""
    rig = Rig(elevation=35, rotation=(0.2, 0.1, 0.4))
    waves = bpy.data.node_groups.new("Waves", "ShaderNodeTree")
    waves.interface.new_socket("UV", in_out="INPUT", socket_type="NodeSocketVector")
    waves.interface.new_socket("Height", in_out="OUTPUT", socket_type="NodeSocketFloat")
    nodes, links = waves.nodes, waves.links
    sep = nodes.new("ShaderNodeSeparateXYZ")
    links.new(nodes.new("NodeGroupInput").outputs[0], sep.inputs[0])
    arg = nodes.new("ShaderNodeMath")
    arg.operation = "MULTIPLY_ADD"  # u * 6 pi + v * 4 pi
    links.new(sep.outputs[0], arg.inputs[0])
    arg.inputs[1].default_value = 6 * np.pi
    vpart = nodes.new("ShaderNodeMath")
    vpart.operation = "MULTIPLY"
    links.new(sep.outputs[1], vpart.inputs[0])
    vpart.inputs[1].default_value = 4 * np.pi
    links.new(vpart.outputs[0], arg.inputs[2])
    sine = nodes.new("ShaderNodeMath")
    sine.operation = "SINE"
    links.new(arg.outputs[0], sine.inputs[0])
    out = nodes.new("ShaderNodeMath")
    out.operation = "MULTIPLY_ADD"
    links.new(sine.outputs[0], out.inputs[0])
    out.inputs[1].default_value, out.inputs[2].default_value = 0.3, 0.5
    links.new(out.outputs[0], nodes.new("NodeGroupOutput").inputs[0])

    def depth_at(uv):  # 1 - height, as the sampler reads a HEIGHT map
        uv = np.asarray(uv, np.float64)
        return (0.5 - 0.3 * np.sin(uv[:, 0] * 6 * np.pi + uv[:, 1] * 4 * np.pi)).astype(np.float32)

    group = api.build_group(method="pom", layers=16, height=waves, shading_normal=True)
    uv, normal, cover = _render_outputs(rig, group, 0.06)
    (a, b, c), flat = _frame(rig, "UV")
    assert npx.normal_step(depth_at) == (spec_module.PROCEDURAL_NORMAL_STEP,) * 2
    expected = npx.relief_normal(uv[cover], depth_at, 0.06, a, b, c)
    err = np.linalg.norm(normal[cover] - expected, axis=1)
    assert np.percentile(err, 99) < 2e-3, np.percentile(err, 99)  # measured 1.3e-5
    assert (np.degrees(np.arccos(np.clip(expected @ flat, -1, 1))) > 5).mean() > 0.3
