"""`batch --scheduler`: the batch's work as a Dask graph, run by workers that share the filesystem.

One apply-and-save task per file, then render tasks per (file, chunk of --chunk frames) that open the
saved output, sent when the file's apply task is done; no more tasks are out than worker threads. Tasks
run in the worker process itself (bpy imports there in about 0.5 s): a file that crashes Blender kills
its worker, the nanny restarts it, the scheduler reruns the task elsewhere and, after --retries reruns,
gives up on it (KilledWorker: that file fails with the reason, the rest goes on). Every task is
idempotent: the .blend and frames are written under a temporary name and renamed, and a rerun replaces
what an earlier attempt of the same task wrote (the checks before any work made sure nothing else was
there). Workers run one thread (--nthreads 1) and must not import bpy before the first task (a worker
preload that does crashes it: bpy then runs in a thread other than the one that imported it).
Dask is optional: imported only here, only with --scheduler."""

import collections
import os
import sys
import time
import uuid

INSTALL = '.venv/bin/pip install "distributed==2026.11.0"  (or: pip install "parallax-addon[dask]")'


def add_arguments(parser):
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the work on Dask: local:N (N worker processes on 127.0.0.1) or tcp://HOST:PORT of a running "
        "`dask scheduler`; workers must see the inputs and --out at the same paths",
    )
    parser.add_argument("--chunk", type=int, default=1, metavar="K", help="with --scheduler: K frames per render task")
    parser.add_argument(
        "--retries", type=int, default=2, metavar="R", help="with --scheduler: rerun a task whose worker died R times"
    )


def check(args):
    """Why the --scheduler options are wrong ("" when they are right or absent); Dask's absence included."""
    if not args.scheduler:
        if args.chunk != 1 or args.retries != 2:
            return "--chunk and --retries need --scheduler"
        return ""
    if args.shard:
        return "--scheduler splits the work itself; drop --shard"
    if args.in_place:
        return (
            "--scheduler reruns a task whose worker died, which would apply twice over an --in-place input; use --out"
        )
    if args.chunk < 1:
        return "--chunk takes a frame count of 1 or more"
    if args.retries < 0:
        return "--retries takes 0 or more"
    if _workers(args.scheduler) is None and not args.scheduler.startswith("tcp://"):
        return "--scheduler {!r}: give local:N (e.g. local:2) or tcp://HOST:PORT".format(args.scheduler)
    try:
        import distributed  # noqa: F401
    except ImportError:
        return "--scheduler needs Dask distributed, which is not installed; install it with: {}".format(INSTALL)
    return ""


def _workers(address):
    if not address.startswith("local:"):
        return None
    try:
        n = int(address[len("local:") :])
    except ValueError:
        return None
    return n if n >= 1 else None


class Unusable(Exception):
    """The cluster cannot do the work (unreachable, no workers, inputs not visible): exit status 2."""


def run(job, stop, say):
    """Run a prepared batch.Batch on the cluster; its report (today's schema plus per-file `tasks`)."""
    import dask

    args = job.args
    with dask.config.set({"distributed.scheduler.allowed-failures": args.retries}):
        cluster, client = _connect(args.scheduler)
        try:
            _check_workers(client, job)
            previous = _set_allowed_failures(client, args.retries)
            try:
                return _Run(job, client, stop, say).run()
            finally:
                _set_allowed_failures(client, previous)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _connect(address):
    import logging

    from distributed import Client, LocalCluster

    n = _workers(address)
    try:
        if n is not None:  # loopback only: nothing listens beyond this machine
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            return cluster, Client(cluster)
        return None, Client(address, timeout=20)
    except (OSError, TimeoutError) as err:
        raise Unusable("cannot reach the Dask scheduler {!r}: {}".format(address, err)) from None


def _check_workers(client, job):
    """Every worker must import the add-on and see each input and --out at the same path, before any work."""
    try:
        client.wait_for_workers(1, timeout=60)
    except TimeoutError:
        raise Unusable("no Dask worker joined the scheduler within 60 s; start `dask worker ADDRESS`") from None
    threads = client.nthreads()
    many = sorted(w for w, n in threads.items() if n != 1)
    if many:  # bpy is not thread-safe: a worker runs one task at a time, always in the same thread
        raise Unusable(
            "Dask worker {} has {} threads; start workers with --nthreads 1".format(many[0], threads[many[0]])
        )
    paths = list(job.plan["files"]) + [job.plan["out"]]
    try:
        seen = client.run(_missing, paths)
    except Exception as err:  # e.g. the add-on is not importable there
        raise Unusable(
            "a Dask worker cannot run the batch ({}: {}); install the add-on and bpy there or set PYTHONPATH".format(
                type(err).__name__, err
            )
        ) from None
    for worker, missing in sorted(seen.items()):
        if missing:
            raise Unusable(
                "Dask worker {} cannot see {!r}: workers read inputs and write --out on a shared filesystem at the "
                "same paths".format(worker, missing[0])
            )


