"""Repeat-zone loops (Blender 5.0+) against the unrolled chunks and numpy; the rules for 4.x.

What it checks (the manual's test page is generated from these docstrings):

Zone against unrolled groups through Cycles for steep, POM, relief and secant at 1, 8, 32, 128, 256 layers and
adaptive layers (p99 at most 1e-4 texel between them, each within 0.01 of numpy; the same flattened node
count; one zone's worth of nodes at any layer count); the loop rules on every Blender (smoke: default,
`loop_for_target`, ZONE refused on 4.x with nothing built); zone groups rebuilt unrolled where zones are
missing and by `rebuild_for_target`; `batch` and `library --target-blender 4.5` write unrolled groups, bad
targets exit 2; on 4.x (smoke), a file saved by 5.0 with a zone group: 4.5 rebuilds and renders 5.0's UVs, 4.2
cannot open it.
"""

import os
import subprocess
import sys
import textwrap

import bpy
import numpy as np
import pytest
from harness import RES, Rig, smooth_field, steep_field

from node_groups import node_counts, spec_of
from parallax_addon import api, scenes
from parallax_addon import numpy_parallax as npx

ZONES = api.zones_supported()
needs_zones = pytest.mark.skipif(not ZONES, reason="shader repeat zones need Blender 5.0")
SCALE = 0.06
LAYERS = (1, 8, 32, 128, 256)
CASES = [(m, n) for m in ("steep", "pom", "relief", "secant") for n in LAYERS]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _tree_kinds(group):
    """Every node type in `group` and the groups it uses."""
    kinds, todo, seen = set(), [group], set()
    while todo:
        tree = todo.pop()
        if tree.name_full in seen:
            continue
        seen.add(tree.name_full)
        for node in tree.nodes:
            kinds.add(node.bl_idname)
            if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
                todo.append(node.node_tree)
    return kinds


@pytest.fixture(scope="module")
def rig():
    r = Rig(elevation=35, resolution=40)
    r.uv, r.cover = r.uv0()
    r.v = r.view()
    r.images = {"steep": r.image("steep", steep_field()), "smooth": r.image("smooth", smooth_field())}
    return r


@needs_zones
@pytest.mark.parametrize("method,layers", CASES, ids=[f"{m}-{n}" for m, n in CASES])
def test_zone_equals_unrolled_in_cycles(rig, method, layers):
    """One zone per loop renders the unrolled chunks' UVs (p99 <= 1e-4 texel) and stays within the
    numpy bound; Cycles unrolls the zone into as many nodes as the chunks hold."""
    image, values = rig.images["steep"]
    zone = api.build_group(method=method, layers=layers, height=image, loop="ZONE")
    unrolled = api.build_group(method=method, layers=layers, height=image, loop="UNROLL")
    assert "GeometryNodeRepeatInput" in _tree_kinds(zone)
    assert "GeometryNodeRepeatInput" not in _tree_kinds(unrolled)
    assert api.group_spec(zone).loop == "ZONE" and api.group_spec(unrolled).loop == "UNROLL"
    assert node_counts(zone)[1] == node_counts(unrolled)[1]
    one = api.build_group(method=method, layers=1, height=image, loop="ZONE")
    assert len(zone.nodes) == len(one.nodes)  # one zone whatever the layer count
    uv_z, depth_z = rig.group_output(zone, SCALE)
    uv_u, depth_u = rig.group_output(unrolled, SCALE)
    c = rig.cover
    between = npx.error_summary(npx.texel_error(uv_z[c], uv_u[c], (RES, RES)))
    assert between["p99"] <= 1e-4, between
    assert np.percentile(np.abs(depth_z[c] - depth_u[c]), 99) <= 1e-5
    expected = rig.trace(
        method,
        npx.HeightField(values),
        SCALE,
        layers=layers,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
    )
    assert npx.error_summary(npx.texel_error(uv_z[c], expected.uv, (RES, RES)))["p99"] <= 0.01
    assert uv_z[c].std() > 0.05, "the plane's UVs vary: the group rendered something"


