"""Apply parallax to the materials of .blend files, save them and optionally render them, unattended.

Every material gets a status: applied, updated (it had parallax and something differed), skipped (it
already matches, or has no height at all) or failed (with the reason: also a height the add-on cannot
take, such as a Displacement on coordinates it cannot trace). The height map is found by
api.find_height: a Displacement node feeding the output wins, then a Bump's image, then the one
Non-Color image texture that only a height could be, then --height. Inputs are opened with scripts
disabled and never modified unless --in-place; outputs go to OUT/<stem>.blend and are not overwritten
without --force. Exit status: 0 when nothing failed, 1 when something failed (the rest still ran), 2 for
bad usage found before any work."""

import argparse
import fnmatch
import glob
import json
import math
import os
import shutil
import sys
import tempfile
import time

from . import dask_batch, devices, guard, isolate, names, options, safe_io

MAX_FRAME = 1048574  # Blender's MAXFRAME: scene frames lie in [-MAX_FRAME, MAX_FRAME]
HELP = "apply parallax to every material of .blend files (and render them), with a JSON report"


def add_arguments(parser):
    parser.add_argument("files", nargs="+", metavar="FILE.blend", help="input .blend files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder: DIR/<stem>.blend, renders")
    parser.add_argument("--report", metavar="PATH", help="JSON report (default DIR/report.json)")
    parser.add_argument("--materials", metavar="GLOB", default="*", help="only materials whose name matches")
    options.add_parallax_arguments(parser)
    parser.add_argument(
        "--optimize",
        type=float,
        metavar="TEXELS",
        help="then api.optimize each file's scene: the cheapest settings within TEXELS for its cameras and frames",
    )
    parser.add_argument("--render", action="store_true", help="render the scene's frames to DIR/<stem>/")
    parser.add_argument("--frames", metavar="A..B", help="with --render: these frames, not the scene's range")
    devices.add_argument(parser)  # --device CPU|CUDA|OPTIX|HIP|ONEAPI|METAL
    parser.add_argument("--shard", metavar="K/N", help="do only the K-th of N parts of the (file, frame) work")
    parser.add_argument("--dry-run", action="store_true", help="report what would happen; write no .blend")
    parser.add_argument("--in-place", action="store_true", help="save the changes into the input files")
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    dask_batch.add_arguments(parser)  # --scheduler, --chunk, --retries


class Usage(Exception):
    """Bad usage found before any work (exit status 2)."""


def run(args):
    try:
        plan = _plan(args)
        lock = guard.claim(plan["out"], [os.path.dirname(plan["report"])], plan["shard"])
    except (Usage, guard.Refused) as err:
        print("error: {}".format(err), file=sys.stderr)
        return 2
    with lock, isolate.Stop() as stop:
        try:
            job = Batch(args, plan)
            job.prepare(stop)
            if args.scheduler:  # the same work as a Dask graph (tools/dask_batch.py)
                report = dask_batch.run(job, stop, lambda text: _say(args, text))
            else:
                report = job.run(stop)
        except (Usage, dask_batch.Unusable) as err:
            print("error: {}".format(err), file=sys.stderr)
            return 2
    path = plan["report"]
    try:
        safe_io.write_json(path, report, replace_link=args.force, indent=1)
    except OSError as err:  # a full disk: the old report (if any) stays whole; say so, never "ok"
        print("error: cannot write the report {!r}: {}".format(path, guard.why(err)), file=sys.stderr)
        return 1
    if stop.signal is not None:
        _say(args, "report: {} (interrupted by {}: rerun the same command to go on)".format(path, stop.signal.name))
        return isolate.EXIT_STATUS[stop.signal]
    _say(args, "report: {} ({})".format(path, "ok" if report["ok"] else "something failed"))
    return 0 if report["ok"] else 1


# --------------------------------------------------------------------------------------------------
# Checks before any work: everything that makes the command wrong, not a file


