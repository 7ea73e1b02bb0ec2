"""Material-library export: the library a user gets from .blend files built here, checked in a process
that cannot import the add-on, re-export stability, and the settings JSON round trip (apply_spec).

What it checks (the manual's test page is generated from these docstrings):

A library exported by the command from files built in the test (two inputs with a colliding material name and
image name) and loaded with `assets_only=True` in a `python -I` process where `import parallax_addon` fails:
every material is an asset with a known catalog UUID, tags, a description, a 128 px preview with pixels,
packed images, and its group is an asset; appended into a file with its own `height` and `albedo` images, it
renders the same UVs as the source file (64 px exact readback, within 1e-6, and parallax moved them). Re-
export: same catalogs and UUIDs, no `.001` names; a changed library file is kept with exit status 2 and a
message naming `--force`, which then overwrites it. Parallax options apply parallax before export and the
input is not saved. `api.apply_spec` on a fresh material from the JSON gives the same `settings()` and bit-
identical rendered UVs (secant adaptive with clip edges and channel L, POM in Object units with a depth map,
plain parallax). The UV density of a scaled and of a stretched plane. The plane preview of a parallax material
differs from the same material without parallax (mean 0.079 per channel) and leaves no scene behind; the
exported `.tres` files parse with `godot-parser` and the JSON's glTF fragment passes the Khronos validator.

The exported JSON carries the shadow on the named Sun, a file without it fails alone, `--shadow-steps` alone
exits 2.
"""

import json
import os
import subprocess
import sys

import bpy
import engine_checks
import harness
import numpy as np
import pytest

from parallax_addon import api, render, scenes
from parallax_addon.__main__ import main
from parallax_addon.tools import catalogs, library_export, previews, surface

RES = 64


def _scene():
    """The probe scene both the sources and the 'other' file share: a 2 m plane, a camera at 35 degrees."""
    scene = scenes.reset()
    render.configure(scene, resolution=(RES, RES))
    scene.render.film_transparent = True
    plane = scenes.plane(size=2.0)
    scenes.camera(elevation=35.0, azimuth=20.0, distance=2.5)
    return scene, plane


def _material(name, height, albedo):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    colour = nt.nodes.new("ShaderNodeTexImage")
    colour.image = albedo
    nt.links.new(colour.outputs["Color"], bsdf.inputs["Base Color"])
    bump = nt.nodes.new("ShaderNodeTexImage")
    bump.image = height
    return mat


def _albedo(name, seed):
    rng = np.random.default_rng(seed)
    image = bpy.data.images.new(name, 16, 16)
    image.pixels.foreach_set(rng.random(16 * 16 * 4).astype(np.float32))
    image.pack()
    return image


def _build_inputs(tmp_path):
    """a.blend: Bricks (POM 16, Object units, 4 cm) and Tiles (secant, UV units); b.blend: another
    Bricks and another image 'height' (both names collide with a.blend's); other.blend: the same scene
    with images of the library's names and different pixels, for the append check."""
    _scene()
    plane = bpy.data.objects["Plane"]
    height = scenes.float_image("height", harness.smooth_field(64))
    bricks = _material("Bricks", height, _albedo("albedo", 1))
    api.apply(bricks, height=height, method="pom", layers=16, units="OBJECT", scale=0.04)
    tiles = _material("Tiles", height, _albedo("tiles albedo", 2))
    api.apply(tiles, height=height, method="secant", layers=8, scale=0.06, reference=0.25)
    plane.data.materials.append(bricks)
    other = bpy.data.objects.new("Other", plane.data.copy())  # Tiles needs a user to be saved
    other.data.materials[0] = tiles
    other.location = (10, 0, 0)
    bpy.context.scene.collection.objects.link(other)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))

    _scene()
    height_b = scenes.float_image("height", harness.steep_field(64))
    bricks_b = _material("Bricks", height_b, _albedo("albedo", 3))
    api.apply(bricks_b, height=height_b, method="relief", layers=8, scale=0.05)
    bpy.data.objects["Plane"].data.materials.append(bricks_b)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "b.blend"))

    _scene()
    for name in ("height", "albedo"):
        _albedo(name, 9).use_fake_user = True
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "other.blend"))


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("library")
    _build_inputs(tmp)
    out = tmp / "lib"
    code = main(
        ["library", str(tmp / "a.blend"), str(tmp / "b.blend"), "--out", str(out), "--report", str(tmp / "r.json")]
    )
    report = json.loads((tmp / "r.json").read_text())
    return tmp, out, code, report


