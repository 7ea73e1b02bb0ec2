"""Write parallax materials as an Asset Browser library: the one code path behind the `library` command
and the File > Export operator.

For one source (an opened .blend, or the current file) it writes, under the library folder:
  <source>.blend               the materials as assets (catalog, tags, description, preview) with their
                               parallax groups as assets too, images packed (or under textures/)
  blender_assets.cats.txt      VERSION 1; UUIDs derived from the catalog path (catalogs.py)
  engines/<source>/<asset>.json  the add-on's settings (api.apply_spec reads them), engine parameters
  engines/<source>/<asset>.tres  a Godot StandardMaterial3D
  textures/<source>/<image>    the height maps (for the engines), and every image with pack=False
  previews/<source>/<asset>.png  the preview, as a file
  parallax_library.json        what this command wrote, with hashes: a file changed since is not
                               overwritten without force

Writing changes the open data (names, asset marks, packing), so it runs where that data is thrown
away: an input the command opened and never saves, or, for the operator, a copy of the current file
opened by a second process (export_current_file).
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile

import bpy

from .. import api, engines, render
from .._deps import node_groups
from . import catalogs, guard, names, options, previews, safe_io, surface

MANIFEST = "parallax_library.json"
CATALOG_ROOT = "Parallax"
MAX_IMAGE_MB = 512  # the default --max-image-mb: an image file above it is not copied or packed
_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", ".png"),
    (b"v/1\x01", ".exr"),
    (b"\xff\xd8\xff", ".jpg"),
    (b"II*\x00", ".tif"),
    (b"MM\x00*", ".tif"),
    (b"BM", ".bmp"),
    (b"#?RADIANCE", ".hdr"),
    (b"#?RGBE", ".hdr"),
    (b"SDPX", ".dpx"),
    (b"XPDS", ".dpx"),
    (b"\x80\x2a\x5f\xd7", ".cin"),
    (b"\x00\x00\x00\x0cjP  ", ".jp2"),
    (b"\xff\x4f\xff\x51", ".j2c"),
    (b"RIFF", ".webp"),
)
_NO_MAGIC = (".tga",)  # formats with no signature: accepted by extension when Blender loads them


def parallax_materials():
    """The file's own materials that have parallax (linked ones cannot be exported from here)."""
    return [
        m
        for m in bpy.data.materials
        if m.library is None and api.has_record(m) and not api.foreign_problem(m) and api.parallax_node(m)
    ]


def foreign_materials():
    """{name: reason} of the file's own materials whose px_state this add-on did not write (forged or
    damaged): reported as failed, never exported or read further."""
    return {m.name: api.foreign_problem(m) for m in bpy.data.materials if m.library is None and api.foreign_problem(m)}


def library_name(source):
    """The library .blend for a source name ("bricks.blend" or "bricks") -> "bricks.blend"."""
    stem = os.path.splitext(os.path.basename(source))[0] or "untitled"
    return file_name(stem) + ".blend"


def file_name(name):
    """A name safe in any file system: letters, digits, '-', '_' and '.' (others become '_'), at most
    names.MAX_STEM bytes before a hash suffix (names.unique_file_names)."""
    return names.unique_file_names([name])[name]


def refused(out_dir, relpaths, force):
    """The relpaths that exist and were changed since this command wrote them (or that it did not
    write): they are kept unless force."""
    if force:
        return []
    known = load_manifest(out_dir)["files"]
    out = []
    for rel in relpaths:
        path = os.path.join(out_dir, rel)
        if os.path.islink(path) or (os.path.exists(path) and known.get(rel) != _sha256(path)):
            out.append(rel)  # a link is never written through: replaced with force only
    return out


def shared_links(out_dir):
    """The folder's shared files (manifest, catalogs) that are symbolic links: never written through,
    replaced with force only."""
    return [f for f in (MANIFEST, catalogs.CATS_FILE) if os.path.islink(os.path.join(out_dir, f))]


