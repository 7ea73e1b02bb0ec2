"""The camera-view error prediction (ui/predict.py): samples, frames, agreement with the oracle."""

import bpy
import numpy as np
import pytest
from ui_support import height_values, textured_material

from parallax_addon import api, numpy_parallax, scenes
from parallax_addon.ui import predict, properties

# --------------------------------------------------------------------------------------------------
# Prediction


def test_view_samples_are_tangent_space_views(scene):
    """UVs rotated a quarter turn: +U runs along world -Y and +V along world +X."""
    obj = scenes.plane("Rotated", uv_corners=[(1, 0), (1, 1), (0, 1), (0, 0)], location=(0, 0, 0))
    scene["obj"].hide_viewport = True  # keep it out of the way (visible_get)
    mat = textured_material("Rot", scene["image"])
    obj.data.materials.append(mat)
    cam = scene["cam"]
    _, (uv, view, cos) = predict.view_samples(mat, cam, scene["scene"], max_points=200)
    assert 100 <= len(uv) <= 200
    assert np.allclose(np.linalg.norm(view, axis=1), 1, atol=1e-6) and np.allclose(cos, view[:, 2])
    # Recover the world point from the rotated UVs: u = (1 - y) / 2, v = (x + 1) / 2 on the 2x2 plane.
    world = np.column_stack([2 * uv[:, 1] - 1, 1 - 2 * uv[:, 0], np.zeros(len(uv))])
    toward = np.array(cam.location)[None] - world
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    expected = np.column_stack([-toward[:, 1], toward[:, 0], toward[:, 2]])  # (I.T, I.B, I.N), T = -Y, B = +X
    assert np.allclose(view, expected, atol=1e-5)
    # Everything sampled is inside the camera frame.
    xy, _ = predict._frame_coords(cam, scene["scene"], world)
    assert (xy >= -1e-6).all() and (xy <= 1 + 1e-6).all()


def test_frame_coords_match_world_to_camera_view(scene):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    cam = scene["cam"]
    cam.data.shift_x, cam.data.sensor_fit = 0.1, "VERTICAL"
    points = np.random.default_rng(1).uniform(-2, 2, (20, 3))
    for ortho in (False, True):
        cam.data.type = "ORTHO" if ortho else "PERSP"
        xy, depth = predict._frame_coords(cam, scene["scene"], points)
        want = np.array([tuple(world_to_camera_view(scene["scene"], cam, Vector(p))) for p in points])
        assert np.allclose(xy, want[:, :2], atol=1e-5) and np.allclose(depth, want[:, 2], atol=1e-5)


def test_prediction_matches_the_oracle(scene):
    mat = scene["mat"]
    predict.clear_cache()
    result = predict.predict(mat)
    assert result.ok and result.n > 500  # its time (result.seconds) is shown in the panel, not tested
    assert 0 <= result.mean <= result.p95
    # The same points through numpy_parallax directly.
    _, (uv, view, _) = predict.view_samples(mat, scene["cam"], scene["scene"])
    field = numpy_parallax.HeightField(height_values())
    scale = mat.parallax.scale  # 0.05 as a float32
    exact, _ = numpy_parallax.exact_hit(uv, view, field, scale)
    got = numpy_parallax.trace("pom", uv, view, field, scale, layers=32)
    summary = numpy_parallax.error_summary(numpy_parallax.texel_error(got.uv, exact, field.size))
    assert summary["mean"] == pytest.approx(result.mean) and summary["p95"] == pytest.approx(result.p95)
    # More layers, less error.
    mat.parallax.layers = 4
    assert predict.predict(mat).p95 > result.p95


def test_prediction_in_physical_units(scene):
    """On the 2 x 2 plane with UVs 0-1, one UV unit is 2 object units: Object Scale 0.1 is UV depth 0.05.
    Scaled by 2, Object space scales with the object (still 0.05) and World space does not (0.025)."""
    mat = scene["mat"]
    s = mat.parallax
    s.scale, s.reference = 0.05, 0.25
    uv_units = predict.predict(mat)
    s.units, s.scale = "OBJECT", 0.1
    physical = predict.predict(mat)
    assert physical.ok and physical.mean == pytest.approx(uv_units.mean, rel=1e-4)
    assert physical.p95 == pytest.approx(uv_units.p95, rel=1e-4)
    s.units = "UV"
    assert predict.predict(mat).p95 > 1.5 * uv_units.p95  # 0.1 UV deep is another relief

    scene["obj"].scale = (2, 2, 2)
    bpy.context.view_layer.update()
    s.units, s.scale = "OBJECT", 0.1
    big = predict.predict(mat)
    s.units, s.scale = "UV", 0.05
    assert big.mean == pytest.approx(predict.predict(mat).mean, rel=1e-4)
    s.units, s.scale = "WORLD", 0.1
    world = predict.predict(mat)
    s.units, s.scale = "UV", 0.025
    assert world.mean == pytest.approx(predict.predict(mat).mean, rel=1e-4)


