"""Run one unit of a command's work (one input file) in a child process, so that a crash there (Blender
segfaults on some hostile files) fails that unit alone and the command goes on with the next.

The parent side is `run_child(task, spec)`: it starts `python -m parallax_addon.tools.isolate TASK SPEC
RESULT`, relays the child's output to stderr line by line (progress stays live) and keeps its last lines
for the failure reason. The child calls the task module's `child(spec, publish)`; `publish(result)`
rewrites RESULT atomically after every step, so even a killed child leaves what it finished.

Stopping (SIGINT / SIGTERM): `Stop` installs handlers in the parent that record the signal and pass
SIGTERM on to the running child; in the child the same signals only set a flag that the task reads at
its safe points (`stop_requested()`, between materials and after each render), so a render that
swallows SIGINT is still stopped after it. A child that does not stop within GRACE_S is killed."""

import collections
import json
import os
import signal
import subprocess
import sys
import tempfile

GRACE_S = 60.0  # a child asked to stop finishes its current step (a render) within this, or is killed
TAIL_LINES = 8  # of the child's output, in the failure reason of a crash
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}

_stop = []  # the signals received in this process (parent or child)


def stop_requested():
    """The signal (SIGINT / SIGTERM) this process was asked to stop by, or None."""
    return _stop[0] if _stop else None


class Stop:
    """In the parent, for the length of a run: SIGINT / SIGTERM are recorded (`signal`) and passed on to
    the running child as SIGTERM, so the work stops at the next safe point and the report is written."""

    def __init__(self):
        self.child = None
        self.saved = {}

    @property
    def signal(self):
        return stop_requested()

    def __enter__(self):
        del _stop[:]
        for sig in EXIT_STATUS:
            try:
                self.saved[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: signals stay as they are
                pass
        return self

    def __exit__(self, *exc):
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
        return False

    def _handle(self, sig, _frame):
        if not _stop:
            _stop.append(signal.Signals(sig))
        child = self.child
        if child is not None and child.poll() is None:
            child.send_signal(signal.SIGTERM)


def signal_name(sig):
    return signal.Signals(sig).name


def run_child(task, spec, stop=None, relay=None):
    """Run `task`'s child(spec, publish) in a child process. Returns (result, failure): result is the
    last published one (None if none was), failure None when the child ended normally, else why not
    (the signal or exit status and its last output lines)."""
    relay = relay or _relay
    with tempfile.TemporaryDirectory(prefix="parallax-child-") as tmp:
        spec_path, result_path = os.path.join(tmp, "spec.json"), os.path.join(tmp, "result.json")
        try:
            with open(spec_path, "w", encoding="utf-8") as f:
                json.dump(spec, f)
        except OSError as err:  # a full disk: this unit fails with the reason, the command goes on
            return None, "could not start: cannot write {}: {}".format(spec_path, err.strerror or err)
        cmd, env, root = _command(task, spec_path, result_path)
        tail = collections.deque(maxlen=TAIL_LINES)
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=root
        )
        if stop is not None:
            stop.child = proc
            if stop.signal is not None:  # asked to stop before it started
                proc.send_signal(signal.SIGTERM)
        try:
            for raw in proc.stdout:
                line = raw.decode("utf-8", "replace").rstrip("\n")
                tail.append(line)
                relay(line)
            code = _wait(proc)
        finally:
            if stop is not None:
                stop.child = None
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        result, final = _read(result_path)
    if code == 0 and final:
        return result, None
    if code < 0:
        how = "crashed with signal {} ({})".format(signal_name(-code), -code)
    else:
        how = "ended with exit status {}".format(code)
    lines = [line for line in tail if line.strip()]
    return result, "{}{}".format(how, "; last output: " + " | ".join(lines) if lines else "")


def _command(task, spec_path, result_path):
    """The child's command line, environment and folder: the same Python and package as this process
    (bpy as a module), or, under a Blender binary, that binary running this file as a script."""
    import bpy

    root = os.path.abspath(__file__)
    for _ in __name__.split("."):  # up to the folder the top-level package is imported from
        root = os.path.dirname(root)
    path = os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
    env = dict(os.environ, PYTHONPATH=path)
    if bpy.app.binary_path:  # a Blender binary: its Python cannot import bpy by itself
        cmd = [bpy.app.binary_path, "-b", "--factory-startup", "--disable-autoexec", "-P", __file__, "--"]
        return cmd + [task, spec_path, result_path], env, root
    return [sys.executable, "-m", __name__, task, spec_path, result_path], env, root


def _wait(proc):
    try:
        return proc.wait(timeout=GRACE_S if stop_requested() else None)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _relay(line):
    print(line, file=sys.stderr, flush=True)


def _read(path):
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None, False
    return data.get("result"), bool(data.get("final"))


def write_json_atomic(path, data, indent=None):
    """Write JSON as a new file beside `path` and rename it over: readers see the old file or the whole
    new one, never a part (a full disk leaves the old file and raises OSError)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=indent)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _child_main(argv):
    import importlib

    task, spec_path, result_path = argv
    for sig in EXIT_STATUS:
        signal.signal(sig, lambda s, _f: _stop.append(signal.Signals(s)) if not _stop else None)
    with open(spec_path, encoding="utf-8") as f:
        spec = json.load(f)
    module = importlib.import_module("{}.{}".format(__package__, task))

    def publish(result, final=False):
        write_json_atomic(result_path, {"result": result, "final": final})

    result = module.child(spec, publish)
    publish(result, final=True)
    return 0


def _main():
    """The child's entry point: hand over to this module as the package imports it (its stop flag is the
    one the tasks read), found from a checkout or an installed extension when run as a script."""
    import importlib

    if __package__:
        package = __package__.rsplit(".", 1)[0]
    else:  # `blender -b -P isolate.py -- ...`
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        import batch_script

        package = batch_script.find_package().__name__
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    return importlib.import_module(package + ".tools.isolate")._child_main(argv)


if __name__ == "__main__":
    sys.exit(_main())
