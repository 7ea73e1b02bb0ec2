"""The batch command, run as a pipeline runs it: a subprocess over .blend files built here like users'
files. Checks statuses, the report, exit codes 0/1/2, untouched inputs, idempotence, shards, dry runs,
and that the outputs render with parallax in a process that cannot import the add-on.

What it checks (the manual's test page is generated from these docstrings):

The batch command as a subprocess over files built in the test (a Displacement material, an unlinked height
image, no height, a mesh without UV map, a linked material, an appended material whose image name collides
with the file's own): statuses and reasons, exit 0/1/2, inputs byte-identical, a second run over the outputs
adds no node group or node, shards cover every (file, frame) once and save every output once, dry run writes
no .blend and predicts, auto layers in place, outputs render identically in `python -I` without the add-on,
the Blender-binary script finds `bl_ext.<repo>.<id>` or the checkout. The shadow options: bad usage
(`--shadow-steps` without `--shadow`, `--light` with `OFF`, 0 or 49 steps, a negative softness, an unknown
mode) exits 2 with nothing written; on a file with two Suns the shadow follows the named one (not the
strongest), the report lists shadow, steps, softness 20 and the Sun and counts 6 more reads, a second run
skips, `--shadow OFF` takes the mix away; a file without that Sun, and one with no Sun at all, fail per
material with the fix (exit 1).
"""

import hashlib
import json
import os
import subprocess
import sys

import blendfiles
import bpy
import numpy as np
import pytest

