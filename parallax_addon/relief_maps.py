"""Tiling test height maps (HEIGHT convention, 1 the top, float32 in [0, 1]) for the max-mip and cone
checks: fractal fBm by octaves, random boxes, bricks read both ways and a sine field. Imports no bpy."""

import os
import sys

import numpy as np

F32 = np.float32
ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets")


def _normalise(a):
    a = np.asarray(a, np.float64)
    a = a - a.min()
    return (a / max(a.max(), 1e-12)).astype(F32)


def fbm(n=256, octaves=6, seed=0, base=2, gain=0.5):
    """Fractal Brownian motion: `octaves` bands of random phases, band k holding the frequencies from
    base 2^k to base 2^(k + 1) cycles per tile at amplitude gain^k (bands above the Nyquist rate drop)."""
    rng = np.random.default_rng(seed)
    k = np.fft.fftfreq(n) * n
    r = np.hypot(*np.meshgrid(k, k))
    amplitude = np.zeros((n, n))
    for o in range(octaves):
        lo, hi = base * 2**o, base * 2 ** (o + 1)
        amplitude[(r >= lo) & (r < hi)] = gain**o / max(lo, 1)
    spec = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) * amplitude
    return _normalise(np.real(np.fft.ifft2(spec)))


def boxes(n=256, count=60, seed=1):
    """Random axis-aligned boxes of random heights with vertical walls (tiling), on a floor at 0."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, n), F32)
    for _ in range(count):
        x, y = rng.integers(0, n, 2)
        bw, bh = rng.integers(n // 32, n // 6, 2)
        height = F32(rng.uniform(0.2, 1.0))
        ys, xs = np.arange(y, y + bh) % n, np.arange(x, x + bw) % n
        out[np.ix_(ys, xs)] = np.maximum(out[np.ix_(ys, xs)], height)
    return out


def bricks(n=256, rows=8, per_row=4, mortar=0.06):
    """Bricks standing up (1) with mortar grooves (0) between, every other row offset by half a brick."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n
    row = np.floor(y * rows)
    bx = (x * per_row + 0.5 * (row % 2)) % 1.0
    by = (y * rows) % 1.0
    ok = (bx > mortar * per_row / 2) & (bx < 1 - mortar * per_row / 2) & (by > mortar * rows / 2)
    ok &= by < 1 - mortar * rows / 2
    return np.where(ok, F32(1.0), F32(0.0)).astype(F32)


def asset(name):
    """A bundled height map (assets/<name>_height.png, 256 px), read without bpy."""
    sys.path.insert(0, ASSETS)
    try:
        import generate_assets
    finally:
        sys.path.remove(ASSETS)
    return generate_assets.read_png_gray16(os.path.join(ASSETS, name + "_height.png")).astype(F32)


def ridges(n=256):
    """The bundled bricks read the other way: the mortar stands up as thin ridges (the issue's map)."""
    return (F32(1.0) - asset("bricks")).astype(F32)


def thin_ridges(n=256, period=32):
    """One-texel raised lines on a floor, a grid every `period` texels (the rows offset by half a period):
    the thin features relaxed cones step over (cone_guard_study: p95 34 texels at 24 reads)."""
    y, x = np.mgrid[0:n, 0:n]
    return ((x % period == 0) | ((y + period // 2) % period == 0)).astype(F32)


def sine(n=256, cycles=8):
    """A sine egg-crate: 0.5 + 0.5 sin(2 pi c x) sin(2 pi c y)."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n
    return (0.5 + 0.5 * np.sin(2 * np.pi * cycles * x) * np.sin(2 * np.pi * cycles * y)).astype(F32)


# The maps (name -> builder): what the max-mip goals are checked on.
MAPS = {
    "fbm6": lambda n=256: fbm(n, 6),
    "fbm8": lambda n=256: fbm(n, 8),
    "boxes": boxes,
    "bricks": lambda n=256: asset("bricks"),
    "ridges": ridges,
    "block_bricks": bricks,
    "sine": sine,
    "thin_ridges": thin_ridges,
}
