"""Export the parallax materials of .blend files as an Asset Browser library (one library .blend per
input, a catalog file, previews) with, per material, a JSON of engine parameters and a Godot .tres.

Inputs are opened without their scripts and never saved. Materials that have no parallax get it when
parallax options are given (--method, --layers... as in batch: the height map is found by
api.find_height, or --height). A library file changed since the last export is not overwritten
without --force. Two inputs with a material of the same name: the first keeps it, later ones are
renamed "Name (input)" (so are names that a library file already in the folder, from other inputs,
holds), and the report lists every rename. Report: JSON on stdout; progress on stderr.
Exit status 0, 1 (an input failed, the others were exported) or 2 (bad usage, nothing done)."""

import argparse
import json
import os
import sys

import bpy

from .. import api
from . import catalogs, guard, isolate, library_export, names, options, previews, safe_io

HELP = "export parallax materials as an Asset Browser library, with engine parameters"


def add_arguments(parser):
    parser.add_argument("files", nargs="+", metavar="FILE.blend", help="input .blend files (never modified)")
    parser.add_argument("--out", required=True, metavar="DIR", help="the library folder (created if needed)")
    parser.add_argument("--catalog", metavar="PATH", help="catalog for every asset (default Parallax/<input name>)")
    parser.add_argument("--preview", choices=previews.KINDS, default="plane", help="preview render (default plane)")
    parser.add_argument("--preview-size", type=int, default=previews.SIZE, help="preview pixels (128 or more)")
    parser.add_argument("--no-pack", action="store_true", help="images as files under DIR/textures, not packed")
    parser.add_argument("--force", action="store_true", help="overwrite library files changed since the last export")
    parser.add_argument("--report", metavar="PATH", help="also write the JSON report to PATH")
    parser.add_argument(
        "--allow-path",
        action="append",
        default=[],
        metavar="DIR",
        help="also copy or pack images from files below DIR (repeatable; the input's folder is always allowed)",
    )
    parser.add_argument(
        "--max-image-mb",
        type=float,
        default=library_export.MAX_IMAGE_MB,
        metavar="MiB",
        help="images above this size are not copied or packed; their materials fail (default %(default)g)",
    )
    # The export operator runs this on a copy of the open file: the manifest records the original.
    parser.add_argument("--copy-of", metavar="PATH", help=argparse.SUPPRESS)
    options.add_parallax_arguments(parser)


def run(args):
    problem = _usage_problem(args)
    if problem:
        print("error: {}".format(problem), file=sys.stderr)
        return 2
    sources = [os.path.abspath(f) for f in args.files]
    earlier = []  # same-named inputs of an earlier run into this folder
    lib_names = _library_names(sources, library_export.load_manifest(args.out), args.copy_of, earlier)
    try:
        folders = [os.path.dirname(os.path.abspath(args.report))] if args.report else []
        lock = guard.claim(os.path.abspath(args.out), folders)
    except guard.Refused as err:
        print("error: {}".format(err), file=sys.stderr)
        return 2
    with lock, isolate.Stop() as stop:
        blocked = library_export.refused(args.out, sorted(set(lib_names.values())), args.force)
        blocked += [] if args.force else library_export.shared_links(args.out)  # before any input is opened
        if blocked:
            print("error: {}".format(library_export.refusal_message(args.out, blocked)), file=sys.stderr)
            return 2
        settings = options.settings_from_args(args)
        report = _export_all(args, sources, lib_names, settings, stop)
    report["collisions"] = earlier + report["collisions"]
    text = json.dumps(report, indent=2)
    print(text)
    if args.report:
        try:
            safe_io.write_text(args.report, text + "\n", replace_link=args.force)
        except OSError as err:
            print("error: cannot write the report {!r}: {}".format(args.report, guard.why(err)), file=sys.stderr)
            return 1
    if stop.signal is not None:
        print("library: interrupted by {}: rerun the same command to go on".format(stop.signal.name), file=sys.stderr)
        return isolate.EXIT_STATUS[stop.signal]
    return 1 if report["failed"] or any(e.get("failed") for e in report["inputs"]) else 0


