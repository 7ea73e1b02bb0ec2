"""Hostile files against the batch and library commands (issue 18, part A), each built here by a short
bpy script: nothing is written outside --out (the filesystem around it is walked), no byte of a
planted secret reaches an output, nothing is written through a link, bad names give unique bounded
files, and an unchanged input exports byte-stable."""

import hashlib
import json
import os
import subprocess
import sys

import blendfiles
import bpy

from parallax_addon import api, scenes
from parallax_addon.__main__ import main
from parallax_addon.tools import batch as batch_tool
from parallax_addon.tools import library_export

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SECRET = b"PX-PLANTED-SECRET-7f3a9c"


def tree_state(top, skip=None):
    """{path: sha256} of every file and link under `top` (links as 'link -> target'), the folder `skip`
    left out: compared before and after a command, it shows any file written, changed or made."""
    skip = os.path.abspath(skip) if skip else None
    state = {}
    for root, dirs, files in os.walk(top):
        if skip and os.path.commonpath([os.path.abspath(root), skip]) == skip:
            continue
        for name in dirs + files:
            path = os.path.join(root, name)
            if os.path.abspath(path) == skip:
                continue
            if os.path.islink(path):
                state[path] = "link -> " + os.readlink(path)
            elif os.path.isdir(path):
                state[path] = "folder"
            elif os.path.getsize(path) > 16 << 20:  # the sparse 1 GiB file: not read, its stat suffices
                st = os.stat(path)
                state[path] = "size {} mtime {}".format(st.st_size, st.st_mtime_ns)
            elif os.path.isfile(path):
                with open(path, "rb") as f:
                    state[path] = hashlib.sha256(f.read()).hexdigest()
    return state


def all_bytes(top):
    out = []
    for root, _dirs, files in os.walk(top):
        for name in files:
            with open(os.path.join(root, name), "rb") as f:
                out.append((os.path.join(root, name), f.read()))
    return out


def parallax_file(folder, name="a", materials=("Bricks",), apply=True):
    """folder/<name>.blend: a camera, a plane and per material an EXR height beside the file."""
    blendfiles.scene_with_camera(resolution=16)
    plane = scenes.plane("Plane")
    for i, mat_name in enumerate(materials):
        height = blendfiles.height_image(folder, "h{}".format(i), blendfiles.field(i + 1, 16))
        mat = blendfiles.with_unlinked_height(mat_name, height, plane)
        if apply:
            api.apply(mat, height=height, method="pom", layers=4)
    return blendfiles.save(os.path.join(str(folder), name + ".blend"))


# --------------------------------------------------------------------------------------------------
# batch


def test_render_file_outputs_land_under_out_and_overwrite_nothing(fresh, tmp_path):
    """Compositor File Output nodes aimed at an absolute folder, at '//../' and at an existing file
    beside the input: every file the render writes is under OUT/<stem>/, the victim is untouched."""
    src = tmp_path / "in"
    src.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"victim\n")
    blendfiles.scene_with_camera(resolution=16)
    scene = bpy.context.scene
    scenes.plane("Plane")
    tree = bpy.data.node_groups.new("Comp", "CompositorNodeTree")
    scene.compositing_node_group = tree
    layers = tree.nodes.new("CompositorNodeRLayers")
    for directory, file_name in ((str(tmp_path / "abs") + "/", "x"), ("//../", "rel"), (str(tmp_path) + "/", "victim")):
        node = tree.nodes.new("CompositorNodeOutputFile")
        node.directory, node.file_name = directory, file_name
        node.format.media_type = "IMAGE"
        node.format.file_format = "PNG"
        node.file_output_items.new("RGBA", "../../up")
        tree.links.new(layers.outputs[0], node.inputs[0])
    victim_png = tmp_path / "victim.png"  # what the third node would write: an existing file
    victim_png.write_bytes(b"keep me")
    path = blendfiles.save(src / "hostile.blend")
    out = tmp_path / "out"
    before = tree_state(tmp_path)
    args = [path, "--out", str(out), "--render", "--frames", "1..2", "--quiet"]
    assert batch_tool.main(args) == 0
    after = tree_state(tmp_path, skip=out)
    assert after == {p: d for p, d in before.items()}, "nothing outside --out changed or appeared"
    report = json.loads((out / "report.json").read_text())
    renders = report["files"][0]["renders"]
    assert [os.path.basename(r["path"]) for r in renders] == ["0001.exr", "0002.exr"]
    for r in renders:
        written = [p for paths in r["file_outputs"].values() for p in paths]
        assert len(r["file_outputs"]) == 3 and len(written) == 3
        assert all(p.startswith(str(out / "hostile" / "file_outputs" / "{:04d}".format(r["frame"]))) for p in written)
        assert all(os.path.isfile(p) for p in written)
    leftovers = [n for n in os.listdir(out / "hostile") if n.startswith(".")]
    assert leftovers == [], "the render's temp folders are gone"
    # a rerun overwrites nothing without --force: bad usage, nothing done
    assert batch_tool.main(args) == 2