@needs_zones
@pytest.mark.parametrize("method", ["pom", "secant"])
def test_adaptive_zone_equals_unrolled(rig, method):
    """Adaptive layers: the zone runs max_layers iterations (a constant, as Cycles needs), and the
    steps past the per-pixel count are no-ops, exactly as in the chunks."""
    image, values = rig.images["smooth"]
    kwargs = dict(method=method, adaptive=True, min_layers=4, max_layers=24, height=image)
    uv_z, _ = rig.group_output(api.build_group(loop="ZONE", **kwargs), SCALE, reference=0.5)
    uv_u, _ = rig.group_output(api.build_group(loop="UNROLL", **kwargs), SCALE, reference=0.5)
    c = rig.cover
    assert npx.error_summary(npx.texel_error(uv_z[c], uv_u[c], (RES, RES)))["p99"] <= 1e-4
    expected = rig.trace(
        method,
        npx.HeightField(values),
        SCALE,
        min_layers=4,
        max_layers=24,
        refine_steps=api.DEFAULT_REFINE.get(method, 0),
        reference=0.5,
    )
    assert npx.error_summary(npx.texel_error(uv_z[c], expected.uv, (RES, RES)))["p99"] <= 0.01


@pytest.mark.smoke
def test_loop_rules(fresh):
    """ZONE by default where Blender has shader repeat zones, else UNROLL; ZONE refused on 4.x before
    anything is built; loop_for_target's rule."""
    image = bpy.data.images.new("h", 8, 8)
    assert api.default_loop() == ("ZONE" if bpy.app.version >= (5, 0, 0) else "UNROLL")
    assert api.loop_for_target((4, 2)) == api.loop_for_target("4.5.3") == "UNROLL"
    assert api.loop_for_target("5.0") == api.loop_for_target((5, 1, 0)) == "ZONE"
    for bad in ("five", (3, 6)):
        with pytest.raises(api.ParallaxError, match="target Blender"):
            api.loop_for_target(bad)
    with pytest.raises(api.ParallaxError, match="loop='SPIRAL' is not supported"):
        api.make_spec("pom", 8, image, loop="SPIRAL")
    before = len(bpy.data.node_groups)
    if ZONES:
        assert api.make_spec("pom", 8, image, loop="ZONE").loop == "ZONE"
    else:
        with pytest.raises(api.ParallaxError, match="needs Blender 5.0 or later.*loop='UNROLL'"):
            api.build_group("pom", 8, image, loop="ZONE")
        assert len(bpy.data.node_groups) == before
    group = api.build_group("relief", 8, image)  # the default loop
    assert ("GeometryNodeRepeatInput" in _tree_kinds(group)) == ZONES


@needs_zones
def test_zone_groups_rebuilt_unrolled_without_zones(fresh, monkeypatch):
    """What the load_post handler does in a Blender without zones: rebuild each zone group unrolled in
    place, keeping the material's links and values (the real 4.5 case: test_file_from_5_0_in_4_x)."""
    from parallax_addon.api import groups

    image = bpy.data.images.new("bricks_height", 16, 16)
    mat = bpy.data.materials.new("M")
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.new("albedo", 4, 4)
    node = api.apply(mat, height=image, method="secant", layers=16, scale=0.07, loop="ZONE")
    assert api.upgrade_groups() == []  # nothing to do where zones exist
    monkeypatch.setattr(groups, "zones_supported", lambda version=None: False)
    assert api.upgrade_groups() == [node.node_tree.name]
    assert "GeometryNodeRepeatInput" not in _tree_kinds(node.node_tree)
    settings = api.settings(mat)
    assert settings["loop"] == "UNROLL" and settings["layers"] == 16 and abs(settings["scale"] - 0.07) < 1e-6
    assert tex.inputs["Vector"].links[0].from_node == node
    assert api.upgrade_groups() == []


