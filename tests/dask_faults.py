"""Faults the Dask tests inject into workers (`dask worker --preload` / distributed.worker.preload), set by
PARALLAX_FAULTS: `crash:STEM` kills the worker with SIGSEGV whenever it opens STEM.blend (a file that
crashes Blender every time); `pause:DIR` makes the first render of a.blend's frame 2 write its worker's
PID to DIR/paused and wait, after Cycles wrote the frame and before it is moved into place, so that the
test can kill the worker by PID in the middle of the render. Nothing here imports bpy at preload time: bpy
imported in a worker's main thread crashes when a task thread uses it, so the faults are put in place by
the first task, in its own thread."""

import os
import signal
import time


def dask_setup(worker):
    from parallax_addon.tools import dask_batch

    real_batch = dask_batch._batch

    def first_batch(spec, force=None):
        job = real_batch(spec, force)
        from parallax_addon.tools import batch

        if dask_batch._batch is first_batch:
            dask_batch._batch = real_batch
            install(batch)
        return job

    dask_batch._batch = first_batch


def install(batch):
    how, _, arg = os.environ.get("PARALLAX_FAULTS", "").partition(":")
    if how == "crash":
        real_open = batch.open_untrusted

        def open_untrusted(path):
            if os.path.basename(path) == arg + ".blend":
                os.kill(os.getpid(), signal.SIGSEGV)
            real_open(path)

        batch.open_untrusted = open_untrusted
    elif how == "pause":
        real_collect = batch._collect

        def collect(work, frame_path, folder, frame, redirected, force):
            marker = os.path.join(arg, "paused")
            if frame == 2 and os.path.basename(folder) == "a" and not os.path.exists(marker):
                with open(marker + ".tmp", "w") as f:
                    f.write(str(os.getpid()))
                os.replace(marker + ".tmp", marker)
                time.sleep(120)  # bounded: the test kills this process long before
            return real_collect(work, frame_path, folder, frame, redirected, force)

        batch._collect = collect
