"""batch --scheduler on Dask distributed, loopback only: a LocalCluster of 2 workers against a plain run
(outputs, report and renders), the real `dask scheduler` / `dask worker` commands with a worker killed by
PID in the middle of a render, a file that crashes Blender every time (beside one whose height lies
outside its folder), --dry-run and --optimize, SIGINT and the resume, the workers' checks and the usage
errors. Renders are 32 px, 1 sample, 2-8 frames; every wait is bounded.

What is checked: `--scheduler local:2` against a plain run (report equal but for times and the tasks,
renders within 1e-6, no temp file left); the real `dask scheduler` and two `dask worker` processes
started and stopped by PID, the worker rendering a frame killed with SIGKILL between Cycles' write and the
move into place (the task reruns: 2 attempts, exit 0, outputs equal); a file that kills its worker every
time fails after `--retries 1` while the others are saved (exit 1); bad usage and an unreachable
scheduler exit 2."""

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import blendfiles
import bpy
import numpy as np
import pytest

from parallax_addon import scenes
from parallax_addon.tools import batch as batch_tool

pytest.importorskip("distributed", reason="make test installs it (requirements.txt)")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = os.path.join(ROOT, "tests")
DASK = os.path.join(os.path.dirname(sys.executable), "dask")
RENDER = ("--render", "--frames", "1..2", "--quiet")


def env(**extra):
    path = os.pathsep.join(filter(None, [ROOT, TESTS, os.environ.get("PYTHONPATH")]))
    return dict(os.environ, PYTHONPATH=path, **extra)


def batch(*args, environ=None):
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "batch", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=400,
        env=environ or env(),
    )
    return proc.returncode, proc.stderr


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """a.blend (an unlinked height) and b.blend (a Displacement), frames 1..2 at 32 px, and a plain run."""
    tmp = tmp_path_factory.mktemp("dask")
    src = tmp / "in"
    src.mkdir()
    for stem, seed in (("a", 1), ("b", 2)):
        blendfiles.scene_with_camera(resolution=32)
        height = blendfiles.height_image(src, stem + "_h", blendfiles.field(seed))
        if stem == "a":
            blendfiles.with_unlinked_height("Mat_a", height, scenes.plane("A"))
        else:
            blendfiles.with_displacement("Mat_b", height, scenes.plane("B"))
        blendfiles.save(src / (stem + ".blend"))
    scenes.reset()
    inputs = [str(src / "a.blend"), str(src / "b.blend")]
    code, err = batch(*inputs, "--out", tmp / "plain", *RENDER)
    assert code == 0, err
    return {"tmp": tmp, "inputs": inputs, "plain": tmp / "plain"}


def normalized(out, plain):
    """The report with this run's folder written as the plain run's, without times and Dask's additions."""
    report = json.loads((out / "report.json").read_text().replace(str(out), str(plain)))

    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in ("seconds", "tasks", "scheduler")}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return strip(report)


def pixels(path):
    image = bpy.data.images.load(str(path), check_existing=False)
    try:
        return np.array(image.pixels[:], dtype=np.float64)
    finally:
        bpy.data.images.remove(image)


def assert_same_as_plain(work, out):
    plain = json.loads((work["plain"] / "report.json").read_text())
    assert normalized(out, work["plain"]) == normalized(work["plain"], work["plain"])
    frames = [r["path"] for f in plain["files"] for r in f["renders"]]
    assert len(frames) == 4 and all(frames)
    for path in frames:
        mine = path.replace(str(work["plain"]), str(out))
        assert np.abs(pixels(mine) - pixels(path)).max() <= 1e-6, mine
    assert sorted(os.listdir(out)) == sorted(os.listdir(work["plain"]))
    assert not glob.glob(str(out / "**" / ".*"), recursive=True), "no temp file or render folder left"


def test_local_cluster_equals_a_plain_run(work):
    out = work["tmp"] / "local"
    code, err = batch(*work["inputs"], "--out", out, "--render", "--frames", "1..2", "--scheduler", "local:2")
    assert code == 0, err
    assert "[4/4]" in err and "ETA" in err, "progress on stderr as a plain run's"
    assert_same_as_plain(work, out)
    report = json.loads((out / "report.json").read_text())
    assert report["scheduler"] == "local:2" and report["ok"]
    for entry in report["files"]:
        tasks = entry["tasks"]
        assert [t["task"] for t in tasks] == ["apply", "render", "render"], "one apply, a render per frame"
        assert all(t["attempts"] == 1 and t["worker"].startswith("tcp://127.0.0.1:") for t in tasks)
        assert all(t["seconds"] > 0 for t in tasks)


