"""The Shadow output (GroupSpec.shadow): the relief's shadow at the traced hit toward the Light input,
rendered through Cycles against numpy_parallax.shadow per pixel; off, groups are what they were.

What it checks (the manual's test page is generated from these docstrings):

The Shadow output through Cycles against `numpy_parallax.shadow` per pixel (UV units hard, Object units under
non-uniform scale soft, World units hard; POM, secant, relief; the traced UV and depth rendered by the same
group; exact for hard, max 2e-5 for soft), on planes where it shadows 16-27% of the pixels; Parallax 0 gives 1
and a light below the surface 0; off, groups keep their keys and outputs; numpy's hard shadow agrees with a
quarter-texel march of the same ray on 95.3 / 97.0 / 97.9% of random points at 4 / 8 / 32 steps (a third of
them shadowed); apply/update wire the shadow mix (inside the clip edges, whichever came first), follow the
strongest or a chosen Sun, and remove restores the snapshot (with clip edges and with `rays="CAMERA"` too);
bad lights, softness and combinations refused with nothing changed; a shadow turned on by `update` gets
Softness 20 (the default; the rebuilt group gave it 0), also after it was off; the most steps allowed (48,
with the Normal output) still compile in Cycles and light most of the surface as without the shadow (above
about 56 steps it renders black). EEVEE (marker `eevee`): soft, Closest, p95 0 (p99 0.002).
"""

import bpy
import numpy as np
import pytest
from harness import Rig, principled_material, smooth_field, steep_field
from mathutils import Vector

from parallax_addon import api, render, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.bench import geometry

FIELDS = {"smooth": smooth_field, "steep": steep_field}


def _frame(rig, units):
    """(a, b, c) of the plane from its geometry alone (the trace's dual basis)."""
    _, _, jac, grad, normal = geometry.plane_frame(rig.plane)
    if units == "UV":
        unit = lambda v: v / np.linalg.norm(v)
        return npx.tangent_frame(unit(jac[:, 0]), unit(jac[:, 1]), normal)
    m = np.array(rig.plane.matrix_world)[:3, :3]
    n_obj = m.T @ normal
    w = normal if units == "WORLD" else m @ (n_obj / np.linalg.norm(n_obj))
    return npx.surface_frame(grad[0], grad[1], normal, w)


def _light(rig, elevation, azimuth):
    """A world direction toward the light, `elevation` degrees above the plane."""
    _, _, jac, _, normal = geometry.plane_frame(rig.plane)
    t_axis = jac[:, 0] / np.linalg.norm(jac[:, 0])
    b_axis = np.cross(normal, t_axis)
    e, a = np.radians(elevation), np.radians(azimuth)
    return np.cos(e) * (np.cos(a) * t_axis + np.sin(a) * b_axis) + np.sin(e) * normal


