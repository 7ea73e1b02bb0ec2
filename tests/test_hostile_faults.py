"""Hostile files and faults (issue 18): a .blend that segfaults Blender fails alone, SIGTERM leaves a
report that a rerun resumes, a second writer on --out is refused, output folders are checked before
any work, forged add-on records are reported as foreign. Each file is built here; batch and library run
as a pipeline runs them (subprocesses)."""

import json
import os
import signal
import subprocess
import sys

import blendfiles
import bpy
import pytest

from parallax_addon import api, scenes
from parallax_addon.tools import guard

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def command(*args, timeout=300):
    """`python -m parallax_addon ARGS` from the repository root: (exit status, stdout, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return proc.returncode, proc.stdout, proc.stderr


def good_file(path, name="Probe", frames=1):
    """A plane whose material has an unlinked Non-Color height (batch applies parallax to it)."""
    blendfiles.scene_with_camera()
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, frames
    folder = os.path.dirname(str(path))
    height = blendfiles.height_image(folder, name.lower() + "_h", blendfiles.field(1))
    blendfiles.with_unlinked_height(name, height, scenes.plane(name))
    return blendfiles.save(path)


def segfaulting_file(path):
    """The factory scene saved uncompressed, its header's version patched to 2.50: reading it makes
    Blender 5.0's versioning code dereference data that is not there (a segfault, signal 11)."""
    bpy.ops.wm.read_factory_settings(use_empty=False)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, compress=False)
    data = bytearray(open(path, "rb").read())
    assert data[:12] == b"BLENDER17-01" or data[:9] in (b"BLENDER-v", b"BLENDER_v")
    at = 13 if data[:12] == b"BLENDER17-01" else 9
    data[at : at + 4] = b"0250"
    open(path, "wb").write(bytes(data))
    scenes.reset()
    return str(path)


def files_under(folder):
    return sorted(os.path.relpath(os.path.join(r, f), folder) for r, _, fs in os.walk(folder) for f in fs)


def test_a_segfaulting_file_fails_alone_and_the_report_is_complete(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    first = good_file(src / "a.blend")
    crash = segfaulting_file(src / "crash.blend")
    last = good_file(src / "z.blend", name="Last")
    probe = subprocess.run([sys.executable, "-c", _OPEN.format(crash)], capture_output=True, timeout=120)
    assert probe.returncode == -signal.SIGSEGV, "the patched header must crash a plain open (else this proves nothing)"

    out = tmp_path / "out"
    code, _, err = command("batch", first, crash, last, "--out", out, "--layers", "8")
    assert code == 1, err
    report = json.loads((out / "report.json").read_text())
    by_name = {os.path.basename(f["input"]): f for f in report["files"]}
    assert list(by_name) == ["a.blend", "crash.blend", "z.blend"] and report["ok"] is False
    assert "crashed with signal SIGSEGV" in by_name["crash.blend"]["error"]
    assert by_name["a.blend"]["saved"] and by_name["z.blend"]["saved"], "the files after the crash still ran"
    assert [m["status"] for m in by_name["z.blend"]["materials"]] == ["applied"]
    assert not (out / "crash.blend").exists()
    assert "crash failed" in err

    # library: the same crash is that input's error, the others are exported, a report on stdout
    lib = tmp_path / "lib"
    # (batch's output reads its height from the input's folder: allowed by --allow-path)
    code, stdout, err = command(
        "library", crash, out / "a.blend", "--out", lib, "--preview", "none", "--allow-path", src
    )
    assert code == 1, err
    lib_report = json.loads(stdout)
    assert "SIGSEGV" in lib_report["inputs"][0]["error"] and not lib_report["inputs"][1].get("error")
    assert (lib / "a.blend").is_file() and not (lib / "crash.blend").exists()


_OPEN = "import bpy; bpy.ops.wm.open_mainfile(filepath={!r}, load_ui=False, use_scripts=False)"


def test_sigterm_leaves_a_report_that_a_rerun_resumes(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    path = good_file(src / "anim.blend", frames=4)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "parallax_addon", "batch", path, "--out", str(out), "--render", "--layers", "8"]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = []
    for line in proc.stderr:  # progress lines: stop it once the first frame is rendered
        seen.append(line)
        if "frame 1 rendered" in line:
            proc.send_signal(signal.SIGTERM)
            break
    rest = proc.communicate(timeout=240)[1]
    assert proc.returncode == 143, "".join(seen) + rest
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] is False and report["interrupted"] == "SIGTERM"
    entry = report["files"][0]
    assert entry["saved"] and entry.get("interrupted") is True
    done = [r["frame"] for r in entry["renders"] if r.get("path")]
    assert 1 in done and len(done) < 4, "it stopped at the safe point after a render, before the last"
    first = os.path.getmtime(entry["renders"][0]["path"])

    code, _, err = command("batch", path, "--out", out, "--render", "--layers", "8")  # no --force
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and not report.get("interrupted")
    assert [r["frame"] for r in report["files"][0]["renders"]] == [1, 2, 3, 4]
    assert all(os.path.isfile(r["path"]) for r in report["files"][0]["renders"])
    assert os.path.getmtime(report["files"][0]["renders"][0]["path"]) == first, "a finished frame is kept"