def _plan(args):
    problem = dask_batch.check(args)
    if problem:
        raise Usage(problem)
    settings = options.settings_from_args(args)
    _check_settings(settings, args)
    if not args.out.strip():
        raise Usage("--out is empty; give the output folder, e.g. --out out")
    files = [os.path.abspath(f) for f in args.files]
    for f in files:
        if not os.path.isfile(f):
            raise Usage("input file {!r} does not exist; check the path".format(f))
        if not f.endswith(".blend"):
            raise Usage("input file {!r} is not a .blend file".format(f))
    if len(set(files)) != len(files):
        raise Usage("an input file is given twice; give each once")
    out = os.path.abspath(args.out)
    stems = [os.path.splitext(os.path.basename(f))[0] for f in files]
    if not args.in_place and len(set(stems)) != len(stems):
        raise Usage("two inputs have the same name, so their outputs in {!r} would collide; rename one".format(out))
    frames = _frames(args.frames) if args.frames else None
    if args.frames and not args.render:
        raise Usage("--frames needs --render")
    if args.report and os.path.isdir(args.report):
        raise Usage(
            "--report {} is a folder; give a file name, e.g. {}".format(
                args.report, os.path.join(args.report, "report.json")
            )
        )
    if args.device and not args.render:
        raise Usage("--device needs --render")
    shard = _shard(args.shard) if args.shard else (1, 1)
    # --in-place writes through a link to the file it points at (the link stays a link)
    outputs = {
        f: os.path.realpath(f) if args.in_place else os.path.join(out, s + ".blend") for f, s in zip(files, stems)
    }
    for f, o in outputs.items():
        if o == f and not args.in_place:
            raise Usage("output {!r} would replace its input; choose another --out or pass --in-place".format(o))
    default_report = "report.json" if shard == (1, 1) else "report-{}-of-{}.json".format(*shard)
    return {
        "settings": settings,
        "files": files,
        "outputs": outputs,
        "stems": dict(zip(files, stems)),
        "out": out,
        "frames": frames,
        "shard": shard,
        "report": os.path.abspath(args.report or os.path.join(out, default_report)),
    }


def _check_settings(settings, args):
    """The option values every material would refuse (a layer count of 0, a negative scale...), checked
    with the settings' own validation on a stand-in height."""
    from .._deps import node_groups
    from ..api import errors

    if args.layers is not None and (args.min_layers is not None or args.max_layers is not None):
        raise Usage("give --layers (a fixed count) or --min-layers/--max-layers (adaptive), not both")
    if args.layers is not None and args.auto_layers is not None:
        raise Usage("--auto-layers chooses the layer count; drop --layers")
    try:
        if "scale" in settings:
            errors.depth_scale(settings["scale"])
        if "midlevel" in settings:
            errors.finite("midlevel", settings["midlevel"])
        spec = node_groups.GroupSpec(
            method=settings.get("method", "relief" if "refine_steps" in settings else "pom"),
            layers=settings.get("layers", 32),
            adaptive=settings.get("adaptive", False),
            min_layers=settings.get("min_layers", 1),
            max_layers=settings.get("max_layers", node_groups.spec.MAX_LAYERS),
            refine_steps=settings.get("refine_steps", 0),
            height=node_groups.HeightSource(image="check"),
        )
        spec.validate()
    except (errors.ParallaxError, node_groups.SpecError) as err:
        raise Usage(str(err)) from None
    if args.auto_layers is not None and not 0 < args.auto_layers < math.inf:
        raise Usage("--auto-layers takes an error budget in texels above 0, e.g. 0.5")
    if args.optimize is not None and not 0 < args.optimize < math.inf:
        raise Usage("--optimize takes an error budget in texels above 0, e.g. 0.5")
    if args.optimize is not None and args.auto_layers is not None:
        raise Usage("--optimize chooses the method and layers itself; drop --auto-layers")
    problem = options.target_problem(args) or options.shadow_problem(args) or options.cone_limit_problem(args)
    if problem:
        raise Usage(problem)


def _frames(text):
    try:
        a, b = (int(x) for x in text.split(".."))
    except ValueError:
        raise Usage("--frames {!r}: give a range A..B, e.g. 1..24".format(text)) from None
    if b < a:
        raise Usage("--frames {!r}: the range ends before it starts".format(text))
    if -MAX_FRAME > a or b > MAX_FRAME:  # Blender's own limit: a longer range is a typo, not a film
        raise Usage("--frames {!r}: frames go from {} to {} in Blender".format(text, -MAX_FRAME, MAX_FRAME))
    return a, b