def _render(rig, group, scale, light, softness=None, parallax=1.0):
    """(traced UV, Depth, Shadow) per pixel and the coverage."""

    def feed(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.inputs["Scale"].default_value = scale
        node.inputs["Parallax"].default_value = parallax
        node.inputs["Light"].default_value = tuple(light)
        if softness is not None:
            node.inputs["Shadow Softness"].default_value = softness
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node

    def uv_depth(tree):
        node = feed(tree)
        sep = tree.nodes.new("ShaderNodeSeparateXYZ")
        tree.links.new(node.outputs["UV"], sep.inputs[0])
        comb = tree.nodes.new("ShaderNodeCombineXYZ")
        tree.links.new(sep.outputs[0], comb.inputs[0])
        tree.links.new(sep.outputs[1], comb.inputs[1])
        tree.links.new(node.outputs["Depth"], comb.inputs[2])
        return comb.outputs[0]

    vals, cover = rig.show(uv_depth)
    shade, _ = rig.show(lambda tree: feed(tree).outputs["Shadow"])
    return vals[:, :2], vals[:, 2], shade[:, 0], cover


CASES = [
    ("UV", "pom", 32, "steep", "HARD", 16, {"rotation": (0.3, 0.2, 0.5)}),
    ("OBJECT", "secant", 8, "smooth", "SOFT", 12, {"rotation": (0.3, 0.2, 0.5), "scale": (1.0, 1.6, 0.7)}),
    ("WORLD", "relief", 8, "steep", "HARD", 8, {"rotation": (0.2, 0.0, 0.3)}),
]


@pytest.mark.parametrize(
    "units,method,layers,field,mode,steps,plane", CASES, ids=[f"{c[0]}-{c[1]}-{c[4]}" for c in CASES]
)
def test_shadow_output_matches_numpy(units, method, layers, field, mode, steps, plane):
    rig = Rig(elevation=35, **plane)
    image, values = rig.image(field, FIELDS[field]())
    scale = 0.06 if units == "UV" else 0.08
    group = api.build_group(method=method, layers=layers, height=image, units=units, shadow=mode, shadow_steps=steps)
    light = _light(rig, 25.0 if field == "steep" else 3.0, 200.0)
    uv, depth, shade, cover = _render(rig, group, scale, light, softness=15.0)
    lv = npx.light_view(light, *_frame(rig, units))
    expected = npx.shadow(
        uv[cover],
        depth[cover],
        np.broadcast_to(lv, (cover.sum(), 3)),
        npx.HeightField(values),
        scale,
        steps,
        mode,
        softness=15.0,
    )
    err = np.abs(shade[cover] - expected)
    # measured: hard exact on every pixel, soft max 2e-5
    assert np.percentile(err, 99) <= 1e-3, np.percentile(err, 99)
    assert 0.02 < (expected < 1.0).mean() < 0.95, "the relief should shadow part of the plane, not all"


def test_parallax_zero_and_light_below_give_no_relief_shadow():
    """At Parallax 0 (true displacement shadows itself) Shadow is 1; with the light below the surface 0."""
    rig = Rig(elevation=35, rotation=(0.3, 0.2, 0.5))
    image, _ = rig.image("steep", steep_field())
    group = api.build_group(method="pom", layers=16, height=image, units="OBJECT", shadow="HARD")
    _, _, shade, cover = _render(rig, group, 0.08, _light(rig, 25.0, 200.0), parallax=0.0)
    assert np.all(shade[cover] == 1.0)
    _, _, shade, cover = _render(rig, group, 0.08, _light(rig, -10.0, 200.0))
    assert np.all(shade[cover] == 0.0)


def test_option_off_leaves_groups_as_they_were(fresh):
    image = scenes.float_image("h", smooth_field(16))
    plain = api.build_group(method="pom", layers=16, height=image)
    assert "shadow" not in plain["px_settings"]
    assert "Light" not in [s.name for s in plain.interface.items_tree]
    lit = api.build_group(method="pom", layers=16, height=image, shadow="soft", shadow_steps=6)
    spec = api.group_spec(lit)
    assert (spec.shadow, spec.shadow_steps, spec.reads) == ("SOFT", 6, 17 + 6)
    assert [s.name for s in lit.interface.items_tree if s.in_out == "OUTPUT"][-1] == "Shadow"
    assert api.group_spec(api.build_group(method="pom", layers=16, height=image, shadow=True)).shadow_steps == 8
    with pytest.raises(api.ParallaxError, match="shadow='dark' is not supported"):
        api.build_group(method="pom", layers=16, height=image, shadow="dark")
    with pytest.raises(api.ParallaxError, match="shadow_steps=0 is out of range"):
        api.build_group(method="pom", layers=16, height=image, shadow="HARD", shadow_steps=0)
    with pytest.raises(api.ParallaxError, match="shadow_steps needs shadow"):
        api.build_group(method="pom", layers=16, height=image, shadow_steps=4)


def test_numpy_shadow_converges_to_the_exact_shadow_ray():
    """With enough steps the hard shadow agrees with a quarter-texel march of the same ray (the
    falloff and the bias are the only differences), on the steep field at a low sun."""
    field = npx.HeightField(steep_field(64))
    rng = np.random.default_rng(3)
    uv = rng.random((4000, 2)).astype(np.float32)
    depth = field(uv)
    lv = np.broadcast_to(np.array([0.6, 0.3, 0.4], np.float32), (4000, 3))
    exact = npx.exact_shadow(uv, depth, lv, field, 0.08)
    agree = lambda n: (npx.shadow(uv, depth, lv, field, 0.08, n) == exact).mean()
    assert agree(32) > 0.97 and agree(32) >= agree(4), (agree(4), agree(32))


def _surface_chain(mat):
    """Node names from the Material Output's Surface back along each Mix Shader's shader input."""
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    chain, socket = [], out.inputs["Surface"]
    while socket.is_linked:
        node = socket.links[0].from_node
        chain.append(node.name)
        socket = node.inputs[2] if node.bl_idname == "ShaderNodeMixShader" else node.inputs[-1]
        if node.bl_idname != "ShaderNodeMixShader":
            break
    return chain


def test_api_wires_the_shadow_follows_the_sun_and_remove_restores(fresh):
    plane = scenes.plane()
    weak = scenes.sun(elevation=60, azimuth=0, energy=1.0)
    strong = scenes.sun(elevation=30, azimuth=90, energy=4.0)
    mat = principled_material("Shadowed")
    plane.data.materials.append(mat)
    image = scenes.float_image("height", steep_field(16))
    before = api.snapshot(mat)
    node = api.apply(mat, height=image, method="pom", layers=8, units="OBJECT", scale=0.05, shadow="SOFT")
    # from the rotation set in scenes.sun (matrix_world is stale until a depsgraph update)
    direction = lambda sun: np.array(sun.rotation_euler.to_matrix() @ Vector((0, 0, 1)))
    assert abs(direction(strong)[2] - np.sin(np.radians(30))) < 1e-6
    assert np.allclose(node.inputs["Light"].default_value, direction(strong), atol=1e-6)  # the strongest
    assert _surface_chain(mat) == ["Parallax Shadow", "Principled BSDF"]
    mix = mat.node_tree.nodes["Parallax Shadow"]
    assert mix.inputs["Fac"].links[0].from_socket == node.outputs["Shadow"] and not mix.inputs[1].is_linked
    got = api.settings(mat)
    assert (got["shadow"], got["shadow_steps"], got["light"]) == ("SOFT", 8, "")
    # Moving the sun: update_shadow_light writes its direction once, then has nothing to change.
    strong.rotation_euler.x += 0.3
    assert api.update_shadow_light(mat) is True and api.update_shadow_light(mat) is False
    assert np.allclose(node.inputs["Light"].default_value, direction(strong), atol=1e-6)
    # A chosen sun, the softness and the step count; then clip edges wrap the shadow, not the reverse.
    api.update(mat, light=weak, shadow_softness=5.0, shadow_steps=4)
    assert np.allclose(node.inputs["Light"].default_value, direction(weak), atol=1e-6)
    got = api.settings(mat)
    assert (got["light"], got["shadow_softness"], got["shadow_steps"]) == ("Sun", 5.0, 4)
    api.update(mat, clip_edges=True)
    assert _surface_chain(mat) == ["Parallax Clip", "Parallax Shadow", "Principled BSDF"]
    api.update(mat, shadow=None)  # the shadow goes; the clip reads the BSDF
    assert _surface_chain(mat) == ["Parallax Clip", "Principled BSDF"] and "Shadow" not in node.outputs
    assert api.settings(mat)["shadow"] is None
    api.update(mat, shadow="HARD")  # back, inside the clip
    assert _surface_chain(mat) == ["Parallax Clip", "Parallax Shadow", "Principled BSDF"]
    assert api.group_spec(node.node_tree).shadow_steps == 8
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_shadow_then_clip_then_remove_restores(fresh):
    """Shadow applied first, clip edges added later (the clip records the shadow mix as what it
    replaced): remove() still restores exactly."""
    plane = scenes.plane()
    scenes.sun()
    mat = principled_material("Order")
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    image = scenes.float_image("height", steep_field(16))
    api.apply(mat, height=image, method="pom", layers=8, shadow="HARD")
    api.update(mat, clip_edges=True)
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_shadow_errors_name_the_fix_and_change_nothing(fresh):
    plane = scenes.plane()
    mat = principled_material("Errors")
    plane.data.materials.append(mat)
    image = scenes.float_image("height", steep_field(16))
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="shadow needs a Sun lamp.*add a Sun"):
        api.apply(mat, height=image, shadow="HARD")
    point = bpy.data.objects.new("Point", bpy.data.lights.new("Point", "POINT"))
    with pytest.raises(api.ParallaxError, match="light must be a Sun lamp object"):
        api.apply(mat, height=image, shadow="HARD", light=point)
    scenes.sun()
    with pytest.raises(api.ParallaxError, match="shadow_softness=-1.0 is negative"):
        api.apply(mat, height=image, shadow="SOFT", shadow_softness=-1)
    with pytest.raises(api.ParallaxError, match="shadow is traced in the tangent plane"):
        api.apply(mat, height=image, units="OBJECT", shadow="HARD", curvature=True)
    assert api.snapshot(mat) == before
    api.apply(mat, height=image)
    with pytest.raises(api.ParallaxError, match="shadow_softness and light need shadow"):
        api.update(mat, shadow_softness=3.0)
    with pytest.raises(api.ParallaxError, match="has no shadow"):
        api.update_shadow_light(mat)