def test_dry_run_and_optimize_distribute_the_same_way(work):
    """--dry-run (predictions, no .blend, no frame) and --optimize through one worker equal a plain run's."""
    tmp = work["tmp"] / "dry"
    for extra in (["--dry-run", "--render", "--frames", "1..2"], ["--optimize", "0.5"]):
        name = extra[0].strip("-")
        plain, dist = tmp / (name + "-plain"), tmp / (name + "-dask")
        assert batch(*work["inputs"], "--out", plain, "--quiet", *extra)[0] == 0
        code, err = batch(*work["inputs"], "--out", dist, "--quiet", "--scheduler", "local:1", *extra)
        assert code == 0, err
        assert normalized(dist, plain) == normalized(plain, plain)
        report = json.loads((dist / "report.json").read_text())
        if extra[0] == "--dry-run":
            assert not list(dist.glob("*.blend")) and all(f["materials"][0]["predicted"] for f in report["files"])
        else:
            assert all(f["optimize"] and f["saved"] for f in report["files"])


def start(cmd, log, **extra):
    return subprocess.Popen(cmd, cwd=ROOT, env=env(**extra), stdout=log, stderr=subprocess.STDOUT)


def stop(procs):
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def wait_for(path, seconds, procs=()):
    deadline = time.monotonic() + seconds
    while not os.path.exists(path):
        assert time.monotonic() < deadline, "{} did not appear within {} s".format(path, seconds)
        assert all(p.poll() is None for p in procs), "a process ended early"
        time.sleep(0.1)