def _shard(text):
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise Usage("--shard {!r}: give K/N, e.g. 1/4 (the first of four parts)".format(text)) from None
    if not 1 <= k <= n:
        raise Usage("--shard {!r}: K must be from 1 to N".format(text))
    return k, n


def _say(args, text):
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------------
# The work


def open_untrusted(path):
    """Open a .blend file without running the scripts it carries (drivers and text blocks stay off)."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)


class Batch:
    """One run: the shard's share of the (file, frame) work, in a deterministic order. Each file's work
    (`_file`) runs in a child process (isolate.run_child), so a file that crashes Blender fails alone."""

    def __init__(self, args, plan):
        self.args = args
        self.plan = plan
        self.t0 = time.perf_counter()
        self.done = 0
        self.total = 0
        self.jobs = []
        self.resumed = {}  # input -> its entry in the interrupted run's report (what is complete)
        self.publish = lambda entry: None  # in a child: hands the entry so far to the parent

    def prepare(self, stop=None):
        """Split the work and check that the outputs this shard writes (its .blend files, frames and report)
        do not exist unless --force (Usage: exit status 2, nothing done). Outputs that the report of an
        interrupted run with the same settings marks complete are kept and not done again (a resume).
        Without --frames, --render reads each file's frame range (in a child process; changes nothing)."""
        previous = self._previous()
        work = self._work(stop)
        k, n = self.plan["shard"]
        mine = [item for i, item in enumerate(work) if i % n == k - 1]
        first = {}
        for i, (path, _frame) in enumerate(work):
            first.setdefault(path, i)
        for path in self.plan["files"]:
            frames = [frame for f, frame in mine if f == path and frame is not None]
            owner = first[path] % n == k - 1  # the shard with the file's first item saves its output
            output = self.plan["outputs"][path]
            before = previous.get(path) or {}
            saved = owner and bool(before.get("saved")) and before.get("output") == output and os.path.isfile(output)
            kept = {r["frame"]: r for r in before.get("renders", []) if r.get("path") and not r.get("error")}
            kept = {f: r for f, r in kept.items() if f in frames and os.path.isfile(r["path"])}
            if saved or kept:
                self.resumed[path] = dict(before, renders=[kept[f] for f in frames if f in kept])
            left = [f for f in frames if f not in kept]
            if owner and not saved and not self.args.dry_run and not self.args.in_place:
                self._not_there(output)
            if not self.args.dry_run:
                folder = os.path.join(self.plan["out"], self.plan["stems"][path])
                if left and os.path.islink(folder):
                    raise Usage(safe_io.link_problem(folder))
                for frame in left:
                    for name in glob.glob(os.path.join(glob.escape(folder), "{:04d}.*".format(frame))):
                        self._not_there(name)
                    self._not_there(os.path.join(folder, FILE_OUTPUTS, "{:04d}".format(frame)))
            if frames or owner:
                self.jobs.append((path, left, owner and not saved))
                self.total += len(left) if left else int(owner and not saved)
        report = self.plan["report"]
        if os.path.islink(report) or (not previous and os.path.isfile(report) and os.path.getsize(report) > 0):
            self._not_there(report)  # an empty one (a write that failed) never blocks a rerun; a link always does

    def _previous(self):
        """{input: entry} of the report an interrupted run of the same settings and shard left at the report
        path (a rerun resumes it); {} for none, another kind of run, or with --force (everything again)."""
        try:
            with open(self.plan["report"], encoding="utf-8") as f:
                old = json.load(f)
        except (OSError, ValueError):
            return {}
        k, n = self.plan["shard"]
        same = old.get("settings") == _plain(self.plan["settings"]) and old.get("shard") == "{}/{}".format(k, n)
        if self.args.force or not old.get("interrupted") or not same or old.get("dry_run") != self.args.dry_run:
            return {}
        return {f["input"]: f for f in old.get("files", []) if isinstance(f, dict) and "input" in f}

    def _not_there(self, path):
        """Outputs are never overwritten silently: an existing one (or a link, even dangling) is bad usage
        without --force; with --force a link is replaced, never written through."""
        if os.path.islink(path) and not self.args.force:
            raise Usage(
                "output {!r} is a symbolic link; pass --force to replace the link (its target is never written)".format(
                    path
                )
            )
        if os.path.lexists(path) and not self.args.force:
            raise Usage("output {!r} exists; pass --force to overwrite it or choose another --out".format(path))

    def run(self, stop=None):
        k, n = self.plan["shard"]
        files = []
        for path, frames, save in self.jobs:
            stopped = stop.signal if stop is not None else None
            if stopped is not None:
                files.append(self._not_run(path, save, stopped))
            elif not frames and not save:  # complete in the interrupted run's report
                files.append(dict(self.resumed[path], resumed=True))
            else:
                files.append(self._isolated(path, frames, save, stop))
        interrupted = stop.signal.name if stop is not None and stop.signal is not None else None
        ok = all(not f.get("error") and all(m["status"] != "failed" for m in f["materials"]) for f in files)
        ok = ok and all(r.get("error") is None for f in files for r in f["renders"]) and interrupted is None
        return {
            "ok": ok,
            "dry_run": self.args.dry_run,
            "shard": "{}/{}".format(k, n),
            "settings": _plain(self.plan["settings"]),
            "seconds": round(time.perf_counter() - self.t0, 3),
            "interrupted": interrupted,
            "files": files,
        }

    def _isolated(self, path, frames, save, stop):
        """_file(path, frames, save) in a child process, its entry merged with what a resumed run kept; a
        crash is this file's error (the signal or exit status and the child's last output)."""
        spec = {
            "args": vars(self.args),
            "plan": self.plan,
            "path": path,
            "frames": frames,
            "save": save,
            "done": self.done,
            "total": self.total,
            "elapsed": time.perf_counter() - self.t0,
        }
        result, failure = isolate.run_child("batch", spec, stop=stop, relay=_relay(self.args.quiet))
        result = result or {}
        entry = result.get("entry") or self._not_run(path, save, None)
        done = result.get("done", self.done)
        if failure is not None:
            entry["error"] = "{}{}".format("" if stop is None or stop.signal is None else "interrupted: ", failure)
            if stop is not None and stop.signal is not None:
                entry["interrupted"] = True
            done = self.done + (len(frames) if frames else int(save))
            _say(
                self.args,
                "[{}/{}] {} failed: {}".format(done, self.total, guard.printable(self.plan["stems"][path]), failure),
            )
        self.done = done
        before = self.resumed.get(path)
        if before is not None:  # a resume: what the interrupted run finished, then what this one did
            if not save and before.get("saved"):
                entry.update(output=before["output"], saved=True)
            entry["renders"] = before.get("renders", []) + entry["renders"]
            entry["resumed"] = True
        return entry

    def _not_run(self, path, save, stopped):
        entry = {"input": path, "output": self.plan["outputs"][path] if save else None, "saved": False}
        entry.update(materials=[], renders=[])
        if stopped is not None:
            entry["interrupted"] = True
        return entry

    def _work(self, stop=None):
        """Every (file, frame) pair in order (frame None without --render): what shards split."""
        ranges = {}
        if self.args.render and not self.plan["frames"]:
            ranges = _scene_ranges(self.plan["files"], stop, quiet=self.args.quiet)
        work = []
        for path in self.plan["files"]:
            if not self.args.render:
                work.append((path, None))
                continue
            frames = self.plan["frames"] or ranges.get(path)
            if frames is None:  # it cannot be opened: one item, that fails with the reason when run
                work.append((path, None))
                continue
            work += [(path, frame) for frame in range(frames[0], frames[1] + 1)]
        return work

    def _tick(self, text):
        self.done += 1
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        _say(self.args, "[{}/{}] {}  ETA {:.0f}s".format(self.done, self.total, text, eta))
        self.publish(self.entry)

    def _file(self, path, frames, save):
        import bpy

        from .. import api

        stem = guard.printable(self.plan["stems"][path])
        output = self.plan["outputs"][path] if save else None  # None: another shard saves it
        entry = self.entry = {"input": path, "output": output, "saved": False, "materials": [], "renders": []}
        try:
            # --in-place saves the file a link points at: open that, so '//' paths mean the same on save
            open_untrusted(os.path.realpath(path) if self.args.in_place else path)
        except Exception as err:  # a corrupt or unreadable file fails alone; the others still run
            entry["error"] = "cannot open: {}".format(err)
            self._tick("{} failed to open".format(stem))
            return entry
        renamed = names.fix_invalid_names()  # bpy cannot read them; the output carries the new names
        if renamed:
            entry["renamed_invalid_names"] = renamed
        fallback = None
        if self.args.height:
            try:
                fallback = api.resolve_image(self.args.height)
            except api.ParallaxError as err:
                entry["error"] = str(err)
        chosen = [
            m for m in bpy.data.materials if not m.is_grease_pencil and fnmatch.fnmatchcase(m.name, self.args.materials)
        ]
        # A linked material may share a local one's name: order by name, then library.
        chosen.sort(key=lambda m: (m.name, m.library.filepath if m.library else ""))
        for material in chosen:
            if isolate.stop_requested():  # a safe point: nothing of this file is saved
                entry["interrupted"] = True
                return entry
            result = self._material(material, fallback)
            entry["materials"].append(result)
            self.publish(entry)
            _say(
                self.args,
                "[{}/{}] {} {} {} ({})".format(
                    self.done + 1,
                    self.total,
                    stem,
                    guard.printable(material.name),
                    result["status"],
                    guard.printable(result["reason"]),
                ),
            )
        if self.args.optimize is not None:
            ours = [m for m in chosen if api.has_record(m) and m.library is None]
            try:
                entry["optimize"] = api.optimize(
                    bpy.context.scene, budget_texels=self.args.optimize, apply=not self.args.dry_run, materials=ours
                )
            except api.ParallaxError as err:  # e.g. no camera: the file fails, the others still run
                entry["error"] = "optimize: {}".format(err)
        if output is not None and not self.args.dry_run:
            try:
                rebuilt = options.prepare_for_target(self.args)  # zone groups, for a 4.x --target-blender
                if rebuilt:
                    entry["rebuilt_unrolled"] = rebuilt
                _save(output, self.plan["out"], in_place=self.args.in_place, force=self.args.force)
                entry["saved"] = True
            except Exception as err:
                reason = guard.why(err)
                hint = "" if "disk full" in reason else " (is the disk full?)"
                entry["error"] = "cannot save {!r}: {}{}".format(output, reason, hint)
        if save and not frames:  # with --render the items are frames
            self._tick("{} {}".format(stem, "checked" if self.args.dry_run else _saved(entry)))
        for frame in frames:
            if isolate.stop_requested():  # after each render: Cycles may have swallowed a SIGINT
                entry["interrupted"] = True
                break
            entry["renders"].append(self._render(stem, frame))
            self.publish(entry)
        return entry

    def _material(self, material, fallback):
        from .. import api

        result = {"material": material.name}
        if material.library is not None:
            result["library"] = material.library.filepath
        settings = dict(self.plan["settings"])
        try:
            settings = options.resolve_light(settings)  # --light: that Sun of this file
            if not api.has_record(material):
                found = api.find_height(material, fallback)
                result["height_found"] = found.how
                if found.candidates:
                    result["candidates"] = found.candidates
                if not found.ok:  # a height the add-on cannot take fails; no height at all is skipped
                    return dict(result, status="failed" if found.has_height else "skipped", reason=found.reason)
                settings.update(found.settings)
            status, reason = api.apply_or_update(material, **settings)
            if self.args.auto_layers is not None:
                status, reason = self._auto_layers(material, status, reason)
        except api.ForeignRecord as err:  # a forged or damaged px_state: reported, never acted on
            return dict(result, status="failed", foreign=True, reason=str(err))
        except api.ParallaxError as err:
            return dict(result, status="failed", reason=str(err))
        except Exception as err:  # a bug or a Blender error: this material fails, the batch goes on
            return dict(result, status="failed", reason="unexpected {}: {}".format(type(err).__name__, err))
        result.update(status=status, reason=reason)
        applied = api.settings(material)
        result["settings"] = {
            k: applied[k]
            for k in (
                "method",
                "layers",
                "adaptive",
                "min_layers",
                "max_layers",
                "refine_steps",
                "units",
                "scale",
                "loop",
                "engine_layers",
            )
        }
        result["settings"]["scale"] = float("{:.6g}".format(applied["scale"]))  # as typed, not float32's tail
        result["settings"]["height"] = applied["height"]["image"] or applied["height"]["group"]
        if applied["shadow"]:  # its Sun: "" follows the scene's strongest
            result["settings"].update({k: applied[k] for k in ("shadow", "shadow_steps", "shadow_softness", "light")})
        result["reads"] = _reads(applied)
        if applied["unrouted"]:
            result["unrouted"] = applied["unrouted"]
            result["reason"] += "; {} texture(s) inside node groups keep the flat UV: {}".format(
                len(applied["unrouted"]), ", ".join(applied["unrouted"])
            )
        if applied["vector"]:  # traced behind the textures' Mapping (Node Wrangler, Poly Haven layouts)
            result["vector"] = applied["vector"]
            result["reason"] += "; traced on {}".format(applied["vector"])
        if applied["replaced_bumps"]:
            result["replaced_bumps"] = applied["replaced_bumps"]
            result["reason"] += "; Bump node(s) {} gave way to the relief's normal (--bumps KEEP keeps them)".format(
                ", ".join(repr(n) for n in applied["replaced_bumps"])
            )
        if applied["other_coordinates"]:
            result["other_coordinates"] = applied["other_coordinates"]
            result["reason"] += "; {} texture(s) on other coordinates keep them: {}".format(
                len(applied["other_coordinates"]), ", ".join(applied["other_coordinates"])
            )
        if applied["traced_bumps"]:  # each runs the whole trace three times (api.fix_bumps)
            result["traced_bumps"] = applied["traced_bumps"]
            result["reason"] += "; Bump {} read(s) the traced UV: the trace runs 3 times (api.fix_bumps)".format(
                ", ".join(applied["traced_bumps"])
            )
        if self.args.dry_run:
            predicted = api.predict_error(material, cameras=_cameras())
            result["predicted"] = _prediction(predicted)
        return result

    def _auto_layers(self, material, status, reason):
        from .. import api

        layers, predicted, met = api.smallest_layers(material, self.args.auto_layers, cameras=_cameras())
        if layers is None:
            return status, "{}; no auto layers: {}".format(reason, predicted.reason)
        key = "max_layers" if api.settings(material)["adaptive"] else "layers"
        if api.settings(material)[key] != layers:
            api.update(material, **{key: layers})
            if status == "skipped":
                status, reason = "updated", "changed {}".format(key)
        verdict = "within" if met else "over"
        return status, "{}; auto layers {} (predicted p95 {:.3g} texel, {} {:g})".format(
            reason, layers, predicted.p95, verdict, self.args.auto_layers
        )

    def _render(self, stem, frame):
        """Render one frame into a new folder inside OUT/<stem>/, with every compositor File Output node
        and disk cache pointed inside it too, then move what it wrote to OUT/<stem>/ (the frame) and
        OUT/<stem>/file_outputs/<frame>/ (the File Outputs): nothing a file asks for lands outside
        --out, and nothing there is overwritten without --force."""
        import bpy

        scene = bpy.context.scene
        folder = os.path.join(self.plan["out"], stem)
        entry = {"frame": frame}
        if self.args.dry_run:
            entry["path"] = None
            self._tick("{} frame {} (dry run: not rendered)".format(stem, frame))
            return entry
        work = None
        try:
            safe_io.make_dirs(folder, self.plan["out"])
            work = tempfile.mkdtemp(prefix=".render-{:04d}-".format(frame), dir=folder)
            redirected = confine_render_outputs(work)
            used = devices.use(self.args.device, scene)
            if used:
                entry["device"] = "{}: {}".format(self.args.device, ", ".join(used))
            scene.frame_set(frame)
            scene.render.filepath = os.path.join(work, "")
            path = scene.render.frame_path(frame=frame)
            scene.render.filepath = path
            t = time.perf_counter()
            bpy.ops.render.render(write_still=True)
            entry.update(seconds=round(time.perf_counter() - t, 3))
            entry.update(_collect(work, path, folder, frame, redirected, self.args.force))
        except (safe_io.UnsafeOutput, RenderRefused, devices.Unavailable) as err:
            entry["error"] = str(err)
        except Exception as err:  # one frame failing leaves the others to run
            entry["error"] = str(err)
        finally:
            if work is not None:
                shutil.rmtree(work, ignore_errors=True)
        self._tick("{} frame {} {}".format(stem, frame, "failed" if entry.get("error") else "rendered"))
        return entry


