"""Benchmark, not a test: the same batch work (FILES .blend files, FRAMES frames each, rendered) as a plain
run, as two `--shard` processes side by side, and as `--scheduler local:2`; files/min and frames/min of
each, the per-task overhead of Dask (a no-op task in bulk, and the batch's task time against its wall
time) and the cold start (a LocalCluster of 2 up, and bpy's first import in a worker).

    .venv/bin/python scripts/bench_distributed.py [--files 4] [--frames 3] [--resolution 64] [--json PATH]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]  # the tests' file builders: the same files as the tests'


def build(folder, files, resolution):
    import blendfiles

    from parallax_addon import scenes

    paths = []
    for i in range(files):
        blendfiles.scene_with_camera(resolution=resolution)
        height = blendfiles.height_image(folder, "h{}".format(i), blendfiles.field(i + 1))
        blendfiles.with_unlinked_height("Mat{}".format(i), height, scenes.plane("P{}".format(i)))
        paths.append(blendfiles.save(os.path.join(folder, "f{}.blend".format(i))))
    scenes.reset()
    return paths


def batch(args):
    return subprocess.Popen(
        [sys.executable, "-m", "parallax_addon", "batch", *args, "--quiet"], cwd=ROOT, stderr=subprocess.PIPE
    )


def timed(procs):
    t = time.perf_counter()
    procs = procs()
    for p in procs:
        _, err = p.communicate(timeout=3600)
        if p.returncode != 0:
            sys.exit("a batch failed: {}".format(err.decode()[-2000:]))
    return time.perf_counter() - t


def dask_costs():
    import logging

    from distributed import Client, LocalCluster

    t = time.perf_counter()
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster,
        Client(cluster) as client,
    ):
        up = time.perf_counter() - t
        t = time.perf_counter()
        client.gather(client.map(_import_bpy, range(2), pure=False))
        first_bpy = time.perf_counter() - t
        n = 500
        t = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        noop = (time.perf_counter() - t) / n
    return {
        "cluster_up_s": round(up, 2),
        "first_bpy_import_s": round(first_bpy, 2),
        "noop_task_ms": round(noop * 1e3, 2),
    }


def _import_bpy(_):
    import bpy  # noqa: F401


def _noop(x):
    return x


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--files", type=int, default=4)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    costs = dask_costs()  # first: LocalCluster's workers inherit sys.path, which bpy's import here changes
    with tempfile.TemporaryDirectory(prefix="bench-distributed-") as tmp:
        files = build(tmp, args.files, args.resolution)
        work = [*files, "--render", "--frames", "1..{}".format(args.frames)]
        out = lambda name: ["--out", os.path.join(tmp, name)]
        runs = {
            "plain": timed(lambda: [batch(work + out("plain"))]),
            # each shard its own --out: the --out lock refuses a second run on the same folder, shards included
            "2 x --shard": timed(
                lambda: [batch(work + out("shard{}".format(k)) + ["--shard", "{}/2".format(k)]) for k in (1, 2)]
            ),
            "--scheduler local:2": timed(lambda: [batch(work + out("dask") + ["--scheduler", "local:2"])]),
        }
        with open(os.path.join(tmp, "dask", "report.json")) as f:
            report = json.load(f)
        task_s = sum(t["seconds"] for e in report["files"] for t in e["tasks"])
        tasks = sum(len(e["tasks"]) for e in report["files"])
    n_frames = args.files * args.frames
    rows = [
        {
            "run": k,
            "seconds": round(s, 1),
            "files_per_min": round(args.files / s * 60, 1),
            "frames_per_min": round(n_frames / s * 60, 1),
        }
        for k, s in runs.items()
    ]
    print("| run | seconds | files/min | frames/min |\n|---|---:|---:|---:|")
    for r in rows:
        print("| {run} | {seconds} | {files_per_min} | {frames_per_min} |".format(**r))
    busy = task_s / (2 * runs["--scheduler local:2"])
    print(
        "\n{} files x {} frames at {} px, 1 sample; Dask: {} tasks, {:.1f} s in tasks, the 2 workers busy {:.0%} of "
        "the wall time; LocalCluster of 2 up in {cluster_up_s} s, bpy's first import in a worker {first_bpy_import_s}"
        " s, a no-op task {noop_task_ms} ms in bulk".format(
            args.files, args.frames, args.resolution, tasks, task_s, busy, **costs
        )
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"runs": rows, "dask": dict(costs, tasks=tasks, task_seconds=round(task_s, 2))}, f, indent=1)


if __name__ == "__main__":
    main()
