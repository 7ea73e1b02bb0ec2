"""The README's picture of exported previews: the bundled bricks and toybox materials with POM, exported
by the library command with plane and sphere previews, side by side in docs/library_previews.png.

    .venv/bin/python scripts/library_previews.py
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from parallax_addon import api, render, scenes  # noqa: E402
from parallax_addon.__main__ import main  # noqa: E402
from parallax_addon.bench.demo import shaded_material  # noqa: E402
from parallax_addon.bench.setups import load_asset  # noqa: E402

OUT = os.path.join(ROOT, "out", "library_demo")
ASSETS = (("Bricks", "bricks", 0.06), ("Toybox", "toybox", 0.05))


def build(path):
    scenes.reset()
    for i, (name, asset, depth) in enumerate(ASSETS):
        mat = shaded_material(name, asset)
        api.apply(mat, height=load_asset(asset, "height"), method="pom", layers=32, units="OBJECT", scale=depth)
        scenes.plane(name, size=2.0, location=(3 * i, 0, 0)).data.materials.append(mat)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=path)


def read_png(path):
    image = bpy.data.images.load(path)
    w, h = image.size
    px = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    bpy.data.images.remove(image)
    return px.reshape(h, w, 4)


if __name__ == "__main__":
    source = os.path.join(OUT, "materials.blend")
    build(source)
    tiles = []
    for kind in ("plane", "sphere"):
        lib = os.path.join(OUT, kind)
        if main(["library", source, "--out", lib, "--preview", kind, "--force"]) != 0:
            sys.exit(1)
        tiles += [read_png(os.path.join(lib, "previews", "materials", name + ".png")) for name, _, _ in ASSETS]
    os.makedirs(os.path.join(ROOT, "docs"), exist_ok=True)
    render.save_png(os.path.join(ROOT, "docs", "library_previews.png"), np.concatenate(tiles, axis=1))
    print("wrote docs/library_previews.png", file=sys.stderr)