def child(spec, publish):
    """In a child process (isolate.run_child): one file's work (Batch._file), or the frame ranges of
    files (`probe`); `publish` hands the parent what is done so far."""
    if "probe" in spec:
        ranges = {}
        for path in spec["probe"]:
            ranges[path] = _scene_range(path)
            publish({"ranges": ranges})
        return {"ranges": ranges}
    plan = dict(spec["plan"], frames=tuple(spec["plan"]["frames"]) if spec["plan"]["frames"] else None)
    plan["shard"] = tuple(plan["shard"])
    job = Batch(argparse.Namespace(**spec["args"]), plan)
    options.bake_limits(job.args, "batch")
    job.done, job.total, job.t0 = spec["done"], spec["total"], job.t0 - spec["elapsed"]
    job.publish = lambda entry: publish({"entry": entry, "done": job.done})
    entry = job._file(spec["path"], spec["frames"], spec["save"])
    return {"entry": entry, "done": job.done}


def _scene_ranges(paths, stop, quiet):
    """{path: (first, last) frame or None} of the scenes the files open with, read in child processes:
    a file that crashes the reader is None (its one item fails when run) and the reading goes on."""
    ranges, todo = {}, list(paths)
    while todo and (stop is None or stop.signal is None):
        result, failure = isolate.run_child("batch", {"probe": todo}, stop=stop, relay=_relay(quiet))
        ranges.update({p: tuple(r) if r else None for p, r in ((result or {}).get("ranges") or {}).items()})
        todo = [p for p in todo if p not in ranges]
        if failure is None:
            break
        if todo:
            ranges[todo.pop(0)] = None  # the file it crashed on
    return ranges


