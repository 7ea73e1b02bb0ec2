"""Values of the wrong type at the scripting API and the CLI (issue 18, API types and options that
slip through): one rule per type everywhere (bools and strings are not numbers, strings are not
bools, lists are not names), each refused with a ParallaxError or exit 2 naming the fix, nothing
changed and nothing written."""

import json
import math
import os
import subprocess
import sys

import blendfiles
import bpy
import pytest

from parallax_addon import api, scenes
from parallax_addon.tools import batch as batch_tool
from parallax_addon.tools import catalogs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def material(fresh, tmp_path):
    blendfiles.scene_with_camera(resolution=16)
    height = blendfiles.height_image(str(tmp_path), "h", blendfiles.field(1, 16))
    return blendfiles.with_unlinked_height("M", height, scenes.plane("Plane")), height


APPLY_BAD = [
    ("clip_edges", "no", "True or False"),
    ("clip_edges", 1, "True or False"),
    ("from_displacement", "no", "True or False"),
    ("adaptive", "no", "True or False"),
    ("invert", "no", "True or False"),
    ("shading_normal", "no", "True or False"),
    ("curvature", 1, "True or False"),
    ("scale", True, "must be a number"),
    ("scale", "0.05", "must be a number"),
    ("reference", "0.5", "must be a number"),
    ("midlevel", "0.5", "must be a number"),
    ("layers", "16", "whole number"),
    ("layers", True, "whole number"),
    ("method", ["pom"], "must be a string"),
    ("uv_map", 5, "must be a string"),
    ("units", 0, "must be a string"),
]


@pytest.mark.parametrize("key,value,message", APPLY_BAD, ids=["{}={!r}".format(k, v) for k, v, _ in APPLY_BAD])
def test_apply_refuses_values_of_the_wrong_type(material, key, value, message):
    mat, height = material
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match=message) as err:
        api.apply(mat, height=height, **{key: value})
    assert key in str(err.value)
    assert api.snapshot(mat) == before and not api.has_record(mat), "nothing changed"


UPDATE_BAD = [
    ("clip_edges", "no", "True or False"),
    ("scale", True, "must be a number"),
    ("scale", "0.05", "must be a number"),
    ("reference", "0.5", "must be a number"),
    ("uv_map", 5, "must be a string"),
    ("method", ["pom"], "must be a string"),
    ("layers", "16", "whole number"),
    ("invert", "yes", "True or False"),
]


@pytest.mark.parametrize("key,value,message", UPDATE_BAD, ids=["{}={!r}".format(k, v) for k, v, _ in UPDATE_BAD])
def test_update_refuses_values_of_the_wrong_type(material, key, value, message):
    mat, height = material
    api.apply(mat, height=height, layers=4)
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match=message):
        api.update(mat, **{key: value})
    assert api.snapshot(mat) == before
    assert api.settings(mat)["clip_edges"] is False


def test_right_types_still_pass(material):
    """The rule is about types, not values: numpy numbers and whole floats are numbers, numpy bools
    are bools."""
    import numpy as np

    mat, height = material
    api.apply(mat, height=height, layers=np.int64(4), scale=np.float32(0.04), clip_edges=np.bool_(True))
    s = api.settings(mat)
    assert s["layers"] == 4 and math.isclose(s["scale"], 0.04, rel_tol=1e-6) and s["clip_edges"] is True
    api.update(mat, layers=6.0, clip_edges=False, reference=1)
    s = api.settings(mat)
    assert s["layers"] == 6 and s["clip_edges"] is False and s["reference"] == 1.0


