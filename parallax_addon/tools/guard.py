"""Before a command's work: its output folders exist and can be written, and no other run writes into
the same --out (an exclusive lock on the folder itself, held until the run ends).

A second batch or library run on a locked --out is refused (exit status 2) before it does anything.
Shards (`batch --shard K/N`) write disjoint outputs, so the shards of one split run side by side into
one --out, as farm templates start them: each holds the folder shared and its own shard exclusively
(a lock file `.parallax-shard-K-of-N.lock`, left in --out), so a whole run, the same shard twice or a
shard of another split is refused. Locks are advisory `flock` locks (POSIX); where there is none
(Windows) runs are not locked."""

import errno
import os
import tempfile

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None


class Refused(Exception):
    """The run cannot start: the message says why and what to do (exit status 2)."""


def claim(out, folders=(), shard=(1, 1)):
    """Create --out (and `folders`, e.g. --report's), check that each can be written, and lock --out
    (for shard K of N > 1: shared, with the shard's own lock file exclusive). Returns a context manager
    that holds the locks; Refused names the problem and the fix."""
    if not out:
        raise Refused("--out is empty; give the output folder")
    for folder in [out, *folders]:
        writable(folder)
    k, n = shard
    if n == 1:
        return _Lock(out)
    folder = _Lock(out, shared=True)
    try:
        for name in os.listdir(out):  # a shard of another split would write the same outputs
            if (
                name.startswith(".parallax-shard-")
                and name.endswith(".lock")
                and not name.endswith("-of-{}.lock".format(n))
            ):
                _Lock(os.path.join(out, name), shared=True, what="shards of another --shard split").release()
        own = _Lock(os.path.join(out, ".parallax-shard-{}-of-{}.lock".format(k, n)), what="shard {}/{}".format(k, n))
    except Refused:
        folder.release()
        raise
    return _Locks(folder, own)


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
    """A lock on a folder or a lock file (exclusive, or shared), taken now (Refused if another process
    holds it the other way), released on exit. A lock file is opened without following links."""

    def __init__(self, path, shared=False, what="another batch or library run"):
        self.fd = None
        if fcntl is None:
            return
        try:
            if os.path.isdir(path):
                self.fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            else:
                self.fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
            fcntl.flock(self.fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except OSError as err:
            self.release()
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise Refused(
                    "{} is writing into {!r}; wait for it to end or choose another --out".format(
                        what, os.path.dirname(path) if not os.path.isdir(path) else path
                    )
                ) from None
            raise Refused("cannot lock {!r}: {}".format(path, why(err))) from None

    def release(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


class _Locks:
    """Several locks held together, released in reverse."""

    def __init__(self, *locks):
        self.locks = locks

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for lock in reversed(self.locks):
            lock.release()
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
