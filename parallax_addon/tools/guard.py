"""Before a command's work: its output folders exist and can be written, and no other run writes into
the same --out (an exclusive lock on the folder itself, held until the run ends; no lock file is left).

A second batch or library run on a locked --out is refused (exit status 2) before it does anything.
Locks are advisory `flock` locks (POSIX); where there is none (Windows) runs are not locked."""

import errno
import os
import tempfile

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None


class Refused(Exception):
    """The run cannot start: the message says why and what to do (exit status 2)."""


def claim(out, folders=()):
    """Create --out (and `folders`, e.g. --report's), check that each can be written, and lock --out.
    Returns a context manager that holds the lock; Refused names the problem and the fix."""
    if not out:
        raise Refused("--out is empty; give the output folder")
    for folder in [out, *folders]:
        writable(folder)
    return _Lock(out)


def writable(folder):
    """Create `folder` if needed and write (and remove) a file there; Refused if either fails."""
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise Refused("cannot write into {!r}: {}; choose a folder you can write to".format(folder, why(err))) from None


def why(err):
    """An error's reason, in words that never read "Success" (what a failed write with errno 0 says)."""
    text = err.strerror if isinstance(err, OSError) and err.strerror else str(err) if err is not None else ""
    text = text.replace("Error: Success", "").replace("Success", "").strip(" :;,.")
    return text or "the write failed (is the disk full?)"


def printable(text):
    """A name or reason for a progress line: control characters (a newline would forge a line) escaped."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class _Lock:
    """An exclusive lock on a folder, taken now (Refused if another process holds it), released on exit."""

    def __init__(self, folder):
        self.fd = None
        if fcntl is None:
            return
        self.fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(self.fd)
            self.fd = None
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise Refused(
                    "another batch or library run is writing into {!r}; wait for it to end or choose "
                    "another --out".format(folder)
                ) from None
            raise Refused("cannot lock {!r}: {}".format(folder, why(err))) from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        return False


BLEND_MAGIC = (b"BLENDER", b"\x28\xb5\x2f\xfd", b"\x1f\x8b")  # plain, zstd- and gzip-compressed .blend
ZSTD_SEEKABLE_END = b"\xb1\xea\x92\x8f"  # the zstd seekable format's footer magic, 0x8F92EAB1 little-endian


def check_blend(path):
    """After Blender saved `path`: OSError unless a whole-looking .blend is there. A save that failed
    (a full disk, a file size limit) may only be logged by Blender and leave nothing, an empty file or a
    truncated one that it calls saved: the end is checked too (a plain file's last block is ENDB; the
    seekable zstd Blender writes ends with its seek table's magic)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
            f.seek(max(0, os.path.getsize(path) - 32))
            tail = f.read()
    except OSError as err:
        raise OSError(err.errno, "the saved file cannot be read back ({})".format(why(err))) from None
    whole = (head.startswith(BLEND_MAGIC[0]) and b"ENDB" in tail) or (
        head.startswith(BLEND_MAGIC[1]) and tail.endswith(ZSTD_SEEKABLE_END)
    )
    if not whole and not head.startswith(BLEND_MAGIC[2]):  # gzip (before 3.0): the magic is all we check
        raise OSError(0, "the file written is empty or incomplete (is the disk full?)")
