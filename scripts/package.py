"""Validate the extension and build dist/<id>-<version>.zip with the extension CLI that ships in the bpy
wheel (no Blender binary needed). Exits non-zero on any failure.

    python scripts/package.py [--output-dir dist]
"""

import argparse
import glob
import importlib.util
import os
import subprocess
import sys
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# What the extension zip ships (docs/guide/install.md says the same): these files and folders of the source
# tree, less SHIPPED_EXCEPT.
SHIPPED = ("blender_manifest.toml", "__init__.py", "LICENSE", "parallax_addon/", "node_groups/")
SHIPPED_EXCEPT = ("parallax_addon/bench/",)
REQUIRED = (
    "blender_manifest.toml",
    "__init__.py",
    "parallax_addon/__init__.py",
    "parallax_addon/ui/registration.py",
    "parallax_addon/_deps.py",
    "node_groups/__init__.py",
)
FORBIDDEN = (
    "tests/",
    "scripts/",
    ".venv/",
    ".git/",
    ".ci/",
    "out/",
    "dist/",
    "__pycache__/",
    "assets/",
    "parallax_addon/bench/",
)


def bpy_scripts():
    """bpy/<major.minor>/scripts inside the installed wheel, found without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("bpy is not installed in this Python; run `make test` once (it creates .venv)")
    root = next(iter(spec.submodule_search_locations))
    found = sorted(glob.glob(os.path.join(root, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")))
    if not found:
        sys.exit(f"no extension CLI (blender_ext.py) under {root}")
    return found[-1].rsplit(os.sep + "addons_core" + os.sep, 1)[0]


def cli(scripts, *args):
    tool = os.path.join(scripts, "addons_core", "bl_pkg", "cli", "blender_ext.py")
    tags = os.path.join(scripts, "modules", "_bpy_internal", "extensions", "tags.py")
    command = [sys.executable, tool, *args, "--valid-tags", tags]
    result = subprocess.run(command, check=False, cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    if result.returncode != 0 or "FATAL_ERROR" in result.stdout + result.stderr:
        sys.exit(f"blender_ext {args[0]} failed (exit {result.returncode})")


def expected_files(root=ROOT):
    """The source files the zip must hold: SHIPPED less SHIPPED_EXCEPT, as git tracks or would track them."""
    out = set()
    for entry in SHIPPED:
        full = os.path.join(root, entry)
        if not entry.endswith("/"):
            out.add(entry)
            continue
        for folder, dirs, files in os.walk(full):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            for name in files:
                if not name.endswith((".pyc", ".blend1")):
                    out.add(os.path.relpath(os.path.join(folder, name), root).replace(os.sep, "/"))
    return {p for p in out if not p.startswith(SHIPPED_EXCEPT)}


def check_zip(path):
    names = zipfile.ZipFile(path).namelist()
    missing = [n for n in REQUIRED if n not in names]
    stray = sorted({n for n in names for bad in FORBIDDEN if n.startswith(bad) or f"/{bad}" in n})
    files = {n for n in names if not n.endswith("/")}
    want = expected_files()
    if missing or stray or files != want:
        sys.exit(f"{path}: missing {missing + sorted(want - files)}, should not contain {stray + sorted(files - want)}")
    return names


def build(output_dir):
    """Validate the source tree, build the zip, validate the zip; return its path."""
    scripts = bpy_scripts()
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    os.makedirs(output_dir, exist_ok=True)
    path = os.path.join(output_dir, f"{manifest['id']}-{manifest['version']}.zip")
    if os.path.exists(path):
        os.remove(path)
    cli(scripts, "validate", ROOT)
    cli(scripts, "build", "--source-dir", ROOT, "--output-filepath", path)
    cli(scripts, "validate", path)
    check_zip(path)
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    args = parser.parse_args()
    path = build(os.path.abspath(args.output_dir))
    print(f"extension package: {os.path.relpath(path, ROOT)} ({len(check_zip(path))} files)")


if __name__ == "__main__":
    main()