from parallax_addon import api, render, scenes
from parallax_addon.tools import batch as batch_tool

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def batch(*args):
    """Run `python -m parallax_addon batch ARGS` from the repository root; (exit status, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "batch", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc.returncode, proc.stderr


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest(), os.path.getmtime(path)


def statuses(report, stem):
    entry = next(f for f in report["files"] if os.path.basename(f["input"]) == stem + ".blend")
    return {m["material"]: m["status"] for m in entry["materials"]}


def probe_material(name, height, obj):
    """Emission of the Texture Coordinate UV (rerouted through the parallax UV once applied), with an
    unlinked Non-Color height texture: the rendered colour is the UV the surface reads."""
    mat = blendfiles.material(name, obj)
    nt = mat.node_tree
    nt.nodes.clear()
    out, emit, coords = (
        nt.nodes.new(t) for t in ("ShaderNodeOutputMaterial", "ShaderNodeEmission", "ShaderNodeTexCoord")
    )
    nt.links.new(coords.outputs["UV"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    nt.nodes.new("ShaderNodeTexImage").image = height
    return mat


@pytest.fixture
def files(fresh, tmp_path):
    """a.blend: a probe (unlinked height), a Displacement material, one with no height;
    b.blend: a mesh without UV map; c.blend: a linked material. Heights are EXR files beside them."""
    src = tmp_path / "in"
    src.mkdir()
    paths = {}
    blendfiles.scene_with_camera()
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 3
    probe_material("Probe", blendfiles.height_image(src, "probe_h", blendfiles.field(1)), scenes.plane("Probe"))
    hidden = scenes.plane("Hidden", location=(0, 0, -5))
    blendfiles.with_displacement("Disp", blendfiles.height_image(src, "disp_h", blendfiles.field(2)), hidden)
    blendfiles.material("Glass", hidden)
    paths["a"] = blendfiles.save(src / "a.blend")

    blendfiles.scene_with_camera()
    blendfiles.with_unlinked_height(
        "NoUV", blendfiles.height_image(src, "b_h", blendfiles.field(3)), blendfiles.no_uv_mesh()
    )
    paths["b"] = blendfiles.save(src / "b.blend")

    scenes.reset()
    lib_obj = scenes.plane("LibPlane")
    blendfiles.with_unlinked_height("LibMat", blendfiles.height_image(src, "lib_h", blendfiles.field(4)), lib_obj)
    lib = blendfiles.save(src / "lib.blend")
    blendfiles.scene_with_camera()
    obj = scenes.plane()
    with bpy.data.libraries.load(lib, link=True) as (_, dst):
        dst.materials = ["LibMat"]
    obj.data.materials.append(dst.materials[0])
    paths["c"] = blendfiles.save(src / "c.blend")
    scenes.reset()
    return paths


@pytest.mark.smoke
def test_statuses_report_progress_and_untouched_inputs(files, tmp_path):
    broken = tmp_path / "in" / "broken.blend"
    broken.write_bytes(b"not a blend file")
    files = dict(files, broken=str(broken))
    before = {k: digest(p) for k, p in files.items()}
    out = tmp_path / "out"
    code, err = batch(files["broken"], files["a"], files["b"], files["c"], "--out", out, "--layers", "8")
    assert code == 1, "a failed material makes the exit status 1; the rest still ran"
    report = json.loads((out / "report.json").read_text())
    assert [os.path.basename(f["output"]) for f in report["files"]] == ["broken.blend", "a.blend", "b.blend", "c.blend"]
    assert report["ok"] is False and "cannot open" in report["files"][0]["error"]
    report["files"].pop(0)
    assert statuses(report, "a") == {"Disp": "applied", "Glass": "skipped", "Probe": "applied"}
    assert statuses(report, "b") == {"NoUV": "failed"}
    assert statuses(report, "c") == {"LibMat": "failed"}
    a, b, c = report["files"]
    disp = next(m for m in a["materials"] if m["material"] == "Disp")
    assert disp["height_found"] == "displacement" and disp["settings"]["units"] == "OBJECT"
    # 8 layers, 1 read, and 4 for the Normal output: the Displacement shaded the relief (Bump Only)
    assert disp["settings"]["layers"] == 8 and disp["reads"] == 13
    assert "no Displacement node" in next(m for m in a["materials"] if m["material"] == "Glass")["reason"]
    assert "no UV map" in b["materials"][0]["reason"]
    assert "linked from" in c["materials"][0]["reason"] and "make it local" in c["materials"][0]["reason"]
    assert all(f["saved"] for f in report["files"])
    assert "[2/4] a Disp applied" in err and "ETA" in err
    assert {k: digest(p) for k, p in files.items()} == before, "inputs are never modified"

    # the saved output has parallax; the linked material's library is untouched too
    bpy.ops.wm.open_mainfile(filepath=str(out / "a.blend"), load_ui=False, use_scripts=False)
    assert api.settings(bpy.data.materials["Probe"])["layers"] == 8
    assert api.settings(bpy.data.materials["Disp"])["units"] == "OBJECT"


def test_a_second_run_over_the_outputs_adds_nothing(files, tmp_path):
    code, _ = batch(files["a"], "--out", tmp_path / "one", "--layers", "8")
    assert code == 0
    code, err = batch(tmp_path / "one" / "a.blend", "--out", tmp_path / "two", "--layers", "8", "--quiet")
    assert code == 0 and err == ""
    report = json.loads((tmp_path / "two" / "report.json").read_text())
    assert set(statuses(report, "a").values()) == {"skipped"}

    def groups(path):
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
        return sorted(g.name for g in bpy.data.node_groups), sorted(
            n.name for m in bpy.data.materials for n in m.node_tree.nodes
        )

    assert groups(tmp_path / "one" / "a.blend") == groups(tmp_path / "two" / "a.blend")
    code, _ = batch(tmp_path / "one" / "a.blend", "--out", tmp_path / "three", "--layers", "12")
    report = json.loads((tmp_path / "three" / "report.json").read_text())
    assert code == 0 and statuses(report, "a") == {"Disp": "updated", "Glass": "skipped", "Probe": "updated"}


def test_options_given_win_over_the_displacement_node(files, tmp_path):
    code, _ = batch(files["a"], "--out", tmp_path / "out", "--scale", "0.2", "--materials", "Disp")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    disp = report["files"][0]["materials"][0]
    assert code == 0 and disp["status"] == "applied" and "scale as given" in disp["reason"]
    assert (disp["settings"]["scale"], disp["settings"]["units"]) == (0.2, "OBJECT")


def in_process(capsys, *args):
    """The batch command in this process (a usage error stops it before any work): (exit status, stderr)."""
    try:
        code = batch_tool.main([str(a) for a in args])
    except SystemExit as exit:  # argparse's own usage errors
        code = exit.code
    return code, capsys.readouterr().err


def test_bad_usage_exits_2_before_any_work(files, tmp_path, capsys):
    out = tmp_path / "out"
    assert in_process(capsys, files["a"], "--out", out, "--no-such-option")[0] == 2
    code, err = in_process(capsys, files["a"], tmp_path / "missing.blend", "--out", out)
    assert code == 2 and "does not exist" in err
    assert in_process(capsys, files["a"], "--out", out, "--layers", "0")[0] == 2
    assert in_process(capsys, files["a"], "--out", out, "--shard", "3/2")[0] == 2
    assert in_process(capsys, files["a"], "--out", out, "--layers", "8", "--max-layers", "16")[0] == 2
    assert in_process(capsys, files["a"], "--out", out, "--layers", "8", "--auto-layers", "0.5")[0] == 2
    assert in_process(capsys, files["a"], "--out", out, "--scale", "-1")[0] == 2
    code, err = in_process(capsys, files["a"], "--out", out, "--frames", "1..3")
    assert code == 2 and "--frames needs --render" in err
    assert batch(files["a"], "--out", out, "--no-such-option")[0] == 2, "the command line says the same"
    assert not out.exists(), "nothing written"
    assert batch(files["a"], "--out", out)[0] == 0
    stamp = digest(out / "a.blend")
    code, err = batch(files["a"], "--out", out)
    assert code == 2 and "--force" in err and digest(out / "a.blend") == stamp, "no silent overwrite"
    assert batch(files["a"], "--out", out, "--force", "--layers", "4")[0] == 0
    assert digest(out / "a.blend") != stamp


def test_shards_cover_every_file_and_frame_once(files, tmp_path):
    out = tmp_path / "out"
    inputs = [files["a"], files["b"], files["c"]]
    reports = []
    for k in (1, 2):
        batch(*inputs, "--out", out, "--shard", "{}/2".format(k), "--render", "--frames", "1..2", "--quiet")
        reports.append(json.loads((out / "report-{}-of-2.json".format(k)).read_text()))
    frames = sorted((f["input"], r["frame"]) for rep in reports for f in rep["files"] for r in f["renders"])
    assert frames == sorted((p, n) for p in inputs for n in (1, 2)), "each (file, frame) once"
    saved = sorted(f["input"] for rep in reports for f in rep["files"] if f["saved"])
    assert saved == sorted(inputs), "each output saved by exactly one shard"
    assert not any("error" in f for rep in reports for f in rep["files"])
    rendered = [r["path"] for rep in reports for f in rep["files"] for r in f["renders"] if "a.blend" in f["input"]]
    assert sorted(os.path.basename(p) for p in rendered) == ["0001.exr", "0002.exr"]
    assert all(os.path.isfile(p) for p in rendered)
    code, err = batch(files["a"], "--out", out, "--in-place", "--render", "--frames", "1..1")
    assert code == 2 and "0001.exr' exists" in err, "frames are not overwritten silently"
    # the scene's own frame range (1..3 in a.blend), and a file that cannot be opened fails alone
    broken = tmp_path / "broken.blend"
    broken.write_bytes(b"not a blend file")
    code, _ = batch(broken, files["a"], "--out", tmp_path / "range", "--render", "--quiet")
    report = json.loads((tmp_path / "range" / "report.json").read_text())
    assert code == 1 and "cannot open" in report["files"][0]["error"]
    assert [r["frame"] for r in report["files"][1]["renders"]] == [1, 2, 3]


def test_dry_run_writes_no_blend_and_predicts(files, tmp_path):
    out = tmp_path / "out"
    code, _ = batch(files["a"], "--out", out, "--layers", "16", "--dry-run")
    assert code == 0
    assert sorted(os.listdir(out)) == ["report.json"]
    report = json.loads((out / "report.json").read_text())
    probe = next(m for m in report["files"][0]["materials"] if m["material"] == "Probe")
    assert report["dry_run"] and probe["status"] == "applied" and probe["reads"] == 17
    assert probe["predicted"]["points"] > 100 and 0 <= probe["predicted"]["p95"] < 1.0
    disp = next(m for m in report["files"][0]["materials"] if m["material"] == "Disp")
    assert disp["predicted"] == {"reason": "no camera sees the material"}
    # --height settles materials detection finds nothing in; --materials picks by name
    code, err = batch(files["a"], "--out", out, "--dry-run", "--height", "disp_h")
    assert code == 2 and "report.json' exists" in err, "the report is not overwritten silently either"
    args = ("--dry-run", "--height", "disp_h", "--materials", "[GP]*", "--force")
    code, _ = batch(files["a"], "--out", out, *args)
    report = json.loads((out / "report.json").read_text())
    glass = report["files"][0]["materials"][0]
    assert statuses(report, "a") == {"Glass": "applied", "Probe": "applied"}
    assert glass["height_found"] == "fallback" and glass["settings"]["height"] == "disp_h"


def test_auto_layers_and_in_place(files, tmp_path):
    out = tmp_path / "out"
    code, _ = batch(files["a"], "--out", out, "--auto-layers", "0.5", "--method", "pom", "--in-place")
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    probe = next(m for m in report["files"][0]["materials"] if m["material"] == "Probe")
    assert report["files"][0]["output"] == files["a"] and "auto layers" in probe["reason"]
    layers = probe["settings"]["layers"]
    assert 1 <= layers < 32
    code, _ = batch(files["a"], "--out", out, "--auto-layers", "0.5", "--method", "pom", "--in-place", "--force")
    report = json.loads((out / "report.json").read_text())
    assert statuses(report, "a")["Probe"] == "skipped", "the same budget gives the same layers"


ISOLATED = """
import importlib.util, sys
import bpy
assert importlib.util.find_spec("parallax_addon") is None and importlib.util.find_spec("node_groups") is None
bpy.ops.wm.open_mainfile(filepath=sys.argv[1], load_ui=False, use_scripts=False)
bpy.context.scene.render.filepath = sys.argv[2]
bpy.ops.render.render(write_still=True)
"""


@pytest.mark.smoke
def test_outputs_render_with_parallax_without_the_add_on(files, tmp_path):
    out = tmp_path / "out"
    assert batch(files["a"], "--out", out, "--layers", "16", "--scale", "0.1")[0] == 0
    # -I: isolated mode, no PYTHONPATH, no user site, and cwd (elsewhere anyway) not on sys.path
    shot = tmp_path / "isolated.exr"
    proc = subprocess.run(
        [sys.executable, "-I", "-c", ISOLATED, str(out / "a.blend"), str(shot)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    isolated = render.read_exr(str(shot))

    bpy.ops.wm.open_mainfile(filepath=str(out / "a.blend"), load_ui=False, use_scripts=False)
    here, _ = render.render_array(bpy.context.scene)
    bpy.ops.wm.open_mainfile(filepath=files["a"], load_ui=False, use_scripts=False)
    flat, _ = render.render_array(bpy.context.scene)

    covered = flat[..., 3] > 0.5
    assert covered.mean() > 0.2
    assert np.abs(isolated - here)[covered].max() < 1e-6, "identical without the add-on"
    shift = np.linalg.norm((isolated - flat)[..., :2][covered], axis=-1)
    assert np.median(shift) > 1e-3, "the saved output renders with parallax, not the flat UV"


WRAPPER = """
import runpy, sys
sys.path.insert(0, sys.argv[1])  # what Blender does for its extension repositories: bl_ext is importable
script = sys.argv[2]
sys.argv = ["blender", "-b", "-P", script, "--", *sys.argv[3:]]
try:
    runpy.run_path(script, run_name="__main__")
