"""Writing outputs safely, and reading only what the user pointed at: the rules every command shares.

Outputs: a file is written as a new temp file in its own folder, then renamed over the target, so a
reader never sees half a file and a crash leaves the old one whole. Nothing is written through a
symbolic link: a link at the output path (live or dangling) is refused (UnsafeOutput) unless
replace_link, and then the link itself is replaced, never its target. Folders are created only below
a root the user gave, never through a link below it.

    with safe_io.replacing(path) as tmp:   # any writer that takes a file name (Blender's saves)
        write_to(tmp)
    safe_io.write_text(path, text); safe_io.write_bytes(path, data); safe_io.write_json(path, obj)
    safe_io.move(src, dst)                 # refuses an existing dst unless replace=True
    safe_io.make_dirs(folder, root)

Reads: read_problem(path, roots, max_bytes) says why a file may not be read ("" when it may): below
one of the roots after resolving links, a regular file, not empty, at most max_bytes (checked with
stat, before any byte is read)."""

import contextlib
import json
import os
import stat
import tempfile


class UnsafeOutput(OSError):
    """An output path the rules refuse (a link, a folder through a link, an existing file)."""


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


_MODE = 0o666 & ~_umask()  # what open() would give a new file (mkstemp makes 0600)


def link_problem(path):
    """Why `path` may not be written without replacing a link ("" when it is not a link)."""
    if os.path.islink(path):
        return "{!r} is a symbolic link (to {!r}); outputs are never written through links: remove it".format(
            path, os.readlink(path)
        )
    return ""


def make_dirs(folder, root):
    """Create `folder` (and its parents) below `root`, refusing a link or a file on the way below root."""
    folder, root = os.path.abspath(folder), os.path.abspath(root)
    rel = os.path.relpath(folder, root)
    if rel == ".":
        os.makedirs(root, exist_ok=True)
        return folder
    if rel.startswith(".." + os.sep) or rel == ".." or os.path.isabs(rel):
        raise UnsafeOutput("{!r} is not below {!r}".format(folder, root))
    os.makedirs(root, exist_ok=True)
    here = root
    for part in rel.split(os.sep):
        here = os.path.join(here, part)
        if os.path.islink(here):
            raise UnsafeOutput(link_problem(here))
        if not os.path.isdir(here):
            os.mkdir(here)  # FileExistsError (an OSError) when a file is in the way
    return folder


@contextlib.contextmanager
def replacing(path, *, replace_link=False, suffix=""):
    """Yield a new temp file's path in `path`'s folder; on success it is renamed to `path` (an existing
    file is replaced: whether that is allowed is the caller's rule), on failure removed. A link at
    `path` raises UnsafeOutput unless replace_link (then the link, not its target, is replaced)."""
    path = os.path.abspath(path)
    if not replace_link and link_problem(path):
        raise UnsafeOutput(link_problem(path))
    folder, name = os.path.split(path)
    fd, tmp = tempfile.mkstemp(prefix=".{}.".format(name[:80]), suffix=".tmp" + suffix, dir=folder)
    os.close(fd)
    try:
        os.chmod(tmp, _MODE)
        yield tmp
        if not os.path.isfile(tmp) or os.path.islink(tmp):
            raise UnsafeOutput("the writer left no file at {!r}".format(tmp))
        os.replace(tmp, path)  # atomic; replaces a link itself, never its target
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


def write_bytes(path, data, *, replace_link=False):
    with replacing(path, replace_link=replace_link) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text(path, text, *, replace_link=False):
    write_bytes(path, text.encode("utf-8"), replace_link=replace_link)


def write_json(path, data, *, replace_link=False, **dump):
    write_text(path, json.dumps(data, **dump) + "\n", replace_link=replace_link)


def move(src, dst, *, replace=False):
    """Rename `src` to `dst`; an existing `dst` (a file or a link) is refused unless replace, which
    replaces it (a link itself, never its target)."""
    if os.path.lexists(dst) and not replace:
        raise UnsafeOutput("{!r} exists; it is not overwritten (pass --force)".format(dst))
    os.replace(src, dst)


def is_below(path, roots):
    """Whether `path`, links resolved, is one of `roots` or inside one (their links resolved too)."""
    real = os.path.realpath(path)
    return any(os.path.commonpath([real, os.path.realpath(r)]) == os.path.realpath(r) for r in roots)


def read_problem(path, roots, max_bytes):
    """Why the file at `path` may not be read ("" when it may): it must resolve (links followed) to a
    regular file below one of `roots`, not empty, of at most `max_bytes` bytes (stat only, no read)."""
    real = os.path.realpath(path)
    if not is_below(real, roots):
        return "{!r} is outside the allowed folders ({})".format(real, ", ".join(sorted(roots)) or "none")
    try:
        st = os.stat(real)
    except OSError as err:
        return "{!r} cannot be read: {}".format(real, err.strerror)
    if not stat.S_ISREG(st.st_mode):
        return "{!r} is not a regular file".format(real)
    if st.st_size == 0:
        return "{!r} is empty".format(real)
    if st.st_size > max_bytes:
        return "{!r} is {:.1f} MiB, above the limit of {:g} MiB".format(real, st.st_size / 2**20, max_bytes / 2**20)
    return ""
