"""Copy a .blend file with its image files shrunk, keeping every node, link and setting as it is.

    .venv/bin/python scripts/shrink_blend.py IN.blend OUT_DIR [--size 64]

Every image with a file on disk is scaled to SIZE x SIZE and written under OUT_DIR at the same path
relative to the .blend (same name and format), and the file is saved as OUT_DIR/<name>.blend
(compressed). Images whose file is missing are left as they are. Used for tests/data (SOURCES.md).
"""

import argparse
import os
import sys

import bpy


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("blend")
    parser.add_argument("out")
    parser.add_argument("--size", type=int, default=64)
    args = parser.parse_args(argv)
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend), load_ui=False, use_scripts=False)
    out = os.path.abspath(args.out)
    for image in bpy.data.images:
        if image.source != "FILE" or image.packed_file is not None or not image.filepath:
            continue
        source = bpy.path.abspath(image.filepath)
        if not os.path.isfile(source):
            print("missing, kept as is:", image.name, image.filepath)
            continue
        relative = image.filepath[2:] if image.filepath.startswith("//") else os.path.basename(source)
        target = os.path.join(out, relative)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        image.scale(args.size, args.size)
        image.filepath_raw = target
        image.save()
        image.filepath_raw = "//" + relative.replace(os.sep, "/")  # relative to the saved copy
        print("shrunk:", image.name, "->", relative)
    path = os.path.join(out, os.path.basename(args.blend))
    bpy.ops.wm.save_as_mainfile(filepath=path, check_existing=False, compress=True, relative_remap=False)
    print("saved", path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