def _missing(paths):
    return [p for p in paths if not os.path.exists(p) or (os.path.isdir(p) and not os.access(p, os.W_OK | os.X_OK))]


def _set_allowed_failures(client, value):
    """The scheduler's allowed-failures (a remote scheduler's own setting; restored after the run)."""

    def swap(dask_scheduler=None, value=value):
        old = dask_scheduler.allowed_failures
        dask_scheduler.allowed_failures = value
        return old

    return client.run_on_scheduler(swap)


class _Run:
    def __init__(self, job, client, stop, say):
        self.job, self.client, self.stop, self.say = job, client, stop, say
        self.args = job.args
        self.entries = {}  # input -> its report entry
        self.tasks = {}  # future key -> (input, kind, frames)
        self.done, self.total = 0, job.total
        self.frames = {path: frames for path, frames, _save in job.jobs}
        self.starts = collections.Counter()  # task key -> how many times a worker started it
        self.later = {}  # input -> its frame chunks, queued when its apply task is done
        self.unsent = set()  # inputs with tasks never sent (stopped by a signal)

    def run(self):
        token = uuid.uuid4().hex[:8]
        topic = "parallax-starts-" + token  # each task says on this topic that a worker started it
        spec = {"args": dict(vars(self.args), quiet=True), "plan": self.job.plan, "drop_paths": _blender_paths()}
        spec["topic"] = topic
        self.client.subscribe_topic(topic, lambda event: self.starts.update([event[1]]))
        try:
            return self._run(spec, token)
        finally:
            self.client.unsubscribe_topic(topic)

    def _submit(self, item):
        """Submit one queued task: ("apply", path, None, None) or ("render", path, frames, applied entry)."""
        kind, path, frames, applied = item
        i = [j[0] for j in self.job.jobs].index(path)
        stem = _key_part(self.job.plan["stems"][path])
        if kind == "apply":
            key = "parallax-apply-{}-{}-{}".format(self.token, i, stem)
            future = self.client.submit(_apply_task, self.spec, path, key=key, pure=False)
        else:
            key = "parallax-render-{}-{}-{}-{}-{}".format(self.token, i, stem, frames[0], frames[-1])
            future = self.client.submit(_render_task, self.spec, path, frames, applied, key=key, pure=False)
        self.tasks[key] = (path, kind, frames or [])
        return future

    def _run(self, spec, token):
        from distributed import wait

        from . import isolate

        self.spec, self.token = spec, token
        queue = collections.deque()
        for path, frames, save in self.job.jobs:
            base = self.job.resumed.get(path)
            if not frames and not save:  # complete in the interrupted run's report
                self.entries[path] = dict(base, resumed=True)
                continue
            self.entries[path] = dict(base, renders=list(base["renders"]), resumed=True) if base else None
            chunks = [frames[a : a + self.args.chunk] for a in range(0, len(frames), self.args.chunk)]
            if save:  # its renders are queued when it is done (a render never waits on a lost result)
                queue.append(("apply", path, None, None))
                self.later[path] = chunks
            else:
                queue.extend(("render", path, chunk, None) for chunk in chunks)
        pending, until = set(), None
        while pending or (queue and until is None):
            if until is None and self.stop is not None and self.stop.signal is not None:
                # SIGINT/SIGTERM: nothing more starts; the running tasks finish (their frames are written
                # and must be in the report, or a rerun would refuse them), for at most GRACE_S
                self.unsent = {item[1] for item in queue}
                queue.clear()
                until = time.monotonic() + isolate.GRACE_S
            if until is not None and (time.monotonic() > until or not pending):
                self.client.cancel(list(pending))
                break
            # no more tasks out than worker threads: a task waiting on a worker that dies would count as
            # one of its attempts (Dask's allowed-failures), so tasks wait here instead
            room = sum(self.client.nthreads().values()) - len(pending)
            while queue and (room > 0 or not pending) and until is None:
                pending.add(self._submit(queue.popleft()))
                room -= 1
            try:  # a bounded wait, so that a signal is seen within a second
                done, pending = wait(pending, timeout=1, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for future in done:
                queue.extend(self._gather(future, submit=until is None))
                future.release()  # results gathered as they arrive, nothing held
        return self._report()

    def _gather(self, future, submit=True):
        """Merge a finished task into its file's entry; returns the render tasks it lets start (to queue)."""
        from distributed import KilledWorker

        key = future.key
        path, kind, frames = self.tasks.pop(key)
        stem = _printable(self.job.plan["stems"][path])
        task = {"task": kind, "key": key}
        if kind == "render":
            task["frames"] = [frames[0], frames[-1]]
        try:
            result = future.result()
        except KilledWorker as err:  # a task that killed its worker every time
            ours = err.task == key
            task.update(worker=getattr(err.last_worker, "address", None), attempts=self.args.retries + 1 if ours else 0)
            why = "killed its Dask worker {} times (a crash); gave up after --retries {}".format(
                self.args.retries + 1, self.args.retries
            )
            result = self._failed(path, kind, frames, why)
        except Exception as err:  # cancelled, or a bug in the task
            task.update(worker=None, attempts=None)
            result = self._failed(path, kind, frames, "{}: {}".format(type(err).__name__, err))
        else:
            task.update(worker=result.pop("worker"), attempts=None, seconds=result.pop("seconds"))
        entry = self._entry(path)
        if kind == "apply":
            renders = entry["renders"]
            entry.update(result["entry"])
            entry["renders"] = renders + entry["renders"]
            for m in result["entry"]["materials"]:
                line = [m["material"], m["status"], m["reason"]]
                self.say("[{}/{}] {} {} {} ({})".format(self.done + 1, self.total, stem, *map(_printable, line)))
            if not self.frames[path]:
                self._tick("{} {}".format(stem, "checked" if self.args.dry_run else _saved(entry)))
            chunks = self.later.pop(path, []) if submit else []
            if chunks and "seconds" not in task:  # the apply task failed: its frames are not rendered
                why = "not rendered: the apply task failed: " + entry["error"]
                entry["renders"] += [{"frame": f, "error": why} for c in chunks for f in c]
                for f in [f for c in chunks for f in c]:
                    self._tick("{} frame {} failed".format(stem, f))
                chunks = []
            entry.setdefault("tasks", []).append(task)
            applied = {"entry": {k: entry.get(k) for k in ("saved", "error")}}
            return [("render", path, chunk, applied) for chunk in chunks]
        else:
            entry["renders"] += result["renders"]
            entry["renders"].sort(key=lambda r: r["frame"])
            for r in result["renders"]:
                self._tick("{} frame {} {}".format(stem, r["frame"], "failed" if r.get("error") else "rendered"))
        entry.setdefault("tasks", []).append(task)
        return []

    def _failed(self, path, kind, frames, why):
        if kind == "apply":
            entry = {"input": path, "output": self.job.plan["outputs"][path], "saved": False, "materials": []}
            return {"entry": dict(entry, renders=[], error=why)}
        return {"renders": [{"frame": f, "error": why} for f in frames]}

    def _entry(self, path):
        if self.entries.get(path) is None:
            self.entries[path] = {"input": path, "output": None, "saved": False, "materials": [], "renders": []}
        return self.entries[path]

    def _tick(self, text):
        self.done += 1
        elapsed = time.perf_counter() - self.job.t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        self.say("[{}/{}] {}  ETA {:.0f}s".format(self.done, self.total, text, eta))

    def _report(self):
        from .batch import _plain

        interrupted = self.stop.signal.name if self.stop is not None and self.stop.signal is not None else None
        files = []
        for path, _frames, save in self.job.jobs:
            entry = self.entries.get(path) or self.job._not_run(path, save, interrupted)
            left = path in self.later or path in self.unsent or any(t[0] == path for t in self.tasks.values())
            if interrupted and left:
                entry["interrupted"] = True
            for task in entry.get("tasks", []):  # the starts counted as they were announced
                if task["attempts"] is None:
                    task["attempts"] = max(1, self.starts[task["key"]])
            entry["tasks"] = sorted(entry.get("tasks", []), key=lambda t: (t["task"] != "apply", t.get("frames")))
            files.append(entry)
        ok = all(not f.get("error") and all(m["status"] != "failed" for m in f["materials"]) for f in files)
        ok = ok and all(r.get("error") is None for f in files for r in f["renders"]) and interrupted is None
        return {  # the plain run's schema, plus the scheduler and each file's tasks
            "ok": ok,
            "dry_run": self.args.dry_run,
            "shard": "1/1",
            "settings": _plain(self.job.plan["settings"]),
            "seconds": round(time.perf_counter() - self.job.t0, 3),
            "interrupted": interrupted,
            "scheduler": self.args.scheduler,
            "files": files,
        }


def _key_part(stem):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in stem)[:40]


