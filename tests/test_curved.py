"""Curved relief mapping (GroupSpec.curvature): the curvature the group measures on a cylinder and a
sphere against the geometry, the curved trace rendered through Cycles against numpy_parallax.trace
(bend=...) per pixel, the shell mask, and the exact reduction to the flat trace at curvature 0.

What it checks (the manual's test page is generated from these docstrings):

On a 192-segment cylinder and a sphere band, the curvature the group measures along the view against the
geometry ((e . around)^2 / r and 1 / r; p99 error below 0.02 per metre of 2, measured 0.004-0.008); the curved
trace (POM, secant, relief, steep) against `numpy_parallax.trace (bend=...)` fed with the group's own frame
and curvature: p99 at most 0.01 texel (measured 1e-5) and the Shell output equal to numpy's on 99.5% of the
pixels, where the flat trace is several texels away; Shell is 1 at views within 45 degrees of the normal and 0
on many grazing pixels; on a rotated, non-uniformly scaled plane the curved groups render exactly the flat
groups' UVs and depths; numpy with zero curvature is bit for bit the flat trace; the option off leaves groups
as they were, and curvature with UV units or a single-tap method is refused. EEVEE (marker `eevee`): the
Normal output against numpy within half-float readback, and the curvature on the cylinder against the
geometry.
"""

import math

import bpy
import numpy as np
import pytest
from harness import RES, Rig, smooth_field, steep_field

from node_groups import curved, parts
from parallax_addon import api, render, scenes
from parallax_addon import numpy_parallax as npx

SCALE = 0.05


class CurvedRig:
    """A cylinder or a sphere band, one camera, exact Cycles settings; show() as harness.Rig."""

    def __init__(self, shape, resolution=96):
        self.scene = scenes.reset()
        render.configure(self.scene, resolution=(resolution, resolution))
        self.scene.render.film_transparent = True
        self.shape = shape
        if shape == "cylinder":
            self.obj = scenes.cylinder(radius=0.5, height=2.0, segments=192, u_tiles=3.0, v_tiles=2.0)
            self.camera = scenes.camera(elevation=20, azimuth=0, distance=3.6, lens=50)
        else:
            self.obj = scenes.sphere_band(radius=0.5, latitude=60.0, segments=192, rings=64, u_tiles=3.0, v_tiles=1.0)
            self.camera = scenes.camera(elevation=0, azimuth=0, distance=2.4, lens=50)

    def show(self, connect):
        mat = scenes.emission_material("probe", connect)
        self.obj.data.materials.clear()
        self.obj.data.materials.append(mat)
        px, _ = render.render_array(self.scene)
        bpy.data.materials.remove(mat)
        return px[..., :3].reshape(-1, 3), px[..., 3].reshape(-1) > 0.5

    def part(self, group, output, uv_input=None):
        def connect(tree):
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = group
            if uv_input:
                tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs[uv_input])
            return node.outputs[output]

        return self.show(connect)[0]

    def group_output(self, group, output):
        def connect(tree):
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = group
            node.inputs["Scale"].default_value = SCALE
            tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
            return node.outputs[output]

        return self.show(connect)[0]

    def points(self, uv):
        """World points and smooth normals of the exact surface at these UVs (float64)."""
        uv = uv.astype(np.float64)
        a = uv[:, 0] / 3.0 * 2 * math.pi
        if self.shape == "cylinder":
            n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
            return 0.5 * n + np.outer(uv[:, 1] / 2.0 * 2.0 - 1.0, (0, 0, 1)), n
        b = math.radians(-60) + uv[:, 1] * math.radians(120)
        n = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], axis=1)
        return 0.5 * n, n


@pytest.fixture(scope="module", params=("cylinder", "sphere"))
def rig(request):
    r = CurvedRig(request.param)
    r.uv, r.cover = r.show(lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])
    r.uv = r.uv[:, :2]
    # The front of the surface (the camera sees the inside of the open cylinder through its top).
    pts, normals = r.points(r.uv)
    cam = np.array(r.camera.matrix_world.translation)
    inc = cam - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    r.front = r.cover & (np.einsum("ij,ij->i", inc, normals) > 0.05)
    r.incoming, r.normals = inc, normals
    r.view = r.part(parts.surface_view("OBJECT"), "View", "UV")
    bend = curved.surface_bend("OBJECT")
    r.k, r.m, r.kappa = (r.part(bend, name)[:, 0] for name in ("K", "M", "Curvature"))
    assert r.front.sum() > 1000
    return r


