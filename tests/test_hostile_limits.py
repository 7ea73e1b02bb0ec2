"""Unbounded work (issue 18): the cone bake shows its progress, stops when asked (nothing changed),
and refuses a height image above a size limit the user can raise (api.set_bake_limits, --max-cone-px)."""

import json
import os
import subprocess
import sys

import blendfiles
import bpy
import numpy as np
import pytest

from parallax_addon import api, cone_maps, scenes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def limits():
    before = api.set_bake_limits()
    yield
    api.set_bake_limits(before["max_size"], before["progress"])


def test_the_bake_reports_progress_and_stops_when_asked():
    depth = np.random.default_rng(1).random((64, 64)).astype(np.float32)
    seen = []
    whole = cone_maps.relaxed_cone_map(depth, exact_radius=4, tile=512, progress=lambda f: seen.append(f))
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 8, seen
    assert np.array_equal(whole, cone_maps.relaxed_cone_map(depth, exact_radius=4, tile=512)), "the same map"
    calls = []
    with pytest.raises(cone_maps.Cancelled):
        cone_maps.relaxed_cone_map(
            depth, exact_radius=4, tile=512, progress=lambda f: calls.append(f) or len(calls) >= 2
        )
    assert len(calls) == 2, "it stopped after the tile that asked"


def _cone_material(tmp_path, size):
    blendfiles.scene_with_camera(resolution=16)
    height = blendfiles.height_image(str(tmp_path), "h", blendfiles.field(1, size))
    return blendfiles.with_unlinked_height("M", height, scenes.plane("Plane")), height


def test_apply_refuses_a_height_above_the_limit_and_a_stopped_bake_changes_nothing(fresh, tmp_path, limits):
    mat, height = _cone_material(tmp_path, 64)
    images = sorted(i.name for i in bpy.data.images)
    before = api.snapshot(mat)
    api.set_bake_limits(max_size=32)
    with pytest.raises(api.ParallaxError, match=r"64x64 px; the cone bake takes at most 32 px.*--max-cone-px"):
        api.apply(mat, height=height, method="cone", layers=8)
    assert api.snapshot(mat) == before and sorted(i.name for i in bpy.data.images) == images

    seen = []
    api.set_bake_limits(max_size=64, progress=lambda name, f: seen.append((name, f)) or True)
    with pytest.raises(api.ParallaxError, match="the cone bake of 'h' was stopped"):
        api.apply(mat, height=height, method="cone", layers=8)
    assert seen == [("h", 1.0)], "asked to stop after its one tile (64 x 64 texels)"
    assert api.snapshot(mat) == before and sorted(i.name for i in bpy.data.images) == images

    api.set_bake_limits(max_size=64, progress=None)
    api.apply(mat, height=height, method="cone", layers=8)
    assert api.settings(mat)["method"] == "cone"
    with pytest.raises(api.ParallaxError, match="max_size must be a whole number"):
        api.set_bake_limits(max_size=True)


def test_batch_limits_the_bake_and_prints_its_progress(fresh, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    _cone_material(src, 64)
    path = blendfiles.save(src / "a.blend")

    def batch(out, *extra):
        proc = subprocess.run(
            [sys.executable, "-m", "parallax_addon", "batch", path, "--out", str(tmp_path / out), "--method", "cone"]
            + list(extra),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        report = tmp_path / out / "report.json"
        return proc.returncode, proc.stderr, json.loads(report.read_text()) if report.exists() else None

    code, err, report = batch("small", "--max-cone-px", "32")
    assert code == 1, err
    material = report["files"][0]["materials"][0]
    assert material["status"] == "failed" and "--max-cone-px" in material["reason"]
    code, err, report = batch("ok")
    assert code == 0, err
    assert "batch: cone bake of h: 100%" in err and report["files"][0]["materials"][0]["status"] == "applied"
    code, err, _ = batch("bad", "--max-cone-px", "0")
    assert code == 2 and "--max-cone-px 0" in err
