"""A live view over Foxglove's WebSocket protocol (the SDK's server, loopback by default)
on the channels of :mod:`quadadrc.export.channels`.

``fly --live``: :class:`LiveView`. The server and every SDK call run in a child process,
so encoding messages never competes with the control loop for the interpreter lock (in
one process a publishing thread delayed the 200 Hz loop by up to a switch interval, 5 ms;
measured p99 period error 1.0–1.3 ms against 0.07 ms without). The loop's side,
:meth:`LiveView.offer` / :meth:`LiveView.offer_event`, packs the row and does one
non-blocking ``send`` on a Unix socket pair of type ``SOCK_SEQPACKET`` (each row one
record, queued whole or not at all) whose send buffer (:data:`QUEUE_BYTES`, capped by
the kernel's ``wmem_max``) is the bounded queue. When the child falls behind (a slow or
stalled viewer, a stopped process) the send fails with EAGAIN and the row is dropped
and counted (:attr:`LiveView.dropped`, logged at the end and at most once a second by
:meth:`LiveView.report_drops`); the SDK also keeps a bounded backlog per client and
drops a slow client's oldest messages.

``simulate --live``: :func:`stream_runs` on a :class:`LiveServer` in the process (there
is no control loop to protect; the core computes a run in one call), the finished runs
at real-time pace, :data:`STREAM_RATE_HZ` rows per second.
"""
from __future__ import annotations

import errno
import heapq
import json
import logging
import math
import socket
import struct
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from quadadrc.export.channels import REF, Publisher, require_sdk

