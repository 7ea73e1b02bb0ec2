"""The camera-view prediction (api.prediction) on curved meshes and with shadows: the curvature it reads
from the mesh's corner normals against the cylinder's geometry, its flat-trace error on a cylinder
against the error Cycles renders, and the shadow against the exact shadow ray, with its reads.

What it checks (the manual's test page is generated from these docstrings):

The curvature the prediction reads from a 192-segment cylinder's corner normals against the geometry (M = (e .
around)^2 / r, p99 within 0.05 per metre of 2, measured 0.035: the facets' normals; K likewise where vz > 0.3)
and none on a flat face; on the bench's cylinder (bricks, POM 16, 96 px) the flat trace's predicted p95 within
30 % of the error Cycles renders against 0.5 px displacement (measured 1.14 against 1.03 texel), the curved
trace's under a tenth of it, both marked curved with their notes; on a plane nothing is curved and there is no
note; the light taken into each point's frame equals `light_view` of the plane's geometry (1e-5); the shadow's
mean difference from the exact shadow ray recomputed by hand, under 0.05 with 16 steps and above it with 2,
the shadow's steps in `reads`, and no Sun said in the note.
"""

import math

import bpy
import numpy as np
import pytest
from harness import principled_material, steep_field

from parallax_addon import api, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.api import prediction
from parallax_addon.bench import geometry, setups
from parallax_addon.bench import run as bench_run


def _grid(n=24):
    g = (np.arange(n) + 0.5) / n
    gx, gy = np.meshgrid(g, g)
    return gx.ravel(), gy.ravel()


def test_the_curvature_read_from_corner_normals_is_the_cylinders(fresh):
    """M = kappa (N.W) with kappa = (e . around)^2 / r along the view's tangential direction e."""
    obj = scenes.cylinder(radius=0.5, height=2.0, segments=192, u_tiles=3.0, v_tiles=2.0)
    cam = scenes.camera(elevation=20, azimuth=0, distance=3.6, lens=50)
    mat = principled_material("Curved")
    obj.data.materials.append(mat)
    hits = prediction._cast(mat, cam, fresh, *_grid(), "", "OBJECT")
    a = hits["uv"][:, 0] / 3.0 * 2 * math.pi
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    points = 0.5 * n + np.outer(hits["uv"][:, 1] - 1.0, (0, 0, 1))
    inc = np.array(cam.location)[None] - points
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    front = np.einsum("ij,ij->i", inc, n) > 0.1
    vt = inc - np.einsum("ij,ij->i", inc, n)[:, None] * n
    e = vt / np.linalg.norm(vt, axis=1, keepdims=True)
    around = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)
    kappa = np.einsum("ij,ij->i", e, around) ** 2 / 0.5
    k, m = hits["bend"]
    assert front.sum() > 200
    err = np.abs(m[front] - kappa[front])
    # of up to 2 per metre; measured 0.035 (the 192 facets' normals against the cylinder's, per hit)
    assert np.percentile(err, 99) < 0.05 and np.median(err) < 0.02 and kappa[front].max() > 1.5, err
    # K = kappa |Vt|^2 / (2 vz^2 (N.W)), vz = V.N / (N.W): N.W = 1 on an unscaled object
    vz = np.einsum("ij,ij->i", inc, n)
    want_k = kappa * np.einsum("ij,ij->i", vt, vt) / (2 * vz * vz)
    # K grows as 1 / vz^2, and vz comes from the facet's normal (as the group's True Normal): 0.5 degree
    # off the cylinder's, a few per cent at vz 0.3 (measured p99 0.056 of the largest K)
    steady = front & (vz > 0.3)
    assert np.percentile(np.abs(k[steady] - want_k[steady]) / want_k[steady].max(), 99) < 0.1
    plane = scenes.plane("Flat", location=(0, 0, -3))
    plane.data.materials.append(mat)
    obj.hide_viewport = True
    flat = prediction._cast(mat, scenes.camera(elevation=60, target=(0, 0, -3)), fresh, *_grid(8), "", "OBJECT")
    assert len(flat["uv"]) > 20 and not np.abs(flat["bend"]).any(), "a flat face has no bend"