def refusal_message(out_dir, rels):
    return (
        "{} in {} changed since the last export (or was not written by it); "
        "pass --force (Force in the operator) to overwrite, or choose another folder".format(", ".join(rels), out_dir)
    )


def load_manifest(out_dir):
    path = os.path.join(out_dir, MANIFEST)
    if os.path.isfile(path) and not os.path.islink(path):  # a link's target is not this folder's record
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        data.setdefault("files", {})
        data.setdefault("libraries", {})
        return data
    return {"version": 1, "files": {}, "libraries": {}}


def export(
    materials,
    out_dir,
    *,
    source,
    names=None,
    catalog=None,
    preview="plane",
    preview_size=previews.SIZE,
    pack=True,
    force=False,
    target=None,
    input_path=None,
    allow_paths=(),
    max_image_mb=MAX_IMAGE_MB,
):
    """Write `materials` (with parallax) of the current data as the library file for `source`.

    names: {material name: asset name} (collisions between sources resolved by the caller).
    catalog: the catalog path ("Parallax/<source>" by default). preview: plane | sphere | none.
    target: the Blender version the library is for (None: this one); passed through for
    version-dependent export, nothing depends on it yet. input_path: the file the data came from,
    recorded in the folder's manifest.
    Images are copied or packed only from files that load as images, of at most max_image_mb MiB,
    below input_path's folder or one of allow_paths (screen_images): a material that uses another
    image fails (the report's "failed", naming the image and the rule) and the others are exported.
    Raises api.ParallaxError before anything is written when a file to write was changed since
    (unless force), or when every material failed. Returns the report: what was written, per material."""
    if preview not in previews.KINDS:
        raise api.ParallaxError("preview={!r}; use one of {}".format(preview, ", ".join(previews.KINDS)))
    names = dict(names or {})
    stem = os.path.splitext(library_name(source))[0]
    catalog = catalogs.clean_path(catalog or "{}/{}".format(CATALOG_ROOT, stem))
    if not catalog:
        raise api.ParallaxError("the catalog path is empty; pass e.g. --catalog Parallax/Bricks")
    if not materials:
        raise api.ParallaxError("{}: no material has parallax; apply it first (or pass --method)".format(source))
    origin = input_path or bpy.data.filepath
    roots = ([os.path.dirname(os.path.abspath(origin))] if origin else []) + [os.path.abspath(p) for p in allow_paths]
    problems = screen_images(images_of(materials), roots, max_image_mb)
    failed = []
    for material in materials:
        bad = [im for im in images_of([material]) if im.as_pointer() in problems]
        if bad:
            failed.append(
                {
                    "material": material.name,
                    "status": "failed",
                    "images": [im.name for im in bad],
                    "reason": "; ".join(problems[im.as_pointer()] for im in bad),
                }
            )
    materials = [m for m in materials if m.name not in {f["material"] for f in failed}]
    if not materials:
        raise api.ParallaxError("; ".join("{}: {}".format(f["material"], f["reason"]) for f in failed))
    textures = _texture_names(images_of(materials), stem)
    plans = [_plan(m, names.get(m.name, m.name), stem, catalog, preview, textures) for m in materials]
    _unique_files(plans)
    lib_rel = library_name(source)
    rels = [lib_rel] + [r for p in plans for r in (p["json"], p["tres"], p["png"]) if r]
    rels += sorted(set(textures.values()) if not pack else {p["height_rel"] for p in plans if p["height_rel"]})
    blocked = refused(out_dir, rels, force)
    blocked += [] if force else shared_links(out_dir)
    if blocked:
        raise api.ParallaxError(refusal_message(out_dir, blocked))

    os.makedirs(out_dir, exist_ok=True)
    for plan in plans:
        plan["pixels"] = _preview_pixels(plan, preview, preview_size)
    uuids = catalogs.write(out_dir, [catalog])
    written = []
    try:
        _write_library(materials, plans, out_dir, lib_rel, textures, uuids[catalog], pack, force, written)
        for plan in plans:
            written += _write_engine_files(plan, out_dir, force)
    finally:  # what was written is recorded even when a later write fails, so a rerun is not refused
        _record(out_dir, written, lib_rel, input_path or source, plans, force)
    return {
        "library": lib_rel,
        "catalog": catalog,
        "catalog_id": uuids[catalog],
        "target": target,
        "materials": [
            {k: p[k] for k in ("name", "asset", "tags", "description", "groups", "json", "tres", "png")} for p in plans
        ],
        "written": sorted(written),
        "failed": failed,
    }


