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
import re
import shutil
import subprocess
import sys
import tempfile

import bpy

from .. import api, engines, render
from .._deps import node_groups
from . import catalogs, options, previews, surface

MANIFEST = "parallax_library.json"
CATALOG_ROOT = "Parallax"
_MAGIC = ((b"\x89PNG", ".png"), (b"v/1\x01", ".exr"), (b"\xff\xd8", ".jpg"), (b"II*\x00", ".tif"))


def parallax_materials():
    """The file's own materials that have parallax (linked ones cannot be exported from here)."""
    return [m for m in bpy.data.materials if m.library is None and api.has_record(m) and api.parallax_node(m)]


def library_name(source):
    """The library .blend for a source name ("bricks.blend" or "bricks") -> "bricks.blend"."""
    stem = os.path.splitext(os.path.basename(source))[0] or "untitled"
    return file_name(stem) + ".blend"


def file_name(name):
    """A name safe in any file system: letters, digits, '-', '_' and '.' (others become '_')."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "unnamed"


def refused(out_dir, relpaths, force):
    """The relpaths that exist and were changed since this command wrote them (or that it did not
    write): they are kept unless force."""
    if force:
        return []
    known = load_manifest(out_dir)["files"]
    out = []
    for rel in relpaths:
        path = os.path.join(out_dir, rel)
        if os.path.exists(path) and known.get(rel) != _sha256(path):
            out.append(rel)
    return out


def refusal_message(out_dir, rels):
    return (
        "{} in {} changed since the last export (or was not written by it); "
        "pass --force (Force in the operator) to overwrite, or choose another folder".format(", ".join(rels), out_dir)
    )


def load_manifest(out_dir):
    path = os.path.join(out_dir, MANIFEST)
    if os.path.isfile(path):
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
):
    """Write `materials` (with parallax) of the current data as the library file for `source`.

    names: {material name: asset name} (collisions between sources resolved by the caller).
    catalog: the catalog path ("Parallax/<source>" by default). preview: plane | sphere | none.
    target: the Blender version the library is for (None: this one); passed through for
    version-dependent export, nothing depends on it yet. input_path: the file the data came from,
    recorded in the folder's manifest.
    Raises api.ParallaxError before anything is written when a file to write was changed since
    (unless force). Returns the report: what was written, per material."""
    if preview not in previews.KINDS:
        raise api.ParallaxError("preview={!r}; use one of {}".format(preview, ", ".join(previews.KINDS)))
    names = dict(names or {})
    stem = os.path.splitext(library_name(source))[0]
    catalog = catalogs.clean_path(catalog or "{}/{}".format(CATALOG_ROOT, stem))
    if not catalog:
        raise api.ParallaxError("the catalog path is empty; pass e.g. --catalog Parallax/Bricks")
    if not materials:
        raise api.ParallaxError("{}: no material has parallax; apply it first (or pass --method)".format(source))
    plans = [_plan(m, names.get(m.name, m.name), stem, catalog, preview) for m in materials]
    _unique_files(plans)
    lib_rel = library_name(source)
    rels = [lib_rel] + [r for p in plans for r in (p["json"], p["tres"], p["png"]) if r]
    rels += sorted({p["height_rel"] for p in plans if p["height_rel"]})
    blocked = refused(out_dir, rels, force)
    if blocked:
        raise api.ParallaxError(refusal_message(out_dir, blocked))

    os.makedirs(out_dir, exist_ok=True)
    for plan in plans:
        plan["pixels"] = _preview_pixels(plan, preview, preview_size)
    uuids = catalogs.write(out_dir, [catalog])
    written = _write_library(materials, plans, out_dir, lib_rel, stem, uuids[catalog], pack)
    for plan in plans:
        written += _write_engine_files(plan, out_dir)
    _record(out_dir, written, lib_rel, input_path or source, plans)
    return {
        "library": lib_rel,
        "catalog": catalog,
        "catalog_id": uuids[catalog],
        "target": target,
        "materials": [
            {k: p[k] for k in ("name", "asset", "tags", "description", "groups", "json", "tres", "png")} for p in plans
        ],
        "written": sorted(written),
    }


def _plan(material, asset, stem, catalog, preview):
    """What will be written for one material, from its settings and its meshes (reads only)."""
    settings = api.settings(material)
    spec = node_groups.spec_of(api.parallax_node(material).node_tree)
    image = bpy.data.images.get(spec.height.image) if spec.height.image else None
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
        "height_rel": _texture_rel(stem, image) if image is not None else None,
        "folder": file_name(stem),
        "has_tres": image is not None,
        "has_png": preview != "none",
    }


def _unique_files(plans):
    """The engine and preview files, in a folder per source (so sources never share a file): two
    assets whose names map to the same file name get _2, _3... (in order)."""
    seen = {}
    for plan in plans:
        key = plan["base"].lower()
        seen[key] = seen.get(key, 0) + 1
        if seen[key] > 1:
            plan["base"] = "{}_{}".format(plan["base"], seen[key])
        where = "{}/{}".format(plan["folder"], plan["base"])
        plan["json"] = "engines/{}.json".format(where)
        plan["tres"] = "engines/{}.tres".format(where) if plan["has_tres"] else None
        plan["png"] = "previews/{}.png".format(where) if plan["has_png"] else None


def _texture_rel(stem, image):
    data, ext = _image_bytes(image, probe=True)
    name = file_name(image.name)
    if not name.lower().endswith(ext):
        name += ext
    return "textures/{}/{}".format(file_name(stem), name)


def _preview_pixels(plan, preview, size):
    if preview == "none":
        return None
    density = plan["density"]
    tile = 1.0 if density is None else density["metres_per_uv"]
    scale = 1.0 if density is None or plan["settings"]["units"] != "OBJECT" else density["object_scale"]
    return previews.render_preview(
        bpy.data.materials[plan["material"]], preview, size=size, tile_m=tile, object_scale=scale
    )


def _write_library(materials, plans, out_dir, lib_rel, stem, catalog_id, pack):
    """The library .blend: the materials renamed, marked and previewed, their groups marked, images
    packed or placed under textures/, then written with their dependencies. This changes the open
    data, so it runs on an opened input that is never saved (the operator exports a copy of the
    current file in a second process). Returns the files written."""
    written = []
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
        written += _place_image(image, out_dir, stem, pack, image.name in heights)
    target = os.path.join(out_dir, lib_rel)
    partial = target + ".part"
    bpy.data.libraries.write(partial, set(ids), fake_user=True, path_remap="NONE", compress=False)
    os.replace(partial, target)
    written.append(lib_rel)
    for plan in plans:
        if plan["png"]:
            os.makedirs(os.path.dirname(os.path.join(out_dir, plan["png"])), exist_ok=True)
            render.save_png(os.path.join(out_dir, plan["png"]), plan["pixels"])
            written.append(plan["png"])
    return written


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


def _place_image(image, out_dir, stem, pack, is_height):
    """Pack the image, or write it under textures/ and point it there (relative to the library);
    height maps are written under textures/ in both cases, for the engine files."""
    data, ext = _image_bytes(image)
    if data is None:
        return []
    rel = _texture_rel(stem, image)
    written = []
    if is_height or not pack:
        path = os.path.join(out_dir, rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "wb") as f:
            f.write(data)
        written.append(rel)
    if pack:
        if image.packed_file is None:
            image.pack()
    else:
        image.filepath = "//" + rel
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
            data = f.read()
    elif image.source == "GENERATED" and not probe:
        image.pack()
        data = image.packed_file.data if image.packed_file is not None else None
    if data is None:
        return None, ".exr" if image.is_float else ".png"
    ext = next((e for magic, e in _MAGIC if data.startswith(magic)), os.path.splitext(image.filepath)[1] or ".png")
    return data, ext.lower()


def _write_engine_files(plan, out_dir):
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
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.write("\n")
    written.append(plan["json"])
    if plan["tres"]:
        with open(os.path.join(out_dir, plan["tres"]), "w", encoding="utf-8") as f:
            f.write(engines.godot_tres(plan["asset"], data["engines"]["godot"]))
        written.append(plan["tres"])
    return written


def _record(out_dir, written, lib_rel, source, plans):
    manifest = load_manifest(out_dir)
    for rel in written:
        manifest["files"][rel] = _sha256(os.path.join(out_dir, rel))
    manifest["libraries"][lib_rel] = {"source": source, "assets": [p["asset"] for p in plans]}
    with open(os.path.join(out_dir, MANIFEST), "w", encoding="utf-8") as f:
        json.dump(manifest, f, indent=2, sort_keys=True)
        f.write("\n")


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