def test_a_second_writer_and_unwritable_folders_are_refused_before_any_work(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    path = good_file(src / "a.blend")
    out = tmp_path / "out"
    with guard.claim(str(out)):  # another run holds --out
        code, _, err = command("batch", path, "--out", out)
        assert code == 2 and "another batch or library run is writing into" in err
        code, _, err = command("library", path, "--out", out, "--method", "pom")
        assert code == 2 and "another batch or library run" in err
    assert files_under(out) == []

    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, _, err = command("batch", path, "--out", blocker / "sub")
    assert code == 2 and "cannot write into" in err and "Success" not in err
    code, _, err = command("batch", path, "--out", out, "--report", blocker / "r.json")
    assert code == 2 and "cannot write into" in err
    code, stdout, err = command("library", path, "--out", out, "--report", blocker / "r.json", "--method", "pom")
    assert code == 2 and "cannot write into" in err and stdout == ""
    for cmd in ("batch", "library"):  # --report naming a folder: refused first, not after the work
        code, stdout, err = command(cmd, path, "--out", out, "--report", tmp_path, "--method", "pom")
        assert code == 2 and "is a folder; give a file name" in err and stdout == "", err
    assert files_under(out) == [], "refused before any work: nothing written"


def test_shards_of_one_split_share_out_and_nothing_else_does(fresh, tmp_path):
    """Farm templates start the shards of one split side by side into one --out (their outputs are
    disjoint): shard 1/2 running lets shard 2/2 in, and refuses a whole run, shard 1/2 again and a shard
    of another split; a whole run refuses every shard."""
    src = tmp_path / "in"
    src.mkdir()
    paths = [good_file(src / "a.blend"), good_file(src / "b.blend")]
    out = tmp_path / "out"
    with guard.claim(str(out), shard=(1, 2)):  # shard 1/2 is running
        code, _, err = command("batch", *paths, "--out", out, "--shard", "2/2", "--layers", "8")
        assert code == 0, err
        assert json.loads((out / "report-2-of-2.json").read_text())["ok"]
        for refused, who in (
            ([], "another batch or library run"),
            (["--shard", "1/2"], "shard 1/2"),
            (["--shard", "1/3"], "shards of another --shard split"),
        ):
            code, _, err = command("batch", *paths, "--out", out, "--layers", "8", *refused)
            assert code == 2 and who + " is writing into" in err, (refused, err)
    with guard.claim(str(out)):  # a whole run holds --out
        code, _, err = command("batch", *paths, "--out", out, "--shard", "1/2", "--layers", "8")
        assert code == 2 and "is writing into" in err
    code, _, err = command("batch", *paths, "--out", out, "--shard", "1/2", "--layers", "8")
    assert code == 0, err  # the locks went with their holders
    assert sorted(f.name for f in out.glob("*.blend")) == ["a.blend", "b.blend"]


def forged_file(path):
    """One good material with parallax and three forged records: not JSON, an unknown key, not an object."""
    good_file(path, name="Good")
    good = bpy.data.materials["Good"]
    api.apply(good, height=bpy.data.images["good_h"], layers=8)
    record = json.loads(good[api.STATE_PROP])
    for name, value in [
        ("NotJSON", "{not json"),
        ("Unknown", json.dumps(dict(record, evil="x"))),
        ("NotObject", json.dumps([1, 2, 3])),
        ("BadNodes", json.dumps(dict(record, nodes=[5]))),
    ]:
        mat = blendfiles.material(name, scenes.plane(name, location=(0, 0, -3)))
        mat[api.STATE_PROP] = value
    return blendfiles.save(path)


def test_forged_records_are_foreign_and_the_run_goes_on(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    forged = forged_file(src / "forged.blend")
    with pytest.raises(api.ForeignRecord, match="delete the property"):
        api.settings(bpy.data.materials["NotJSON"])  # the API refuses it too, naming the fix
    other = good_file(src / "other.blend", name="Other")
    api.apply(bpy.data.materials["Other"], height=bpy.data.images["other_h"], layers=8)
    blendfiles.save(other)

    code, _, err = command("batch", forged, other, "--out", tmp_path / "out", "--layers", "16")
    assert code == 1, err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    mats = {m["material"]: m for f in report["files"] for m in f["materials"]}
    for name in ("NotJSON", "Unknown", "NotObject", "BadNodes"):
        assert mats[name]["status"] == "failed" and mats[name]["foreign"] is True, mats[name]
        assert "did not write" in mats[name]["reason"] and "unexpected" not in mats[name]["reason"]
    assert "unknown key(s) 'evil'" in mats["Unknown"]["reason"]
    assert mats["Good"]["status"] == "updated" and mats["Other"]["status"] == "updated"

    code, stdout, err = command("library", forged, other, "--out", tmp_path / "lib", "--preview", "none")
    assert code == 1, err
    lib = json.loads(stdout)
    first, second = lib["inputs"]
    assert not first.get("error") and not second.get("error"), (first, second)
    assert sorted(f["material"] for f in first["failed"] if f.get("foreign")) == [
        "BadNodes",
        "NotJSON",
        "NotObject",
        "Unknown",
    ]
    assert [m["name"] for m in first["materials"]] == ["Good"] and second["materials"]
    assert "Traceback" not in err


def test_a_newline_in_a_material_name_cannot_forge_a_progress_line(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    path = good_file(src / "a.blend", name="Probe")
    bpy.data.materials["Probe"].name = "Evil\n[9/9] forged ok"
    blendfiles.save(path)
    code, _, err = command("batch", path, "--out", tmp_path / "out", "--layers", "8")
    assert code == 0, err
    assert not any(line.startswith("[9/9]") for line in err.splitlines())
    assert "Evil\\n[9/9] forged ok" in err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["files"][0]["materials"][0]["material"] == "Evil\n[9/9] forged ok"


def test_fuzz_contains_every_crash_and_nothing_escapes(tmp_path):
    """The fuzz command on three mutants (a truncation, the 2.50 header that segfaults Blender, a flipped
    header byte): every crash is contained, no escape, and the line the README quotes."""
    code, stdout, err = command("fuzz", "--files", "3", "--out", tmp_path / "fz", timeout=600)
    assert code == 0, err
    line = stdout.strip().splitlines()[-1]
    assert line.startswith("fuzz: 3 files, ") and line.endswith(", 0 escapes"), line
    crashes = int(line.split(", ")[1].split()[0])
    assert crashes >= 2, "the 2.50 header crashes batch's and library's child (else the fuzz proves little)"
    report = json.loads((tmp_path / "fz" / "batch" / "report.json").read_text())
    assert len(report["files"]) == 3 and sum("crashed with signal" in (f.get("error") or "") for f in report["files"])


def test_an_invalid_utf8_material_name_is_renamed_and_the_file_runs(fresh, tmp_path):
    """bpy raises UnicodeDecodeError reading such a name: batch renames it (reported) and goes on."""
    src = tmp_path / "in"
    src.mkdir()
    good_file(src / "bad.blend", name="QQQQBAD")
    path = str(src / "bad.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    data = open(path, "rb").read()
    assert data.count(b"MAQQQQBAD\0") == 1
    open(path, "wb").write(data.replace(b"MAQQQQBAD\0", b"MAQ\xff\xfeQBAD\0"))
    code, _, err = command("batch", path, "--out", tmp_path / "out", "--layers", "8")
    assert code == 0 and "UnicodeDecodeError" not in err, err
    entry = json.loads((tmp_path / "out" / "report.json").read_text())["files"][0]
    assert entry["renamed_invalid_names"] == [{"kind": "material", "renamed_to": "Material (invalid name 1)"}]
    assert [(m["material"], m["status"]) for m in entry["materials"]] == [("Material (invalid name 1)", "applied")]


def _limited(size, *args):
    """The command with every file it (and its children) writes limited to `size` bytes: a write past it
    fails with EFBIG as on a full disk (Python ignores SIGXFSZ)."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=limit,
    )
    return proc.returncode, proc.stderr


def test_a_full_disk_is_reported_truthfully_and_leaves_no_broken_report(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    path = good_file(src / "a.blend")
    out = tmp_path / "out"
    code, err = _limited(16_000, "batch", path, "--out", out, "--layers", "8")  # the .blend does not fit
    assert code == 1 and "Traceback" not in err and "Success" not in err, err
    assert "a failed to save" in err and "a saved" not in err
    entry = json.loads((out / "report.json").read_text())["files"][0]
    assert entry["saved"] is False and "cannot save" in entry["error"] and "disk full" in entry["error"]
    assert files_under(out) == ["report.json"], "no partial .blend, no temp file"

    out2 = tmp_path / "out2"
    code, err = _limited(300, "batch", path, "--out", out2, "--layers", "8")  # not even the report fits
    assert code == 1 and "Traceback" not in err, err
    assert "cannot write the report" in err and "File too large" in err
    assert files_under(out2) == [], "no 0-byte report.json to block a rerun"
    code, _, err = command("batch", path, "--out", out2, "--layers", "8")  # no --force needed
    assert code == 0, err
    assert json.loads((out2 / "report.json").read_text())["files"][0]["saved"] is True


def test_sigint_to_the_process_group_during_a_render_stops_with_130(fresh, tmp_path):
    """Ctrl-C reaches every process of the group, the rendering child too (Cycles swallows it there):
    the run still stops after that frame, writes its report and exits 130, with no traceback."""
    src = tmp_path / "in"
    src.mkdir()
    path = good_file(src / "anim.blend", frames=3)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "parallax_addon", "batch", path, "--out", str(out), "--render", "--layers", "8"]
    proc = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "frame 1 rendered" in line:  # the child is rendering frame 2 now, or about to
            os.killpg(proc.pid, signal.SIGINT)
            break
    rest = proc.communicate(timeout=240)[1]
    text = "".join(seen) + rest
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
    report = json.loads((out / "report.json").read_text())
    assert report["interrupted"] == "SIGINT" and report["ok"] is False
    assert report["files"][0].get("interrupted") is True
    assert len([r for r in report["files"][0]["renders"] if r.get("path")]) < 3
