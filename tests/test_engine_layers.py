"""engine_layers="DYNAMIC": adaptive layers per engine in one material. The Material Output targets
Cycles and keeps the constant max count; a second output targets EEVEE and reads a copy of the surface
whose group runs min(ceil(n) + 1, max) steps per pixel. Each engine is checked against numpy, and the
material is restored exactly, updated consistently and kept across a save.

What it checks (the manual's test page is generated from these docstrings):

`engine_layers="DYNAMIC"` (Loops, above): in numpy the per-pixel count gives the fixed-max trace bit for bit
for steep, POM, relief and secant on 4000 random views, half of it would not, and `ceil(n)` without the + 1
would not on the relief's floor; the material's layout (outputs, the copy, the linked count); Cycles renders
it through its output as numpy's fixed-max trace (p99 at most 1e-4 texel) while the dynamic group alone runs 0
steps there; EEVEE (marker `eevee`) renders the EEVEE output's copy (a change to its group node alone shows)
as numpy's trace at the per-pixel count, within half-float readback; refusals (fixed layers, UNROLL, single
tap, curvature, an output not targeting All, another EEVEE output, 4.x) change nothing; updates, the shadow's
Light, true displacement and remove (with clip edges, `rays="CAMERA"` and a shadow) keep it consistent and
restore the snapshot; a saved file reopens, renders the same (Cycles, and EEVEE with marker `eevee`) and
updates; `batch --engine-layers DYNAMIC` applies it (a second run skips), the library JSON records it and
`apply_spec` restores it, bad combinations exit 2; a renamed first output is still found; a 4.x target
rebuilds both groups unrolled; on every Blender (smoke) DYNAMIC is refused where it cannot run (4.x, UNROLL)
with nothing changed.
"""

import dataclasses
import json

import bpy
import numpy as np
import pytest
from harness import Rig, steep_field

from parallax_addon import api, render, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.api import engine_layers as engines
from parallax_addon.api import groups

needs_zones = pytest.mark.skipif(not api.zones_supported(), reason="per-pixel zone counts need Blender 5.0")
SCALE = 0.06
REF = 0.5
KW = dict(method="pom", adaptive=True, min_layers=4, max_layers=24, interpolation="Closest", loop="ZONE")
HALF_UV = 2.0**-11  # EEVEE's Combined pass precision for values in [0.5, 1)


