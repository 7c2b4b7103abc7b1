"""Is a started SITL's PID loop running?  The check :class:`SitlProcess` makes on every start.

Betaflight 4.6.0 SITL sometimes starts with its PID loop stalled (issue 10: about 3 of
45 starts; the CLI ``status`` then says ``GYRO rate: 0`` and ``BOOTGRACE`` never
clears). Its serial task still answers MSP, so the start-up handshake passes; nothing
else notices until a flight waits for arming forever.

The criterion, and why
----------------------
``MSP_STATUS`` begins with ``getTaskDeltaTimeUs(TASK_PID)`` (``msp/msp.c``): the time
between the two latest runs of the PID task, which the scheduler re-measures on every
run (``scheduler.c``, ``taskLatestDeltaTimeUs``), on the host's clock. The gyro, filter
and PID tasks run together from the scheduler's gyro-locked section, so

* a PID loop that never ran reports 0 (this is the CLI's ``GYRO rate: 0``: the gyro
  task's delta is 0 as well);
* a PID loop that ran and then stopped reports the same value forever;
* a running one reports a new measurement in every reply: a SITL process is paced by
  ``nanosleep`` on a host, whose jitter moves the period by microseconds at every run
  (measured on 40 fresh starts of 4.6.0 SITL, none of them stalled on that idle
  machine: 9 to 16 distinct values in 16 replies 100 ms apart, mostly 70–160 µs, and
  never more than 3 equal replies in a row, with or without state packets; then 105
  starts under two CPU hogs: no false alarm, each check decided in 30–40 ms).

So the loop is *running* once two replies report different cycle times and the newest
is not 0, and *stalled* when :data:`PID_LOOP_MIN_SAMPLES` replies over at least
:data:`PID_LOOP_PROBE_S` all report one value. The check needs no flight-dynamics
packets (the PID loop runs on the firmware's own clock; its gyro simply holds the last
value) and no RC, so it cannot disturb the gyro calibration or the receiver of the
test that follows; it normally ends after two or three replies (20–40 ms).
The arming-disable flags are no use here: ``BOOTGRACE`` is cleared by the RX task only
while RC frames flow, and is legitimately set for ``pwr_on_arm_grace`` seconds anyway.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

from quadadrc.msp import commands as msp

from .msp_adapter import MspReplyReader, encode_request

__all__ = ["PID_LOOP_MIN_SAMPLES", "PID_LOOP_PROBE_S", "PidLoopVerdict", "pid_loop_verdict", "probe_pid_loop"]

PID_LOOP_MIN_SAMPLES = 8
"""Replies that must all report one cycle time before the loop is called stalled."""
PID_LOOP_PROBE_S = 1.0
"""Least time those replies span (and the probe's bound when the firmware answers slowly)."""
_REQUEST_INTERVAL_S = 0.02  # SITL answers TCP on a ~10 ms poll


@dataclass(frozen=True)
class PidLoopVerdict:
    """Outcome of :func:`probe_pid_loop`.

    Attributes
    ----------
    running : bool
        True: the PID loop runs. False: stalled, or too few replies to tell.
    cycle_times_us : tuple of int
        PID-task cycle times of the ``MSP_STATUS`` replies, in order.
    elapsed_s : float
        Duration of the probe.
    reason : str
        One line for logs and errors.
    """

    running: bool
    cycle_times_us: tuple
    elapsed_s: float
    reason: str


def pid_loop_verdict(cycle_times_us, elapsed_s: float, *, min_samples: int = PID_LOOP_MIN_SAMPLES,
                     probe_s: float = PID_LOOP_PROBE_S) -> PidLoopVerdict | None:
    """Judge the cycle times seen so far: a verdict, or None while undecided.

    Running as soon as two replies differ and the newest is not 0; stalled once
    ``min_samples`` replies spanning ``probe_s`` all report one value; when
    ``elapsed_s`` exceeds twice ``probe_s`` without either, "not answering" (not running).
    """
    seen = tuple(int(v) for v in cycle_times_us)
    if len(set(seen)) >= 2 and seen[-1] != 0:
        return PidLoopVerdict(True, seen, elapsed_s, f"PID loop running: cycle times {_show(seen)} µs")
    if len(seen) >= min_samples and elapsed_s >= probe_s:
        what = ("the gyro and PID tasks never ran (the CLI would say GYRO rate: 0)" if seen[0] == 0
                else "the PID task has stopped")
        return PidLoopVerdict(False, seen, elapsed_s,
                              f"PID loop stalled: MSP_STATUS cycle time {seen[0]} µs in all {len(seen)} "
                              f"replies over {elapsed_s:.2f} s; {what}")
    if elapsed_s >= 2 * probe_s:
        return PidLoopVerdict(False, seen, elapsed_s,
                              f"PID loop unknown: only {len(seen)} MSP_STATUS replies in {elapsed_s:.2f} s"
                              + (f" (cycle times {_show(seen)} µs)" if seen else ""))
    return None


def _show(values) -> str:
    return ", ".join(str(v) for v in values[:10]) + (", …" if len(values) > 10 else "")


def probe_pid_loop(sock: socket.socket, *, min_samples: int = PID_LOOP_MIN_SAMPLES,
                   probe_s: float = PID_LOOP_PROBE_S) -> PidLoopVerdict:
    """Ask ``MSP_STATUS`` over an open MSP connection until :func:`pid_loop_verdict` decides.

    ``sock`` is a connected TCP socket to a SITL UART (e.g. from
    :meth:`SitlProcess.open_msp`); its timeout is restored afterwards. Bounded by
    ``2 * probe_s``.
    """
    reader = MspReplyReader()
    seen: list[int] = []
    old_timeout = sock.gettimeout()
    t0 = time.monotonic()
    next_request = t0
    try:
        while True:
            now = time.monotonic()
            verdict = pid_loop_verdict(seen, now - t0, min_samples=min_samples, probe_s=probe_s)
            if verdict is not None:
                return verdict
            if now >= next_request:
                sock.sendall(encode_request(msp.MSP_STATUS))
                next_request = now + _REQUEST_INTERVAL_S
            sock.settimeout(max(0.001, next_request - time.monotonic()))
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            if not data:
                return PidLoopVerdict(False, tuple(seen), time.monotonic() - t0,
                                      "MSP connection closed during the PID-loop check")
            for cmd, payload, is_error in reader.feed(data):
                if cmd == msp.MSP_STATUS and not is_error and len(payload) >= 2:
                    seen.append(msp.unpack_status(payload).cycle_time_us if len(payload) >= 11
                                else int.from_bytes(payload[:2], "little"))
    finally:
        sock.settimeout(old_timeout)
