"""SIGINT and SIGTERM as an exception for offline jobs that write files (``simulate``,
``compare``, ``replay``, ``plot``): :func:`abort_on_signals` turns the first signal into
:class:`Interrupted` in the main thread, so the job removes what it had not finished on
the way out; :func:`uninterruptible` holds a signal back until a rename or a clean-up is
done, so an output is either the old one or the new one. (The fly loop handles its own
signals: a kill there is a disarm, not an exception.)
"""
from __future__ import annotations

import contextlib
import signal
from typing import Iterator

__all__ = ["Interrupted", "abort_on_signals", "uninterruptible"]


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM inside :func:`abort_on_signals`: raised in the main thread, so an
    unfinished output is removed on the way out. A KeyboardInterrupt, so code that
    handles Ctrl-C handles SIGTERM alike; the CLI exits with :attr:`exit_code`."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)
        self.name = signal.Signals(signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 SIGINT, 143 SIGTERM)."""
        return 128 + self.signum


#: The signal state of :func:`abort_on_signals`: a signal that arrived inside
#: :func:`uninterruptible` waits there until the step is done.
_SIGNALS = {"depth": 0, "deferred": None, "signum": None}


def _on_signal(signum, frame) -> None:
    if _SIGNALS["signum"] is not None:  # a second signal cannot cut the clean-up of the first
        return
    _SIGNALS["signum"] = signum
    if _SIGNALS["depth"]:
        _SIGNALS["deferred"] = signum
    else:
        raise Interrupted(signum)


@contextlib.contextmanager
def abort_on_signals() -> Iterator[None]:
    """Turn the first SIGINT or SIGTERM into :class:`Interrupted` (main thread only; a
    no-op elsewhere); the previous handlers come back on exit. Inside
    :func:`uninterruptible` the exception waits until that step is complete.

    The exception is raised wherever the main thread is, which may be inside a library
    that calls back into Python from C (matplotlib's renderer turned one into ``ValueError:
    Invalid bounding box``) or catches it: a signal that fired still leaves as
    :class:`Interrupted`, chained to what came out instead, or raised on the way out when
    nothing did."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _SIGNALS.update(depth=0, deferred=None, signum=None)
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except Interrupted:
        raise
    except BaseException as exc:
        if _SIGNALS["signum"] is not None:   # the signal's exception was replaced on its way up
            raise Interrupted(_SIGNALS["signum"]) from exc
        raise
    else:
        if _SIGNALS["signum"] is not None:   # ... or swallowed: the job is still interrupted
            raise Interrupted(_SIGNALS["signum"])
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def uninterruptible() -> Iterator[None]:
    """A step no signal may cut: under :func:`abort_on_signals` a signal is held until the
    step is done (the handler runs in the main thread whichever thread the kernel picks);
    SIGINT and SIGTERM are also blocked in this thread, for callers without the handler."""
    mask = hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM}) if mask else None
    _SIGNALS["depth"] += 1
    try:
        yield
    finally:
        _SIGNALS["depth"] -= 1
        if mask:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        if not _SIGNALS["depth"] and _SIGNALS["deferred"] is not None:
            signum, _SIGNALS["deferred"] = _SIGNALS["deferred"], None
            raise Interrupted(signum)
