"""Names from untrusted files made safe: datablock names that are not valid UTF-8, and file names
derived from datablock names that must stay unique, bounded and the same on every run."""

import hashlib
import re

MAX_STEM = 64  # bytes of a file name's readable part; the whole name stays far below 255 bytes


def fix_invalid_names():
    """Rename the datablocks whose names are not valid UTF-8 (bpy raises UnicodeDecodeError reading
    them) to "<Kind> (invalid name N)", N counting in the collection's order (the same every run).
    The open data only; returns [{"kind", "renamed_to"}] for the report."""
    import bpy

    renamed = []
    for kind, collection in (
        ("material", bpy.data.materials),
        ("image", bpy.data.images),
        ("node group", bpy.data.node_groups),
        ("object", bpy.data.objects),
        ("mesh", bpy.data.meshes),
        ("scene", bpy.data.scenes),
    ):
        count = 0
        for datablock in list(collection):
            try:
                _ = datablock.name
            except UnicodeDecodeError:
                count += 1
                if datablock.library is not None:
                    continue  # a linked one cannot be renamed; it is skipped where it is used
                datablock.name = "{} (invalid name {})".format(kind.capitalize(), count)
                renamed.append({"kind": kind, "renamed_to": datablock.name})
    return renamed


def clean(name):
    """Letters, digits, '-', '_' and '.' (others become '_'), no leading/trailing dots or '_'."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")


def digest(name):
    """8 hex digits of the name's SHA-1: the suffix that tells apart names that clean alike."""
    return hashlib.sha1(name.encode("utf-8", "surrogateescape")).hexdigest()[:8]


def unique_file_names(names):
    """{name: file name stem} for a set of datablock names sharing one folder: the cleaned name when it
    is short enough and no other name cleans to it (case-insensitively, for every file system);
    otherwise the cleaned name cut to MAX_STEM with '-' and 8 hex digits of the name's SHA-1. Of
    names that clean alike, one that needed no cleaning keeps it (of case-only twins, the first in
    sorted order). Depends only on the set of names, never on their order."""
    names = sorted(set(names))
    stems = {n: clean(n) for n in names}

    def hashed(name):
        return "{}-{}".format(clean(name)[:MAX_STEM] or "unnamed", digest(name))

    by_key = {}
    for name in names:
        stem = stems[name]
        if not stem or len(stem.encode()) > MAX_STEM:
            stems[name] = hashed(name)
        else:
            by_key.setdefault(stem.lower(), []).append(name)
    for group in by_key.values():
        if len(group) < 2:
            continue
        exact = [n for n in group if stems[n] == n]
        for name in group:
            if name not in exact[:1]:
                stems[name] = hashed(name)
    return stems