def _relay(quiet):
    return (lambda line: None) if quiet else None


def _saved(entry):
    return "saved" if entry["saved"] else "failed to save"


def _plain(settings):
    """The settings as the report's JSON holds them (what a resume compares)."""
    return json.loads(json.dumps(settings))


FILE_OUTPUTS = "file_outputs"  # OUT/<stem>/file_outputs/<frame>/<node>/: what File Output nodes wrote


class RenderRefused(Exception):
    """A render whose outputs cannot be kept under --out (the frame fails with this reason)."""


def _save(output, out, *, in_place, force):
    """Save the open file to `output`: written as a temp file beside it and renamed (never through a
    link; --in-place resolved links before), with no `.blend1` backup of an output; --in-place keeps
    Blender's one `.blend1` backup of the input it replaces."""
    import bpy

    if in_place:
        folder = os.path.dirname(output)
    else:
        folder = safe_io.make_dirs(os.path.dirname(output), out)
    filepaths = bpy.context.preferences.filepaths
    versions = filepaths.save_version
    filepaths.save_version = 0
    try:
        with safe_io.replacing(output, replace_link=force, suffix=".blend") as tmp:
            bpy.ops.wm.save_as_mainfile(filepath=tmp, check_existing=False)
            guard.check_blend(tmp)  # before the rename: a truncated save never takes the output's place
            if in_place and os.path.isfile(output):
                backup = output + "1"
                if not os.path.islink(backup):
                    shutil.copy2(output, backup)
    finally:
        filepaths.save_version = versions
    return folder