def _outputs(mat):
    return {n.name: n.target for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"}


def _uv_material(name="Probe"):
    """Emits the UV a Texture Coordinate reads (apply() reroutes it to the traced UV)."""
    return scenes.emission_material(name, lambda tree: tree.nodes.new("ShaderNodeTexCoord").outputs["UV"])


@pytest.fixture(scope="module")
def rig():
    """A plane at 20 degrees (the per-pixel count spans about 17-21 of 24), its UVs and views."""
    r = Rig(elevation=20)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.height, r.values = r.image("steep", steep_field())
    r.mat = _uv_material()
    api.apply(r.mat, height=r.height, scale=SCALE, reference=REF, engine_layers="DYNAMIC", **KW)
    return r


def _expected(rig, dynamic):
    kw = dict(min_layers=KW["min_layers"], max_layers=KW["max_layers"], reference=REF, dynamic=dynamic)
    return rig.trace("pom", npx.HeightField(rig.values, interpolation="Closest"), SCALE, **kw)


def _render_uv(rig, engine):
    rig.plane.data.materials.clear()  # Rig.show (group_output) leaves the plane without it
    rig.plane.data.materials.append(rig.mat)
    render.configure(rig.scene, engine=engine, resolution=(64, 64))
    rig.scene.render.film_transparent = True
    px, _ = render.render_array(rig.scene)
    return px[..., :2].reshape(-1, 2)[rig.cover]


def test_numpy_dynamic_count_changes_nothing_and_fewer_steps_would():
    """The per-pixel count min(ceil(n) + 1, max) gives the fixed-max trace exactly (the steps it leaves
    out are no-ops) for every layered method, while half of it would not."""
    rng = np.random.default_rng(7)
    n = 4000
    uv = rng.random((n, 2)).astype(np.float32)
    elevation = rng.uniform(np.radians(3), np.radians(85), n)
    azimuth = rng.uniform(0, 2 * np.pi, n)
    view = np.stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], axis=1
    )
    field = npx.HeightField(steep_field())
    kw = dict(min_layers=4, max_layers=48)
    n_layers = npx.layer_count(view.astype(np.float32), **kw)
    counts = npx.dynamic_count(n_layers, 48)
    kw["reference"] = 0.3
    assert counts.min() < 12 and 40 < counts.max() < 48, "the views should span the counts, below max"
    for method in ("steep", "pom", "relief", "secant"):
        steps = api.DEFAULT_REFINE.get(method, 0)
        fixed = npx.trace(method, uv, view, field, 0.08, refine_steps=steps, **kw)
        dynamic = npx.trace(method, uv, view, field, 0.08, refine_steps=steps, dynamic=True, **kw)
        assert np.array_equal(fixed.uv, dynamic.uv) and np.array_equal(fixed.depth, dynamic.depth), method
    half = npx._march(field, uv, npx.offset_vector(view, 0.08), n_layers, 48, counts=counts // 2)[0]
    full = npx._march(field, uv, npx.offset_vector(view, 0.08), n_layers, 48)[0]
    assert (np.abs(half - full).max(axis=1) > 1e-3).mean() > 0.1  # measured: 0.2
    # The + 1: on the relief's floor (depth 1) float32 rounding leaves T just under 1 after ceil(n)
    # steps where n is just below a whole number (74 - 1e-5...), which then needs one more. These views
    # are 3 such among 200000 random ones (none of the others needs it).
    cos = np.array([0.4354839026927948, 0.5483874082565308, 0.13709767162799835, 0.5, 0.9], np.float32)
    view = np.stack([np.sqrt(1 - cos**2), np.zeros_like(cos), cos], axis=1).astype(np.float32)
    n_layers = npx.layer_count(view, min_layers=4, max_layers=128)
    floor, p, uv = npx.HeightField(np.zeros((4, 4))), npx.offset_vector(view, 0.08), np.full((5, 2), 0.5, np.float32)
    full = npx._march(floor, uv, p, n_layers, 128)[0]
    plus_one = npx._march(floor, uv, p, n_layers, 128, counts=npx.dynamic_count(n_layers, 128))[0]
    ceil_only = npx._march(floor, uv, p, n_layers, 128, counts=np.ceil(n_layers))[0]
    assert np.array_equal(full, plus_one) and not np.array_equal(full, ceil_only)
    with pytest.raises(ValueError, match="dynamic needs adaptive layers"):
        npx.trace("pom", uv, view, field, 0.08, layers=16, dynamic=True)


@needs_zones
def test_material_layout(rig):
    """The first output targets Cycles and reads the constant-count group; the EEVEE output reads a copy
    of the Emission fed by a second group node with the dynamic group; settings() says DYNAMIC."""
    nt = rig.mat.node_tree
    assert _outputs(rig.mat) == {"Material Output": "CYCLES", engines.PREFIX + " Output": "EEVEE"}
    node, second = nt.nodes[api.NODE_NAME], nt.nodes[engines.PREFIX]
    spec, dyn = api.group_spec(node.node_tree), api.group_spec(second.node_tree)
    assert (spec.dynamic, dyn.dynamic) == (False, True) and dyn.loop == "ZONE"
    assert [getattr(spec, k) for k in ("method", "min_layers", "max_layers")] == [
        getattr(dyn, k) for k in ("method", "min_layers", "max_layers")
    ]
    zone = next(n for n in second.node_tree.nodes if n.bl_idname == "GeometryNodeRepeatInput")
    assert zone.inputs["Iterations"].is_linked, "the EEVEE group's count is per pixel"
    zone = next(n for n in node.node_tree.nodes if n.bl_idname == "GeometryNodeRepeatInput")
    assert not zone.inputs["Iterations"].is_linked and zone.inputs["Iterations"].default_value == 24
    eevee_surface = nt.nodes[engines.PREFIX + " Output"].inputs["Surface"].links[0].from_node
    assert eevee_surface.name == engines.PREFIX + " Emission"
    assert eevee_surface.inputs["Color"].links[0].from_node == second
    assert second.inputs["UV"].links[0].from_node == node.inputs["UV"].links[0].from_node
    assert [s.default_value for s in second.inputs[1:]] == [s.default_value for s in node.inputs[1:]]
    assert api.settings(rig.mat)["engine_layers"] == "DYNAMIC"
    assert api.parallax_node(rig.mat) == node


@needs_zones
def test_cycles_renders_the_max_count(rig):
    """Cycles renders the material through its own output at the constant max count, as numpy's
    fixed-max adaptive trace; the dynamic group on its own runs 0 steps there (the reason for the split)."""
    expected = _expected(rig, dynamic=False)
    uv = _render_uv(rig, "CYCLES")
    err = npx.texel_error(uv, expected.uv, rig.values.shape)
    assert np.percentile(err, 99) <= 1e-4, npx.error_summary(err)
    # Steep's UV is where the march stopped: the ray's start after 0 steps
    steep = api.build_group(height=rig.height, **dict(KW, method="steep"))
    dynamic = groups.build(dataclasses.replace(api.group_spec(steep), dynamic=True))
    alone, _ = rig.group_output(dynamic, SCALE, reference=REF)
    start = rig.uv[rig.cover] + npx.offset_vector(rig.v[rig.cover], SCALE)[:, :2] * REF
    assert np.abs(alone[rig.cover] - start).max() < 1e-5
    marched, _ = rig.group_output(steep, SCALE, reference=REF)
    assert np.abs(marched[rig.cover] - start).max(axis=1).mean() > 0.01


@needs_zones
@pytest.mark.eevee
def test_eevee_renders_the_per_pixel_count(rig):
    """EEVEE renders the EEVEE output's copy (a change to its group node alone shows there), and it
    matches numpy's trace at the per-pixel count, as the fixed-max group does in EEVEE."""
    expected = _expected(rig, dynamic=True)
    uv = _render_uv(rig, "EEVEE")
    inside = ((expected.uv > 0) & (expected.uv < 1)).all(axis=1)  # the Combined pass clamps negatives
    err = np.abs(uv[inside] - expected.uv[inside]).max(axis=1)
    assert uv[inside].max() > 0.05, "EEVEE rendered nothing (shader failed to compile?)"
    assert np.median(err) <= HALF_UV and np.percentile(err, 90) <= 2 * HALF_UV, np.percentile(err, [50, 90, 99])
    second = rig.mat.node_tree.nodes[engines.PREFIX]
    second.inputs["Scale"].default_value = 0.0  # the copy only: EEVEE now shows the start UV
    try:
        flat = _render_uv(rig, "EEVEE")
    finally:
        second.inputs["Scale"].default_value = SCALE
    assert np.abs(flat[inside] - rig.uv[rig.cover][inside]).max() <= 2 * HALF_UV


@needs_zones
def test_refused_where_it_cannot_run_and_nothing_changes(fresh, monkeypatch):
    plane = scenes.plane()
    mat = _uv_material()
    plane.data.materials.append(mat)
    height = scenes.float_image("h", steep_field(16))
    before = api.snapshot(mat)
    bad = [
        (dict(KW, adaptive=False, layers=16), "needs adaptive layers"),
        (dict(KW, loop="UNROLL"), "needs loop='ZONE'"),
        (dict(KW, method="parallax"), "a layered method"),
        (dict(KW, units="OBJECT", curvature=True), "turn off curvature"),
        (dict(KW, engine_layers="FAST"), "engine_layers='FAST' is not supported"),
    ]
    for kwargs, message in bad:
        kwargs.setdefault("engine_layers", "DYNAMIC")
        with pytest.raises(api.ParallaxError, match=message):
            api.apply(mat, height=height, **kwargs)
        assert api.snapshot(mat) == before
    mat.node_tree.nodes["Material Output"].target = "CYCLES"
    with pytest.raises(api.ParallaxError, match="targets Cycles: set its target to All"):
        api.apply(mat, height=height, engine_layers="DYNAMIC", **KW)
    mat.node_tree.nodes["Material Output"].target = "ALL"
    extra = mat.node_tree.nodes.new("ShaderNodeOutputMaterial")
    extra.target = "EEVEE"
    with pytest.raises(api.ParallaxError, match="already targets EEVEE"):
        api.apply(mat, height=height, engine_layers="DYNAMIC", **KW)
    mat.node_tree.nodes.remove(extra)
    monkeypatch.setattr(groups, "zones_supported", lambda version=None: False)
    with pytest.raises(api.ParallaxError, match="needs Blender 5.0 or later"):
        api.apply(mat, height=height, engine_layers="DYNAMIC", **dict(KW, loop=None))
    monkeypatch.undo()
    assert api.snapshot(mat) == before
    # on a material that has it, a change that makes the count constant is refused until it says SAME
    api.apply(mat, height=height, engine_layers="DYNAMIC", **KW)
    applied = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="engine_layers='SAME'"):
        api.update(mat, adaptive=False, layers=16)
    with pytest.raises(api.ParallaxError, match="needs loop='ZONE'"):
        api.update(mat, loop="UNROLL")
    assert api.snapshot(mat) == applied
    mat.node_tree.nodes["Material Output"].name = "Out"  # renamed by hand: still found as the first output
    api.update(mat, max_layers=32)
    assert _outputs(mat) == {"Out": "CYCLES", engines.PREFIX + " Output": "EEVEE"}
    api.update(mat, loop="UNROLL", engine_layers="SAME")
    assert _outputs(mat) == {"Out": "ALL"} and api.settings(mat)["engine_layers"] == "SAME"