def _export_all(args, sources, lib_names, settings, stop=None):
    """Each input's export in a child process (isolate.run_child, `child` below): a crash fails that
    input alone. The names that earlier inputs took travel to each child and back."""
    taken = _assets_kept(args.out, set(lib_names.values()))  # asset name -> input that has it
    images = {}  # image name -> inputs
    report = {"out": os.path.abspath(args.out), "inputs": [], "collisions": [], "failed": 0}
    for i, source in enumerate(sources, 1):
        entry = {"file": source, "library": lib_names[source], "applied": [], "skipped": []}
        if stop is not None and stop.signal is not None:
            report["inputs"].append(dict(entry, interrupted=True))
            report["interrupted"] = stop.signal.name
            continue
        print("library: [{}/{}] {}".format(i, len(sources), source), file=sys.stderr)
        spec = {"args": vars(args), "source": source, "library": lib_names[source], "settings": settings}
        spec["taken"] = taken
        result, failure = isolate.run_child("library", spec, stop=stop)
        result = result or {}
        entry = result.get("entry") or entry
        report["inputs"].append(entry)
        report["collisions"] += result.get("collisions", [])
        taken.update(result.get("taken", {}))
        for name in result.get("images", []):
            images.setdefault(name, []).append(source)
        if failure is not None:
            entry["error"] = failure
            if stop is not None and stop.signal is not None:
                entry["interrupted"] = True
            print("library: {}: {}".format(os.path.basename(source), failure), file=sys.stderr)
        if entry.get("error") or entry.get("failed"):
            report["failed"] += 1
    for name, where in sorted(images.items()):
        if len(where) > 1:
            report["collisions"].append(
                {"kind": "image", "name": name, "inputs": where, "resolved": "each library file keeps its own"}
            )
    return report


def child(spec, publish):
    """In a child process (isolate.run_child): open one input, apply the options and export it."""
    args = argparse.Namespace(**spec["args"])
    source = spec["source"]
    taken, collisions, images = dict(spec["taken"]), [], []
    entry = {"file": source, "library": spec["library"], "applied": [], "skipped": []}

    def done():
        return {"entry": entry, "taken": taken, "collisions": collisions, "images": images}

    options.bake_limits(args, "library")
    try:
        bpy.ops.wm.open_mainfile(filepath=source, load_ui=False, use_scripts=False)
        renamed = names.fix_invalid_names()
        if renamed:
            entry["renamed_invalid_names"] = renamed
        api.upgrade_groups()  # in memory only: the library holds current groups
        _apply_options(entry, spec["settings"], args.height)
        rebuilt = options.prepare_for_target(args)
        if rebuilt:
            entry["rebuilt_unrolled"] = rebuilt  # zone groups, for --target-blender below 5.0
        for name, reason in sorted(library_export.foreign_materials().items()):
            entry.setdefault("failed", []).append({"material": name, "reason": reason, "foreign": True})
            print("library: {}: failed: {}".format(guard.printable(name), guard.printable(reason)), file=sys.stderr)
        materials = library_export.parallax_materials()
        if not materials and entry.get("failed"):  # say why, not "apply it first"
            raise api.ParallaxError(
                "no material has parallax: "
                + "; ".join("{}: {}".format(f["material"], f["reason"]) for f in entry["failed"])
            )
        for linked in [m for m in bpy.data.materials if m.library is not None and api.has_record(m)]:
            entry["skipped"].append(
                {
                    "material": linked.name,
                    "reason": "linked from {}: export that file".format(linked.library.filepath),
                }
            )
        assets = _asset_names(materials, source, taken, collisions)
        images += sorted({im.name for m in materials for im in library_export.images_of([m])})
        publish(done())
        if isolate.stop_requested():  # before the export: nothing of this input written
            entry["interrupted"] = True
            entry["error"] = "interrupted before its export"
            return done()
        refused = entry.get("failed", [])  # the options' failures; the export's own come after them
        entry.update(
            library_export.export(
                materials,
                args.out,
                source=spec["library"],
                names=assets,
                catalog=args.catalog,
                preview=args.preview,
                preview_size=args.preview_size,
                pack=not args.no_pack,
                force=args.force,
                input_path=args.copy_of or source,
                allow_paths=args.allow_path,
                max_image_mb=args.max_image_mb,
            )
        )
        entry["failed"] = refused + entry.get("failed", [])
        for asset in assets.values():
            taken[asset] = source
        for failed in entry["failed"][len(refused) :]:
            print(
                "library: {}: {}".format(guard.printable(failed["material"]), guard.printable(failed["reason"])),
                file=sys.stderr,
            )
    except (api.ParallaxError, OSError, RuntimeError) as err:
        entry["error"] = str(err)
        print("library: {}: {}".format(os.path.basename(source), guard.printable(err)), file=sys.stderr)
    return done()