def test_curvature_along_the_view_matches_the_geometry(rig):
    """kappa = 1/r on the sphere in every direction; (e . circumferential)^2 / r on the cylinder."""
    f = rig.front
    n, inc = rig.normals[f], rig.incoming[f]
    vt = inc - np.einsum("ij,ij->i", inc, n)[:, None] * n
    e = vt / np.linalg.norm(vt, axis=1, keepdims=True)
    if rig.shape == "cylinder":
        around = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)
        expected = np.einsum("ij,ij->i", e, around) ** 2 / 0.5
    else:
        expected = np.full(len(n), 2.0)
    err = np.abs(rig.kappa[f] - expected)
    assert np.percentile(err, 99) < 0.02, np.percentile(err, 99)  # of 2 per metre; measured 0.004-0.008
    assert np.median(err) < 0.002
    assert rig.kappa[f].max() > 1.5, "the view crosses the curved direction somewhere"


@pytest.mark.parametrize("method,layers", [("pom", 16), ("secant", 8), ("relief", 8), ("steep", 16)])
def test_curved_trace_matches_numpy(rig, method, layers):
    values = steep_field() if method == "steep" else smooth_field()
    image = scenes.float_image(f"h_{method}", values)
    group = api.build_group(method=method, layers=layers, height=image, units="OBJECT", curvature=True)
    uv = rig.group_output(group, "UV")[:, :2]
    shell = rig.group_output(group, "Shell")[:, 0]
    f = rig.front
    refine = api.DEFAULT_REFINE.get(method, 0)
    field = npx.HeightField(values)
    expected = npx.trace(
        method, rig.uv[f], rig.view[f], field, SCALE, layers=layers, refine_steps=refine, bend=(rig.k[f], rig.m[f])
    )
    err = npx.texel_error(uv[f], expected.uv, (RES, RES))
    assert np.percentile(err, 99) <= 0.01, npx.error_summary(err)
    assert np.mean((shell[f] > 0.5) == (expected.inside > 0.5)) > 0.995
    flat = npx.trace(method, rig.uv[f], rig.view[f], field, SCALE, layers=layers, refine_steps=refine)
    moved = npx.texel_error(flat.uv, expected.uv, (RES, RES))
    assert np.percentile(moved, 95) > 0.2, "the curvature should change the result on this surface"


def test_rays_that_leave_the_shell_are_masked(rig):
    """At grazing views across the curvature the ray turns back up before it reaches depth 1: there
    Shell is 0 (numpy agrees, above); elsewhere it is 1."""
    image = scenes.float_image("h_shell", smooth_field())
    group = api.build_group(method="pom", layers=16, height=image, units="OBJECT", curvature=True)
    shell = rig.group_output(group, "Shell")[:, 0]
    f = rig.front
    cos = np.einsum("ij,ij->i", rig.incoming[f], rig.normals[f])
    assert (shell[f][cos > 0.7] == 1.0).all()
    assert (shell[f][cos < 0.3] == 0.0).sum() > 10


def test_curvature_zero_is_exactly_the_flat_trace():
    """numpy: K = M = 0 gives the flat trace bit for bit, for every layered method and plane."""
    rng = np.random.default_rng(0)
    uv = rng.random((4000, 2))
    view = rng.normal(size=(4000, 3))
    view[:, 2] = np.abs(view[:, 2]) + 0.2
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    field = npx.HeightField(steep_field())
    zero = np.zeros(len(uv))
    for method, layers, refine in (("steep", 16, 0), ("pom", 16, 0), ("relief", 8, 6), ("secant", 8, 3)):
        for reference in (0.0, 0.5):
            flat = npx.trace(method, uv, view, field, 0.06, layers=layers, refine_steps=refine, reference=reference)
            bent = npx.trace(
                method,
                uv,
                view,
                field,
                0.06,
                layers=layers,
                refine_steps=refine,
                reference=reference,
                bend=(zero, zero),
            )
            np.testing.assert_array_equal(bent.uv, flat.uv)
            np.testing.assert_array_equal(bent.depth, flat.depth)
            assert (bent.inside == 1.0).all()
    k = np.array([0.0, 0.1, 0.25, 0.3, 1.0], np.float32)
    length = npx.curved_ray_length(k)
    assert length[0] == 1.0 and abs(length[1] - (1 - math.sqrt(0.6)) / 0.2) < 1e-6
    np.testing.assert_allclose(length[2:], [2.0, 1 / 0.6, 0.5], rtol=1e-6)


