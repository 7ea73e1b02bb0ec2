"""Deterministic test textures for the parallax add-on (stdlib + numpy only, no bpy).

Writes, next to this file, for each name in NAMES:
  <name>_height.png  16-bit grayscale, 1.0 = top of the relief, 0 = deepest
  <name>_albedo.png  8-bit RGB
  <name>_normal.png  8-bit RGB, OpenGL convention (+Y up), tangent space, n * 0.5 + 0.5

"bricks" is the smooth map (bevelled bricks), "toybox" the steep-walled one (recessed panels).
Arrays use Blender's row order (row 0 = v = 0, the bottom); the PNG writer flips them so the
files show upright. All maps are 256x256 and tile seamlessly.
"""

import struct
import zlib
from pathlib import Path

import numpy as np

NAMES = ("bricks", "toybox")
SIZE = 256
NORMAL_STRENGTH = 8.0  # per-texel height gradient multiplier: a relief depth of 8/256 of the tile
ASSET_DIR = Path(__file__).resolve().parent


# --- tileable building blocks (pixel centres, u along columns, v along rows) --------------------


def _uv(n=SIZE):
    c = (np.arange(n) + 0.5) / n
    return np.meshgrid(c, c)  # u[row, col], v[row, col]


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _periodic_noise(rng, n, cells, octaves=3):
    """Value noise in [0, 1] on a lattice that wraps, so the result tiles."""
    out = np.zeros((n, n))
    total = 0.0
    for o in range(octaves):
        c = cells * 2**o
        grid = rng.random((c, c))
        x = (np.arange(n) + 0.5) * c / n
        i0 = np.floor(x).astype(int) % c
        i1 = (i0 + 1) % c
        f = _smoothstep(x - np.floor(x))
        top = grid[np.ix_(i0, i0)] * (1 - f)[None, :] + grid[np.ix_(i0, i1)] * f[None, :]
        bot = grid[np.ix_(i1, i0)] * (1 - f)[None, :] + grid[np.ix_(i1, i1)] * f[None, :]
        amp = 0.5**o
        out += amp * (top * (1 - f)[:, None] + bot * f[:, None])
        total += amp
    return out / total


def _rounded_box_sdf(px, py, hx, hy, r):
    """Signed distance (negative inside) to a rectangle of half size (hx, hy), corner radius r."""
    qx, qy = np.abs(px) - (hx - r), np.abs(py) - (hy - r)
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    return outside + np.minimum(np.maximum(qx, qy), 0) - r


def _normalize01(a):
    return (a - a.min()) / (a.max() - a.min())


def _to_u8(rgb):
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


# --- the two materials ------------------------------------------------------------------------


def _bricks(n=SIZE):
    rows, cols = 4, 2
    mortar, bevel, corner = 6.0, 12.0, 5.0  # in texels
    rng = np.random.default_rng(1234)
    u, v = _uv(n)
    row = np.floor(v * rows).astype(int)
    uu = (u - 0.5 / cols * (row % 2)) % 1.0  # running bond: odd rows shifted half a brick
    col = np.floor(uu * cols).astype(int)
    bw, bh = n / cols, n / rows
    px = (uu * cols - col - 0.5) * bw
    py = (v * rows - row - 0.5) * bh
    d = _rounded_box_sdf(px, py, bw / 2 - mortar / 2, bh / 2 - mortar / 2, corner)
    profile = _smoothstep(-d / bevel)  # 0 in the mortar, 1 on the flat face, smooth in between

    per_brick = rng.random((rows, cols, 4))[row, col]
    face = 0.92 + 0.05 * per_brick[..., 0] + 0.05 * (_periodic_noise(rng, n, 8, 4) - 0.5)
    grout = 0.10 + 0.08 * (_periodic_noise(rng, n, 16, 3) - 0.5)
    height = _normalize01(grout + (face - grout) * profile)

    brick_rgb = np.array([150.0, 62.0, 44.0]) * (0.8 + 0.35 * per_brick[..., 1:2])
    brick_rgb = brick_rgb + np.array([20.0, 12.0, 6.0]) * (per_brick[..., 2:3] - 0.5)
    speckle = _periodic_noise(rng, n, 32, 2)[..., None]
    brick_rgb = brick_rgb * (0.85 + 0.3 * speckle) * (0.7 + 0.3 * profile[..., None])
    mortar_rgb = np.array([168.0, 163.0, 152.0]) * (0.85 + 0.3 * speckle)
    mask = _smoothstep(-d / 2.0)[..., None]
    albedo = _to_u8(mortar_rgb + (brick_rgb - mortar_rgb) * mask)
    return height, albedo


def _wood_grain(rng, n, along_u, stripes=14):
    """Tileable grain stripes in [0, 1]; `along_u` runs the fibres horizontally."""
    u, v = _uv(n)
    warp = _periodic_noise(rng, n, 4, 3)
    across = v if along_u else u
    return 0.5 + 0.5 * np.sin(2 * np.pi * (stripes * across + 1.5 * warp))