def _uv_probe_render(blend_material):
    """Render the probe scene with `blend_material` emitting its Parallax UV; (H, W, 4) floats."""
    probe = scenes.uv_probe(blend_material)
    bpy.data.objects["Plane"].data.materials.clear()
    bpy.data.objects["Plane"].data.materials.append(probe)
    px, _ = render.render_array(bpy.context.scene)
    return px


# Runs under `python -I` (no repository, no PYTHONPATH, no cwd on sys.path): the add-on cannot be imported.
_ISOLATED = r"""
import json, os, sys
try:
    import parallax_addon
    importable = True
except ImportError:
    importable = False
import bpy
import numpy as np

lib, other, exr, cats = sys.argv[1:5]
out = {"importable": importable}
bpy.ops.wm.open_mainfile(filepath=other, load_ui=False, use_scripts=False)
with bpy.data.libraries.load(lib, assets_only=True) as (src, dst):
    out["asset_materials"] = list(src.materials)
    out["asset_groups"] = list(src.node_groups)
    out["asset_images"] = list(src.images)
    dst.materials = list(src.materials)
mats = {}
for mat in dst.materials:
    a = mat.asset_data
    px = np.empty(len(mat.preview.image_pixels_float) if mat.preview else 0, np.float32)
    if mat.preview:
        mat.preview.image_pixels_float.foreach_get(px)
    node = mat.node_tree.nodes["Parallax"]
    group = node.node_tree
    images = [n.image for t in (mat.node_tree, group) for n in t.nodes if n.bl_idname == "ShaderNodeTexImage"]
    inner = [n.node_tree for n in group.nodes if n.bl_idname == "ShaderNodeGroup"]
    while inner:
        t = inner.pop()
        images += [n.image for n in t.nodes if n.bl_idname == "ShaderNodeTexImage"]
        inner += [n.node_tree for n in t.nodes if n.bl_idname == "ShaderNodeGroup"]
    mats[mat.name] = {
        "asset": a is not None,
        "catalog_id": a.catalog_id if a else None,
        "tags": [t.name for t in a.tags] if a else [],
        "description": a.description if a else "",
        "preview_size": list(mat.preview.image_size) if mat.preview else [],
        "preview_max": float(px.max()) if px.size else 0.0,
        "images": [[i.name, i.packed_file is not None] for i in images if i is not None],
        "image_files": [[i.filepath, len(i.pixels) > 0] for i in images if i is not None],  # pixels loads it
        "group": group.name,
        "group_is_asset": group.asset_data is not None,
    }
out["materials"] = mats
out["own_images"] = sorted(i.name for i in bpy.data.images)
scene = bpy.context.scene
mat = bpy.data.materials[sys.argv[5]]
probe = mat.copy()
nt = probe.node_tree
outnode = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
emit = nt.nodes.new("ShaderNodeEmission")
nt.links.new(nt.nodes["Parallax"].outputs["UV"], emit.inputs["Color"])
nt.links.new(emit.outputs[0], outnode.inputs["Surface"])
plane = bpy.data.objects["Plane"]
plane.data.materials.clear()
plane.data.materials.append(probe)
scene.render.filepath = exr
bpy.ops.render.render(write_still=True)
print("RESULT " + json.dumps(out))
"""


def _isolated(tmp, lib_file, material):
    """Load `lib_file` in a `python -I` process into other.blend and render `material`'s UV probe there."""
    script = tmp / "isolated.py"
    script.write_text(_ISOLATED)
    exr = tmp / "isolated.exr"
    cats = tmp / "lib" / catalogs.CATS_FILE
    run = subprocess.run(
        [sys.executable, "-I", str(script), str(lib_file), str(tmp / "other.blend"), str(exr), str(cats), material],
        cwd=str(tmp),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    line = next(x for x in run.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :]), render.read_exr(str(exr))