def _file_name(name):
    """A file-name part with no folder in it: separators and leading dots go."""
    cleaned = "".join("_" if c in "/\\:" or ord(c) < 32 else c for c in name).lstrip(". ")
    return cleaned[:100] or "unnamed"


def confine_render_outputs(work):
    """Point every compositor File Output node (in any compositor node tree, groups included) into
    `work`/<index>_<node>/, with file and slot names that cannot climb out, and every disk cache that
    a frame change may write into `work` too. Returns {folder name in work: "tree/node"}. Raises
    RenderRefused for a File Output that cannot be changed (in a linked node tree)."""
    import bpy

    redirected = {}
    trees = sorted(
        (t for t in bpy.data.node_groups if t.bl_idname == "CompositorNodeTree"),
        key=lambda t: (t.library.filepath if t.library else "", t.name),
    )
    index = 0
    for tree in trees:
        for node in sorted(tree.nodes, key=lambda n: n.name):
            if node.bl_idname != "CompositorNodeOutputFile":
                continue
            if tree.library is not None or not tree.is_editable:
                raise RenderRefused(
                    "File Output node {!r} is in node tree {!r} linked from {!r}: its paths cannot be kept under "
                    "--out, so the render is refused; make the tree local or remove the node".format(
                        node.name, tree.name, tree.library.filepath if tree.library else "?"
                    )
                )
            index += 1
            name = "{:02d}_{}".format(index, _file_name(node.name))
            node.directory = os.path.join(work, FILE_OUTPUTS, name, "")
            node.file_name = _file_name(os.path.basename(node.file_name.replace("\\", "/")))
            for item in node.file_output_items:
                item.name = _file_name(item.name)
            redirected[name] = "{}/{}".format(tree.name, node.name)
    _confine_caches(os.path.join(work, "caches"))
    return redirected