def test_batch_outputs_never_written_through_links(fresh, tmp_path):
    """A dangling report.json link and a live <stem>.blend link in --out: refused without --force;
    with --force the links are replaced by files and their targets never written."""
    src = tmp_path / "in"
    src.mkdir()
    path = parallax_file(src, apply=False)
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.blend"
    victim.write_bytes(b"victim")
    (out / "a.blend").symlink_to(victim)
    (out / "report.json").symlink_to(tmp_path / "nowhere.json")
    args = [path, "--out", str(out), "--layers", "4", "--quiet"]
    assert batch_tool.main(args) == 2
    assert victim.read_bytes() == b"victim" and not (tmp_path / "nowhere.json").exists()
    assert batch_tool.main(args + ["--force"]) == 0
    assert victim.read_bytes() == b"victim" and not (tmp_path / "nowhere.json").exists()
    assert not os.path.islink(out / "a.blend") and not os.path.islink(out / "report.json")
    assert json.loads((out / "report.json").read_text())["ok"] is True
    assert not (out / "a.blend1").exists(), "outputs get no .blend1 backup"
    assert sorted(n for n in os.listdir(out) if n.startswith(".")) == [], "no temp file left"


def test_in_place_writes_through_a_link_to_its_target(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    target = parallax_file(src, apply=False)
    link = tmp_path / "link.blend"
    link.symlink_to(target)
    original = open(target, "rb").read()
    assert batch_tool.main([str(link), "--out", str(tmp_path / "o"), "--in-place", "--layers", "4", "--quiet"]) == 0
    assert os.path.islink(link) and os.readlink(link) == target, "the link stays a link"
    assert open(target, "rb").read() != original
    assert open(target + "1", "rb").read() == original, "--in-place keeps one .blend1 backup: the input as it was"
    bpy.ops.wm.open_mainfile(filepath=target, load_ui=False, use_scripts=False)
    assert api.settings(bpy.data.materials["Bricks"])["layers"] == 4


# --------------------------------------------------------------------------------------------------
# library


def _library(*args, env=None):
    """`python -m parallax_addon library ARGS` in a subprocess: (exit status, report)."""
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "library", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    return proc.returncode, json.loads(proc.stdout) if proc.stdout.strip() else None, proc.stderr


def test_library_copies_and_packs_only_allowed_images(fresh, tmp_path):
    """Images pointing at a secret outside the input's folder, /etc/passwd, /proc/self/environ, a
    non-image inside the folder and a 1 GiB sparse file: their materials fail with the rule and the
    option, the good one is exported, and no output holds a byte of any of them."""
    src = tmp_path / "in"
    src.mkdir()
    secret = tmp_path / "secret.png"
    secret.write_bytes(SECRET + b"\n")
    (src / "notes.png").write_bytes(SECRET + b" inside\n")
    with open(src / "huge.exr", "wb") as f:
        f.truncate(1 << 30)  # sparse: no disk used, and never read
    hostile = {"Secret": str(secret), "Environ": "/proc/self/environ", "Notes": "//notes.png", "Huge": "//huge.exr"}
    if os.path.isfile("/etc/passwd"):
        hostile["Passwd"] = "/etc/passwd"
    blendfiles.scene_with_camera(resolution=16)
    plane = scenes.plane("Plane")
    height = blendfiles.height_image(src, "h", blendfiles.field(1, 16))
    for name in ["Good", *hostile]:
        mat = blendfiles.with_unlinked_height(name, height, plane)
        if name in hostile:
            image = bpy.data.images.new(name + " img", 4, 4)
            image.source = "FILE"
            image.filepath = hostile[name]
            node = mat.node_tree.nodes.new("ShaderNodeTexImage")
            node.image = image
        api.apply(mat, height=height, method="pom", layers=4)
    path = blendfiles.save(src / "a.blend")
    env = dict(os.environ, PX_PLANTED=SECRET.decode())  # what /proc/self/environ would carry
    planted = [SECRET]
    if "Passwd" in hostile:
        planted.append(open("/etc/passwd", "rb").read().splitlines()[0])
    for extra in ([], ["--no-pack"]):
        out = tmp_path / ("out" + "".join(extra))
        before = tree_state(tmp_path)
        code, report, err = _library(path, "--out", out, "--preview", "none", *extra, env=env)
        assert tree_state(tmp_path, skip=out) == before, "nothing outside --out changed or appeared"
        assert code == 1, err
        entry = report["inputs"][0]
        assert [m["asset"] for m in entry["materials"]] == ["Good"]
        failed = {f["material"]: f["reason"] for f in entry["failed"]}
        assert sorted(failed) == sorted(hostile)
        assert all("--allow-path" in r and "--max-image-mb" in r for r in failed.values())
        assert "outside the allowed folders" in failed["Secret"] and "outside" in failed["Environ"]
        assert "not an image file" in failed["Notes"] and "above the limit" in failed["Huge"]
        for name, data in all_bytes(out):
            assert not any(p in data for p in planted), name
        assert max(os.path.getsize(p) for p, _ in all_bytes(out)) < 8 << 20
    # allowing the secret's folder does not make a text file an image
    code, report, _ = _library(path, "--out", tmp_path / "o3", "--preview", "none", "--allow-path", tmp_path)
    failed = {f["material"]: f["reason"] for f in report["inputs"][0]["failed"]}
    assert "not an image file" in failed["Secret"]


def test_library_never_writes_through_links(fresh, tmp_path):
    """A dangling parallax_library.json link and a catalog file linked to a victim: refused before any
    input is opened (exit 2, nothing written). An engine JSON linked to a victim: that input fails
    (exit 1) and nothing of it is written. With --force the links are replaced by files; no target
    is ever written, and no byte of the victim (read through the link) reaches an output."""
    src = tmp_path / "in"
    src.mkdir()
    path = parallax_file(src)
    victim = tmp_path / "victim.json"
    victim.write_bytes(b'{"files": {}, "libraries": {}, "secret": "' + SECRET + b'"}')
    cats_victim = tmp_path / "cats.txt"
    cats_victim.write_bytes(b"VERSION 1\n00000000-0000-0000-0000-000000000000:" + SECRET + b":x\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / library_export.MANIFEST).symlink_to(tmp_path / "nowhere.json")
    (out / "blender_assets.cats.txt").symlink_to(cats_victim)
    args = ["library", path, "--out", str(out), "--preview", "none"]
    before = tree_state(tmp_path)
    assert main(args) == 2
    assert tree_state(tmp_path) == before, "nothing written anywhere"
    # only an engine file linked: found once the input is open; that input fails, nothing written
    (out / library_export.MANIFEST).unlink()
    (out / "blender_assets.cats.txt").unlink()
    (out / "engines" / "a").mkdir(parents=True)
    (out / "engines" / "a" / "Bricks.json").symlink_to(victim)
    before = tree_state(tmp_path)
    code, report, err = _library(*args[1:])
    assert code == 1 and "Bricks.json" in report["inputs"][0]["error"], err
    assert tree_state(tmp_path) == before, "nothing written anywhere"
    # --force: every link replaced by a file, no target written
    (out / library_export.MANIFEST).symlink_to(victim)
    (out / "blender_assets.cats.txt").symlink_to(cats_victim)
    outside = tree_state(tmp_path, skip=out)
    assert main(args + ["--force"]) == 0
    assert tree_state(tmp_path, skip=out) == outside and not (tmp_path / "nowhere.json").exists()
    for name in (library_export.MANIFEST, "blender_assets.cats.txt", "engines/a/Bricks.json"):
        assert not os.path.islink(out / name), name
    assert json.loads((out / "engines" / "a" / "Bricks.json").read_text())["asset"]["name"] == "Bricks"
    for name, data in all_bytes(out):
        assert SECRET not in data, name


def _invalid_utf8(path, marker, raw):
    """Patch a name in an uncompressed .blend: `marker` (ASCII) becomes `raw` (same length)."""
    data = open(path, "rb").read()
    assert data.count(marker) == 1 and len(raw) == len(marker)
    open(path, "wb").write(data.replace(marker, raw))


def test_library_bad_names_give_unique_bounded_files(fresh, tmp_path):
    """Names that clean alike ('a/b', 'a_b'; two non-ASCII names; case-only twins), a 255-byte name,
    an invalid UTF-8 name; image names that clean alike too: every material gets its own engine files
    and its own height texture, the manifest lists them all and a rerun is not refused."""
    src = tmp_path / "in"
    src.mkdir()
    names = ["a/b", "a_b", "Ziegel ä", "Ziegel ö", "Bricks", "bricks", "L" * 255, "QQQQBAD"]
    blendfiles.scene_with_camera(resolution=16)
    plane = scenes.plane("Plane")
    image_names = ["h/1", "h_1", "ä", "ö", "H", "h", "I" * 255, "QQQQIMG"]
    for i, (name, image_name) in enumerate(zip(names, image_names)):
        height = blendfiles.height_image(src, "f{}".format(i), blendfiles.field(i + 1, 16))
        height.name = image_name
        mat = blendfiles.with_unlinked_height(name, height, plane)
        api.apply(mat, height=height, method="pom", layers=4)
    assert len(bpy.data.materials["L" * 255].name.encode()) == 255
    path = str(src / "a.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    _invalid_utf8(path, b"MAQQQQBAD\0", b"MAQ\xff\xfeQBAD\0")  # the ID names (MA, IM) only
    _invalid_utf8(path, b"IMQQQQIMG\0", b"IMQ\xc3\x28QIMG\0")
    out = tmp_path / "out"
    args = ["library", path, "--out", str(out), "--preview", "none", "--report", str(tmp_path / "r.json")]
    assert main(args) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    entry = report["inputs"][0]
    assert {r["kind"] for r in entry["renamed_invalid_names"]} == {"material", "image"}
    assert len(entry["materials"]) == len(names)
    files = [m["json"] for m in entry["materials"]]
    assert len({f.lower() for f in files}) == len(files), "one engine file per material, on any file system"
    assert all(len(os.path.basename(f).encode()) < 100 for f in files)
    manifest = library_export.load_manifest(str(out))
    on_disk = {os.path.relpath(p, out) for p, _ in all_bytes(out)} - {library_export.MANIFEST}
    assert on_disk - {"blender_assets.cats.txt"} == set(manifest["files"]), "the manifest lists every file"
    textures = set()
    for m in entry["materials"]:
        spec = json.loads((out / m["json"]).read_text())
        texture = spec["engines"]["godot"]["parameters"]["heightmap_texture"]
        assert (out / "engines" / "a" / texture).resolve().is_file()
        textures.add(texture)
    assert len(textures) == len(names), "every material reads its own height texture"
    assert main(args) == 0, "a rerun is not refused as changed"


def library_content(path):
    """What a library .blend holds, by name: each material's and node group's custom properties (the
    add-on's records and specs) and nodes, each image's packed bytes (hashed)."""
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)

    def props(datablock):
        return json.dumps(datablock.items() and {k: str(v) for k, v in datablock.items()}, sort_keys=True)

    def nodes(tree):
        return sorted((n.bl_idname, n.name, getattr(getattr(n, "node_tree", None), "name", "")) for n in tree.nodes)

    return {
        "materials": {m.name: (props(m), nodes(m.node_tree)) for m in bpy.data.materials},
        "node_groups": {g.name: (props(g), nodes(g)) for g in bpy.data.node_groups},
        "images": {
            i.name: hashlib.sha256(i.packed_file.data).hexdigest() if i.packed_file else i.filepath
            for i in bpy.data.images
        },
    }


def test_library_reexport_is_stable(fresh, tmp_path):
    """An input without parallax, given it by the command each run (the image tag made in memory):
    exporting it twice into the same folder gives the same datablock names and data, and every file
    but the library .blend byte-equal. The .blend itself is not: Blender writes heap addresses and
    uninitialised buffer tails into it, so its hash (and the manifest line holding it) differs."""
    src = tmp_path / "in"
    src.mkdir()
    path = parallax_file(src, materials=("Bricks", "Tiles"), apply=False)
    out = tmp_path / "out"
    runs = []
    for _ in range(2):
        assert main(["library", path, "--out", str(out), "--preview", "none", "--method", "pom", "--layers", "4"]) == 0
        files = {os.path.relpath(p, out): hashlib.sha256(d).hexdigest() for p, d in all_bytes(out)}
        manifest = library_export.load_manifest(str(out))
        manifest["files"].pop("a.blend")
        runs.append((files, manifest, library_content(out / "a.blend")))
    (files_one, manifest_one, content_one), (files_two, manifest_two, content_two) = runs
    assert sorted(files_one) == sorted(files_two)
    for name in files_one:
        if name not in ("a.blend", library_export.MANIFEST):
            assert files_one[name] == files_two[name], name
    assert manifest_one == manifest_two
    assert any(n.startswith(".PX Height") for n in content_one["node_groups"])
    assert {"Bricks", "Tiles"} <= set(content_one["materials"]) and content_one["images"]
    assert content_one == content_two, "the same datablock names, records, nodes and packed bytes"


def test_library_remaps_relative_library_links(fresh, tmp_path):
    """A node group linked with '//../outside/lib.blend' into the material: the library file's link
    resolves to the same file from the output folder."""
    outside = tmp_path / "outside"
    outside.mkdir()
    scenes.reset()
    group = bpy.data.node_groups.new("Tint", "ShaderNodeTree")
    group.interface.new_socket("Value", in_out="OUTPUT", socket_type="NodeSocketFloat")
    group.use_fake_user = True
    blendfiles.save(outside / "lib.blend")
    src = tmp_path / "in"
    src.mkdir()
    blendfiles.scene_with_camera(resolution=16)
    plane = scenes.plane("Plane")
    height = blendfiles.height_image(src, "h", blendfiles.field(1, 16))
    mat = blendfiles.with_unlinked_height("Bricks", height, plane)
    bpy.ops.wm.save_as_mainfile(filepath=str(src / "a.blend"))
    with bpy.data.libraries.load("//../outside/lib.blend", link=True, relative=True) as (_, dst):
        dst.node_groups = ["Tint"]
    mat.node_tree.nodes.new("ShaderNodeGroup").node_tree = dst.node_groups[0]
    api.apply(mat, height=height, method="pom", layers=4)
    path = blendfiles.save(src / "a.blend")
    assert bpy.data.libraries[0].filepath.startswith("//../outside")
    out = tmp_path / "deeper" / "lib_out"
    assert main(["library", path, "--out", str(out), "--preview", "none"]) == 0
    scenes.reset()
    bpy.ops.wm.open_mainfile(filepath=str(out / "a.blend"), load_ui=False, use_scripts=False)
    links = [os.path.normpath(bpy.path.abspath(lib.filepath)) for lib in bpy.data.libraries]
    assert links == [str(outside / "lib.blend")]
    tint = bpy.data.node_groups["Tint"]
    assert tint.library is not None and not tint.is_missing


def test_same_named_inputs_of_two_runs_do_not_replace_each_other(fresh, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    first = parallax_file(one, materials=("Bricks",))
    second = parallax_file(two, materials=("Tiles",))
    out = tmp_path / "out"
    assert main(["library", first, "--out", str(out), "--preview", "none"]) == 0
    kept = open(out / "a.blend", "rb").read()
    report = tmp_path / "r.json"
    assert main(["library", second, "--out", str(out), "--preview", "none", "--report", str(report)]) == 0
    data = json.loads(report.read_text())
    assert data["inputs"][0]["library"] == "a_2.blend"
    collision = next(c for c in data["collisions"] if c["kind"] == "input")
    assert collision["inputs"] == [first, second] and collision["renamed_to"] == "a_2.blend"
    assert open(out / "a.blend", "rb").read() == kept
    manifest = library_export.load_manifest(str(out))
    assert manifest["libraries"]["a.blend"]["source"] == first
    assert manifest["libraries"]["a_2.blend"]["source"] == second
    assert (out / "engines" / "a" / "Bricks.json").is_file()


def test_image_tags_are_derived_not_random(fresh, tmp_path):
    """The same image (name, file) gets the same tag in every session; its copy another one, and so
    does the same name on a file with other pixels."""

    def tag_of(values, copy=False):
        scenes.reset()
        if values == 2 and os.path.exists(tmp_path / "h.exr"):
            os.unlink(tmp_path / "h.exr")  # the same path, other pixels
        height = blendfiles.height_image(tmp_path, "h", blendfiles.field(values, 16))
        mat = blendfiles.material("M", scenes.plane("Plane"))
        api.apply(mat, height=height, method="pom", layers=4)
        if not copy:
            return height["px_image_uid"]
        twin = height.copy()
        api.apply(blendfiles.material("N", bpy.data.objects["Plane"]), height=twin, method="pom", layers=4)
        return height["px_image_uid"], twin["px_image_uid"]

    first = tag_of(1)
    assert tag_of(1) == first, "a new session, the same image: the same tag"
    kept, twin = tag_of(1, copy=True)
    assert kept == first and twin != first, "the copy gets its own tag, the original keeps its own"
    assert tag_of(2) != first, "the same name and path, other pixels: another tag"