def test_library_layout_and_report(library):
    tmp, out, code, report = library
    assert code == 0, report
    assert sorted(os.listdir(out)) == sorted(
        ["a.blend", "b.blend", catalogs.CATS_FILE, library_export.MANIFEST, "engines", "previews", "textures"]
    )
    # the colliding material and image names are reported, the second Bricks renamed
    kinds = {(c["kind"], c["name"]): c for c in report["collisions"]}
    assert kinds[("material", "Bricks")]["renamed_to"] == "Bricks (b)"
    assert ("image", "height") in kinds and ("image", "albedo") in kinds
    assets = {m["asset"] for entry in report["inputs"] for m in entry["materials"]}
    assert assets == {"Bricks", "Tiles", "Bricks (b)"}
    for name in ("a/Bricks", "a/Tiles", "b/Bricks_b"):
        assert (out / "engines" / f"{name}.json").is_file() and (out / "engines" / f"{name}.tres").is_file()
        assert (out / "previews" / f"{name}.png").is_file()
    tres = (out / "engines" / "a" / "Bricks.tres").read_text()
    assert 'path="../../textures/a/height.exr"' in tres  # relative to the .tres
    for name in ("a/Bricks", "a/Tiles", "b/Bricks_b"):  # Godot resources, Height-group properties only
        _, texture = engine_checks.check_tres((out / "engines" / f"{name}.tres").read_text())
        assert (out / "engines" / name).parent.joinpath(texture).resolve().is_file()
    assert (out / "textures" / "a" / "height.exr").is_file() and (out / "textures" / "b" / "height.exr").is_file()
    entries = catalogs.read(str(out))
    assert {p for p, _ in entries.values()} == {"Parallax", "Parallax/a", "Parallax/b"}


def test_library_gltf_fragment_validates(library, tmp_path):
    """The glTF fragment in an exported JSON, written beside it: valid for the Khronos validator (its EXR
    image only warned about, and listed). A test of its own: without node only this part skips."""
    _, out, code, _ = library
    assert code == 0
    gltf = json.loads((out / "engines" / "a" / "Bricks.json").read_text())["engines"]["gltf"]
    assert gltf["document"]["materials"][0]["name"] == "Bricks"
    assert any("height map is EXR" in c for c in gltf["cannot_express"])
    where = out / "engines" / "a" / "Bricks.gltf"
    try:
        report = engine_checks.gltf_report(gltf["document"], where)
    finally:
        where.unlink(missing_ok=True)  # the other tests list the library's files
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]


@pytest.mark.smoke
def test_library_loads_without_the_addon_and_renders_equal(library, tmp_path):
    tmp, out, code, _ = library
    assert code == 0
    result, isolated_px = _isolated(tmp, out / "a.blend", "Bricks")
    assert result["importable"] is False
    assert sorted(result["asset_materials"]) == ["Bricks", "Tiles"]
    zone = " Zone" if api.default_loop() == "ZONE" else ""  # the default loop is in the group's name
    assert sorted(result["asset_groups"]) == [
        "Parallax POM 16 Object{} (height)".format(zone),
        "Parallax Secant 8 +3{} (height)".format(zone),
    ]
    known = {u for u in catalogs.read(str(out))}
    for name, m in result["materials"].items():
        assert m["asset"] and m["catalog_id"] == catalogs.catalog_uuid("Parallax/a"), name
        assert m["catalog_id"] in known
        assert m["preview_size"] == [128, 128] and m["preview_max"] > 0.05, name
        assert m["group_is_asset"], name
        assert m["images"] and all(packed for _, packed in m["images"]), m["images"]
        assert m["description"]
    assert result["materials"]["Bricks"]["tags"] == ["pom", "layers 16", "OBJECT", "depth 4 cm"]
    assert result["materials"]["Tiles"]["tags"][:3] == ["secant", "layers 8", "UV"]
    # appended into a file with its own 'height' and 'albedo': the library's come in renamed
    assert {"height", "albedo", "height.001", "albedo.001"} <= set(result["own_images"])
    assert ["height.001", True] in result["materials"]["Bricks"]["images"]

    bpy.ops.wm.open_mainfile(filepath=str(tmp / "a.blend"), load_ui=False, use_scripts=False)
    source_px = _uv_probe_render(bpy.data.materials["Bricks"])
    cover = source_px[..., 3] > 0.5
    assert cover.mean() > 0.5
    assert np.array_equal(isolated_px[..., 3] > 0.5, cover)
    assert np.abs(isolated_px[cover, :2] - source_px[cover, :2]).max() <= 1e-6
    # and parallax really moved the UVs (the probe is not the plain UV)
    plain = bpy.data.materials["Bricks"].copy()
    api.remove(plain)
    moved = np.abs(_uv_probe_plain(plain)[cover, :2] - source_px[cover, :2]).max()
    assert moved > 0.005


