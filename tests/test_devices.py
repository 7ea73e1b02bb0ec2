"""batch --device: the Cycles device of every render. CPU renders what the default does; a GPU kind this
machine lacks fails each frame with the reason (exit 1) instead of falling back to the CPU unseen. The
GPU kinds themselves are not rendered here (no GPU on this machine).

What is checked: `--device CPU` equals the default render; a missing GPU kind fails the frame with the
reason ("no CUDA device on this machine")."""

import json
import os
import subprocess
import sys

import blendfiles
import bpy
import numpy as np

from parallax_addon import scenes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def batch(*args):
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "batch", *map(str, args), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc.returncode, proc.stderr


def pixels(path):
    image = bpy.data.images.load(str(path), check_existing=False)
    try:
        return np.array(image.pixels[:])
    finally:
        bpy.data.images.remove(image)


def test_device(fresh, tmp_path):
    blendfiles.scene_with_camera(resolution=32)
    height = blendfiles.height_image(tmp_path, "h", blendfiles.field(1))
    blendfiles.with_unlinked_height("Mat", height, scenes.plane("P"))
    src = blendfiles.save(tmp_path / "a.blend")
    scenes.reset()
    render = ("--render", "--frames", "1..1")
    assert batch(src, "--out", tmp_path / "plain", *render)[0] == 0
    assert batch(src, "--out", tmp_path / "cpu", *render, "--device", "cpu")[0] == 0
    entry = json.loads((tmp_path / "cpu" / "report.json").read_text())["files"][0]
    assert entry["renders"][0]["device"] == "CPU: CPU"
    same = pixels(tmp_path / "cpu" / "a" / "0001.exr") - pixels(tmp_path / "plain" / "a" / "0001.exr")
    assert np.abs(same).max() <= 1e-6
    code, _ = batch(src, "--out", tmp_path / "cuda", *render, "--device", "CUDA")
    frame = json.loads((tmp_path / "cuda" / "report.json").read_text())["files"][0]["renders"][0]
    if frame.get("error"):  # no CUDA here: said, not rendered on the CPU instead
        assert code == 1 and "no CUDA device on this machine" in frame["error"] and frame.get("path") is None
        assert not (tmp_path / "cuda" / "a" / "0001.exr").exists()
    else:
        assert code == 0 and frame["device"].startswith("CUDA: ")
    code, err = batch(src, "--out", tmp_path / "x", "--device", "CPU")
    assert code == 2 and "--device needs --render" in err