def _usage_problem(args):
    missing = [f for f in args.files if not os.path.isfile(f)]
    if missing:
        return "no such file: {}; give existing .blend files".format(", ".join(missing))
    not_blend = [f for f in args.files if not f.lower().endswith(".blend")]
    if not_blend:
        return "{} is not a .blend file".format(", ".join(not_blend))
    if not args.out.strip():
        return "--out is empty; give the library folder, e.g. --out assets/parallax"
    if args.catalog is not None and (not args.catalog.isprintable() or not catalogs.clean_path(args.catalog)):
        return "--catalog {!r}: give a path of printable characters, e.g. Parallax/Bricks".format(args.catalog)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        return "--out {} is a file; give a folder".format(args.out)
    not_dirs = [d for d in args.allow_path if not os.path.isdir(d)]
    if not_dirs:
        return "--allow-path {}: not a folder; give existing folders".format(", ".join(not_dirs))
    if not args.max_image_mb > 0 or args.max_image_mb == float("inf"):
        return "--max-image-mb {}: give a size in MiB above 0, e.g. 512".format(args.max_image_mb)
    if args.report and os.path.isdir(args.report):
        return "--report {} is a folder; give a file name, e.g. {}".format(
            args.report, os.path.join(args.report, "report.json")
        )
    if args.report and not os.path.isdir(os.path.dirname(os.path.abspath(args.report))):
        return "--report {}: cannot write into {}: not an existing folder; create it or choose another path".format(
            args.report, os.path.dirname(os.path.abspath(args.report))
        )
    if args.preview_size < 128 or args.preview_size > 1024:
        return "--preview-size {} is out of range; use 128 to 1024".format(args.preview_size)
    problem = options.target_problem(args) or options.shadow_problem(args) or options.cone_limit_problem(args)
    if problem:
        return problem
    if getattr(args, "auto_layers", None) is not None:
        return "--auto-layers needs the batch command (it predicts per camera); run batch first, then library"
    return ""


def _assets_kept(out_dir, rewritten):
    """The assets of library files already in the folder that this run does not rewrite (an earlier
    export of other inputs): their names are taken too."""
    kept = {}
    for lib, entry in library_export.load_manifest(out_dir)["libraries"].items():
        if lib not in rewritten and os.path.isfile(os.path.join(out_dir, lib)):
            for asset in entry.get("assets", []):
                kept[asset] = entry.get("source", lib)
    return kept


def _library_names(sources, manifest, copy_of, collisions):
    """A library .blend name per input: its name, with _2, _3... for inputs that share a name, in this
    run or with another input an earlier run exported into the folder (the manifest's source): that
    one is kept and the collision reported, as for a material name."""
    recorded = {lib.lower(): e.get("source") for lib, e in manifest["libraries"].items()}
    out, used = {}, set()
    for source in sources:
        origin = copy_of or source
        name = library_export.library_name(source)
        stem = os.path.splitext(name)[0]
        new, count = name, 1
        while new.lower() in used or recorded.get(new.lower(), origin) != origin:
            count += 1
            new = "{}_{}.blend".format(stem, count)
        if recorded.get(name.lower(), origin) != origin:
            collisions.append(
                {
                    "kind": "input",
                    "name": name,
                    "inputs": [recorded[name.lower()], origin],
                    "renamed_to": new,
                    "resolved": "the earlier input keeps {}".format(name),
                }
            )
        used.add(new.lower())
        out[source] = new
    return out


def _apply_options(entry, settings, height_name):
    """Apply / update parallax as the options say (nothing when none is given)."""
    if not settings and not height_name:
        return
    fallback = api.resolve_image(height_name) if height_name else None
    settings = options.resolve_light(settings)  # --light: that Sun of this file (else the file fails)
    for material in bpy.data.materials:
        if material.library is not None or material.node_tree is None or material.users == 0:
            continue
        if api.foreign_problem(material):
            continue  # reported by the export (library_export.foreign_materials)
        if api.has_record(material):
            try:
                status, reason = api.apply_or_update(material, **settings) if settings else ("skipped", "no options")
            except api.ParallaxError as err:
                _refused(entry, material, str(err), failed=True)
                continue
        else:
            found = api.find_height(material, fallback)
            if not found.ok:  # a height the add-on cannot take fails; no height at all is skipped
                _refused(entry, material, found.reason, failed=found.has_height)
                continue
            try:
                status, reason = api.apply_or_update(material, **{**settings, **found.settings})
            except api.ParallaxError as err:
                _refused(entry, material, str(err), failed=True)
                continue
        entry["applied"].append({"material": material.name, "status": status, "reason": reason})


def _refused(entry, material, reason, failed):
    """A material the options did not apply to: `failed` (it has a height the add-on could not take,
    said on stderr) or skipped (no height at all)."""
    entry.setdefault("failed" if failed else "skipped", []).append({"material": material.name, "reason": reason})
    if failed:
        print(
            "library: {}: failed: {}".format(guard.printable(material.name), guard.printable(reason)), file=sys.stderr
        )


def _asset_names(materials, source, taken, collisions):
    """{material name: asset name}: a name an earlier input has becomes "Name (input)" (then " 2"...)."""
    stem = os.path.splitext(os.path.basename(source))[0]
    names = {}
    used = set(taken)
    for material in materials:
        name = material.name
        if name in used:
            new = "{} ({})".format(name, stem)
            n = 2
            while new in used:
                new = "{} ({} {})".format(name, stem, n)
                n += 1
            collisions.append(
                {"kind": "material", "name": name, "inputs": [taken.get(name, source), source], "renamed_to": new}
            )
            name = new
        used.add(name)
        names[material.name] = name
    return names