def screen_images(images, roots, max_image_mb):
    """{image.as_pointer(): why it may not be copied or packed} for the images that break the rules:
    a file image must be below one of `roots` (links resolved), a regular file of at most
    max_image_mb MiB (checked before any byte is read), start with an image format's signature and
    load in Blender; a packed image must be within the size limit. Generated images always pass."""
    limit = int(max_image_mb * 2**20)
    hint = (
        "only image files below the input's folder or an --allow-path DIR, of at most --max-image-mb "
        "{:g} MiB, are copied or packed; pass --allow-path or a larger --max-image-mb to allow it".format(max_image_mb)
    )
    out = {}
    for image in images:
        problem = ""
        if image.packed_file is not None:
            if image.packed_file.size > limit:
                problem = "packed data is {:.1f} MiB, above the limit".format(image.packed_file.size / 2**20)
        elif image.source in ("FILE", "SEQUENCE", "MOVIE", "TILED"):
            path = bpy.path.abspath(image.filepath, library=image.library)
            if image.source == "FILE":
                problem = safe_io.read_problem(path, roots, limit) or _not_an_image(image, path)
            elif not safe_io.is_below(os.path.dirname(path), roots):  # tiles, frames: Blender reads them
                problem = "{!r} is outside the allowed folders".format(os.path.realpath(os.path.dirname(path)))
        if problem:
            out[image.as_pointer()] = "image {!r}: {}; {}".format(image.name, problem, hint)
    return out


def _not_an_image(image, path):
    """Why a readable file is not an image ("" when it is): no known signature, or Blender cannot load it."""
    with open(path, "rb") as f:
        head = f.read(16)
    if not any(head.startswith(m) for m, _ in _MAGIC) and not path.lower().endswith(_NO_MAGIC):
        return "{!r} is not an image file (no image format's signature)".format(path)
    if head.startswith(b"RIFF") and b"WEBP" not in head:
        return "{!r} is not an image file (a RIFF file that is not WebP)".format(path)
    if image.size[0] == 0 or image.size[1] == 0:  # Blender loads it here (a mapped header read)
        return "{!r} does not load as an image".format(path)
    return ""


def _texture_names(images, stem):
    """{image name: textures/<source>/<file>} for the images of one library: unique, bounded file names
    (names.unique_file_names) with the extension of the image's format."""
    exts = {im.name: _image_bytes(im, probe=True)[1] for im in images}
    stems = names.unique_file_names(exts)
    files = {n: stems[n] if stems[n].lower().endswith(e) else stems[n] + e for n, e in exts.items()}
    taken = [f.lower() for f in files.values()]
    for n, e in exts.items():  # "h" (a PNG) and "h.png": the one that needed the extension gets a hash
        if taken.count(files[n].lower()) > 1 and files[n] != stems[n]:
            files[n] = "{}-{}{}".format(stems[n], names.digest(n), e)
    folder = file_name(stem)
    return {n: "textures/{}/{}".format(folder, f) for n, f in files.items()}