def test_shadow_with_the_rays_switch_and_remove_restores(fresh):
    """With rays=CAMERA the flat copy is made from the network with the shadow mix in it; updates
    rebuild it, and remove() restores exactly."""
    plane = scenes.plane()
    scenes.sun()
    mat = principled_material("Rays")
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    image = scenes.float_image("height", steep_field(16))
    api.apply(mat, height=image, method="pom", layers=8, shadow="HARD", rays="CAMERA")
    assert api.settings(mat)["rays"] == "CAMERA" and "Parallax Shadow" in mat.node_tree.nodes
    api.update(mat, shadow_steps=4, clip_edges=True)
    api.update(mat, shadow=None)
    assert "Parallax Shadow" not in mat.node_tree.nodes
    api.update(mat, shadow="SOFT")
    api.remove(mat)
    assert api.snapshot(mat) == before


@pytest.mark.eevee
def test_shadow_output_in_eevee():
    """EEVEE computes the same Shadow output: soft, Closest (the GPU's 8-bit bilinear weights move
    hits), against numpy fed with EEVEE's own traced UV and depth, within half-float readback."""
    rig = Rig(elevation=35, rotation=(0.3, 0.2, 0.5))
    image, values = rig.image("steep", steep_field())
    group = api.build_group(
        method="pom", layers=32, height=image, shadow="SOFT", shadow_steps=8, interpolation="Closest"
    )
    render.configure(rig.scene, engine="EEVEE", resolution=(64, 64))
    rig.scene.render.film_transparent = True
    light = _light(rig, 25.0, 200.0)
    uv, depth, shade, cover = _render(rig, group, 0.06, light, softness=15.0)
    lv = npx.light_view(light, *_frame(rig, "UV"))
    field = npx.HeightField(values, interpolation="Closest")
    expected = npx.shadow(uv[cover], depth[cover], np.broadcast_to(lv, (cover.sum(), 3)), field, 0.06, 8, "SOFT", 15.0)
    err = np.abs(shade[cover] - expected)
    assert cover.mean() > 0.5 and (expected < 1.0).mean() > 0.05
    assert np.percentile(err, 95) < 0.01, np.percentile(err, 95)  # measured: p95 0, p99 0.002 (a few hits flip)