def _printable(text):
    from .guard import printable  # control characters escaped: a newline in a name cannot forge a line

    return printable(text)


def _saved(entry):
    return "saved" if entry["saved"] else "failed to save"


# --------------------------------------------------------------------------------------------------
# On the workers


def _blender_paths():
    """The sys.path entries bpy added here (its scripts/modules holds bpy's Python half): LocalCluster's workers
    inherit this process's sys.path, and there they would shadow the bpy module itself."""
    import bpy

    local = os.path.realpath(bpy.utils.resource_path("LOCAL"))
    return [p for p in sys.path if os.path.realpath(p).startswith(local + os.sep)]


def _ready(spec):
    """First in every task, before anything imports bpy: a new worker's sys.path without the entries bpy
    adds (bpy imports itself from the module, then adds them), Blender's own lines to its log."""
    if "bpy" not in sys.modules:
        sys.path[:] = [p for p in sys.path if p not in spec["drop_paths"]]
        os.dup2(2, 1)  # file reads, saved frames: to the worker's log (stderr), not stdout


def _batch(spec, force=None):
    import argparse

    _ready(spec)
    from . import batch

    args = dict(spec["args"])
    if force is not None:
        args["force"] = force
    plan = dict(spec["plan"], frames=tuple(spec["plan"]["frames"]) if spec["plan"]["frames"] else None)
    plan["shard"] = tuple(plan["shard"])
    return batch.Batch(argparse.Namespace(**args), plan)


