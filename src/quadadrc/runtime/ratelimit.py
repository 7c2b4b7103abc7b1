"""Rate limiting of reports, for everything that reports from inside the fly loop.

A flood of bad input (datagrams, MSP noise, failing writes) must not become a flood of
log lines: :class:`RateLimiter` lets one report per key through per ``interval_s`` and
counts the ones it held back; :class:`RateLimitedLog` does the same for ``logging``
lines and appends "(N similar suppressed)" to the next line of a kind. Neither raises.
"""
from __future__ import annotations

import logging
import time
from typing import Any, Callable, Hashable

__all__ = ["RateLimiter", "RateLimitedLog"]


class RateLimiter:
    """At most one report per key per ``interval_s``; counts the ones held back.

    Parameters
    ----------
    interval_s : float, optional
        Shortest spacing of two reports of one key (default 1 s).
    clock : callable, optional
        Monotonic clock, used when :meth:`allow` is not given a time.

    Attributes
    ----------
    suppressed : int
        Reports held back so far, all keys together.
    """

    def __init__(self, interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic):
        self.interval_s = float(interval_s)
        self.clock = clock
        self.suppressed = 0
        self._last: dict[Hashable, float] = {}
        self._held: dict[Hashable, int] = {}

    def allow(self, key: Hashable, now: float | None = None) -> tuple[bool, int]:
        """(report now?, reports of ``key`` held back since its last one)."""
        t = self.clock() if now is None else now
        last = self._last.get(key)
        if last is not None and t - last < self.interval_s:
            self._held[key] = self._held.get(key, 0) + 1
            self.suppressed += 1
            return False, 0
        self._last[key] = t
        return True, self._held.pop(key, 0)


class RateLimitedLog:
    """``logging`` lines, at most one per ``interval_s`` for each kind of message.

    Parameters
    ----------
    logger : logging.Logger
    clock : callable, optional
        Monotonic clock (seconds).
    interval_s : float, optional
        Shortest spacing of two lines of one kind (default 1 s).
    prefix : str, optional
        Put before every line (``"<prefix>: "``), e.g. the source's name.
    """

    def __init__(self, logger: logging.Logger, clock: Callable[[], float] = time.monotonic,
                 interval_s: float = 1.0, prefix: str = ""):
        self.logger = logger
        self.prefix = prefix
        self._limiter = RateLimiter(interval_s, clock)

    @property
    def suppressed(self) -> int:
        """Lines suppressed so far, all kinds together."""
        return self._limiter.suppressed

    def log(self, level: int, kind: Hashable, message: str, *args: Any) -> bool:
        """Log ``message % args`` unless a line of ``kind`` went out less than
        ``interval_s`` ago; returns whether it was logged. Never raises."""
        allowed, held = self._limiter.allow(kind)
        if not allowed:
            return False
        if self.prefix:
            message, args = "%s: " + message, (self.prefix, *args)
        if held:
            message, args = message + " (%d similar suppressed)", (*args, held)
        try:
            self.logger.log(level, message, *args)
        except Exception:  # noqa: BLE001 - a broken handler must not reach the loop
            pass
        return True

    def warning(self, message: str, *args: Any, kind: Hashable = "") -> bool:
        """:meth:`log` at WARNING."""
        return self.log(logging.WARNING, kind, message, *args)
