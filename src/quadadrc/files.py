"""Files as a boundary: what kind of file a path is (for every reader and writer that
refuses anything but a regular file), and atomic writes (temporary file beside the
target, fsync, rename) for every output: run sets, figures, replayed logs, tables."""
from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
from pathlib import Path
from typing import Callable, Iterator

from quadadrc.interrupts import uninterruptible

__all__ = ["file_kind", "NotRegularFile", "read_regular_file", "fsync_path", "atomic_file", "atomic_write", "pid_alive", "remove_stale_temporaries"]

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISREG, "a regular file"))


def file_kind(mode: int) -> str:
    """``"a directory"``, ``"a FIFO (named pipe)"``, … for an ``st_mode``."""
    for test, what in _KINDS:
        if test(mode):
            return what
    return "a special file"



class NotRegularFile(ValueError):
    """A path that is not a regular file; :attr:`kind` says what it is."""

    def __init__(self, kind: str):
        super().__init__(f"is {kind}, not a regular file")
        self.kind = kind


def read_regular_file(path: str | os.PathLike, limit: int | None = None, what: str = "file") -> bytes:
    """The bytes of a regular file, never blocking on open.

    The path is checked with ``stat`` first; the file is opened ``O_NONBLOCK`` (a FIFO
    swapped in after the check cannot hang the open) and checked again on the open
    descriptor; with ``limit``, at most ``limit + 1`` bytes are read.

    Raises
    ------
    OSError
        The file cannot be read.
    NotRegularFile
        A directory, FIFO, device or socket.
    ValueError
        Larger than ``limit`` (the message names ``what``).
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise NotRegularFile(file_kind(st.st_mode))
    if limit is not None and st.st_size > limit:
        raise ValueError(f"is {st.st_size} bytes; a {what} may have at most {limit} bytes")
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
                 | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotRegularFile(file_kind(st.st_mode))
        cap = st.st_size if limit is None else limit + 1
        chunks, size = [], 0
        while size < cap:
            chunk = os.read(fd, min(cap - size, 1 << 24))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    finally:
        os.close(fd)
    if limit is not None and size > limit:
        raise ValueError(f"grew beyond {limit} bytes while being read")
    return b"".join(chunks)

def fsync_path(path: str | os.PathLike, directory: bool = False) -> None:
    """fsync a file (an error raises) or a directory (where the filesystem allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    except OSError:
        if directory:
            return
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, sync_dir: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (not yet created); when the block ends
    normally, fsync it, rename it over ``path`` and (``sync_dir``) fsync the directory;
    when it raises (an interrupt included), remove it. SIGINT/SIGTERM are held back
    during the rename and the removal (:func:`quadadrc.interrupts.uninterruptible`), so
    either the old file or the whole new one is at ``path``."""
    out = Path(path)
    tmp = out.with_name(f".{out.name[:180]}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    done = False
    try:
        yield tmp
        with uninterruptible():
            fsync_path(tmp)
            os.replace(tmp, out)
            done = True
            if sync_dir:
                fsync_path(out.parent, directory=True)
    finally:
        if not done:
            with uninterruptible(), contextlib.suppress(OSError):
                os.unlink(tmp)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None], *, sync_dir: bool = True) -> Path:
    """``write(tmp)`` through :func:`atomic_file` (the parent directory is created)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(out, sync_dir=sync_dir) as tmp:
        write(tmp)
    return out


#: The temporary name :func:`atomic_file` gives: ``.<name>.<pid>.<8 hex>.tmp``.
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp$")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return pid != 0


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Remove the :func:`atomic_file` temporaries in ``directory`` whose writer is gone
    (a ``kill -9`` between write and rename leaves one); return them."""
    removed = []
    with contextlib.suppress(OSError):
        for e in Path(directory).iterdir():
            m = _TEMPORARY.match(e.name)
            if m and e.is_file() and not pid_alive(int(m["pid"])):
                with contextlib.suppress(OSError):
                    e.unlink()
                    removed.append(e)
    return removed
