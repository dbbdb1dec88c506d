"""The project's one home for reading and writing files it is given or makes.

Every input file is read with :func:`read_capped`: it must be a regular file (a FIFO would hang
the reader, a device such as ``/dev/zero`` would fill the memory, a folder or a symlink loop is a
mistake) and no larger than a cap that fits its kind, checked before anything is decoded. Every
output file is written with :func:`atomic_write_bytes`, so a reader sees the old or the whole new
file. ``sim`` imports nothing of the planner (it plays a vehicle), so it keeps its own small
reader of the one file it is given beside the fleet file (the signing key).
"""
from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path

KIB = 1024
MIB = 1024 * KIB
#: caps by kind: each is far above any real file of its kind and far below what would hurt
TEXT_CAP_BYTES = 16 * MIB  # fleet, task, solution, .plan, .waypoints, scenario lists
MAP_IMAGE_CAP_BYTES = 512 * MIB  # a PGM/PNG of MAX_MAP_PIXELS cells, uncompressed
SIGNING_KEY_CAP_BYTES = 4 * KIB  # 64 hex digits and some whitespace (or 32 raw bytes)

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


class UnreadableFile(OSError):
    """An input file that is not a regular file, is too large, or cannot be opened: one line that
    names the file and what it is for (an ``OSError``, so every command reports it as bad input)."""

    def __init__(self, path, what: str, why: str):
        self.path, self.why = str(path), why
        super().__init__(f"cannot read {what} {self.path!r} ({why})")

    def __str__(self) -> str:  # OSError's own str() would print the args tuple
        return self.args[0]


def read_capped(path, max_bytes: int, what: str = "file", head_only: bool = False) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``, or :class:`UnreadableFile`
    (``head_only``: its first ``max_bytes``, whatever its size).

    ``what`` names the file's role in the message ("the signing key file", "map image"). The file
    is opened non-blocking (so a FIFO does not hang the open) and judged by ``fstat`` of what was
    opened (so a file swapped after a check cannot slip through)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        why = "a symlink loop" if exc.errno == errno.ELOOP else (exc.strerror or str(exc))
        raise UnreadableFile(path, what, why) from None
    try:
        mode = os.fstat(fd).st_mode
        for is_kind, kind in _KINDS:
            if is_kind(mode):
                raise UnreadableFile(path, what, f"is {kind}, not a regular file")
        if not stat.S_ISREG(mode):
            raise UnreadableFile(path, what, "is not a regular file")
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, min(MIB, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > max_bytes and head_only:
            return b"".join(chunks)[:max_bytes]
        if size > max_bytes:
            raise UnreadableFile(path, what, f"is larger than {_size(max_bytes)}, too large for one")
        return b"".join(chunks)
    except UnreadableFile:
        raise
    except OSError as exc:
        raise UnreadableFile(path, what, exc.strerror or str(exc)) from None
    finally:
        os.close(fd)


def _size(n: int) -> str:
    return f"{n // MIB} MiB" if n >= MIB and n % MIB == 0 else f"{n // KIB} KiB" if n % KIB == 0 else f"{n} bytes"


def atomic_write_bytes(path, data: bytes) -> None:
    """Write a file so that readers see either the old or the whole new content."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