__all__ = ["LiveView", "LiveServer", "stream_runs", "DEFAULT_PORT", "STREAM_RATE_HZ", "LiveViewError",
           "QUEUE_BYTES"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765            #: Foxglove's default WebSocket port
STREAM_RATE_HZ = 50.0          #: rows per second ``simulate --live`` streams
REPUBLISH_S = 1.0              #: the scene and the reference trail again, for clients that join late
TRAIL_POINTS = 500             #: most points of the live reference trail
TRAIL_INTERVAL_S = 0.05        #: least log time between two points of the trail
QUEUE_BYTES = 1 << 20          #: send buffer asked for (the kernel caps it at net.core.wmem_max)
MAX_EVENT_BYTES = 4096         #: an event's record is cut to this


class LiveViewError(OSError):
    """The server could not start (one line: where and why)."""


class LiveServer:
    """The SDK's WebSocket server with the channels of one flight (in this process).

    Parameters
    ----------
    port, host : the address (port 0: any free port, see :attr:`port`; loopback by default).
    fan : a scenario's ``[wind.fan]`` to draw, optional.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", *, fan: Mapping[str, Any] | None = None,
                 name: str = "quadadrc"):
        self.fg = require_sdk()
        self.host, self.fan = host, fan
        self.context = self.fg.Context()
        try:
            self.server = self.fg.start_server(name=name, host=host, port=int(port), context=self.context)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveViewError(f"cannot start the live view on {host}:{port}: {exc}") from None
        self.publishers: dict[str, Publisher] = {}
        self.errors = 0
        self._trail: list[Any] = []
        self._trail_t = -math.inf
        self._next_scene = 0.0

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publisher(self, columns: Sequence[str], prefix: str = "") -> Publisher:
        pub = Publisher(self.context, columns, prefix=prefix)
        self.publishers[prefix.strip("/")] = pub
        return pub

    def publish_row(self, pub: Publisher, t_s: float, value: Mapping[str, float]) -> None:
        """One row, the reference trail, and every :data:`REPUBLISH_S` the scene and trail."""
        self._safely(pub.row, t_s, value)
        point = tuple(value.get(c, math.nan) for c in REF)
        if t_s - self._trail_t >= TRAIL_INTERVAL_S and all(math.isfinite(v) for v in point) and pub.has_ref:
            self._trail_t = t_s
            self._trail.append(pub.ref_pose_of(point))
            if len(self._trail) > TRAIL_POINTS:
                del self._trail[::2]
        if time.monotonic() >= self._next_scene:
            self._next_scene = time.monotonic() + REPUBLISH_S
            self._safely(pub.scene_update, t_s, self.fan)
            self._safely(pub.path_poses, t_s, self._trail)

    def _safely(self, fn: Callable[..., Any], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - the view must not die with one bad row
            self.errors += 1
            if self.errors == 1:
                log.warning("live view: publishing failed: %s: %s", type(exc).__name__, exc)

    def close(self) -> None:
        for pub in self.publishers.values():
            pub.close()
        if self.server is not None:
            self.server.stop()
            self.server = None


def _serve(sock: Any, names: list[str], port: int, host: str, fan: Any, conn: Any) -> None:
    """The child process of :class:`LiveView`: serve until the loop's end of ``sock`` closes."""
    import signal

    # Ctrl-C and a dropped SSH session reach the whole process group: the flight decides
    # (kill, land), and this process ends when the loop closes its end of the socket
    for sig in (signal.SIGINT, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_IGN)
    try:
        server = LiveServer(port, host, fan=fan)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, one line
        conn.send(("error", str(exc) if isinstance(exc, LiveViewError) else f"{type(exc).__name__}: {exc}"))
        return
    pub = server.publisher(names)
    row = struct.Struct(f"<{len(names) + 1}d")
    conn.send(("ready", server.port))
    rows = events = 0
    while True:
        record = sock.recv(1 << 16)
        if not record:
            break
        if record[:1] == b"R" and len(record) == 1 + row.size:
            t_s, *values = row.unpack_from(record, 1)
            server.publish_row(pub, t_s, dict(zip(names, values)))
            rows += 1
        elif record[:1] == b"E":
            try:
                t_s, kind, message, data = json.loads(record[1:])
            except ValueError:
                server.errors += 1
                continue
            server._safely(pub.event, t_s, kind, message, data)
            events += 1
    server.close()
    conn.send(("stats", {"sent": rows, "events_sent": events, "errors": server.errors}))


class LiveView:
    """The fly loop's live view: a :class:`LiveServer` in a child process fed through a pipe.

    Parameters
    ----------
    port : int
        TCP port (0: any free port, see :attr:`port`).
    host : str
        Address to bind; loopback by default (an SSH tunnel to watch from elsewhere).
    fan : mapping, optional
        A scenario's ``[wind.fan]`` to draw in the scene.
    start_timeout_s : float
        Longest wait for the child to bind its port.
    queue_bytes : int
        Send buffer asked for: the queue's bound (the kernel doubles it for bookkeeping
        and caps it at ``net.core.wmem_max``).
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", *, fan: Mapping[str, Any] | None = None,
                 start_timeout_s: float = 20.0, queue_bytes: int = QUEUE_BYTES):
        self.queue_bytes = int(queue_bytes)
        require_sdk()
        self.host, self.requested_port, self.fan = host, int(port), fan
        self.start_timeout_s = start_timeout_s
        self.port: int | None = None
        self.offered = self.dropped = self.events_dropped = 0
        self.child_stats: dict = {}
        self._sock = None
        self._proc = None
        self._conn = None
        self._index: list[int] = []
        self._row: struct.Struct | None = None
        self._warned_t = -math.inf
        self._reported = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self, names: Sequence[str]) -> "LiveView":
        """Start the child serving the channels of rows with fields ``names``; returns self.

        Raises
        ------
        LiveViewError
            The port cannot be bound or the child did not start (one line).
        """
        import multiprocessing

        self.names = list(names)
        self._row = struct.Struct(f"<{len(self.names) + 1}d")
        ctx = multiprocessing.get_context("spawn")   # a fresh interpreter: no fork of the loop's threads
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            mine.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.queue_bytes)
        except OSError:
            pass                                       # the default buffer is a shorter queue
        mine.setblocking(False)
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(theirs, names, self.requested_port, self.host, self.fan, child),
                                 name="quadadrc-live", daemon=True)
        self._proc.start()
        theirs.close()
        child.close()
        self._sock, self._conn = mine, parent
        if not parent.poll(self.start_timeout_s):
            self.close()
            raise LiveViewError(f"live view: the server did not start within {self.start_timeout_s:g} s")
        what, value = parent.recv()
        if what != "ready":
            self.close()
            raise LiveViewError(value)
        self.port = value
        return self

    def bind(self, index: Mapping[str, int]) -> None:
        """Where each of the started ``names`` is in the rows :meth:`offer` will get."""
        self._index = [index[n] for n in self.names]

    # ------------------------------------------------------------ the loop's side

    def _write(self, record: bytes) -> bool:
        try:
            self._sock.send(record)
            return True
        except BlockingIOError:
            return False
        except OSError as exc:
            if exc.errno in (errno.EPIPE, errno.ECONNRESET, errno.ENOBUFS):   # the child is gone
                return False
            raise

    def offer(self, t_s: float, row: Sequence[float]) -> None:
        """Send one row (never blocks: dropped and counted when the queue is full)."""
        if self._sock is None:
            return
        self.offered += 1
        if not self._write(b"R" + self._row.pack(t_s, *[row[i] for i in self._index])):
            self.dropped += 1
            self.report_drops(t_s)

    def offer_event(self, t_s: float, kind: str, message: str, data: Mapping[str, Any] | None = None) -> None:
        """Send one event (a transition with its reason, a fault, a note); scalar data only."""
        if self._sock is None:
            return
        small = {k: v for k, v in (data or {}).items() if isinstance(v, (str, int, float, bool)) and len(str(v)) < 200}
        payload = json.dumps([t_s, kind, str(message)[:2000], small], default=str).encode()
        if len(payload) > MAX_EVENT_BYTES:
            payload = json.dumps([t_s, kind, str(message)[:500], {}]).encode()
        if not self._write(b"E" + payload):
            self.events_dropped += 1

    def report_drops(self, now_s: float) -> None:
        """Log the drops since the last report, at most once a second of ``now_s``."""
        if self.dropped != self._reported and now_s - self._warned_t >= 1.0:
            log.warning("live view: %d of %d rows dropped (the viewer side is slower than the loop)",
                        self.dropped, self.offered)
            self._reported, self._warned_t = self.dropped, now_s

    # ------------------------------------------------------------ lifecycle

    def close(self, timeout_s: float = 3.0) -> dict:
        """Close the socket (the child drains it and stops the server); returns :attr:`stats`."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._conn is not None:
            if self._conn.poll(timeout_s):
                try:
                    what, value = self._conn.recv()
                    if what == "stats":
                        self.child_stats = value
                except (EOFError, OSError):
                    pass
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            self._proc.join(timeout_s)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout_s)
            self._proc = None
            if self.dropped:
                log.warning("live view: %d of %d rows dropped (the viewer side was slower than the loop)",
                            self.dropped, self.offered)
        return self.stats

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    @property
    def stats(self) -> dict:
        return {"offered": self.offered, "dropped": self.dropped, "events_dropped": self.events_dropped,
                "sent": self.child_stats.get("sent"), "events_sent": self.child_stats.get("events_sent"),
                "errors": self.child_stats.get("errors")}

    def describe(self) -> str:
        s = self.stats
        return (f"{s['sent']} of {s['offered']} rows sent, {s['dropped']} dropped (queue full); "
                f"{s['events_sent']} events; {s['errors']} publishing errors")