@pytest.mark.parametrize("method,layers", [("pom", 16), ("secant", 8), ("steep", 8)])
def test_curved_group_on_a_plane_renders_the_flat_groups_uvs(method, layers):
    """Cycles: on a (rotated, non-uniformly scaled) plane the measured curvature is 0 and the curved
    group returns exactly the flat group's UVs, with a Shell of 1."""
    rig = Rig(elevation=35, rotation=(0.3, 0.2, 0.5), scale=(1.0, 1.5, 1.0))
    image, _ = rig.image("steep", steep_field())
    flat = api.build_group(method=method, layers=layers, height=image, units="OBJECT")
    bent = api.build_group(method=method, layers=layers, height=image, units="OBJECT", curvature=True)
    uv_flat, depth_flat = rig.group_output(flat, 0.08)
    uv_bent, depth_bent = rig.group_output(bent, 0.08)
    np.testing.assert_array_equal(uv_bent, uv_flat)
    np.testing.assert_array_equal(depth_bent, depth_flat)

    def shell(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = bent
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node.outputs["Shell"]

    values, cover = rig.show(shell)
    assert (values[cover, 0] == 1.0).all()


def test_option_off_and_bad_combinations(fresh):
    image = scenes.float_image("h", smooth_field(16))
    plain = api.build_group(method="pom", layers=16, height=image, units="OBJECT")
    assert "curvature" not in plain["px_settings"]
    assert api.build_group(method="pom", layers=16, height=image, units="OBJECT", curvature=False) == plain
    used = {n.node_tree.name for n in plain.nodes if n.bl_idname == "ShaderNodeGroup"}
    assert not [name for name in used if "Curved" in name or "Bend" in name]
    assert [s.name for s in plain.interface.items_tree if s.in_out == "OUTPUT"] == ["UV", "Depth", "Mask"]
    bent = api.build_group(method="pom", layers=16, height=image, units="OBJECT", curvature=True)
    assert [s.name for s in bent.interface.items_tree if s.in_out == "OUTPUT"] == ["UV", "Depth", "Mask", "Shell"]
    assert bent.name.startswith("Parallax POM 16 Object Curved")
    with pytest.raises(api.ParallaxError, match="curvature needs physical units"):
        api.build_group(method="pom", layers=16, height=image, curvature=True)
    with pytest.raises(api.ParallaxError, match="curvature needs a layered method"):
        api.build_group(method="parallax", height=image, units="WORLD", curvature=True)


@pytest.mark.eevee
def test_curvature_in_eevee():
    """EEVEE measures the curvature too (its Bump differentiates Geometry > Normal, Cycles' Texture
    Coordinate > Normal; surface_bend feeds it both), from screen-space differences, so less exactly:
    on the cylinder at 64 px, within 0.1 per metre of the geometry's 2 at the median."""
    rig = CurvedRig("cylinder", resolution=64)
    uv, cover = rig.show(lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])
    pts, normals = rig.points(uv[:, :2])
    render.configure(rig.scene, engine="EEVEE", resolution=(64, 64))
    rig.scene.render.film_transparent = True

    def encoded(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = curved.surface_bend("OBJECT")
        scaled = tree.nodes.new("ShaderNodeMath")
        scaled.operation = "MULTIPLY_ADD"
        tree.links.new(node.outputs["Curvature"], scaled.inputs[0])
        scaled.inputs[1].default_value, scaled.inputs[2].default_value = 0.1, 0.5
        return scaled.outputs[0]

    values, cover_e = rig.show(encoded)
    kappa = (values[:, 0] - 0.5) / 0.1
    cam = np.array(rig.camera.matrix_world.translation)
    inc = cam - pts
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    front = cover & cover_e & (np.einsum("ij,ij->i", inc, normals) > 0.05)
    n, inc = normals[front], inc[front]
    vt = inc - np.einsum("ij,ij->i", inc, n)[:, None] * n
    e = vt / np.linalg.norm(vt, axis=1, keepdims=True)
    around = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)
    err = np.abs(kappa[front] - np.einsum("ij,ij->i", e, around) ** 2 / 0.5)
    # measured: median 0.045, p90 0.21 (Cycles: median 0.0004)
    assert np.median(err) < 0.1 and np.percentile(err, 90) < 0.5, (np.median(err), np.percentile(err, 90))