def _confine_caches(folder):
    """Disk caches (point caches, fluid domains) write as frames change: off, or into `folder`."""
    import bpy

    for obj in bpy.data.objects:
        if obj.library is not None:
            continue
        for mod in obj.modifiers:
            cache = getattr(mod, "point_cache", None)
            if cache is not None and cache.use_disk_cache:
                cache.use_disk_cache = False
            domain = getattr(mod, "domain_settings", None)
            if domain is not None:
                domain.cache_directory = os.path.join(folder, _file_name(obj.name))
        for psys in obj.particle_systems:
            if psys.point_cache.use_disk_cache:
                psys.point_cache.use_disk_cache = False
    for scene in bpy.data.scenes:
        world = scene.rigidbody_world
        if world is not None and world.point_cache is not None and world.point_cache.use_disk_cache:
            world.point_cache.use_disk_cache = False


def _collect(work, frame_path, folder, frame, redirected, force):
    """Move what a render wrote in `work` to its place under `folder`; an existing file there is kept
    (the frame fails) unless force. Returns the report's path and file_outputs."""
    found = {}
    final = None
    if os.path.isfile(frame_path):
        final = os.path.join(folder, os.path.basename(frame_path))
        safe_io.move(frame_path, final, replace=force)
    written = os.path.join(work, FILE_OUTPUTS)
    target = os.path.join(folder, FILE_OUTPUTS, "{:04d}".format(frame))
    for root, dirs, files in os.walk(written):
        dirs.sort()
        for name in sorted(files):
            src = os.path.join(root, name)
            rel = os.path.relpath(src, written)
            dst = os.path.join(target, rel)
            safe_io.make_dirs(os.path.dirname(dst), folder)
            safe_io.move(src, dst, replace=force)
            node = redirected.get(rel.split(os.sep)[0], "?")
            found.setdefault(node, []).append(dst)
    out = {"path": final}
    if found:
        out["file_outputs"] = found
    if final is None:
        raise RenderRefused("the render wrote no frame at {!r}".format(frame_path))
    return out