def stream_runs(path: str | Path, live: LiveServer, *, speed: float = 1.0, rate_hz: float = STREAM_RATE_HZ,
                sleep: Callable[[float], None] = time.sleep, clock: Callable[[], float] = time.monotonic) -> int:
    """Stream the runs at ``path`` (a run or an output directory) on ``live``,
    ``rate_hz`` rows per second, ``speed`` × real time; returns rows sent.

    Every run is on its own topic prefix (``/adrc``, ``/wind`` …) when there are several,
    as in the MCAP export; the scene and the whole reference path go first.
    """
    from quadadrc.export.mcap import _path_points, _selected_rows, load_sources

    feeds = []
    for k, src in enumerate(load_sources(path)):
        pub = live.publisher(list(src.columns), prefix=f"/{src.name}" if src.name else "")
        idx, _ = _selected_rows(src.columns["t_s"], rate_hz)
        if not idx.size:
            continue
        t0 = float(src.columns["t_s"][idx[0]])
        pub.scene_update(t0, src.fan)
        if pub.has_ref:
            pub.path(t0, _path_points(src.columns))
        cols = {c: v[idx].tolist() for c, v in src.columns.items()}
        feeds.append([(t, k, i, pub, cols) for i, t in enumerate(cols["t_s"])])
    start, t_first, sent = clock(), None, 0
    for t_s, _, i, pub, cols in heapq.merge(*feeds, key=lambda item: (item[0], item[1])):
        t_first = t_s if t_first is None else t_first
        wait = start + (t_s - t_first) / speed - clock()
        if wait > 0:
            sleep(wait)
        live._safely(pub.row, t_s, {c: v[i] for c, v in cols.items()})
        sent += 1
    return sent