def _plan(material, asset, stem, catalog, preview, textures):
    """What will be written for one material, from its settings and its meshes (reads only)."""
    settings = api.settings(material)
    spec = node_groups.spec_of(api.parallax_node(material).node_tree)
    # its name now (api.settings), not the recorded one: the image may have been renamed since
    image = bpy.data.images.get(settings["height"]["image"]) if spec.height.image else None
    width = image.size[0] if image is not None else None
    density = surface.measure(material, settings.get("uv_map", ""), width)
    depth_m, depth_uv, assumed = engines.relief_depth(settings, density)
    layers = (
        "{}-{}".format(settings["min_layers"], settings["max_layers"])
        if settings["adaptive"]
        else str(settings["layers"])
    )
    tags = [settings["method"], "layers {}".format(layers), settings["units"], "depth {:.3g} cm".format(100 * depth_m)]
    if spec.method not in node_groups.spec.STEPPED:
        tags[1] = "layers 1"
    description = "{}: relief {:.3g} cm ({} units, scale {:.4g}){}; from {}".format(
        spec.label(),
        100 * depth_m,
        settings["units"],
        settings["scale"],
        ", assuming 1 UV unit per metre (no mesh uses it)" if assumed else "",
        stem,
    )
    base = file_name(asset)
    return {
        "material": material.name,
        "name": material.name,
        "asset": asset,
        "base": base,
        "catalog": catalog,
        "settings": settings,
        "density": density,
        "depth_uv": depth_uv,
        "tags": tags,
        "description": description,
        "groups": [],
        "image": image.name if image is not None else None,
        "height_rel": textures[image.name] if image is not None else None,
        "folder": file_name(stem),
        "has_tres": image is not None,
        "has_png": preview != "none",
    }


def _unique_files(plans):
    """The engine and preview files, in a folder per source (so sources never share a file): file
    names unique, bounded and the same on every run (names.unique_file_names)."""
    stems = names.unique_file_names(p["asset"] for p in plans)
    for plan in plans:
        plan["base"] = stems[plan["asset"]]
        where = "{}/{}".format(plan["folder"], plan["base"])
        plan["json"] = "engines/{}.json".format(where)
        plan["tres"] = "engines/{}.tres".format(where) if plan["has_tres"] else None
        plan["png"] = "previews/{}.png".format(where) if plan["has_png"] else None


def _preview_pixels(plan, preview, size):
    if preview == "none":
        return None
    density = plan["density"]
    tile = 1.0 if density is None else density["metres_per_uv"]
    scale = 1.0 if density is None or plan["settings"]["units"] != "OBJECT" else density["object_scale"]
    return previews.render_preview(
        bpy.data.materials[plan["material"]], preview, size=size, tile_m=tile, object_scale=scale
    )


def _write_library(materials, plans, out_dir, lib_rel, textures, catalog_id, pack, force, written):
    """The library .blend: the materials renamed, marked and previewed, their groups marked, images
    packed or placed under textures/, then written with their dependencies (relative paths remapped
    to the library's folder, as a save does). This changes the open data, so it runs on an opened
    input that is never saved (the operator exports a copy of the current file in a second
    process). Appends the files written to `written`."""
    ids = []
    for plan in plans:
        mat = bpy.data.materials[plan["material"]]
        if mat.name != plan["asset"]:
            mat.name = plan["asset"]
            if mat.name != plan["asset"]:
                raise api.ParallaxError(
                    "cannot rename {!r} to {!r}: the file has a material of that name; rename one of them".format(
                        plan["material"], plan["asset"]
                    )
                )
        _mark(mat, catalog_id, plan["tags"], plan["description"])
        if plan["pixels"] is not None:
            previews.set_preview(mat, plan["pixels"])
        ids.append(mat)
    for group in groups_of(ids):
        spec = node_groups.spec_of(group)
        for plan, mat in zip(plans, ids):
            if group in groups_of([mat]):
                plan["groups"].append(group.name)
        _mark(group, catalog_id, [spec.method, "node group"], "{} (parallax node group)".format(spec.label()))
        ids.append(group)
    heights = {p["image"] for p in plans if p["image"]}
    for image in images_of(ids):
        written += _place_image(image, out_dir, textures[image.name], pack, image.name in heights, force)
    target = os.path.join(out_dir, lib_rel)
    with safe_io.replacing(target, replace_link=force, suffix=".blend") as tmp:
        bpy.data.libraries.write(tmp, set(ids), fake_user=True, path_remap="RELATIVE", compress=False)
        guard.check_blend(tmp)  # a full disk may leave a truncated file that Blender does not report
    written.append(lib_rel)
    for plan in plans:
        if plan["png"]:
            path = os.path.join(out_dir, plan["png"])
            safe_io.make_dirs(os.path.dirname(path), out_dir)
            with safe_io.replacing(path, replace_link=force, suffix=".png") as tmp:
                render.save_png(tmp, plan["pixels"])
            written.append(plan["png"])