def test_on_a_cylinder_the_flat_prediction_matches_the_render(fresh):
    """The flat trace's predicted p95 against the UV error Cycles renders against 0.5 px displacement
    (96 px, the bench's cylinder); with curvature the prediction is the curved trace against its own
    model (far smaller, and said so); both say the reference was the curved one."""
    scene_def = setups.SCENES["cylinder"]
    scene, obj = setups.build(scene_def, (96, 96))
    mat, height = setups.asset_material("Bench", "bricks", scene_def)
    obj.data.materials.append(mat)
    api.use_true_displacement(mat, True, dicing_rate=0.5)
    probe = scenes.uv_probe(mat)
    ref = bench_run._render_exact(scene, probe, obj)
    bpy.data.materials.remove(probe)
    api.use_true_displacement(mat, False)
    probe = scenes.uv_probe(mat)
    flat_uv = bench_run._render_exact(scene, probe, obj)
    bpy.data.materials.remove(probe)
    both = (flat_uv[..., 3] > 0.5) & (ref[..., 3] > 0.5)
    measured = np.percentile(npx.texel_error(flat_uv[..., :2][both], ref[..., :2][both], tuple(height.size)), 95)
    prediction.clear_cache()
    flat = api.predict_error(mat)
    assert flat.ok and flat.curved and "the trace flat" in flat.note
    assert measured > 0.8, "the flat trace is off on this cylinder (bench: p95 1.36 texel at 256 px)"
    assert abs(flat.p95 - measured) < 0.3 * measured, (flat.p95, measured)  # measured 1.14 against 1.03
    api.update(mat, curvature=True)
    curved = api.predict_error(mat)
    assert curved.curved and curved.p95 < 0.1 * flat.p95 and "second-order model" in curved.note
    assert curved.reads == flat.reads == 17


def test_on_a_plane_nothing_is_curved(fresh):
    """The flat reference, no note: as before curvature was modelled."""
    scene, obj, mat, _ = setups.closeup("bricks", (32, 32))
    p = api.predict_error(mat)
    assert p.ok and not p.curved and p.note == "" and p.shadow != p.shadow  # NaN: no shadow


@pytest.fixture
def low_sun(fresh):
    """A plane with a steep relief under a Sun 25 degrees up; pom 16 in Object units."""
    plane = scenes.plane()
    scenes.camera(elevation=40, azimuth=15, distance=2.5, lens=50)
    sun = scenes.sun(elevation=25, azimuth=200)
    bpy.context.view_layer.update()
    mat = principled_material("Shadowed")
    plane.data.materials.append(mat)
    image = scenes.float_image("height", steep_field(32))
    api.apply(mat, height=image, method="pom", layers=16, units="OBJECT", scale=0.1, midlevel=1.0)
    return plane, sun, mat


def test_the_light_in_the_trace_frame_is_the_geometrys(low_sun, fresh):
    plane, sun, mat = low_sun
    hits = prediction._cast(mat, fresh.camera, fresh, *_grid(8), "", "OBJECT")
    toward = np.array(sun.matrix_world.to_3x3().col[2])
    _, _, _, grad, normal = geometry.plane_frame(plane)
    want = npx.light_view(toward, *npx.surface_frame(grad[0], grad[1], normal, normal))
    got = np.einsum("nij,j->ni", hits["frame"], toward)
    assert len(got) > 20 and np.allclose(got, np.broadcast_to(want, got.shape), atol=1e-5)


def test_the_shadow_is_predicted_against_the_exact_shadow_ray(low_sun, fresh):
    _, sun, mat = low_sun
    prediction.clear_cache()
    api.update(mat, shadow="HARD", shadow_steps=16)
    many = api.predict_error(mat)
    api.update(mat, shadow_steps=2)
    few = api.predict_error(mat)
    assert many.reads == 17 + 16 and few.reads == 17 + 2, "the shadow's reads are in the cost"
    assert 0 <= many.shadow < 0.05 < few.shadow, (many.shadow, few.shadow)
    assert many.p95 == few.p95, "the shadow does not change the traced UV"
    # The same points by hand: the shadow from the traced hit against the exact ray from the exact hit.
    s, height = prediction.applied(mat)
    inputs = prediction._inputs(mat, s, height, [fresh.camera], fresh, prediction.MAX_POINTS)
    toward = np.array(sun.matrix_world.to_3x3().col[2])
    lv = np.einsum("nij,j->ni", inputs["frame"], toward)
    traced = prediction._trace(inputs, *prediction._settings(s))
    field = inputs["field"]
    got = npx.shadow(traced.uv, traced.depth, lv, field, s.scale, 2)
    want = npx.exact_shadow(inputs["exact"], inputs["exact_depth"], lv, field, s.scale, texel_size=field.size)
    assert few.shadow == pytest.approx(float(np.mean(np.abs(got - want))))
    assert (want == 0).mean() > 0.1, "a low sun shadows a good part of this relief"
    bpy.data.objects.remove(sun)
    gone = api.predict_error(mat)
    assert gone.ok and gone.shadow != gone.shadow and "no Sun" in gone.note
