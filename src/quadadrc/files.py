"""What kind of file a path is, for the messages of every reader and writer that refuses
anything but a regular file (configuration, flight logs, outputs, pose tables)."""
from __future__ import annotations

import stat

__all__ = ["file_kind"]

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISREG, "a regular file"))


def file_kind(mode: int) -> str:
    """``"a directory"``, ``"a FIFO (named pipe)"``, … for an ``st_mode``."""
    for test, what in _KINDS:
        if test(mode):
            return what
    return "a special file"