@needs_zones
def test_rebuild_for_target(fresh):
    """Before saving for a 4.x target, zone groups are rebuilt unrolled in place; a 5.0 target keeps them."""
    image = bpy.data.images.new("h", 16, 16)
    mat = bpy.data.materials.new("M")
    node = api.apply(mat, height=image, method="relief", layers=32, loop="ZONE")
    plain = api.build_group("parallax", 1, image)
    assert api.rebuild_for_target("5.0") == []
    assert api.rebuild_for_target((4, 5)) == [node.node_tree.name]
    assert "GeometryNodeRepeatInput" not in _tree_kinds(node.node_tree) and api.settings(mat)["loop"] == "UNROLL"
    assert api.rebuild_for_target("4.2") == [] and api.group_spec(plain).method == "parallax"


_WRITE_50 = """
import sys
sys.path[:0] = [{root!r}, {tests!r}]
import bpy, numpy as np
from harness import Rig, steep_field
from node_groups import node_counts, spec_of
from parallax_addon import api, scenes
rig = Rig(elevation=35, resolution=32)
image, values = rig.image("steep", steep_field())
group = api.build_group(method="pom", layers=32, height=image, loop="ZONE")
uv, _ = rig.group_output(group, 0.06)
np.save({npy!r}, uv)
mat = bpy.data.materials.new("probe")  # rig.show removes its material: build the one to keep
mat.use_nodes = True
tree = mat.node_tree
node = tree.nodes.new("ShaderNodeGroup")
node.node_tree = group
node.inputs["Scale"].default_value = 0.06
tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
emit = tree.nodes.new("ShaderNodeEmission")
tree.links.new(node.outputs["UV"], emit.inputs["Color"])
out = tree.nodes["Material Output"]
tree.links.new(emit.outputs[0], out.inputs["Surface"])
rig.plane.data.materials.clear()
rig.plane.data.materials.append(mat)
bpy.ops.wm.save_as_mainfile(filepath={blend!r})
"""


def _python_50():
    """A Python with bpy 5.0 (the project venv, which the matrix runs the 4.x venvs beside), or None."""
    for python in (os.path.join(ROOT, ".venv", "bin", "python"), os.environ.get("PARALLAX_BPY50_PYTHON", "")):
        if python and os.path.exists(python):
            probe = subprocess.run(
                [python, "-c", "import bpy; print(bpy.app.version[0])"], capture_output=True, text=True, timeout=120
            )
            if probe.returncode == 0 and probe.stdout.strip().splitlines()[-1:] == ["5"]:
                return python
    return None