def test_the_panels_prediction_counts_the_shadow(scene):
    """The panel's settings with a shadow: its reads in the cost, its difference from the exact shadow
    ray toward the panel's Sun, and a change of its steps makes the shown prediction stale."""
    mat = scene["mat"]
    s = mat.parallax
    s.units, s.scale = "OBJECT", 0.2
    plain = predict.predict(mat)
    assert plain.ok and plain.shadow != plain.shadow and plain.reads == 33
    sun = scenes.sun(elevation=25, azimuth=200)
    bpy.context.view_layer.update()
    s.shadow, s.shadow_steps, s.shadow_light = "HARD", 12, sun
    shadowed = predict.predict(mat)
    assert shadowed.reads == 33 + 12 and 0 <= shadowed.shadow < 0.2 and shadowed.p95 == plain.p95
    predict.store(mat, scene["scene"], shadowed)
    assert predict.shown(mat, scene["scene"]) == (shadowed, True)
    s.shadow_steps = 2
    assert predict.shown(mat, scene["scene"])[1] is False, "the shown prediction is for other settings"
    assert predict.predict(mat).reads == 33 + 2


def test_prediction_reasons(scene):
    mat = scene["mat"]
    scene["scene"].camera = None
    assert predict.predict(mat).reason == "the scene has no camera"
    scene["scene"].camera = scene["cam"]
    scene["cam"].rotation_euler = (0, 0, 0)  # looking straight down from below the plane's side: nothing seen
    scene["cam"].location = (0, 0, -5)
    bpy.context.view_layer.update()
    assert predict.predict(mat).reason == "no camera sees the material"


@pytest.mark.parametrize("units", ["UV", "OBJECT", "WORLD"])
def test_view_vectors_match_the_node_group_in_cycles(fresh, units):
    """The one render here: the view vector the group traces along (.PX Tangent View, or .PX Surface View
    for physical units) as Cycles computes it equals the one predict.cast computes, on a rotated,
    non-uniformly scaled object with mirrored UVs, pixel by pixel."""
    from node_groups import parts
    from parallax_addon import render

    obj = scenes.plane(
        "Mirrored", uv_corners=[(1, 0), (0, 0), (0, 1), (1, 1)], rotation=(0.3, -0.2, 0.7), scale=(1.3, 0.8, 1.5)
    )
    cam = scenes.camera(elevation=40.0, azimuth=25.0, distance=3.2)
    view_group = parts.tangent_view("") if units == "UV" else parts.surface_view(units)

    def connect(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = view_group
        if units != "UV":
            tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        return node.outputs["View"]

    mat = scenes.emission_material("ViewOut", connect)
    obj.data.materials.append(mat)
    w, h = 24, 18
    render.configure(fresh, "CYCLES", resolution=(w, h))
    bpy.context.view_layer.update()
    pixels, _ = render.render_array(fresh)
    gx, gy = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    _, view, _, index = predict.cast(mat, cam, fresh, gx.ravel(), gy.ravel(), units=units)
    assert len(index) > 100
    got = pixels[..., :3].reshape(-1, 3)[index]
    assert np.abs(got - view).max() < 1e-4 * max(1.0, np.abs(view).max())


def test_the_api_predicts_what_the_panel_predicts_for_the_applied_settings(scene):
    """api.predict_error / api.smallest_layers (the batch command's) read the applied settings; the
    panel's prediction reads the panel's: for the same settings they agree exactly."""
    mat = scene["mat"]
    s = mat.parallax
    s.method, s.layers, s.scale = "pom", 6, 0.08
    api.apply(mat, **properties.api_kwargs(mat))
    predict.clear_cache()
    panel, applied = predict.predict(mat), api.predict_error(mat)
    assert applied.ok and applied.n > 100
    assert (applied.mean, applied.p95) == (panel.mean, panel.p95)
    layers, result, met = api.smallest_layers(mat, 0.2, cameras=[scene["cam"]])
    assert met and layers == predict.smallest_layers(mat, 0.2, [scene["cam"]])[0]
    s.layers = layers
    assert predict.predict(mat).p95 == result.p95 <= 0.2