def test_the_reading_calls_refuse_bad_budgets_scenes_cameras_and_materials(material):
    mat, height = material
    api.apply(mat, height=height, layers=4)
    before = api.snapshot(mat)
    cases = [
        (lambda: api.smallest_layers(mat, math.nan), "budget must be a finite number"),
        (lambda: api.smallest_layers(mat, "0.5"), "budget must be a number"),
        (lambda: api.smallest_layers(mat, 0), "budget must be above 0"),
        (lambda: api.predict_error(mat, cameras=5), "cameras must be a list of camera objects"),
        (lambda: api.predict_error(mat, cameras=[bpy.data.objects["Plane"]]), "cameras must be camera objects"),
        (lambda: api.predict_error(mat, scene=5), "scene must be a bpy.types.Scene"),
        (lambda: api.predict_error(mat, max_points=10**9), "max_points must be a whole number from 1"),
        (lambda: api.lod_distance(mat, scene="Scene"), "scene must be a bpy.types.Scene"),
        (lambda: api.optimize(budget_texels="0.5"), "budget_texels must be a number"),
        (lambda: api.optimize(budget_texels=True), "budget_texels must be a number"),
        (lambda: api.optimize(frames="x"), "frames must be a whole number"),
        (lambda: api.optimize(frames=0), "frames must be a whole number from 1 to"),
        (lambda: api.optimize(frames=10**9), "frames must be a whole number from 1 to"),
        (lambda: api.optimize(materials=5), "materials must be a list of materials"),
        (lambda: api.optimize(materials=["M"]), "materials must be bpy.types.Material"),
        (lambda: api.optimize(scene=5), "scene must be a bpy.types.Scene"),
        (lambda: api.optimize(apply="no"), "apply must be True or False"),
        (lambda: api.use_true_displacement(mat, "no"), "enabled must be True or False"),
    ]
    for call, message in cases:
        with pytest.raises(api.ParallaxError, match=message):
            call()
    assert api.snapshot(mat) == before, "nothing changed"


def test_apply_spec_refuses_a_bad_spec_and_a_missing_height(material):
    mat, height = material
    api.apply(mat, height=height, layers=4)
    spec = api.settings(mat)
    api.remove(mat)
    with pytest.raises(api.ParallaxError, match="height is a int"):
        api.apply_spec(mat, spec, height=5)
    with pytest.raises(api.ParallaxError, match="the spec has no method"):
        api.apply_spec(mat, 5)
    height.name = "renamed"
    with pytest.raises(api.ParallaxError, match="which is not in this file; load it or pass height="):
        api.apply_spec(mat, spec, height=None)
    assert not api.has_record(mat)
    api.apply_spec(mat, spec, height=height)
    assert api.settings(mat)["layers"] == 4


# --------------------------------------------------------------------------------------------------
# the CLI: options that used to pass the usage check


def _cli(*args, cwd):
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=ROOT),
    )
    return proc.returncode, proc.stdout, proc.stderr


def test_options_that_slipped_through_are_refused_before_any_work(fresh, tmp_path):
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))
    before = sorted(os.listdir(tmp_path))
    for args, message in [
        (["batch", "a.blend", "--out", "o", "--optimize", "inf"], "--optimize takes an error budget"),
        (["batch", "a.blend", "--out", "o", "--auto-layers", "inf"], "--auto-layers takes an error budget"),
        (["batch", "a.blend", "--out", "o", "--render", "--frames", "1..100000000"], "frames go from"),
        (["batch", "a.blend", "--out", ""], "--out is empty"),
        (["library", "a.blend", "--out", ""], "--out is empty"),
        (["library", "a.blend", "--out", "o", "--catalog", "Parallax\nforged:line"], "printable characters"),
        (["library", "a.blend", "--out", "o", "--catalog", "//"], "printable characters"),
    ]:
        code, stdout, err = _cli(*args, cwd=tmp_path)
        assert code == 2 and message in err and "Traceback" not in err, (args, err)
        assert stdout == ""
    assert sorted(os.listdir(tmp_path)) == before, "nothing written (not even into the current folder)"


def test_a_newline_in_an_input_name_cannot_forge_a_catalog_line(tmp_path):
    """The default catalog is Parallax/<input name>: a control character in the name becomes a space."""
    written = catalogs.write(str(tmp_path), ["Parallax/evil\n00000000-0000-0000-0000-000000000000:x:y"])
    lines = (tmp_path / catalogs.CATS_FILE).read_text().splitlines()
    entries = [line for line in lines if line and not line.startswith(("#", "VERSION"))]
    assert len(entries) == 2, entries  # Parallax and its child, nothing forged
    assert list(written) == ["Parallax/evil 00000000-0000-0000-0000-000000000000-x-y"]
    assert json.dumps(written)  # a plain mapping


def test_frames_bound_is_blenders_own():
    assert batch_tool._frames("1..24") == (1, 24)
    assert batch_tool._frames("{0}..{0}".format(batch_tool.MAX_FRAME)) == (batch_tool.MAX_FRAME,) * 2
    with pytest.raises(batch_tool.Usage):
        batch_tool._frames("0..{}".format(batch_tool.MAX_FRAME + 1))
