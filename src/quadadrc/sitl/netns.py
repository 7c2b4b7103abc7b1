"""A private network namespace with only loopback, for SITL and its helpers.

SITL binds all interfaces (TCP 5761 for UART1, UDP 9003/9004 in, and sends to
127.0.0.1:9001/9002), so it runs inside a fresh network namespace that has only
loopback (needs ``CAP_SYS_ADMIN``, i.e. root). Sockets are created *inside* the
namespace (:meth:`NetworkNamespace.socket`): a socket belongs to the namespace it was
created in, whichever thread later uses it. Processes enter it through ``nsenter``
(:meth:`NetworkNamespace.wrap_command`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import os
import shutil
import socket
import struct
import sys
import threading
from typing import Sequence

from .errors import SitlError, SitlUnavailable

__all__ = ["NetworkNamespace", "netns_unavailable_reason"]

_CLONE_NEWNET = 0x40000000
_SIOCGIFFLAGS = 0x8913
_SIOCSIFFLAGS = 0x8914
_IFF_UP = 0x1
_libc = None


def _get_libc():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _libc


def _run_in_thread(fn):
    """Run ``fn`` in a short-lived thread (namespace changes stay in that thread)."""
    result: dict = {}

    def target():
        try:
            result["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller
            result["error"] = exc

    t = threading.Thread(target=target, name="quadadrc-netns", daemon=True)
    t.start()
    t.join()
    if "error" in result:
        raise result["error"]
    return result.get("value")


def _bring_loopback_up() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        ifreq = struct.pack("16sH14x", b"lo", 0)
        flags = struct.unpack("16sH14x", fcntl.ioctl(s.fileno(), _SIOCGIFFLAGS, ifreq))[1]
        fcntl.ioctl(s.fileno(), _SIOCSIFFLAGS, struct.pack("16sH14x", b"lo", flags | _IFF_UP))


class NetworkNamespace:
    """A fresh network namespace with only loopback, held open by a file descriptor.

    Created from a short-lived thread (``unshare(CLONE_NEWNET)`` affects only
    the calling thread), so the caller's own namespace never changes.  The
    namespace lives until :meth:`close` and the last socket or process in it
    is gone.  Needs ``CAP_SYS_ADMIN``.
    """

    def __init__(self) -> None:
        libc = _get_libc()

        def create() -> int:
            if libc.unshare(_CLONE_NEWNET) != 0:
                err = ctypes.get_errno()
                raise SitlUnavailable(
                    f"unshare(CLONE_NEWNET) failed: {os.strerror(err)} "
                    "(a private network namespace needs root / CAP_SYS_ADMIN)"
                )
            fd = os.open(f"/proc/self/task/{threading.get_native_id()}/ns/net", os.O_RDONLY)
            try:
                _bring_loopback_up()
            except OSError:
                os.close(fd)
                raise
            return fd

        self._fd: int | None = _run_in_thread(create)

    @property
    def fd(self) -> int:
        """File descriptor of the namespace (``/proc/self/fd/<fd>`` for ``nsenter --net=``)."""
        if self._fd is None:
            raise SitlError("network namespace is closed")
        return self._fd

    def run(self, fn):
        """Call ``fn()`` in a thread that has entered this namespace; return its result."""
        libc = _get_libc()
        fd = self.fd

        def enter_and_call():
            if libc.setns(fd, _CLONE_NEWNET) != 0:
                raise SitlError(f"setns failed: {os.strerror(ctypes.get_errno())}")
            return fn()

        return _run_in_thread(enter_and_call)

    def socket(self, family: int = socket.AF_INET, type: int = socket.SOCK_DGRAM,
               proto: int = 0) -> socket.socket:
        """Create a socket inside the namespace (usable from any thread afterwards)."""
        return self.run(lambda: socket.socket(family, type, proto))

    def wrap_command(self, args: Sequence[str]) -> tuple[list[str], tuple[int, ...]]:
        """Return ``(argv, pass_fds)`` that runs ``args`` inside the namespace via ``nsenter``."""
        nsenter = shutil.which("nsenter")
        if nsenter is None:
            raise SitlUnavailable("nsenter (util-linux) is needed to start processes in the namespace")
        return [nsenter, f"--net=/proc/self/fd/{self.fd}", "--", *map(str, args)], (self.fd,)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "NetworkNamespace":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def netns_unavailable_reason() -> str | None:
    """Return why a private network namespace cannot be made here, or None if it can."""
    if not sys.platform.startswith("linux"):
        return f"network namespaces need Linux (this is {sys.platform})"
    if shutil.which("nsenter") is None:
        return "nsenter (util-linux) is not installed"
    try:
        ns = NetworkNamespace()
    except SitlUnavailable as exc:
        return str(exc)
    except OSError as exc:
        return f"cannot set up a network namespace: {exc}"
    ns.close()
    return None
