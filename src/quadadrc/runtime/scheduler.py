"""A drift-free periodic scheduler on the monotonic clock, measuring its own timing.

Deadline k is ``anchor + k · period`` — computed, never accumulated from sleeps, so
rounding and oversleeping do not drift the schedule. An iteration that starts after its
deadline is *late* and is counted; the schedule is kept (the next deadlines stay on the
grid, so a short stall is caught up) unless the overrun exceeds ``reanchor_after_s``,
in which case the missed deadlines are skipped and the grid is re-anchored at the
current time (counted too). The last ``busy_wait_s`` before a deadline are spun on the
clock instead of slept, since ``time.sleep`` wakes ~50–100 µs late on Linux.

Per iteration the scheduler records, in ring buffers of ``ring_size`` samples:

* ``lateness`` — wake time − deadline (≥ 0; how late the iteration started);
* ``period error`` — (wake_k − wake_{k−1}) − period (the jitter of the actual period);
* ``compute`` — :meth:`PeriodicScheduler.end_iteration` time − wake time.

The clock and sleep are injectable (``clock() -> s``, ``sleep(s)``) for deterministic
tests with a fake clock.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["PeriodicScheduler", "Tick", "TimingStats", "RingBuffer"]

log = logging.getLogger(__name__)


class RingBuffer:
    """Fixed-size float ring buffer with percentiles over the samples it holds.

    Parameters
    ----------
    size : int
        Capacity (the newest ``size`` samples are kept).
    """

    __slots__ = ("_buf", "_n", "_i")

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"ring size must be >= 1, got {size}")
        self._buf = np.zeros(int(size))
        self._n = 0
        self._i = 0

    def append(self, value: float) -> None:
        """Add one sample (overwrites the oldest when full)."""
        self._buf[self._i] = value
        self._i = (self._i + 1) % self._buf.size
        if self._n < self._buf.size:
            self._n += 1

    def __len__(self) -> int:
        return self._n

    def values(self) -> np.ndarray:
        """The held samples, oldest first (a copy)."""
        if self._n < self._buf.size:
            return self._buf[: self._n].copy()
        return np.concatenate((self._buf[self._i:], self._buf[: self._i]))

    def percentile(self, q: float) -> float:
        """The q-th percentile (0…100) of the held samples; NaN when empty."""
        if self._n == 0:
            return float("nan")
        return float(np.percentile(self._buf[: self._n] if self._n < self._buf.size else self._buf, q))

    def max(self) -> float:
        """Largest held sample; NaN when empty."""
        return float(np.max(self._buf[: self._n])) if self._n else float("nan")


@dataclass(frozen=True)
class Tick:
    """One scheduled iteration.

    Attributes
    ----------
    index : int
        Iteration number since :meth:`PeriodicScheduler.start` (0, 1, 2 …; counts every
        iteration run, not skipped deadlines).
    deadline_s : float
        When the iteration was due (clock seconds).
    wake_s : float
        When it started.
    lateness_s : float
        ``wake_s - deadline_s``.
    period_error_s : float
        Actual period minus the nominal one (NaN for the first iteration).
    late : bool
        The deadline had already passed when the scheduler was asked for it.
    reanchored : bool
        The overrun exceeded ``reanchor_after_s`` and the grid was re-anchored here.
    """

    index: int
    deadline_s: float
    wake_s: float
    lateness_s: float
    period_error_s: float
    late: bool
    reanchored: bool


@dataclass(frozen=True)
class TimingStats:
    """Summary of the scheduler's ring buffers (seconds) and counters."""

    iterations: int
    late: int
    reanchors: int
    skipped_deadlines: int
    period_error_p50_s: float
    period_error_p99_s: float
    period_error_max_s: float
    lateness_p50_s: float
    lateness_p99_s: float
    compute_p50_s: float
    compute_p99_s: float
    compute_max_s: float

    def describe(self) -> str:
        """One line in milliseconds, for logs."""
        ms = 1e3
        return (f"{self.iterations} it, {self.late} late, {self.reanchors} re-anchors; "
                f"|period err| p50 {self.period_error_p50_s * ms:.3f} p99 {self.period_error_p99_s * ms:.3f} "
                f"max {self.period_error_max_s * ms:.3f} ms; lateness p99 {self.lateness_p99_s * ms:.3f} ms; "
                f"compute p50 {self.compute_p50_s * ms:.3f} p99 {self.compute_p99_s * ms:.3f} "
                f"max {self.compute_max_s * ms:.3f} ms")


