"""Files as a boundary: what kind of file a path is (for every reader and writer that
refuses anything but a regular file), and atomic writes (temporary file beside the
target, fsync, rename) for every output: run sets, figures, replayed logs, tables."""
from __future__ import annotations

import contextlib
import os
import secrets
import stat
from pathlib import Path
from typing import Callable, Iterator

from quadadrc.interrupts import uninterruptible

__all__ = ["file_kind", "fsync_path", "atomic_file", "atomic_write"]

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISREG, "a regular file"))


def file_kind(mode: int) -> str:
    """``"a directory"``, ``"a FIFO (named pipe)"``, … for an ``st_mode``."""
    for test, what in _KINDS:
        if test(mode):
            return what
    return "a special file"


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
