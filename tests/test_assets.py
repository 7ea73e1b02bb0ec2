import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from assets import generate_assets as ga  # noqa: E402

ASSETS = REPO / "assets"
KINDS = ("height", "albedo", "normal")


def _max_step(h):
    """Largest height difference between neighbouring texels, across the wrap too."""
    return max(np.abs(h - np.roll(h, 1, axis=0)).max(), np.abs(h - np.roll(h, 1, axis=1)).max())


def test_committed_files_match_regeneration(tmp_path):
    # Compared as decoded pixels, not file bytes: another zlib build may compress differently.
    ga.main(tmp_path)
    for name in ga.NAMES:
        for kind in KINDS:
            committed, fresh = ASSETS / f"{name}_{kind}.png", tmp_path / f"{name}_{kind}.png"
            assert committed.is_file(), committed
            a, b = ga.read_png(committed), ga.read_png(fresh)
            assert a.dtype == b.dtype and np.array_equal(a, b), committed.name


@pytest.mark.parametrize("name", ga.NAMES)
def test_height_round_trip_and_row_order(name, tmp_path):
    h = ga.height_array(name)
    assert h.shape == (256, 256) and h.dtype == np.float64
    assert h.min() == 0.0 and h.max() == 1.0
    ga.write_png(tmp_path / "h.png", np.round(h * 65535).astype(np.uint16))
    back = ga.read_png_gray16(tmp_path / "h.png")
    assert np.abs(back - h).max() <= 0.5 / 65535 + 1e-12
    # The file stores the top of the image (v = 1, the last array row) first.
    data = (tmp_path / "h.png").read_bytes()
    raw = zlib.decompressobj().decompress(data[data.index(b"IDAT") + 4 :])
    first = np.frombuffer(raw[1 : 1 + 2 * 256], ">u2")
    assert np.array_equal(first, np.round(h[-1] * 65535).astype(np.uint16))


@pytest.mark.parametrize("name", ga.NAMES)
def test_normal_map_unit_and_gradient_sign(name):
    n = ga.read_png(ASSETS / f"{name}_normal.png").astype(np.float64) / 255.0 * 2.0 - 1.0
    assert np.abs(np.linalg.norm(n, axis=-1) - 1.0).max() < 0.02
    assert (n[..., 2] > 0).all()
    h = ga.height_array(name)
    dx = np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)  # height rising toward +u
    dy = np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)  # height rising toward +v (up the image)
    for grad, comp in ((dx, n[..., 0]), (dy, n[..., 1])):
        assert (grad > 0.05).sum() > 100 and (grad < -0.05).sum() > 100
        assert (comp[grad > 0.05] < 0).all() and (comp[grad < -0.05] > 0).all()
    # A synthetic ramp rising toward +x tilts the normal toward -x, and only in x.
    ramp = ga.normal_map(np.tile(np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False)), (64, 1)))
    assert ramp[0, 1, 0] < 0 and ramp[0, 40, 0] > 0 and np.abs(ramp[..., 1]).max() < 1e-12


def test_toybox_is_steep_and_bricks_smooth():
    assert _max_step(ga.height_array("toybox")) > 0.5
    assert _max_step(ga.height_array("bricks")) < 0.15