@needs_zones
def test_update_remove_and_true_displacement_keep_it_consistent(fresh):
    """With clip edges, camera-only rays and a shadow: every update rebuilds EEVEE's copy from the
    network as it is (and the Light of both group nodes follows the Sun), true displacement reaches both
    outputs, and remove() restores the material exactly, purging both groups."""
    plane = scenes.plane()
    mat = _uv_material()
    plane.data.materials.append(mat)
    sun = scenes.sun()
    height = scenes.float_image("h", steep_field(16))
    before = api.snapshot(mat)
    kw = dict(KW, units="OBJECT", scale=0.05)
    api.apply(mat, height=height, engine_layers="DYNAMIC", clip_edges=True, rays="CAMERA", shadow="HARD", **kw)
    nt = mat.node_tree
    copies = sorted(n.name for n in nt.nodes if n.name.startswith(engines.PREFIX + " "))
    assert engines.PREFIX + " Parallax Clip" in copies and engines.PREFIX + " Parallax Shadow" in copies
    api.update(mat, max_layers=40, scale=0.07)
    second = nt.nodes[engines.PREFIX]
    assert api.group_spec(second.node_tree).max_layers == 40 and api.group_spec(second.node_tree).dynamic
    assert second.inputs["Scale"].default_value == pytest.approx(0.07)
    sun.rotation_euler.x += 0.3
    assert api.update_shadow_light(mat)
    assert tuple(second.inputs["Light"].default_value) == tuple(nt.nodes[api.NODE_NAME].inputs["Light"].default_value)
    api.use_true_displacement(mat, True)
    disp = nt.nodes["Material Output"].inputs["Displacement"].links[0].from_node
    assert nt.nodes[engines.PREFIX + " Output"].inputs["Displacement"].links[0].from_node == disp
    assert nt.nodes[engines.PREFIX].inputs["Parallax"].default_value == 0.0
    api.use_true_displacement(mat, False)
    assert nt.nodes[engines.PREFIX].inputs["Parallax"].default_value == 1.0
    assert not nt.nodes[engines.PREFIX + " Output"].inputs["Displacement"].is_linked
    assert _outputs(mat) == {"Material Output": "CYCLES", engines.PREFIX + " Output": "EEVEE"}
    api.remove(mat)
    assert api.snapshot(mat) == before
    assert _outputs(mat) == {"Material Output": "ALL"}
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")], "unused groups are purged"


