"""The Shadow output (GroupSpec.shadow): the relief's shadow at the traced hit toward the Light input,
rendered through Cycles against numpy_parallax.shadow per pixel; off, groups are what they were."""

import numpy as np
import pytest
from harness import Rig, smooth_field, steep_field

from parallax_addon import api, scenes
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
    ("OBJECT", "secant", 8, "steep", "SOFT", 12, {"rotation": (0.3, 0.2, 0.5), "scale": (1.0, 1.6, 0.7)}),
    ("WORLD", "relief", 8, "smooth", "HARD", 8, {"rotation": (0.2, 0.0, 0.3)}),
]


@pytest.mark.parametrize(
    "units,method,layers,field,mode,steps,plane", CASES, ids=[f"{c[0]}-{c[1]}-{c[4]}" for c in CASES]
)
def test_shadow_output_matches_numpy(units, method, layers, field, mode, steps, plane):
    rig = Rig(elevation=35, **plane)
    image, values = rig.image(field, FIELDS[field]())
    scale = 0.06 if units == "UV" else 0.08
    group = api.build_group(method=method, layers=layers, height=image, units=units, shadow=mode, shadow_steps=steps)
    light = _light(rig, 25.0 if field == "steep" else 8.0, 200.0)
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
    # measured: hard exact on every pixel, soft max 3e-4 (p99 3e-7)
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