def _trees(materials):
    """Every node tree the materials use: theirs and the groups inside, each once."""
    found, todo = [], [m.node_tree for m in materials if isinstance(m, bpy.types.Material)]
    while todo:
        tree = todo.pop()
        if tree is None or tree in found:
            continue
        found.append(tree)
        todo += [n.node_tree for n in tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    return found


def groups_of(materials):
    """The user-facing parallax groups the materials use (not their internal parts)."""
    return [t for t in _trees(materials) if node_groups.spec_of(t) is not None]


def images_of(materials):
    """Every image an Image Texture node reads in the materials and their groups."""
    found = []
    for tree in _trees(materials):
        for node in tree.nodes:
            if node.bl_idname == "ShaderNodeTexImage" and node.image is not None and node.image not in found:
                found.append(node.image)
    return found


def _mark(datablock, catalog_id, tags, description):
    datablock.asset_mark()
    data = datablock.asset_data
    data.catalog_id = catalog_id
    data.description = description
    for tag in list(data.tags):
        data.tags.remove(tag)
    for tag in tags:
        data.tags.new(tag, skip_if_exists=True)


def _place_image(image, out_dir, rel, pack, is_height, force):
    """Pack the image, or write it under textures/ and point it there (relative to the library);
    height maps are written under textures/ in both cases, for the engine files. Only images that
    passed screen_images get here."""
    data, _ext = _image_bytes(image)
    if data is None:
        return []
    written = []
    path = os.path.join(out_dir, rel)
    if is_height or not pack:
        safe_io.make_dirs(os.path.dirname(path), out_dir)
        safe_io.write_bytes(path, data, replace_link=force)
        written.append(rel)
    if pack:
        if image.packed_file is None:
            image.pack()
    else:
        # relative to the open file, so that the write's remap makes it relative to the library
        image.filepath = bpy.path.relpath(path) if bpy.data.filepath else path
        if image.packed_file is not None:
            image.unpack(method="REMOVE")
    return written


def _image_bytes(image, probe=False):
    """(file bytes, extension) of an image: its packed file, its file on disk, or (packing it) the
    pixels of a generated image. probe=True changes nothing (a generated image reads as PNG)."""
    data = None
    if image.packed_file is not None:
        data = image.packed_file.data
    elif image.source == "FILE" and os.path.isfile(bpy.path.abspath(image.filepath, library=image.library)):
        with open(bpy.path.abspath(image.filepath, library=image.library), "rb") as f:
            data = f.read(16) if probe else f.read()  # probe: the signature only
    elif image.source == "GENERATED" and not probe:
        image.pack()
        data = image.packed_file.data if image.packed_file is not None else None
    if data is None:
        return None, ".exr" if image.is_float else ".png"
    ext = next((e for magic, e in _MAGIC if data.startswith(magic)), os.path.splitext(image.filepath)[1] or ".png")
    return data, ext.lower()


def _write_engine_files(plan, out_dir, force=False):
    """The material's JSON (settings + engine parameters) and Godot .tres."""
    texture = "../../" + plan["height_rel"] if plan["height_rel"] else None  # from engines/<source>/
    data = engines.engine_parameters(plan["settings"], plan["density"], texture, name=plan["asset"])
    data["asset"] = {
        "name": plan["asset"],
        "source_material": plan["name"],
        "catalog": plan["catalog"],
        "tags": plan["tags"],
        "groups": plan["groups"],
    }
    written = []
    path = os.path.join(out_dir, plan["json"])
    safe_io.make_dirs(os.path.dirname(path), out_dir)
    safe_io.write_json(path, data, replace_link=force, indent=2, sort_keys=True)
    written.append(plan["json"])
    if plan["tres"]:
        tres = engines.godot_tres(plan["asset"], data["engines"]["godot"])
        safe_io.write_text(os.path.join(out_dir, plan["tres"]), tres, replace_link=force)
        written.append(plan["tres"])
    return written


def _record(out_dir, written, lib_rel, source, plans, force=False):
    manifest = load_manifest(out_dir)
    for rel in written:
        manifest["files"][rel] = _sha256(os.path.join(out_dir, rel))
    manifest["libraries"][lib_rel] = {"source": source, "assets": [p["asset"] for p in plans]}
    safe_io.write_json(os.path.join(out_dir, MANIFEST), manifest, replace_link=force, indent=2, sort_keys=True)


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def export_current_file(
    out_dir, *, catalog=None, preview="plane", pack=True, force=False, target_blender=None, timeout=600
):
    """Export the current file's parallax materials through the `library` command, run on a copy of
    them in a second process (so nothing here is renamed, marked or packed). target_blender: the
    Blender the library is for (the command's --target-blender: below 5.0 its groups are unrolled).
    Returns (exit status, report dict or None, the command's error output)."""
    materials = parallax_materials()
    if not materials:
        raise api.ParallaxError("no material in this file has parallax; apply it first")
    problem = options.target_blender_problem(target_blender) if target_blender else ""
    if problem:
        raise api.ParallaxError(problem)
    users = [
        o for o in bpy.data.objects if o.library is None and any(s.material in materials for s in o.material_slots)
    ]
    source = os.path.basename(bpy.data.filepath) or "untitled.blend"
    work = tempfile.mkdtemp(prefix="px_library_")
    try:
        copy = os.path.join(work, library_name(source))
        # the objects come along for the UV density; paths made absolute so images resolve from the copy
        bpy.data.libraries.write(copy, set(materials) | set(users), fake_user=True, path_remap="ABSOLUTE")
        report_path = os.path.join(work, "report.json")
        argv = ["library", copy, "--out", os.path.abspath(bpy.path.abspath(out_dir)), "--report", report_path]
        argv += ["--copy-of", bpy.data.filepath or source]
        argv += ["--preview", preview] + (["--catalog", catalog] if catalog else [])
        argv += ([] if pack else ["--no-pack"]) + (["--force"] if force else [])
        argv += ["--target-blender", target_blender] if target_blender else []
        run = subprocess.run(_command(argv), capture_output=True, text=True, timeout=timeout)
        report = None
        if os.path.isfile(report_path):
            with open(report_path, encoding="utf-8") as f:
                report = json.load(f)
        return run.returncode, report, run.stderr
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _command(argv):
    """The command line that runs `python -m parallax_addon <argv>` with this add-on: Blender in the
    background (an installed extension), or this Python (bpy as a module)."""
    addon_dir = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    package = __package__.rsplit(".", 1)[0]  # ...parallax_addon
    if "." in package:  # installed: <repo>.<extension id>.parallax_addon; import it by its folder
        root = os.path.dirname(addon_dir)
        path, module = os.path.dirname(root), os.path.basename(root) + ".parallax_addon.__main__"
    else:
        path, module = os.path.dirname(addon_dir), "parallax_addon.__main__"
    code = (
        "import importlib, sys; sys.path.insert(0, {!r}); sys.argv = ['parallax_addon'] + {!r}; "
        "sys.exit(importlib.import_module({!r})._cli())".format(path, argv, module)
    )
    if bpy.app.binary_path:
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", code]
    return [sys.executable, "-c", code]