class PeriodicScheduler:
    """Runs iterations on the grid ``anchor + k · period``.

    Parameters
    ----------
    period_s : float
        Nominal period (e.g. 0.005 for 200 Hz).
    clock : callable, optional
        Monotonic clock in seconds (default ``time.monotonic``).
    sleep : callable, optional
        Sleep for a duration in seconds (default ``time.sleep``).
    busy_wait_s : float, optional
        Spin on the clock for this long before each deadline instead of sleeping
        (default 0.3 ms; 0 disables).
    reanchor_after_s : float, optional
        Overrun beyond which the grid is re-anchored instead of caught up (default
        ``4 * period_s``).
    ring_size : int, optional
        Samples kept for the percentiles (default 4096).
    log_every_s : float or None, optional
        Log a :class:`TimingStats` line at INFO this often (None: never).
    pre_deadline : callable, optional
        Called once per on-time iteration when the sleep ends (``busy_wait_s`` before
        the deadline), e.g. to parse telemetry off the critical path; work that runs past
        the deadline makes the iteration late.

    Examples
    --------
    >>> sched = PeriodicScheduler(0.005)       # doctest: +SKIP
    >>> sched.start()                          # doctest: +SKIP
    >>> while running:                         # doctest: +SKIP
    ...     tick = sched.wait_next()
    ...     work(tick)
    ...     sched.end_iteration()
    """

    def __init__(self, period_s: float, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, busy_wait_s: float = 3e-4,
                 reanchor_after_s: float | None = None, ring_size: int = 4096,
                 log_every_s: float | None = 10.0, pre_deadline: Callable[[], None] | None = None):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        if busy_wait_s < 0:
            raise ValueError(f"busy_wait_s must be >= 0, got {busy_wait_s!r}")
        self.period_s = float(period_s)
        self.clock = clock
        self.sleep = sleep
        self.busy_wait_s = float(busy_wait_s)
        self.reanchor_after_s = 4.0 * self.period_s if reanchor_after_s is None else float(reanchor_after_s)
        self.log_every_s = log_every_s
        self.pre_deadline = pre_deadline
        self.period_error = RingBuffer(ring_size)
        self.lateness = RingBuffer(ring_size)
        self.compute = RingBuffer(ring_size)
        self.iterations = 0
        self.late_count = 0
        self.reanchors = 0
        self.skipped_deadlines = 0
        self._anchor: float | None = None
        self._k = 0
        self._last_wake: float | None = None
        self._last_log: float = 0.0
        self.current: Tick | None = None

    # -------------------------------------------------------------- schedule

    @property
    def anchor_s(self) -> float | None:
        """Time of deadline 0 of the current grid (None before :meth:`start`)."""
        return self._anchor

    def deadline(self, k: int) -> float:
        """Deadline k of the current grid: ``anchor + k · period`` (no accumulation)."""
        if self._anchor is None:
            raise RuntimeError("scheduler not started")
        return self._anchor + k * self.period_s

    def start(self, now_s: float | None = None) -> None:
        """Anchor the grid: the first iteration is due at ``now_s`` (default: now)."""
        self._anchor = self.clock() if now_s is None else float(now_s)
        self._k = 0
        self._last_wake = None
        self._last_log = self._anchor

    def wait_next(self) -> Tick:
        """Wait for the next deadline and return its :class:`Tick`.

        Sleeps until ``busy_wait_s`` before the deadline, then spins. A deadline already
        past is run at once (counted late); one past by more than ``reanchor_after_s``
        re-anchors the grid at the current time.
        """
        if self._anchor is None:
            self.start()
        clock = self.clock
        deadline = self._anchor + self._k * self.period_s
        now = clock()
        late = now > deadline and self._k > 0  # deadline 0 is the anchor itself
        reanchored = False
        if late:
            self.late_count += 1
            overrun = now - deadline
            if overrun > self.reanchor_after_s:
                missed = int(overrun // self.period_s)
                self.skipped_deadlines += missed
                self.reanchors += 1
                self._anchor, self._k = now, 0
                deadline = now
                reanchored = True
                log.warning("scheduler overrun %.2f ms > %.2f ms: re-anchored, %d deadlines skipped",
                            overrun * 1e3, self.reanchor_after_s * 1e3, missed)
        else:
            remaining = deadline - now
            if remaining > self.busy_wait_s:
                self.sleep(remaining - self.busy_wait_s)
            if self.pre_deadline is not None:
                self.pre_deadline()
            now = clock()
            while now < deadline:
                now = clock()
        wake = now
        lateness = wake - deadline
        if self._last_wake is None or reanchored:
            period_error = float("nan")
        else:
            period_error = (wake - self._last_wake) - self.period_s
            self.period_error.append(period_error)
        self.lateness.append(lateness)
        self._last_wake = wake
        tick = Tick(self.iterations, deadline, wake, lateness, period_error, late, reanchored)
        self.current = tick
        self.iterations += 1
        self._k += 1
        return tick

    def end_iteration(self, now_s: float | None = None) -> float:
        """Record the end of the current iteration's work; return its compute time (s)."""
        if self.current is None:
            return float("nan")
        end = self.clock() if now_s is None else now_s
        compute = end - self.current.wake_s
        self.compute.append(compute)
        if self.log_every_s is not None and end - self._last_log >= self.log_every_s:
            self._last_log = end
            log.info("timing: %s", self.stats().describe())
        return compute

    # ----------------------------------------------------------------- stats

    def stats(self) -> TimingStats:
        """Percentiles over the ring buffers (absolute period error) and the counters."""
        pe = self.period_error.values()
        ape = np.abs(pe) if pe.size else pe

        def pct(a, q):
            return float(np.percentile(a, q)) if a.size else float("nan")

        return TimingStats(
            iterations=self.iterations, late=self.late_count, reanchors=self.reanchors,
            skipped_deadlines=self.skipped_deadlines,
            period_error_p50_s=pct(ape, 50), period_error_p99_s=pct(ape, 99),
            period_error_max_s=float(ape.max()) if ape.size else float("nan"),
            lateness_p50_s=self.lateness.percentile(50), lateness_p99_s=self.lateness.percentile(99),
            compute_p50_s=self.compute.percentile(50), compute_p99_s=self.compute.percentile(99),
            compute_max_s=self.compute.max(),
        )

    def run(self, body: Callable[[Tick], bool | None], max_iterations: int | None = None) -> TimingStats:
        """Call ``body(tick)`` every period until it returns False or ``max_iterations``.

        Returns
        -------
        TimingStats
        """
        if self._anchor is None:
            self.start()
        n = 0
        while max_iterations is None or n < max_iterations:
            tick = self.wait_next()
            keep_going = body(tick)
            self.end_iteration()
            n += 1
            if keep_going is False:
                break
        return self.stats()