def _started(spec):
    """Announce on the run's topic that this worker starts the task: the client counts the attempts."""
    from distributed import get_worker

    try:
        worker = get_worker()
    except ValueError:
        return
    worker.log_event(spec["topic"], worker.get_current_task())


def _where():
    from distributed import get_worker

    try:
        return get_worker().address
    except ValueError:
        return None


def _apply_task(spec, path):
    """Apply and save one file (Batch._file without frames); the .blend is written by temp + rename."""
    t = time.perf_counter()
    _ready(spec)
    _started(spec)
    job = _batch(spec)
    output = job.plan["outputs"][path]
    _remove(os.path.dirname(output), ".{}.*.tmp.blend".format(os.path.basename(output)[:80]))  # a killed attempt's
    entry = job._file(path, [], True)
    outside = _outside_images(path)
    if outside:
        entry["external_images"] = outside
    return {"entry": entry, "worker": _where(), "seconds": round(time.perf_counter() - t, 3)}


def _outside_images(path):
    """The image files the open file reads that are not packed and lie outside the input's folder: another
    machine without shared storage will not have them (pack with `bat pack` first)."""
    import bpy

    folder = os.path.dirname(os.path.realpath(path))
    found = set()
    for image in bpy.data.images:
        if image.source not in ("FILE", "SEQUENCE", "TILED") or image.packed_file is not None or not image.filepath:
            continue
        real = os.path.realpath(bpy.path.abspath(image.filepath, library=image.library))
        if os.path.commonpath([real, folder]) != folder:
            found.add(real)
    return sorted(found)


def _render_task(spec, path, frames, applied):
    """Render `frames` of the saved output. A rerun replaces the frames an earlier attempt moved into place
    (the checks before any work found none there, so whatever is there is this task's own)."""
    _ready(spec)
    _started(spec)
    from . import batch

    t = time.perf_counter()
    job = _batch(spec, force=True)
    job.entry = {}  # what Batch._tick publishes (nothing, here)
    stem = _printable(job.plan["stems"][path])
    output = job.plan["outputs"][path]
    folder = os.path.join(job.plan["out"], job.plan["stems"][path])
    for frame in frames:  # a killed attempt's render folders (only this task renders these frames)
        _remove(folder, ".render-{:04d}-*".format(frame))
    renders = []
    entry = (applied or {}).get("entry")
    if job.args.dry_run:
        renders = [job._render(stem, f) for f in frames]
    elif entry is not None and "cannot open" in (entry.get("error") or ""):
        renders = []  # as a plain run: a file that cannot be opened has no frames
    elif entry is not None and not entry["saved"]:
        renders = [{"frame": f, "error": "not rendered: {!r} was not saved".format(output)} for f in frames]
    else:
        try:
            batch.open_untrusted(output)
        except Exception as err:
            renders = [{"frame": f, "error": "cannot open {!r}: {}".format(output, err)} for f in frames]
        else:
            renders = [job._render(stem, f) for f in frames]
    return {"renders": renders, "worker": _where(), "seconds": round(time.perf_counter() - t, 3)}


def _remove(folder, pattern):
    import glob
    import shutil

    for stale in glob.glob(os.path.join(glob.escape(folder), pattern)):
        if os.path.isdir(stale) and not os.path.islink(stale):
            shutil.rmtree(stale, ignore_errors=True)
        else:
            os.unlink(stale)
