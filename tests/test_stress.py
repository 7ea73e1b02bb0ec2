"""Numerical stress: views no camera gives on a plane (edge-on, below the surface) through the Cycles
groups against numpy, the shift bound, and `stress --quick` as CI runs it.

What it checks (the manual's test page is generated from these docstrings):

The groups fed views no camera gives a plane (V.z exactly 0, -0.1, -20 and -90 degrees, 0.1 degree up; per
pixel through `tools/stress_render.py`) through Cycles equal numpy (p99 at most 0.01 texel), stay finite and
shift as at `sin 1 deg` (not 0, not a jump); the shift bound is reached and never passed; a non-finite result
makes `stress` exit 1 and say so on its last line; `stress --quick` as CI runs it (exit 0, the last line, the
JSON: every map, both engines, at least 2000 Cycles pixels; an existing `--json` is never overwritten).
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from parallax_addon import api, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.tools import stress

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = [("parallax", 1), ("offset_limited", 1), ("steep", 8), ("pom", 16), ("relief", 4), ("secant", 4)]


@pytest.fixture(scope="module")
def probe():
    from parallax_addon.tools.stress_render import Probe

    p = Probe(16)
    p.image = scenes.float_image("stress_height", stress.height_maps(stress.RES)["smooth"])
    p.values = scenes.image_channel(p.image)
    return p


def _edge_views():
    """Exactly edge-on (V.z = 0), just below it, well below it, straight down, and 0.1 degree up."""
    rng = np.random.default_rng(4)
    elev = np.repeat([0.0, -0.1, -20.0, -90.0, 0.1, 1.0, 30.0], 36)
    view = stress.views(elev, rng.uniform(0, 360, elev.size))
    uv = rng.random((elev.size, 2)).astype(np.float32)
    return uv, view, elev


@pytest.mark.parametrize("method,layers", CASES, ids=[m for m, _ in CASES])
def test_edge_on_and_below_the_surface_through_cycles(probe, method, layers):
    """The group (fed these views per pixel) stays finite and equals numpy; at V.z <= 0 it shifts as
    at sin(1 degree) (spec.MIN_VIEW_Z), not 0 (a plain safe divide) and not a huge jump."""
    uv, view, elev = _edge_views()
    refine = api.DEFAULT_REFINE.get(method, 0)
    group = api.build_group(method=method, layers=layers, height=probe.image, refine_steps=refine)
    got, depth = probe.run(group, uv, view, 0.05, 0.5)
    field = npx.HeightField(probe.values)
    want = npx.trace(method, uv, view, field, 0.05, layers=layers, refine_steps=refine, reference=0.5)
    assert np.isfinite(got).all() and np.isfinite(depth).all()
    err = npx.texel_error(got, want.uv, (stress.RES, stress.RES))
    assert np.percentile(err, 99) <= 0.01, np.percentile(err, [50, 99, 100])
    shift = np.hypot(*(got - uv).T)
    assert shift.max() <= 0.05 * npx.MAX_SHIFT_RATIO * (0.5 + 1 / layers) * (1 + 1e-4)
    if method != "offset_limited":  # at V.z <= 0 the shift is that of the floored view, not 0
        below = elev <= 0
        floored = npx.trace(
            method,
            uv,
            view * [1, 1, 0] + [0, 0, npx.MIN_VIEW_Z],
            field,
            0.05,
            layers=layers,
            refine_steps=refine,
            reference=0.5,
        )
        floored_err = npx.texel_error(got[below], floored.uv[below], (stress.RES, stress.RES))
        assert np.percentile(floored_err, 99) <= 0.01
        sideways = (elev <= 0) & (elev > -90)
        assert np.median(shift[sideways]) > 0.1, "the group passed the UV through where the view is edge-on"


def test_shift_bound_is_reached_and_never_passed():
    """At V.z <= sin(1 degree) a single tap shifts by Scale x MAX_SHIFT_RATIO x |d - ref| exactly."""
    field = npx.HeightField(np.zeros((4, 4)))  # depth 1 everywhere: the bottom of the relief
    view = stress.views([0.0, -30.0, 0.5], [0.0, 90.0, 45.0])
    r = npx.trace("parallax", np.full((3, 2), 0.5, np.float32), view, field, 0.2, reference=0.0)
    shift = np.hypot(*(r.uv - 0.5).T)
    ratio = shift / stress.shift_bound(np.full(3, 0.2, np.float32), np.zeros(3), None)
    np.testing.assert_allclose(ratio, np.hypot(*view[:, :2].T), rtol=1e-5)  # |V.xy| of the bound's 1
    assert ratio.max() <= 1.0 + 1e-6


def test_non_finite_results_fail_the_run(monkeypatch, capsys):
    """K > 0 gives exit status 1 and says so on the last line (numpy only, a small grid)."""
    grid = dict(stress.QUICK, azimuths=(0.0,), scales=(0.05,), references=(0.0,), layers=(4,), adaptive=None, points=2)
    monkeypatch.setattr(stress, "QUICK", grid)
    args = argparse.Namespace(quick=True, no_render=True, no_eevee=True, json=None)
    assert stress.run(args) == 0
    real = stress.trace

    def broken(config, *a):
        r = real(config, *a)
        if config[0] == "pom":
            r.uv[0] = np.nan
        return r

    monkeypatch.setattr(stress, "trace", broken)
    assert stress.run(args) == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("stress: ") and " 5 non-finite," in last, last  # one point per map


@pytest.mark.slow
def test_stress_quick_runs_as_ci_runs_it(tmp_path):
    report = tmp_path / "stress.json"
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "stress", "--quick", "--json", str(report)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,  # a hang guard only
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[-1].startswith("stress: ") and ", 0 non-finite, worst " in lines[-1], lines[-1]
    data = json.loads(report.read_text())
    assert data["non_finite"] == 0 and data["over_bound"] == 0 and data["failed_renders"] == 0
    assert {r["engine"] for r in data["render"]} == {"CYCLES", "EEVEE"}
    assert sum(r["n"] for r in data["render"] if r["engine"] == "CYCLES") >= 2000
    assert {r["map"] for r in data["numpy"]} == {"smooth", "steep", "constant", "spike", "outside"}
    assert {r["method"] for r in data["numpy"]} == {
        "parallax",
        "offset_limited",
        "steep",
        "pom",
        "relief",
        "secant",
        "cone",
        "maxmip",
    }
    # its run time (about 20 s on 2 cores) is a figure the report prints, not a test: timed tests flake
    again = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "stress", "--quick", "--no-render", "--json", str(report)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode == 2 and "exists" in again.stderr, "an existing report must not be overwritten"