@needs_zones
def test_saved_and_reopened_it_keeps_working(fresh, tmp_path):
    """A saved file keeps both outputs and renders the same in Cycles after reopening; the reopened
    material updates and removes as before."""
    import blendfiles

    rig = Rig(elevation=20, resolution=32)
    height = blendfiles.height_image(tmp_path, "steep", steep_field(32))
    mat = _uv_material()
    rig.plane.data.materials.append(mat)
    before = api.snapshot(mat)
    api.apply(mat, height=height, scale=SCALE, engine_layers="DYNAMIC", **KW)
    px, _ = render.render_array(rig.scene)
    path = str(tmp_path / "dynamic.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    mat = bpy.data.materials["Probe"]
    assert api.settings(mat)["engine_layers"] == "DYNAMIC"
    assert api.group_spec(mat.node_tree.nodes[engines.PREFIX].node_tree).dynamic
    again, _ = render.render_array(bpy.context.scene)
    assert np.array_equal(px, again)
    api.update(mat, max_layers=16)
    assert api.group_spec(mat.node_tree.nodes[engines.PREFIX].node_tree).max_layers == 16
    api.remove(mat)
    assert api.snapshot(mat) == before


@needs_zones
@pytest.mark.eevee
def test_saved_file_renders_the_same_in_eevee(fresh, tmp_path):
    """EEVEE renders the reopened file's EEVEE output as it rendered it before saving."""
    import blendfiles

    rig = Rig(elevation=20, resolution=32, engine="EEVEE")
    height = blendfiles.height_image(tmp_path, "steep", steep_field(32))
    mat = _uv_material()
    rig.plane.data.materials.append(mat)
    api.apply(mat, height=height, scale=SCALE, engine_layers="DYNAMIC", **KW)
    px, _ = render.render_array(rig.scene)
    path = str(tmp_path / "dynamic.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    again, _ = render.render_array(bpy.context.scene)
    shown = px[..., 3] > 0.5
    assert shown.mean() > 0.3 and px[..., :2][shown].max() > 0.05, "EEVEE rendered nothing"
    assert np.array_equal(px, again)


@needs_zones
def test_batch_and_library_carry_it(fresh, tmp_path):
    """batch --engine-layers DYNAMIC applies it (a second run changes nothing), the library's JSON
    records it and apply_spec brings it back; it is bad usage (exit 2) with --loop UNROLL or a 4.x target."""
    import blendfiles

    from parallax_addon.__main__ import main

    blendfiles.scene_with_camera()
    height = blendfiles.height_image(tmp_path, "h", blendfiles.field(1))
    blendfiles.with_unlinked_height("Tiles", height, scenes.plane("P"))
    src = blendfiles.save(tmp_path / "in.blend")
    out = tmp_path / "out"
    opts = ["--method", "pom", "--min-layers", "4", "--max-layers", "24", "--engine-layers", "DYNAMIC"]
    for bad in (["--loop", "UNROLL"], ["--target-blender", "4.5"]):
        assert main(["batch", src, "--out", str(out), *opts, *bad]) == 2
        assert main(["library", src, "--out", str(tmp_path / "lib"), "--preview", "none", *opts, *bad]) == 2
    assert not out.exists() and not (tmp_path / "lib").exists()
    assert main(["batch", src, "--out", str(out), *opts]) == 0
    entry = json.loads((out / "report.json").read_text())["files"][0]["materials"][0]
    assert entry["status"] == "applied" and entry["settings"]["engine_layers"] == "DYNAMIC"
    again = tmp_path / "again"
    assert main(["batch", str(out / "in.blend"), "--out", str(again), *opts]) == 0
    entry = json.loads((again / "report.json").read_text())["files"][0]["materials"][0]
    assert entry["status"] == "skipped", entry
    lib = tmp_path / "lib"
    # the batch output reads its height beside the input, outside its own folder: allowed explicitly
    assert (
        main(["library", str(out / "in.blend"), "--out", str(lib), "--preview", "none", "--allow-path", str(tmp_path)])
        == 0
    )
    spec = json.loads((lib / "engines" / "in" / "Tiles.json").read_text())
    assert spec["parallax"]["engine_layers"] == "DYNAMIC"
    bpy.ops.wm.open_mainfile(filepath=str(out / "in.blend"), load_ui=False, use_scripts=False)
    mat = bpy.data.materials["Tiles"]
    api.remove(mat)
    api.apply_spec(mat, spec)
    assert api.settings(mat)["engine_layers"] == "DYNAMIC"
    assert _outputs(mat) == {"Material Output": "CYCLES", engines.PREFIX + " Output": "EEVEE"}


@needs_zones
def test_for_a_4x_target_both_outputs_run_the_max_count(fresh):
    """rebuild_for_target("4.5") (what batch and library do for a 4.x target) rebuilds the EEVEE copy's
    group unrolled at the constant count, like the first one; remove() still restores the material."""
    plane = scenes.plane()
    mat = _uv_material()
    plane.data.materials.append(mat)
    height = scenes.float_image("h", steep_field(16))
    before = api.snapshot(mat)
    api.apply(mat, height=height, engine_layers="DYNAMIC", **KW)
    nt = mat.node_tree
    rebuilt = api.rebuild_for_target("4.5")
    assert len(rebuilt) == 2
    for name in (api.NODE_NAME, engines.PREFIX):
        spec = api.group_spec(nt.nodes[name].node_tree)
        assert spec.loop == "UNROLL" and not spec.dynamic
        assert not any(n.bl_idname == "GeometryNodeRepeatInput" for n in nt.nodes[name].node_tree.nodes)
    api.remove(mat)
    assert api.snapshot(mat) == before


@pytest.mark.smoke
def test_refused_in_4x_and_with_unrolled_loops(fresh):
    """On every Blender: in 4.x DYNAMIC is refused as needing 5.0, in 5.0 with an unrolled loop as
    needing ZONE; nothing changes either way."""
    mat = _uv_material()
    height = scenes.float_image("h", steep_field(16))
    before = api.snapshot(mat)
    kw = dict(KW, loop="UNROLL", engine_layers="DYNAMIC")
    message = "needs loop='ZONE'" if api.zones_supported() else "needs Blender 5.0 or later"
    with pytest.raises(api.ParallaxError, match=message):
        api.apply(mat, height=height, **kw)
    assert api.snapshot(mat) == before and not api.has_record(mat)
