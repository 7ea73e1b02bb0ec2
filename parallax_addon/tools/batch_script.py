"""The batch command under a Blender binary:

    blender -b --disable-autoexec [FILE.blend] -P <extension>/parallax_addon/tools/batch_script.py \
        -- [FILE.blend...] --out DIR [options]

Everything after `--` is the batch command's arguments (see `python -m parallax_addon batch --help`); with
no input file there, the file Blender opened is the input. The add-on's package is found whether the
extension is installed (importable as `bl_ext.<repo>.<id>`, the two folders above this one's package) or
this file is run from a source checkout. Exits with the batch command's status (0, 1 or 2)."""

import importlib
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))  # the extension root: parallax_addon/ and node_groups/ inside


def find_package():
    """The parallax_addon package: `bl_ext.<repo>.<id>.parallax_addon` when this file belongs to an
    installed extension, else the source checkout's top-level `parallax_addon`."""
    repo, ext_id = os.path.basename(os.path.dirname(ROOT)), os.path.basename(ROOT)
    try:
        package = importlib.import_module("bl_ext.{}.{}.parallax_addon".format(repo, ext_id))
    except ImportError:
        package = None
    if package is not None and os.path.dirname(os.path.abspath(package.__file__)) == os.path.dirname(HERE):
        return package
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    return importlib.import_module("parallax_addon")


def arguments(argv):
    """The batch arguments: what follows `--`; the open file is the input when none is given."""
    args = argv[argv.index("--") + 1 :] if "--" in argv else []
    if not any(a.endswith(".blend") and not a.startswith("-") for a in args):
        import bpy

        if bpy.data.filepath:
            args = [bpy.data.filepath, *args]
    return args


def main():
    package = find_package()
    batch = importlib.import_module(package.__name__ + ".tools.batch")
    return batch.main(arguments(sys.argv))


if __name__ == "__main__":
    sys.exit(main())
