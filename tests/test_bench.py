"""The benchmark runs as a user runs it (`python -m parallax_addon bench --quick`) and writes what the
README promises: the CSV columns, JSON, the Pareto plot and the comparison images.

What it checks (the manual's test page is generated from these docstrings):

`bench --quick` and `bench --numpy --quick` run as a user runs them; the CSV has every column, the reference
has zero error against itself, parallax is within a texel of the exact hit, displacement needs several times
the memory on the floor, and the plots and images exist. On the low-sun scene (quick, toybox) hard and soft S8
gain more than 3 dB over no shadow (measured 5.9 and 5.5 at 64 px), stay under their perfect-shadow bound,
match over 70 % of displacement's shadowed pixels, and the shadow table and image are written.
"""

import csv
import json
import math
import os
import subprocess
import sys

import pytest

from parallax_addon import api
from parallax_addon.bench.run import COLUMNS, QUICK_CONFIGS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(*args, out):
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "bench", *args, "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.slow
def test_bench_quick_writes_the_table(tmp_path):
    log = _run("--quick", *(["--loop", "both"] if api.zones_supported() else []), out=tmp_path)
    with open(tmp_path / "bench.csv") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == COLUMNS
        rows = list(reader)
    configs = {r["config"] for r in rows}
    assert {"displacement 0.5px", "displacement 1px"} <= configs
    loops = 2 if api.zones_supported() else 1
    assert len(rows) == 2 * (2 + loops * len(QUICK_CONFIGS))  # two scenes
    if loops == 2:  # the same config both ways: the same UVs and cost, the loop in its column and label
        by = {(r["scene"], r["config"]): r for r in rows}
        for r in rows:
            if r["loop"] == "ZONE":
                other = by[(r["scene"], r["config"].replace(" zone", " unroll"))]
                assert other["loop"] == "UNROLL" and other["reads"] == r["reads"] and other["nodes"] == r["nodes"]
                assert abs(float(other["uv_p95"]) - float(r["uv_p95"])) <= 1e-4, (r, other)
    for r in rows:
        assert float(r["render_s"]) > 0 and float(r["cycles_mem_mb"]) > 0 and int(r["nodes"]) > 0, r
        assert math.isfinite(float(r["uv_p95"])) and math.isfinite(float(r["uv_p95_exact"])), r
        if r["method"] == "displacement":
            assert int(r["reads"]) == 0
        else:
            assert int(r["reads"]) > 1 and float(r["build_s"]) > 0
            # parallax is within a texel of the exact hit on these flat scenes, wherever it renders
            assert float(r["uv_p95_exact"]) < 1.0, r
    ref = [r for r in rows if r["config"] == "displacement 0.5px"]
    assert all(float(r["uv_p95"]) == 0.0 for r in ref), "the reference has no error against itself"
    # true displacement needs far more memory than parallax on the grazing floor
    floor = {r["config"]: r for r in rows if r["scene"] == "floor"}
    for pom in [c for c in floor if c.startswith("pom 16")]:
        assert float(floor["displacement 0.5px"]["cycles_mem_mb"]) > 4 * float(floor[pom]["cycles_mem_mb"])
        assert math.isfinite(float(floor[pom]["eevee_compile_s"]))  # measured once, copied to every scene
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["machine"] and len(data["rows"]) == len(rows) and data["targets"]
    for name in ("pareto.png", "closeup_bricks_compare.png", "floor_bricks_compare.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    assert "targets" in log


def test_bench_shadow_scene(tmp_path):
    """The low-sun scene (quick: 64 px): the shadow rows gain over the same config without a shadow, stay
    under their perfect-shadow bound, match most of displacement's shadowed pixels, and the shadow table
    and image are written."""
    configs = ("secant 8+3", "secant 8+3 S8", "secant 8+3 S8 soft")
    _run(
        "--quick",
        "--scene",
        "lowsun",
        "--height",
        "toybox",
        *(x for c in configs for x in ("--config", c)),
        out=tmp_path,
    )
    with open(tmp_path / "bench.csv") as f:
        rows = {r["config"]: r for r in csv.DictReader(f)}
    plain = float(rows["secant 8+3"]["shaded_psnr_db"])
    for label in configs[1:]:
        r = rows[label]
        assert r["shadow_steps"] == "8" and int(r["reads"]) == int(rows["secant 8+3"]["reads"]) + 8, r
        psnr, bound = float(r["shaded_psnr_db"]), float(r["shadow_bound_psnr_db"])
        assert psnr > plain + 3.0, (label, psnr, plain)  # measured +5.9 (hard), +5.5 (soft) at 64 px
        assert psnr < bound and float(r["shadow_matched"]) > 0.7, r
    assert math.isnan(float(rows["secant 8+3"]["shadow_bound_psnr_db"]))
    table = (tmp_path / "bench.md").read_text()
    assert "| shadow PSNR (dB) |" in table and "| lowsun | toybox | secant 8+3 S8 soft |" in table
    assert (tmp_path / "lowsun_toybox_shadow.png").stat().st_size > 1000


def test_bench_numpy_quick(tmp_path):
    log = _run("--numpy", "--quick", out=tmp_path)
    with open(tmp_path / "numpy_sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["height"] for r in rows} == {"bricks", "toybox", "ridges"}  # ridges: where relaxed cones skip
    pom = {
        (int(r["elevation"]), int(r["layers"])): float(r["p95"])
        for r in rows
        if r["method"] == "pom" and r["height"] == "bricks"
    }
    assert pom[(20, 64)] < pom[(20, 8)], "more layers must mean less error against the exact hit"
    assert (tmp_path / "numpy_sweep_bricks.png").stat().st_size > 1000
    assert "fewest reads" in log
    equal = [r for r in rows if r["equal"] == "True" and r["elevation"] == "20"]
    assert {int(r["reads"]) for r in equal if r["method"] == "cone"} == {12, 16, 24, 32}
    assert {int(r["reads"]) for r in equal if r["method"] == "maxmip"} == {12, 16, 24, 32}
    for r in equal:  # every method of a row of the table reads the same number of times
        assert int(r["reads"]) in (12, 16, 24, 32), r
    table = (tmp_path / "numpy_equal_reads.md").read_text()
    assert table.count("| toybox |") == 4 and "cone" in table and "maxmip" in table
    # the max-mip goals at the views: max-mip at 32 reads within p99 0.05 texel of the exact hit
    goals = (tmp_path / "numpy_exact_goals.md").read_text()
    for line in goals.splitlines():
        if "| 20 deg, 32 |" in line:
            p99 = float(line.strip("| ").split(" | ")[-1].split(" / ")[-1].strip("*"))
            assert p99 <= 0.05, line
    assert goals.count("| 20 deg, 32 |") == 2 and "| ridges 256 px |" in goals


@pytest.mark.parametrize("mode", [[], ["--numpy"]])
def test_bench_names_a_missing_height_map_and_exits_2(tmp_path, mode):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "parallax_addon",
            "bench",
            "--quick",
            *mode,
            "--height",
            "nosuchmap",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "nosuchmap" in proc.stderr and "bundled: bricks, toybox" in proc.stderr
    assert not (tmp_path / "bench.csv").exists()


def test_bench_runs_max_mip_and_skips_it_on_a_map_that_is_not_a_power_of_two(tmp_path):
    import numpy as np

    from parallax_addon import scenes

    scenes.reset()
    odd = scenes.float_image("odd_height", np.random.default_rng(1).random((48, 64)))
    odd.filepath_raw, odd.file_format = str(tmp_path / "odd_height.png"), "PNG"
    odd.save()
    configs = ("--config", "maxmip 8+3", "--config", "pom 16", "--scene", "closeup", "--no-eevee")
    log = _run("--quick", "--height", "bricks", "--height", str(tmp_path / "odd_height.png"), *configs, out=tmp_path)
    assert "odd  maxmip 8+3: skipped, the height (48 px) is not a power of two" in log, log
    with open(tmp_path / "bench.csv") as f:
        rows = {(r["height"], r["config"]): r for r in csv.DictReader(f)}
    assert ("odd", "maxmip 8+3") not in rows and ("odd", "pom 16") in rows
    mm = rows[("bricks", "maxmip 8+3")]
    assert int(mm["reads"]) == 16 and float(mm["uv_p95"]) <= 0.5, mm
