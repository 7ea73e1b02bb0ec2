"""The render-farm templates in parallax_addon/farm/: the Open Job Description template checked with
`openjd check` and run with `openjd run` over 3 shards, and the Flamenco 3 job type compiled under Node.js
against a stand-in of Flamenco's author API, its compiled commands then run as the batch. Neither
Deadline Cloud nor a Flamenco Manager is run here.

What is checked: `openjd check` and `openjd run` of the OpenJD template over 3 shards (each file saved
once); the Flamenco job type compiled under Node against a stand-in `author` API
(tests/flamenco_standin.js) and its commands run; the `bat pack` recipe
(test_bat_pack_then_batch_on_a_machine_without_the_originals: a height outside the file's folder, the
originals removed, the batch reads it from the pack)."""

import json
import os
import shutil
import subprocess
import sys

import blendfiles
import pytest

from parallax_addon import scenes
from parallax_addon.tools import batch as batch_tool

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FARM = os.path.join(ROOT, "parallax_addon", "farm")
OPENJD = os.path.join(os.path.dirname(sys.executable), "openjd")
NODE = shutil.which("node")


@pytest.fixture
def inputs(fresh, tmp_path):
    """Three .blend files with an unlinked height each, in one folder."""
    src = tmp_path / "in"
    src.mkdir()
    for i, stem in enumerate("abc"):
        blendfiles.scene_with_camera(resolution=32)
        height = blendfiles.height_image(src, stem + "_h", blendfiles.field(i + 1))
        blendfiles.with_unlinked_height("Mat_" + stem, height, scenes.plane(stem))
        blendfiles.save(src / (stem + ".blend"))
    scenes.reset()
    return src


def reports(out, n):
    return [json.loads((out / "report-{}-of-{}.json".format(k, n)).read_text()) for k in range(1, n + 1)]


def assert_each_file_saved_once(out, n, folder):
    saved = sorted(os.path.basename(f["input"]) for r in reports(out, n) for f in r["files"] if f["saved"])
    assert saved == ["a.blend", "b.blend", "c.blend"], "each input saved by exactly one shard"
    assert all(r["ok"] for r in reports(out, n))
    assert sorted(p for p in os.listdir(out) if p.endswith(".blend")) == saved
    assert all(str(folder) in f["input"] for r in reports(out, n) for f in r["files"])


@pytest.mark.skipif(not os.path.isfile(OPENJD), reason="make test installs openjd-cli (requirements.txt)")
def test_open_job_description_template_checks_and_runs_three_shards(inputs, tmp_path):
    template = os.path.join(FARM, "openjd_batch.yaml")
    check = subprocess.run([OPENJD, "check", template], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "passes validation" in check.stdout, check.stdout + check.stderr
    out = tmp_path / "out"
    params = {
        "InputDir": str(inputs),
        "OutDir": str(out),
        "Shards": 3,
        "BatchCommand": "{} -m parallax_addon batch".format(sys.executable),
        "AddonPath": ROOT,
        "ExtraArgs": "--quiet",
    }
    run = subprocess.run(
        [OPENJD, "run", template, "--job-param", json.dumps(params), "--output", "json"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=str(tmp_path),
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout[run.stdout.index("{") :])
    assert summary["status"] == "success" and summary["chunks_run"] == 3, summary["message"]
    shards = [m["message"] for m in summary["logs"] if m.get("message", "").startswith("Shard(INT) = ")]
    assert shards == ["Shard(INT) = 1", "Shard(INT) = 2", "Shard(INT) = 3"]
    assert_each_file_saved_once(out, 3, inputs)


@pytest.mark.skipif(NODE is None, reason="needs Node.js (/usr/bin/node)")
def test_flamenco_job_type_compiles_to_one_batch_task_per_shard(inputs, tmp_path):
    def compile_job(settings):
        path = tmp_path / "settings.json"
        path.write_text(json.dumps(settings))
        standin = os.path.join(ROOT, "tests", "flamenco_standin.js")
        job = os.path.join(FARM, "parallax_batch.js")
        return subprocess.run([NODE, standin, job, str(path)], capture_output=True, text=True, timeout=60)

    out = tmp_path / "out"
    files = ";".join(str(inputs / (s + ".blend")) for s in "abc")
    script = os.path.join(ROOT, "parallax_addon", "tools", "batch_script.py")
    proc = compile_job({"inputs": files, "out": str(out), "shards": 2, "batch_script": script, "extra_args": "--quiet"})
    assert proc.returncode == 0, proc.stderr
    compiled = json.loads(proc.stdout)
    assert [t["name"] for t in compiled["tasks"]] == ["batch-1-of-2", "batch-2-of-2"]
    parser = batch_tool.argparse.ArgumentParser()
    batch_tool.add_arguments(parser)
    for k, task in enumerate(compiled["tasks"], 1):
        (command,) = task["commands"]
        assert command["type"] == "exec" and command["parameters"]["exe"] == "{blender}"
        args = command["parameters"]["args"]
        assert args[:5] == ["-b", "--factory-startup", "-P", script, "--"]
        batch_args = args[5:]
        assert parser.parse_args(batch_args).shard == "{}/2".format(k), "the batch accepts what was compiled"
        # the Worker would run {blender} with batch_script.py; here the same batch through this Python
        run = subprocess.run(
            [sys.executable, "-m", "parallax_addon", "batch", *batch_args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert run.returncode == 0, run.stderr
    assert_each_file_saved_once(out, 2, inputs)
    missing = compile_job({"inputs": " ; ", "out": str(out), "batch_script": script})
    assert missing.returncode == 1 and "at least one .blend" in missing.stderr


BAT = os.path.join(os.path.dirname(sys.executable), "bat")


@pytest.mark.skipif(not os.path.isfile(BAT), reason="make test installs blender-asset-tracer (requirements.txt)")
def test_bat_pack_then_batch_on_a_machine_without_the_originals(fresh, tmp_path):
    """The packing recipe for farms without shared storage: `bat pack` a file whose height lives outside its
    folder, remove the originals, and the batch still finds the height inside the pack."""
    project = tmp_path / "project"
    (project / "textures").mkdir(parents=True)
    (project / "shots").mkdir()
    blendfiles.scene_with_camera(resolution=32)
    height = blendfiles.height_image(project / "textures", "h", blendfiles.field(1))
    blendfiles.with_unlinked_height("Mat", height, scenes.plane("P"))
    src = blendfiles.save(project / "shots" / "a.blend")
    scenes.reset()
    packed = tmp_path / "packed"
    proc = subprocess.run(
        [BAT, "pack", "-p", str(project), src, str(packed)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    shutil.rmtree(project)  # the farm machine has only the pack
    (blend,) = [os.path.join(r, f) for r, _, fs in os.walk(packed) for f in fs if f.endswith(".blend")]
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "batch", blend, "--out", str(out), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    (entry,) = json.loads((out / "report.json").read_text())["files"]
    assert entry["saved"] and [m["status"] for m in entry["materials"]] == ["applied"]
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(out / "a.blend"), load_ui=False, use_scripts=False)
    image = bpy.data.images["h"]
    found = os.path.realpath(bpy.path.abspath(image.filepath))
    assert found.startswith(str(packed)) and os.path.isfile(found), "the height read from the pack"
