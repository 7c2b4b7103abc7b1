"""A live view over Foxglove's WebSocket protocol (the SDK's server, loopback by default)
on the channels of :mod:`quadadrc.export.channels`.

The control loop only calls :meth:`LiveView.offer` / :meth:`LiveView.offer_event`: a copy
of the row into a bounded deque, no lock, no I/O, no SDK call. A background thread
drains the deque and does the SDK calls, yielding the GIL after every row
(``time.sleep(0)``) so the loop waits at most one row's encoding for it. When the
viewer side is slower than the loop the *oldest* queued rows are dropped, counted in
:attr:`LiveView.dropped` and logged from the drain thread at most once a second; the
SDK itself keeps a bounded backlog per client and drops a slow client's oldest
messages, so a stalled client never reaches back into the loop.

``quadadrc simulate --live`` streams the finished runs (the core computes a run in one
call) at real-time pace, decimated to :data:`STREAM_RATE_HZ`: :func:`stream_runs`.
"""
from __future__ import annotations

import collections
import heapq
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from quadadrc.export.channels import REF, Publisher, require_sdk

__all__ = ["LiveView", "stream_runs", "DEFAULT_PORT", "STREAM_RATE_HZ", "LiveViewError"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765            #: Foxglove's default WebSocket port
STREAM_RATE_HZ = 50.0          #: rows per second ``simulate --live`` streams
REPUBLISH_S = 1.0              #: the scene and the reference trail again, for clients that join late
TRAIL_POINTS = 500             #: most points of the live reference trail
TRAIL_INTERVAL_S = 0.05        #: least log time between two points of the trail


class LiveViewError(OSError):
    """The server could not start (one line: where and why)."""


class LiveView:
    """A Foxglove WebSocket server fed from the loop without blocking it.

    Parameters
    ----------
    port : int
        TCP port (0: any free port, see :attr:`port`).
    host : str
        Address to bind; loopback by default (use an SSH tunnel to watch from elsewhere).
    capacity : int
        Rows the queue holds before the oldest are dropped.
    fan : mapping, optional
        A scenario's ``[wind.fan]`` to draw in the scene.
    name : str
        Server name shown by Foxglove.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", *, capacity: int = 512,
                 fan: Mapping[str, Any] | None = None, name: str = "quadadrc"):
        self.fg = require_sdk()
        self.host, self.requested_port, self.name = host, int(port), name
        self.capacity = int(capacity)
        self.fan = fan
        self._rows: collections.deque = collections.deque(maxlen=self.capacity)
        self._events: collections.deque = collections.deque(maxlen=self.capacity)
        self.offered = 0
        self.dropped = 0
        self.events_dropped = 0
        self.sent_rows = 0
        self.sent_events = 0
        self.errors = 0
        self.server = None
        self.context = None
        self.publishers: dict[str, Publisher] = {}
        self._index: dict[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._trail: list[Any] = []   # foxglove.Pose of the reference, every TRAIL_INTERVAL_S
        self._trail_t = -math.inf
        self._reported_drops = 0
        self._warned_t = -math.inf

    # ------------------------------------------------------------ lifecycle

    def start(self) -> "LiveView":
        """Start the server (before the flight: a port in use is an error here, not in the air)."""
        self.context = self.fg.Context()
        try:
            self.server = self.fg.start_server(name=self.name, host=self.host, port=self.requested_port,
                                               context=self.context)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveViewError(f"cannot start the live view on {self.host}:{self.requested_port}: {exc}") from None
        return self

    @property
    def port(self) -> int:
        return self.server.port if self.server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def bind(self, index: Mapping[str, int]) -> None:
        """Name → position of the rows :meth:`offer` will get; creates the channels and
        starts the drain thread."""
        if self.context is None:
            raise RuntimeError("LiveView.start() first")
        self._index = dict(index)
        self.publishers[""] = Publisher(self.context, list(self._index))
        self._thread = threading.Thread(target=self._drain, name="quadadrc-live", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 1.0) -> dict:
        """Stop the drain thread and the server; returns :attr:`stats`."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        for pub in self.publishers.values():
            pub.close()
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.dropped:
            log.warning("live view: %d of %d rows dropped (the viewer side was slower than the loop)",
                        self.dropped, self.offered)
        return self.stats

    @property
    def stats(self) -> dict:
        return {"offered": self.offered, "sent": self.sent_rows, "dropped": self.dropped,
                "events_sent": self.sent_events, "events_dropped": self.events_dropped, "errors": self.errors}

    def describe(self) -> str:
        s = self.stats
        return (f"{s['sent']} of {s['offered']} rows sent, {s['dropped']} dropped; {s['events_sent']} events; "
                f"{s['errors']} publishing errors")

    # ------------------------------------------------------------ the loop's side

    def offer(self, t_s: float, row: Sequence[float]) -> None:
        """Queue a copy of one row (never blocks; the oldest row goes when the queue is full)."""
        if len(self._rows) >= self.capacity:
            self.dropped += 1
        self._rows.append((t_s, tuple(row)))
        self.offered += 1

    def offer_event(self, t_s: float, kind: str, message: str, data: Mapping[str, Any] | None = None) -> None:
        """Queue one event (a transition with its reason, a fault, a note)."""
        if len(self._events) >= self.capacity:
            self.events_dropped += 1
        self._events.append((t_s, kind, message, dict(data or {})))

    # ------------------------------------------------------------ the drain thread

    def _drain(self) -> None:
        pub = self.publishers[""]
        names = list(self._index.items())
        next_scene = 0.0
        while not self._stop.is_set():
            busy = False
            while self._events:
                t_s, kind, message, data = self._events.popleft()
                self._publish(lambda: pub.event(t_s, kind, message, data))
                self.sent_events += 1
                busy = True
            if self._rows:
                t_s, row = self._rows.popleft()
                value = {n: row[i] if i < len(row) else math.nan for n, i in names}
                self._publish(lambda: pub.row(t_s, value))
                self.sent_rows += 1
                self._extend_trail(t_s, value)
                if time.monotonic() >= next_scene:
                    next_scene = time.monotonic() + REPUBLISH_S
                    self._publish(lambda: (pub.scene_update(t_s, self.fan), pub.path_poses(t_s, self._trail)))
                busy = True
            if self.dropped != self._reported_drops and time.monotonic() - self._warned_t >= 1.0:
                log.warning("live view: %d rows dropped so far (queue of %d full: the viewer side is slower "
                            "than the loop)", self.dropped, self.capacity)
                self._reported_drops, self._warned_t = self.dropped, time.monotonic()
            time.sleep(0 if busy else 0.002)
        while self._events:          # the last transitions and the end note still go out
            t_s, kind, message, data = self._events.popleft()
            self._publish(lambda: pub.event(t_s, kind, message, data))
            self.sent_events += 1

    def _publish(self, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - the view must not die with one bad row
            self.errors += 1
            if self.errors == 1:
                log.warning("live view: publishing failed: %s: %s", type(exc).__name__, exc)

    def _extend_trail(self, t_s: float, value: Mapping[str, float]) -> None:
        point = tuple(value.get(c, math.nan) for c in REF)
        if t_s - self._trail_t < TRAIL_INTERVAL_S or not all(math.isfinite(v) for v in point):
            return
        self._trail_t = t_s
        self._trail.append(self.publishers[""].ref_pose_of(point))
        if len(self._trail) > TRAIL_POINTS:
            del self._trail[::2]


def stream_runs(path: str | Path, live: LiveView, *, speed: float = 1.0, rate_hz: float = STREAM_RATE_HZ,
                sleep: Callable[[float], None] = time.sleep, clock: Callable[[], float] = time.monotonic) -> int:
    """Stream the runs at ``path`` (a run or an output directory) on a started ``live``
    server, ``rate_hz`` rows per second, ``speed`` × real time; returns rows sent.

    Every run is on its own topic prefix (``/adrc``, ``/wind`` …) when there are several,
    as in the MCAP export; the scene and the whole reference path go first.
    """
    from quadadrc.export.mcap import _path_points, _selected_rows, load_sources

    sources = load_sources(path)
    feeds = []
    for k, src in enumerate(sources):
        pub = Publisher(live.context, list(src.columns), prefix=f"/{src.name}" if src.name else "")
        live.publishers[src.name] = pub
        idx, _ = _selected_rows(src.columns["t_s"], rate_hz)
        if not idx.size:
            continue
        t0 = float(src.columns["t_s"][idx[0]])
        pub.scene_update(t0, src.fan)
        if pub.has_ref:
            pub.path(t0, _path_points(src.columns))
        cols = {c: v[idx].tolist() for c, v in src.columns.items()}
        times = cols["t_s"]
        feeds.append(((times[i], k, i, pub, cols) for i in range(len(times))))
    start = clock()
    t_first = None
    sent = 0
    for t_s, _, i, pub, cols in heapq.merge(*feeds, key=lambda item: (item[0], item[1])):
        t_first = t_s if t_first is None else t_first
        wait = start + (t_s - t_first) / speed - clock()
        if wait > 0:
            sleep(wait)
        pub.row(t_s, {c: v[i] for c, v in cols.items()})
        sent += 1
    return sent