def test_unpacked_library_links_its_images_relative(library):
    """--no-pack: the images sit under textures/ beside the library, linked relative to it, and the
    appended material still renders the source's UVs."""
    tmp, _out, _code, _ = library
    lib = tmp / "lib_nopack"
    args = ["library", str(tmp / "a.blend"), "--out", str(lib), "--no-pack", "--preview", "none"]
    assert main([*args, "--catalog", "Materials/Walls"]) == 0
    assert {p for p, _ in catalogs.read(str(lib)).values()} == {"Materials", "Materials/Walls"}
    assert json.loads((lib / "engines" / "a" / "Bricks.json").read_text())["asset"]["catalog"] == "Materials/Walls"
    assert sorted(os.listdir(lib / "textures" / "a")) == ["albedo.png", "height.exr", "tiles_albedo.png"]
    with bpy.data.libraries.load(str(lib / "a.blend")) as (src, dst):
        dst.images = list(src.images)
    # stored relative to the library (appending remaps them to this file; they still point there)
    paths = sorted(os.path.normpath(bpy.path.abspath(i.filepath)) for i in dst.images)
    assert paths == [str(lib / "textures" / "a" / n) for n in ("albedo.png", "height.exr", "tiles_albedo.png")]
    assert all(i.filepath.startswith("//") for i in dst.images)
    assert all(i.packed_file is None for i in dst.images)
    result, isolated_px = _isolated(tmp, lib / "a.blend", "Bricks")
    assert result["importable"] is False
    assert result["materials"]["Bricks"]["catalog_id"] == catalogs.catalog_uuid("Materials/Walls")
    files = result["materials"]["Bricks"]["image_files"]
    assert files and all(ok for _, ok in files), files  # found and loaded from textures/
    assert not any(packed for _, packed in result["materials"]["Bricks"]["images"])
    bpy.ops.wm.open_mainfile(filepath=str(tmp / "a.blend"), load_ui=False, use_scripts=False)
    source_px = _uv_probe_render(bpy.data.materials["Bricks"])
    cover = source_px[..., 3] > 0.5
    assert np.abs(isolated_px[cover, :2] - source_px[cover, :2]).max() <= 1e-6


def test_engine_files_and_earlier_libraries_are_respected(library, capsys):
    """A changed engine JSON is kept (that input fails, exit status 1); a later export of other inputs
    into the same folder does not reuse the asset names an earlier library file holds."""
    tmp, out, code, _ = library
    assert code == 0
    changed = out / "engines" / "a" / "Tiles.json"
    changed.write_text("{}\n")
    capsys.readouterr()
    assert main(["library", str(tmp / "a.blend"), "--out", str(out), "--preview", "none"]) == 1
    assert "engines/a/Tiles.json" in capsys.readouterr().err
    assert changed.read_text() == "{}\n"
    assert main(["library", str(tmp / "a.blend"), "--out", str(out), "--force", "--preview", "none"]) == 0
    assert json.loads(changed.read_text())["parallax"]["method"] == "secant"
    # b.blend alone, into the folder that holds a.blend's library: its Bricks is still renamed
    capsys.readouterr()
    assert main(["library", str(tmp / "b.blend"), "--out", str(out), "--force", "--preview", "none"]) == 0
    text = capsys.readouterr().out
    report = json.loads(text[text.index("{") :])
    assert [m["asset"] for m in report["inputs"][0]["materials"]] == ["Bricks (b)"]
    assert report["collisions"][0]["renamed_to"] == "Bricks (b)"


def _uv_probe_plain(material):
    nt = material.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    bpy.data.objects["Plane"].data.materials.clear()
    bpy.data.objects["Plane"].data.materials.append(material)
    return render.render_array(bpy.context.scene)[0]