@pytest.mark.smoke
@pytest.mark.skipif(ZONES, reason="checks what a Blender without shader repeat zones does with a 5.0 file")
def test_file_from_5_0_in_4_x(tmp_path):
    """A file saved by 5.0 with a zone group: 4.5 opens it and the add-on's load_post handler rebuilds
    the group unrolled, which renders the UVs 5.0 rendered; 4.2 cannot open a 5.0 file at all (5.0
    writes a new file header), which is why loop_for_target alone cannot make a file for 4.2."""
    python = _python_50()
    if python is None:
        pytest.skip("no bpy 5.0 Python to write the file (the project's .venv or PARALLAX_BPY50_PYTHON)")
    blend, npy = str(tmp_path / "zones.blend"), str(tmp_path / "uv50.npy")
    script = _WRITE_50.format(root=ROOT, tests=os.path.join(ROOT, "tests"), npy=npy, blend=blend)
    done = subprocess.run([python, "-c", textwrap.dedent(script)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    if bpy.app.version < (4, 5, 0):
        with pytest.raises(RuntimeError, match="not a blend file"):
            bpy.ops.wm.open_mainfile(filepath=blend, load_ui=False, use_scripts=False)
        return
    from parallax_addon import render
    from parallax_addon.ui import handlers

    bpy.ops.wm.open_mainfile(filepath=blend, load_ui=False, use_scripts=False)
    group = next(g for g in bpy.data.node_groups if spec_of(g) is not None)
    assert "GeometryNodeRepeatInput" in _tree_kinds(group)  # as saved
    px, _ = render.render_array(bpy.context.scene)
    shown = px[..., 3] > 0.5
    assert shown.mean() > 0.5 and np.abs(px[..., :2][shown]).max() == 0.0  # 4.5 runs no zone: UV (0, 0)
    handlers.upgrade_on_load()
    assert "GeometryNodeRepeatInput" not in _tree_kinds(group)
    assert api.group_spec(group).loop == "UNROLL"
    px, _ = render.render_array(bpy.context.scene)
    uv, cover = px[..., :2].reshape(-1, 2), px[..., 3].reshape(-1) > 0.5
    uv50 = np.load(npy)
    assert cover.mean() > 0.5
    err = npx.error_summary(npx.texel_error(uv[cover], uv50[cover], (RES, RES)))
    assert err["p99"] <= 0.01, err
    sys.stdout.flush()


@needs_zones
def test_library_for_a_4x_target(tmp_path):
    """library --target-blender 4.5 writes unrolled groups (what 4.5 runs; the rebuilt groups are in the
    report); a 4.2 target, or --loop ZONE with a 4.x target, is bad usage (exit 2) before any work."""
    from test_library import _build_inputs

    from parallax_addon.__main__ import main

    _build_inputs(tmp_path)
    lib = tmp_path / "lib"
    src = str(tmp_path / "a.blend")
    report = tmp_path / "r.json"
    assert (
        main(
            ["library", src, "--out", str(lib), "--preview", "none", "--target-blender", "4.5", "--report", str(report)]
        )
        == 0
    )
    import json

    entry = json.loads(report.read_text())["inputs"][0]
    assert sorted(entry["rebuilt_unrolled"]) == [
        "Parallax POM 16 Object (height)",
        "Parallax Secant 8 +3 (height)",
    ]
    with bpy.data.libraries.load(str(lib / "a.blend")) as (found, wanted):
        wanted.node_groups = list(found.node_groups)
    kinds = set()
    for group in wanted.node_groups:
        kinds |= _tree_kinds(group)
    assert "ShaderNodeGroup" in kinds and "GeometryNodeRepeatInput" not in kinds
    for bad in (["--target-blender", "4.2"], ["--target-blender", "4.5", "--loop", "ZONE"], ["--target-blender", "x"]):
        assert main(["library", src, "--out", str(tmp_path / "lib2"), "--preview", "none", *bad]) == 2
    assert not (tmp_path / "lib2").exists()


@needs_zones
def test_batch_for_a_4x_target(fresh, tmp_path):
    """batch --target-blender 4.5 saves its outputs with unrolled groups (listed in the report), the
    input untouched; a 4.2 target or --loop ZONE for 4.x is bad usage (exit 2) before any work."""
    import json

    import blendfiles

    from parallax_addon.__main__ import main

    blendfiles.scene_with_camera()
    height = blendfiles.height_image(tmp_path, "h", blendfiles.field(1))
    mat = blendfiles.with_unlinked_height("Zoned", height, scenes.plane("P"))
    node = api.apply(mat, height=height, method="pom", layers=32, loop="ZONE")
    zone_name = node.node_tree.name
    src = blendfiles.save(tmp_path / "zoned.blend")
    before = open(src, "rb").read()
    out = tmp_path / "out"
    for bad in (["--target-blender", "4.2"], ["--target-blender", "4.5", "--loop", "ZONE"]):
        assert main(["batch", src, "--out", str(out), *bad]) == 2
    assert not out.exists()
    assert main(["batch", src, "--out", str(out), "--target-blender", "4.5"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["files"][0]["rebuilt_unrolled"] == [zone_name.replace(" Zone", "")]
    assert open(src, "rb").read() == before
    bpy.ops.wm.open_mainfile(filepath=str(out / "zoned.blend"), load_ui=False, use_scripts=False)
    group = bpy.data.materials["Zoned"].node_tree.nodes[api.NODE_NAME].node_tree
    assert "GeometryNodeRepeatInput" not in _tree_kinds(group) and api.group_spec(group).loop == "UNROLL"