def test_real_scheduler_and_workers_with_a_worker_killed_mid_render(work):
    """`dask scheduler` and two `dask worker` processes, started and stopped here by PID; the worker
    rendering a.blend's frame 2 is killed (SIGKILL) after Cycles wrote the frame, before it was moved."""
    tmp = work["tmp"] / "real"
    tmp.mkdir()
    out, sched_file, faults = tmp / "out", tmp / "scheduler.json", tmp / "faults"
    faults.mkdir()
    log = open(tmp / "cluster.log", "wb")
    procs = []
    try:
        procs.append(
            start(
                [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
                + ["--scheduler-file", str(sched_file)],
                log,
            )
        )
        wait_for(sched_file, 60, procs)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            worker = [DASK, "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"]
            procs.append(start(worker + ["--preload", "dask_faults"], log, PARALLAX_FAULTS="pause:" + str(faults)))
        run = subprocess.Popen(
            [sys.executable, "-m", "parallax_addon", "batch", *work["inputs"], "--out", str(out), *RENDER]
            + ["--scheduler", address],
            cwd=ROOT,
            env=env(),
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(run)
        wait_for(faults / "paused", 240, procs)
        pid = int((faults / "paused").read_text())
        assert glob.glob(str(out / "a" / ".render-0002-*" / "*.exr")), "killed with the frame written, not moved"
        os.kill(pid, signal.SIGKILL)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
    finally:
        stop(procs)
        log.close()
    assert_same_as_plain(work, out)
    report = json.loads((out / "report.json").read_text())
    tasks = {
        (os.path.basename(f["input"]), t["task"], tuple(t.get("frames", ()))): t
        for f in report["files"]
        for t in f["tasks"]
    }
    assert tasks[("a.blend", "render", (2, 2))]["attempts"] == 2, "the killed task ran again"
    others = {k: t["attempts"] for k, t in tasks.items() if k != ("a.blend", "render", (2, 2))}
    assert set(others.values()) == {1}, others
    assert all(p.poll() is not None for p in procs), "every process started here is stopped"


def test_a_file_that_crashes_every_time_fails_after_the_retries(work):
    tmp = work["tmp"] / "crash"
    tmp.mkdir()
    shutil.copy(work["inputs"][0], tmp / "crash.blend")
    (tmp / "shot").mkdir()
    (tmp / "tex").mkdir()
    blendfiles.scene_with_camera(resolution=32)  # its height lives outside its folder
    blendfiles.with_unlinked_height(
        "Mat", blendfiles.height_image(tmp / "tex", "h", blendfiles.field(3)), scenes.plane()
    )
    outside = blendfiles.save(tmp / "shot" / "outside.blend")
    scenes.reset()
    inputs = [work["inputs"][0], str(tmp / "crash.blend"), work["inputs"][1], outside]
    preload = env(PARALLAX_FAULTS="crash:crash", DASK_DISTRIBUTED__WORKER__PRELOAD=json.dumps(["dask_faults"]))
    code, err = batch(*inputs, "--out", tmp / "out", "--scheduler", "local:2", "--retries", "1", environ=preload)
    assert code == 1, err
    report = json.loads((tmp / "out" / "report.json").read_text())
    entries = {os.path.basename(f["input"]): f for f in report["files"]}
    assert "killed its Dask worker 2 times" in entries["crash.blend"]["error"]
    assert entries["crash.blend"]["tasks"][0]["attempts"] == 2 and not entries["crash.blend"]["saved"]
    assert entries["a.blend"]["saved"] and entries["b.blend"]["saved"] and not report["ok"]
    assert not (tmp / "out" / "crash.blend").exists()
    assert entries["outside.blend"]["saved"] and entries["outside.blend"]["materials"][0]["status"] == "applied"
    assert entries["outside.blend"]["external_images"] == [os.path.realpath(tmp / "tex" / "h.exr")]
    assert "external_images" not in entries["a.blend"], "its height lies beside it"


def test_usage(work, monkeypatch, capsys):
    out = work["tmp"] / "usage"
    a = work["inputs"][0]
    assert batch_tool.main([a, "--out", str(out), "--scheduler", "local:0"]) == 2
    assert batch_tool.main([a, "--out", str(out), "--scheduler", "local:2", "--shard", "1/2"]) == 2
    assert batch_tool.main([a, "--out", str(out), "--scheduler", "local:2", "--in-place"]) == 2
    assert batch_tool.main([a, "--out", str(out), "--chunk", "2"]) == 2
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    assert batch_tool.main([a, "--out", str(out), "--scheduler", "local:2"]) == 2
    err = capsys.readouterr().err
    assert "local:N" in err and "drop --shard" in err and "--in-place" in err and "need --scheduler" in err
    assert "pip install" in err and "distributed" in err
    code, err = batch(a, "--out", out, "--scheduler", "tcp://127.0.0.1:9")  # nothing listens there
    assert code == 2 and "cannot reach the Dask scheduler" in err, err
    assert not (out / "a.blend").exists()


def test_workers_that_cannot_see_the_inputs_or_run_two_threads_stop_the_run(tmp_path):
    """Before any work (a stand-in client: on loopback every worker sees the same files): a worker that
    lacks an input, or runs 2 threads, is named with the fix; what a worker checks is real (_missing)."""
    from types import SimpleNamespace

    from parallax_addon.tools import dask_batch

    there = tmp_path / "a.blend"
    there.write_bytes(b"")
    gone = str(tmp_path / "elsewhere" / "b.blend")
    assert dask_batch._missing([str(there), str(tmp_path), gone]) == [gone]

    class Client:
        def __init__(self, threads):
            self.threads = threads

        def wait_for_workers(self, n, timeout):
            pass

        def nthreads(self):
            return {"tcp://10.0.0.7:4000": self.threads}

        def run(self, fn, paths):
            return {"tcp://10.0.0.7:4000": fn([p.replace("b.blend", "elsewhere/b.blend") for p in paths])}

    job = SimpleNamespace(plan={"files": [str(there), str(tmp_path / "b.blend")], "out": str(tmp_path)})
    (tmp_path / "b.blend").write_bytes(b"")
    with pytest.raises(dask_batch.Unusable, match="tcp://10.0.0.7:4000 cannot see .*elsewhere/b.blend.*shared"):
        dask_batch._check_workers(Client(1), job)
    with pytest.raises(dask_batch.Unusable, match="has 2 threads; start workers with --nthreads 1"):
        dask_batch._check_workers(Client(2), job)


def test_sigint_stops_between_tasks_and_a_rerun_resumes(work):
    out = work["tmp"] / "sigint"
    cmd = [sys.executable, "-m", "parallax_addon", "batch", *work["inputs"], "--out", str(out)]
    cmd += ["--render", "--frames", "1..8", "--scheduler", "local:1"]
    run = subprocess.Popen(cmd, cwd=ROOT, env=env(), stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        for line in run.stderr:  # ends when the run does: bounded by the deadline and the run's own end
            assert time.monotonic() < deadline, "no progress within 240 s"
            if line.startswith("[1/16]") and "ETA" in line:
                run.send_signal(signal.SIGINT)
                break
        run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(timeout=30)
    assert run.returncode == 130
    report = json.loads((out / "report.json").read_text())
    assert report["interrupted"] == "SIGINT" and not report["ok"]
    rendered = [r["path"] for f in report["files"] for r in f["renders"] if r.get("path")]
    assert 1 <= len(rendered) < 16 and all(map(os.path.isfile, rendered)), "stopped before the end"
    code, err = batch(*cmd[4:])
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    frames = sorted((os.path.basename(f["input"]), r["frame"]) for f in report["files"] for r in f["renders"])
    assert frames == [(stem, n) for stem in ("a.blend", "b.blend") for n in range(1, 9)]
    assert report["ok"] and all(os.path.isfile(r["path"]) for f in report["files"] for r in f["renders"])
    assert not glob.glob(str(out / "**" / ".*"), recursive=True)