def test_reexport_is_stable_and_refuses_changed_files(library, capsys):
    tmp, out, code, report = library
    assert code == 0
    cats_before = catalogs.read(str(out))
    args = ["library", str(tmp / "a.blend"), str(tmp / "b.blend"), "--out", str(out)]
    assert main(args) == 0
    assert catalogs.read(str(out)) == cats_before  # same catalogs, same UUIDs
    for lib in ("a.blend", "b.blend"):
        with bpy.data.libraries.load(str(out / lib)) as (src, _dst):
            names = list(src.materials) + list(src.images) + list(src.node_groups)
        assert names and not [n for n in names if n[-4:-3] == "." and n[-3:].isdigit()], names
    # a library file changed since (e.g. edited in Blender) is kept, with a message and exit status 2
    changed = out / "b.blend"
    changed.write_bytes(changed.read_bytes() + b"\0")
    kept = changed.read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "b.blend" in err and "--force" in err
    assert changed.read_bytes() == kept
    assert main([*args, "--force", "--preview", "none"]) == 0
    assert changed.read_bytes() != kept


def test_library_options_apply_parallax_first(tmp_path):
    """As a user runs it (python -m): --method/--layers as in batch give a material without parallax
    its parallax first (height found by the rule); stdout is the JSON report alone, progress on stderr."""
    _scene()
    height = scenes.float_image("relief", harness.smooth_field(32))
    mat = _material("Plain", height, _albedo("albedo", 4))
    bpy.data.objects["Plane"].data.materials.append(mat)
    src = tmp_path / "plain.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    before = src.read_bytes()
    lib = tmp_path / "lib"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    run = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "library", str(src), "--out", str(lib), "--method", "steep",
         "--layers", "4"],
        cwd=root, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout)  # nothing else on stdout: Cycles' progress went to stderr
    assert "library: [1/1]" in run.stderr
    assert report["inputs"][0]["applied"][0]["status"] == "applied"
    spec = json.loads((lib / "engines" / "plain" / "Plain.json").read_text())["parallax"]
    assert (spec["method"], spec["layers"], spec["height"]["image"]) == ("steep", 4, "relief")
    assert src.read_bytes() == before  # the input is never saved
    assert (lib / "previews" / "plain" / "Plain.png").is_file()
    assert main(["library", str(tmp_path / "missing.blend"), "--out", str(lib)]) == 2
    assert main(["library", str(src), "--out", str(lib), "--preview-size", "64"]) == 2
    assert main(["library", str(src), "--out", str(lib), "--auto-layers", "0.5"]) == 2


def test_library_shadow_options(tmp_path, capsys):
    """--shadow / --shadow-steps / --light as in batch: the exported settings carry the shadow on the
    named Sun; a file without that Sun fails alone (exit 1); --shadow-steps without --shadow is bad
    usage (exit 2, nothing written)."""
    _scene()
    sun = scenes.sun(elevation=25, azimuth=200)
    sun.name = "Key"
    height = scenes.float_image("relief", harness.smooth_field(32))
    bpy.data.objects["Plane"].data.materials.append(_material("Lit", height, _albedo("albedo", 5)))
    lit = tmp_path / "lit.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(lit))
    bpy.data.objects.remove(sun)
    dark = tmp_path / "dark.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(dark))
    lib = tmp_path / "lib"
    assert main(["library", str(lit), "--out", str(lib), "--shadow-steps", "6"]) == 2
    assert "needs --shadow HARD or SOFT" in capsys.readouterr().err and not lib.exists()
    shadow = ["--shadow", "HARD", "--shadow-steps", "6", "--light", "Key", "--preview", "none"]
    assert main(["library", str(lit), str(dark), "--out", str(lib), *shadow]) == 1
    report = json.loads(capsys.readouterr().out)
    assert "error" not in report["inputs"][0] and "--light 'Key'" in report["inputs"][1]["error"]
    spec = json.loads((lib / "engines" / "lit" / "Lit.json").read_text())["parallax"]
    assert (spec["shadow"], spec["shadow_steps"], spec["light"]) == ("HARD", 6, "Key")