def _scene_range(path):
    """The frame range of the scene a file opens with, or None when it cannot be opened."""
    import bpy

    try:
        open_untrusted(path)
    except RuntimeError:
        return None
    scene = bpy.context.scene
    if scene is None:
        return None
    return scene.frame_start, scene.frame_end


def _cameras():
    import bpy

    return [o for o in bpy.context.scene.objects if o.type == "CAMERA"]


def _reads(applied):
    from .._deps import node_groups

    keys = ("method", "layers", "adaptive", "min_layers", "max_layers", "refine_steps")
    options = {k: bool(applied.get(k)) for k in ("shading_normal", "curvature")}  # their reads too
    shadow = {"shadow": applied["shadow"], "shadow_steps": applied["shadow_steps"]} if applied.get("shadow") else {}
    return node_groups.GroupSpec(**{k: applied[k] for k in keys}, **options, **shadow).reads


def _prediction(p):
    if not p.ok:
        return {"reason": p.reason}
    out = {"mean": round(float(p.mean), 5), "p95": round(float(p.p95), 5), "points": int(p.n), "curved": p.curved}
    if p.shadow == p.shadow:  # not NaN: a shadow, against the exact shadow ray
        out["shadow"] = round(float(p.shadow), 5)
    if p.note:
        out["note"] = p.note
    return out


def main(argv):
    """`blender -b ... -P batch_script.py -- ARGS` and tests: parse ARGS as the batch command's."""
    parser = argparse.ArgumentParser(prog="batch", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))
