"""Asset catalogs: blender_assets.cats.txt (VERSION 1) with UUIDs derived from the catalog path, so the
same path gets the same UUID on every export, on every machine. No bpy."""

import os
import uuid

from . import safe_io

CATS_FILE = "blender_assets.cats.txt"
_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://extensions.blender.org/parallax_mapping/catalogs")
_HEADER = """# This is an Asset Catalog Definition file for Blender.
#
# Empty lines and lines starting with `#` will be ignored.
# The first non-ignored line should be the version indicator.
# Other lines are of the format "UUID:catalog/path/for/assets:simple catalog name"
"""


def clean_path(path):
    """A catalog path as Blender writes it: '/'-separated, no empty parts, no ':' (the file's separator)
    and no control character (a newline would start a forged line of the catalog file)."""
    path = "".join(c if c.isprintable() else " " for c in str(path))
    parts = [p.strip().replace(":", "-") for p in path.replace("\\", "/").split("/")]
    return "/".join(p for p in parts if p)


def catalog_uuid(path):
    """The catalog's UUID: uuid5 of its cleaned path."""
    return str(uuid.uuid5(_NAMESPACE, clean_path(path)))


def with_parents(paths):
    """Every path and each of its parents (Blender shows a catalog tree), sorted."""
    out = set()
    for path in paths:
        parts = clean_path(path).split("/")
        out.update("/".join(parts[: i + 1]) for i in range(len(parts)))
    return sorted(p for p in out if p)


def read(directory):
    """{uuid: (path, simple name)} from the library's catalog file (empty when there is none, or when
    it is a symbolic link: what it points at is not the library's to read)."""
    found = {}
    path = os.path.join(directory, CATS_FILE)
    if os.path.islink(path) or not os.path.isfile(path):
        return found
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line or line.startswith("#") or line.startswith("VERSION"):
                continue
            parts = line.split(":", 2)
            if len(parts) == 3:
                found[parts[0]] = (parts[1], parts[2])
    return found


def write(directory, paths):
    """Add the catalogs for `paths` (and their parents) to the library's catalog file, keeping every
    catalog already there (the user's own ones too); returns {path: uuid} for `paths`."""
    entries = read(directory)
    for path in with_parents(paths):
        entries[catalog_uuid(path)] = (path, path.replace("/", "-"))
    lines = [_HEADER, "VERSION 1", ""]
    lines += ["{}:{}:{}".format(u, p, s) for u, (p, s) in sorted(entries.items(), key=lambda e: e[1][0])]
    text = "\n".join(lines) + "\n"
    target = os.path.join(directory, CATS_FILE)
    old = open(target, encoding="utf-8").read() if os.path.isfile(target) and not os.path.islink(target) else None
    if old != text:  # a new file renamed into place; a link is replaced, never written through
        safe_io.write_text(target, text, replace_link=True)
    return {clean_path(p): catalog_uuid(p) for p in paths}