def test_uv_density_measured_from_the_mesh(fresh):
    plane = scenes.plane(size=2.0, scale=(3, 3, 3))  # 6 m across, UVs 0..1
    mat = bpy.data.materials.new("M")
    plane.data.materials.append(mat)
    d = surface.measure(mat, texture_width=256)
    assert d["uv_per_metre"] == pytest.approx(1 / 6)
    assert d["texels_per_metre"] == pytest.approx(256 / 6)
    assert d["object_scale"] == pytest.approx(3.0)
    assert d["metres_per_u"] == pytest.approx(6.0) and d["metres_per_v"] == pytest.approx(6.0)
    # HDRP's primitive size: the mesh's own 2 m per UV unit, before the object's scale
    assert (d["object_metres_per_u"], d["object_metres_per_v"]) == (pytest.approx(2.0), pytest.approx(2.0))
    assert surface.measure(bpy.data.materials.new("unused")) is None
    # stretched 3:1 and rotated: one density from the areas, one length per UV axis for HDRP
    stretched = scenes.plane("S", size=2.0, scale=(3, 1, 1), rotation=(0.3, 0, 0.5))
    other = bpy.data.materials.new("S")
    stretched.data.materials.append(other)
    d = surface.measure(other)
    assert d["uv_per_metre"] == pytest.approx(12**-0.5)
    assert (d["metres_per_u"], d["metres_per_v"]) == (pytest.approx(6.0), pytest.approx(2.0))
    assert (d["object_metres_per_u"], d["object_metres_per_v"]) == (pytest.approx(2.0), pytest.approx(2.0))
    assert d["object_scale"] == pytest.approx(1.0)


CASES = [
    dict(method="secant", adaptive=True, min_layers=4, max_layers=16, refine_steps=2, scale=0.07, reference=0.3,
         channel="L", clip_edges=True),
    dict(method="pom", layers=12, units="OBJECT", scale=0.05, midlevel=0.6, convention="DEPTH", invert=True),
    dict(method="parallax", scale=0.03, interpolation="Closest", extension="EXTEND"),
    dict(method="relief", layers=8, units="WORLD", scale=0.05, shading_normal=True, curvature=True),
    dict(method="steep", layers=8, units="OBJECT", scale=0.05, shadow="SOFT", shadow_steps=6, shadow_softness=7.0),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c["method"] for c in CASES])
def test_apply_spec_round_trip(fresh, case):
    """settings() -> JSON -> apply_spec on a fresh copy of the material: the same settings and the
    same rendered UVs, bit for bit."""
    _scene()
    if case.get("shadow"):
        scenes.sun()
    height = scenes.float_image("h", harness.smooth_field(64))
    source = _material("Source", height, _albedo("albedo", 5))
    fresh_copy = source.copy()
    api.apply(source, height=height, **case)
    spec = json.loads(json.dumps({"parallax": api.settings(source)}))  # as the engine JSON stores it
    api.apply_spec(fresh_copy, spec)
    assert api.settings(fresh_copy) == api.settings(source)
    a = _uv_probe_render(source)
    b = _uv_probe_render(fresh_copy)
    assert (a[..., 3] > 0.5).mean() > 0.5
    assert np.array_equal(a, b)
    with pytest.raises(api.ParallaxError, match="already has parallax"):
        api.apply_spec(fresh_copy, spec)
    bare = source.copy()
    api.remove(bare)
    with pytest.raises(api.ParallaxError, match="not in this file"):
        api.apply_spec(bare, {**spec["parallax"], "height": {**spec["parallax"]["height"], "image": "gone"}})
    assert not api.has_record(bare)


def test_preview_shows_the_relief(fresh):
    """The plane preview of a parallax material differs from the same material without parallax (the
    relief moves the texture), and the preview scene is gone afterwards."""
    _scene()
    height = scenes.float_image("h", harness.steep_field(64))
    mat = _material("Relief", height, height)
    api.apply(mat, height=height, method="pom", layers=16, scale=0.08)
    flat = mat.copy()
    api.remove(flat)
    objects, scenes_before = len(bpy.data.objects), len(bpy.data.scenes)
    a = previews.render_preview(mat, "plane", size=128, samples=4)
    b = previews.render_preview(flat, "plane", size=128, samples=4)
    assert a.shape == (128, 128, 4) and 0.0 <= a.min() and a.max() <= 1.0
    assert np.abs(a[..., :3] - b[..., :3]).mean() > 0.02  # measured 0.079
    assert (len(bpy.data.objects), len(bpy.data.scenes)) == (objects, scenes_before)