def _toybox(n=SIZE):
    panels, margin, corner = 2, 16.0, 3.0  # 2x2 recessed panels, frame bars 2 * margin wide
    rng = np.random.default_rng(5678)
    u, v = _uv(n)
    cell = n / panels
    px = ((u * panels) % 1.0 - 0.5) * cell
    py = ((v * panels) % 1.0 - 0.5) * cell
    d = _rounded_box_sdf(px, py, cell / 2 - margin, cell / 2 - margin, corner)
    frame = np.clip(0.5 + d, 0.0, 1.0)  # 1 on the frame; a one-texel (antialiased) vertical wall

    grain_frame = _wood_grain(rng, n, along_u=True)
    grain_panel = _wood_grain(rng, n, along_u=False)
    grain = grain_panel + (grain_frame - grain_panel) * frame
    floor_level = 0.22 + 0.03 * (_periodic_noise(rng, n, 8, 2) - 0.5)
    height = _normalize01(floor_level + (1.0 - floor_level) * frame - 0.03 * grain)

    light, dark = np.array([182.0, 126.0, 72.0]), np.array([118.0, 74.0, 38.0])
    wood = light + (dark - light) * grain[..., None] ** 1.5
    occlusion = 1.0 - 0.35 * np.exp(np.minimum(d, 0.0) / 6.0)  # darker at the foot of the wall
    shade = 1.0 + (0.55 * occlusion - 1.0) * (1.0 - frame)
    albedo = _to_u8(wood * shade[..., None])
    return height, albedo


_MAKERS = {"bricks": _bricks, "toybox": _toybox}


def height_array(name):
    """(H, W) float64 height in [0, 1], row 0 = v = 0 (Blender's order)."""
    return _MAKERS[name]()[0]


def albedo_array(name):
    """(H, W, 3) uint8 albedo, row 0 = v = 0."""
    return _MAKERS[name]()[1]


def normal_map(height, strength=NORMAL_STRENGTH):
    """Tangent-space unit normals (H, W, 3) from central differences that wrap (the maps tile).
    Rows run along +v, so +Y of the normal points up the image (OpenGL convention)."""
    dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) * 0.5
    dy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) * 0.5
    n = np.stack([-strength * dx, -strength * dy, np.ones_like(height)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def encode_normal(n):
    return _to_u8((n * 0.5 + 0.5) * 255.0)


# --- minimal PNG I/O --------------------------------------------------------------------------

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_png(path, array):
    """uint8 (H, W, 3) -> 8-bit RGB, uint16 (H, W) -> 16-bit gray. Row 0 is the image bottom."""
    a = np.asarray(array)[::-1]
    if a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        depth, colour = 8, 2
    elif a.dtype == np.uint16 and a.ndim == 2:
        depth, colour, a = 16, 0, a.astype(">u2")
    else:
        raise ValueError(f"unsupported array {a.dtype} {a.shape}")
    h, w = a.shape[:2]
    raw = b"".join(b"\x00" + a[r].tobytes() for r in range(h))  # filter type 0 on every row
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    Path(path).write_bytes(
        _SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw, 9)) + _chunk(b"IEND", b"")
    )


def read_png(path):
    """Inverse of write_png (only what it writes): uint array with row 0 = image bottom."""
    data = Path(path).read_bytes()
    if data[:8] != _SIGNATURE:
        raise ValueError(f"{path}: not a PNG")
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(kind + body) != crc:
            raise ValueError(f"{path}: bad CRC in {kind!r}")
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    w, h, depth, colour, _, _, interlace = ihdr
    if (depth, colour) == (16, 0):
        dtype, channels = np.dtype(">u2"), 1
    elif (depth, colour) == (8, 2):
        dtype, channels = np.dtype(np.uint8), 3
    else:
        raise ValueError(f"{path}: unsupported PNG format {depth}-bit colour type {colour}")
    if interlace:
        raise ValueError(f"{path}: interlaced PNGs are not supported")
    stride = 1 + w * channels * dtype.itemsize
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, stride)
    if np.any(rows[:, 0] != 0):
        raise ValueError(f"{path}: only filter type 0 is supported")
    pixels = np.frombuffer(rows[:, 1:].tobytes(), dtype).reshape((h, w, channels))
    pixels = pixels[::-1].astype(np.uint16 if depth == 16 else np.uint8)
    return pixels[..., 0] if channels == 1 else pixels


def read_png_gray16(path):
    """16-bit gray PNG -> float64 (H, W) in [0, 1], row 0 = v = 0."""
    return read_png(path).astype(np.float64) / 65535.0


def main(out_dir=None):
    out = Path(out_dir) if out_dir is not None else ASSET_DIR
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in NAMES:
        height, albedo = _MAKERS[name]()
        files = {
            "height": np.round(height * 65535.0).astype(np.uint16),
            "albedo": albedo,
            "normal": encode_normal(normal_map(height)),
        }
        for kind, array in files.items():
            path = out / f"{name}_{kind}.png"
            write_png(path, array)
            paths.append(path)
            print(path)
    return paths


if __name__ == "__main__":
    main()