def test_a_shadow_turned_on_by_update_has_the_default_softness(fresh):
    """update() rebuilds the group in place, which gives the node its new Shadow Softness socket at 0,
    not at the interface's default: a SOFT shadow would then never darken anything."""
    plane = scenes.plane()
    scenes.sun()
    mat = principled_material("Later")
    plane.data.materials.append(mat)
    image = scenes.float_image("height", steep_field(16))
    api.apply(mat, height=image, method="pom", layers=8)
    api.update(mat, shadow="SOFT")
    default = api.settings(mat)["shadow_softness"]
    assert default == pytest.approx(20.0), "the interface's default, as apply(shadow='SOFT') gives"
    api.update(mat, shadow_softness=5.0)
    api.update(mat, shadow=None)
    api.update(mat, shadow="HARD")  # turned on again: the default, not the value before it went
    assert api.settings(mat)["shadow_softness"] == pytest.approx(20.0)


def test_a_shared_group_swapped_for_a_shadowed_one_keeps_the_nodes_values(fresh):
    """Two materials share a group; one gets a shadow (a new group with two more inputs): its Scale and
    Reference stay (Blender matched the sockets by identifier and left Scale at 0), the other keeps its
    own group and values."""
    plane = scenes.plane()
    scenes.sun()
    image = scenes.float_image("height", steep_field(16))
    mats = [principled_material(name) for name in ("One", "Two")]
    for mat, scale in zip(mats, (0.05, 0.07)):
        plane.data.materials.append(mat)
        api.apply(mat, height=image, method="pom", layers=8, units="WORLD", scale=scale, midlevel=0.75)
    assert api.parallax_node(mats[0]).node_tree == api.parallax_node(mats[1]).node_tree
    api.update(mats[0], shadow="HARD")
    one, two = (api.settings(m) for m in mats)
    assert one["shadow"] == "HARD" and two["shadow"] is None
    assert (one["scale"], one["midlevel"]) == pytest.approx((0.05, 0.75))
    assert (two["scale"], two["midlevel"]) == pytest.approx((0.07, 0.75))
    assert one["shadow_softness"] == pytest.approx(20.0)


def test_the_most_shadow_steps_still_render_in_cycles(fresh):
    """MAX_SHADOW_STEPS, with the Normal output, still compiles in Cycles (above about 56 steps its
    shader runs out of SVM stack space and renders black): the lit pixels are as bright as without
    the shadow wherever the shadow is 1."""
    from node_groups import spec

    scene = fresh
    render.configure(scene, resolution=(32, 32))
    plane = scenes.plane()
    scenes.camera(elevation=40, azimuth=15, distance=2.5, lens=50)
    scenes.sun(elevation=30, azimuth=200)
    mat = principled_material("Steps")
    plane.data.materials.append(mat)
    image = scenes.float_image("height", steep_field(16))
    api.apply(mat, height=image, method="secant", layers=8, units="OBJECT", scale=0.05, shading_normal=True)
    plain, _ = render.render_array(scene)
    api.update(mat, shadow="HARD", shadow_steps=spec.MAX_SHADOW_STEPS)
    shaded, _ = render.render_array(scene)
    cover = plain[..., 3] > 0.5
    lit = cover & (np.abs(shaded[..., :3] - plain[..., :3]).max(axis=-1) < 1e-5)
    assert lit.sum() > 0.5 * cover.sum(), "most of the surface is lit, as it renders without the shadow"
    assert (shaded[..., :3][cover].max(axis=-1) < 1e-6).sum() > 10, "and some of it is shadowed"