except SystemExit as done:
    used = sorted(m for m in sys.modules if m.endswith("tools.batch"))
    print("USED", used, "CHECKOUT", "parallax_addon" in sys.modules)
    sys.exit(done.code)
"""


@pytest.mark.parametrize("installed", [True, False])
def test_blender_binary_script_finds_its_package(files, tmp_path, installed):
    """tools/batch_script.py (`blender -b -P ... -- ARGS`) imports the add-on as bl_ext.<repo>.<id> when it
    belongs to an installed extension, and from the checkout otherwise."""
    import shutil

    if installed:
        root = tmp_path / "ext"
        ext = root / "bl_ext" / "user_default" / "parallax_mapping"
        for package in ("parallax_addon", "node_groups"):
            shutil.copytree(os.path.join(ROOT, package), ext / package, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy(os.path.join(ROOT, "__init__.py"), ext / "__init__.py")
        for folder in (root / "bl_ext", root / "bl_ext" / "user_default"):
            (folder / "__init__.py").write_text("")
        script = ext / "parallax_addon" / "tools" / "batch_script.py"
    else:
        root, script = tmp_path, os.path.join(ROOT, "parallax_addon", "tools", "batch_script.py")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-I", "-c", WRAPPER, str(root), str(script), files["a"], "--out", str(out), "--quiet"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    if installed:
        assert "USED ['bl_ext.user_default.parallax_mapping.parallax_addon.tools.batch'] CHECKOUT False" in proc.stdout
    else:
        assert "USED ['parallax_addon.tools.batch'] CHECKOUT True" in proc.stdout
    assert statuses(json.loads((out / "report.json").read_text()), "a")["Probe"] == "applied"


def test_appended_material_with_a_colliding_image_name(fresh, tmp_path):
    """A file whose own image 'h' collides with the image of a material appended from a library that
    already has parallax: each keeps sampling its own image, in the saved output too."""
    (tmp_path / "lib").mkdir()
    scenes.reset()
    lib_image = blendfiles.height_image(tmp_path / "lib", "h", blendfiles.field(5))
    lib_mat = blendfiles.with_unlinked_height("Appended", lib_image, scenes.plane("LibPlane"))
    api.apply(lib_mat, height=lib_image, layers=8)
    lib = blendfiles.save(tmp_path / "lib" / "lib.blend")
    blendfiles.scene_with_camera()
    obj = scenes.plane()
    blendfiles.with_unlinked_height("Mine", blendfiles.height_image(tmp_path, "h", blendfiles.field(6)), obj)
    with bpy.data.libraries.load(lib, link=False) as (_, dst):
        dst.materials = ["Appended"]
    obj.data.materials.append(dst.materials[0])
    path = blendfiles.save(tmp_path / "d.blend")

    code, _ = batch(path, "--out", tmp_path / "out", "--layers", "8")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert code == 0 and statuses(report, "d") == {"Appended": "skipped", "Mine": "applied"}
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "out" / "d.blend"), load_ui=False, use_scripts=False)

    def sampled(name):
        group = api.parallax_node(bpy.data.materials[name]).node_tree
        sampler = next(
            n.node_tree for n in group.nodes if n.bl_idname == "ShaderNodeGroup" and "Height" in n.node_tree.name
        )
        return {
            os.path.normpath(bpy.path.abspath(n.image.filepath))
            for n in sampler.nodes
            if n.bl_idname == "ShaderNodeTexImage"
        }

    assert sampled("Mine") == {str(tmp_path / "h.exr")}
    assert sampled("Appended") == {str(tmp_path / "lib" / "h.exr")}


def test_optimize_after_applying(files, tmp_path):
    out = tmp_path / "out"
    code, err = batch(files["a"], "--out", out, "--method", "pom", "--layers", "128", "--optimize", "0.5")
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    probe = next(r for r in report["files"][0]["optimize"] if r["material"] == "Probe")
    assert probe["changed"] and probe["p95"] <= 0.5 and probe["reads_after"] < probe["reads_before"] == 129
    bpy.ops.wm.open_mainfile(filepath=str(out / "a.blend"), load_ui=False, use_scripts=False)
    got = api.settings(bpy.data.materials["Probe"])
    assert (got["method"], got["layers"]) == (probe["after"]["method"], probe["after"]["layers"])
    code, err = batch(files["a"], "--out", out, "--optimize", "0", "--force")
    assert code == 2 and "--optimize" in err


def test_shadow_options(fresh, tmp_path, capsys):
    """--shadow / --shadow-steps / --shadow-softness / --light: bad usage exits 2 before any work; a file
    with Suns gets the shadow on the named one (in the report, idempotent, OFF takes it away); a file
    with no Sun fails per material with the fix, the rest still runs (exit 1)."""
    src = tmp_path / "in"
    src.mkdir()
    blendfiles.scene_with_camera()
    blendfiles.with_unlinked_height("Lit", blendfiles.height_image(src, "lit_h", blendfiles.field(5)), scenes.plane())
    key = scenes.sun(elevation=25, azimuth=200, energy=1.0)
    key.name = "KeySun"
    scenes.sun(elevation=60, azimuth=0, energy=5.0)  # the strongest: --light must win over it
    sunny = blendfiles.save(src / "sunny.blend")
    blendfiles.scene_with_camera()
    blendfiles.with_unlinked_height("Dark", blendfiles.height_image(src, "dark_h", blendfiles.field(6)), scenes.plane())
    dark = blendfiles.save(src / "dark.blend")
    out = tmp_path / "out"
    for bad, says in (
        (["--shadow-steps", "8"], "needs --shadow HARD or SOFT"),
        (["--shadow", "OFF", "--light", "KeySun"], "not OFF"),
        (["--shadow", "HARD", "--shadow-steps", "0"], "shadow_steps"),
        (["--shadow", "HARD", "--shadow-steps", "49"], "shadow_steps"),
        (["--shadow", "SOFT", "--shadow-softness", "-1"], "negative"),
    ):
        code = batch_tool.main([sunny, "--out", str(out), *bad])  # in this process: it stops before any work
        err = capsys.readouterr().err
        assert code == 2 and says in err, (bad, err)
    assert batch(sunny, "--out", out, "--shadow", "DIM")[0] == 2
    assert not out.exists(), "nothing written"

    options = ("--shadow", "SOFT", "--shadow-steps", "6", "--light", "KeySun", "--layers", "8")
    code, err = batch(sunny, dark, "--out", out, *options)
    assert code == 1, err
    report = json.loads((out / "report.json").read_text())
    assert report["settings"]["shadow"] == "SOFT" and report["settings"]["light"] == "KeySun"
    lit = report["files"][0]["materials"][0]
    assert lit["status"] == "applied", lit
    assert {k: lit["settings"][k] for k in ("shadow", "shadow_steps", "shadow_softness", "light")} == {
        "shadow": "SOFT",
        "shadow_steps": 6,
        "shadow_softness": 20.0,
        "light": "KeySun",
    }
    assert lit["reads"] == 9 + 6, "the shadow's reads are counted"
    failed = report["files"][1]["materials"][0]
    assert failed["status"] == "failed" and "--light 'KeySun': this file has no object" in failed["reason"]
    code, err = batch(dark, "--out", tmp_path / "strongest", "--shadow", "HARD")
    report = json.loads((tmp_path / "strongest" / "report.json").read_text())
    reason = report["files"][0]["materials"][0]["reason"]
    assert code == 1 and "shadow needs a Sun lamp" in reason and "add a Sun" in reason

    bpy.ops.wm.open_mainfile(filepath=str(out / "sunny.blend"), load_ui=False, use_scripts=False)
    node = api.parallax_node(bpy.data.materials["Lit"])
    toward = bpy.data.objects["KeySun"].matrix_world.to_3x3().col[2]
    assert np.allclose(node.inputs["Light"].default_value, toward, atol=1e-6), "the named Sun, not the strongest"
    again = tmp_path / "again"
    code, _ = batch(out / "sunny.blend", "--out", again, *options)
    assert code == 0 and statuses(json.loads((again / "report.json").read_text()), "sunny") == {"Lit": "skipped"}
    code, _ = batch(out / "sunny.blend", "--out", tmp_path / "off", "--shadow", "OFF")
    report = json.loads((tmp_path / "off" / "report.json").read_text())
    assert code == 0 and statuses(report, "sunny") == {"Lit": "updated"}
    assert "shadow" not in report["files"][0]["materials"][0]["settings"]
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "off" / "sunny.blend"), load_ui=False, use_scripts=False)
    assert api.settings(bpy.data.materials["Lit"])["shadow"] is None
    assert "Parallax Shadow" not in bpy.data.materials["Lit"].node_tree.nodes


def test_max_mip_method(fresh, tmp_path):
    """--method maxmip: a power-of-two height is applied (its atlas baked and packed into the output);
    a 48 px one fails with the reason and the fix, the rest still runs (exit 1)."""
    src = tmp_path / "in"
    src.mkdir()
    blendfiles.scene_with_camera()
    blendfiles.with_unlinked_height("Pow2", blendfiles.height_image(src, "p2_h", blendfiles.field(7)), scenes.plane())
    good = blendfiles.save(src / "good.blend")
    blendfiles.scene_with_camera()
    odd = blendfiles.height_image(src, "odd_h", blendfiles.field(8, res=48))
    blendfiles.with_unlinked_height("Odd", odd, scenes.plane())
    bad = blendfiles.save(src / "odd.blend")
    out = tmp_path / "out"
    code, err = batch(good, bad, "--out", out, "--method", "maxmip", "--layers", "16")
    assert code == 1, err
    report = json.loads((out / "report.json").read_text())
    applied = report["files"][0]["materials"][0]
    assert applied["status"] == "applied", applied
    assert (applied["settings"]["method"], applied["settings"]["layers"]) == ("maxmip", 16)
    assert applied["reads"] == 16 + 8, "the traversal's reads and its tail's"
    failed = report["files"][1]["materials"][0]
    assert failed["status"] == "failed" and "power-of-two height image" in failed["reason"], failed
    assert "48 px" in failed["reason"] and "Resize" in failed["reason"]
    scenes.reset()
    bpy.ops.wm.open_mainfile(filepath=str(out / "good.blend"), load_ui=False, use_scripts=False)
    atlases = [i for i in bpy.data.images if i.get(api.pyramids.OF_PROP)]
    assert len(atlases) == 1 and atlases[0].packed_file is not None, "the atlas travels with the file"
