"""Crash-safe flight logs: one fixed-width float64 record per loop iteration, plus events.

File layout (little-endian, one file)::

    magic      8 bytes   b"QAFLOG\\x00\\x01"
    header     u32 length, u32 CRC-32, JSON (UTF-8): format, version, fields (name, unit,
               doc), record_size, flush_interval_s, created_utc, config (the run's echo)
    chunks     repeated:  4-byte tag, u32 payload length, u32 CRC-32 of payload, payload
               tag b"QAD1": payload = n records × record_size bytes (float64 fields in
                            header order; field 0 is always ``seq``, the record counter)
               tag b"QAE1": payload = one event as a JSON object (t_s, kind, message, seq, data)
               tag b"QAZ1": payload = end-of-log marker, a JSON object written by
                            :meth:`FlightLogWriter.close` (rows, events, the writer's losses)

Records are batched in memory and written with one ``os.write`` per batch, at least
every ``flush_interval_s`` (default 50 ms, at most 100 ms) of loop time, and before every
event; the kernel keeps written bytes when the process is killed (``kill -9``), so a kill
at any moment loses at most the unflushed batch. There is no ``fsync`` per batch (a power
cut may lose more; :meth:`FlightLogWriter.close` fsyncs). Once open, the writer never
raises into the loop: bad values, unserialisable events and I/O errors are counted
(:attr:`FlightLogWriter.stats`) and warned about at most once a second.

:func:`read_flight_log` raises :class:`FlightLogError` only when the file has no usable
header; past the header it skips damaged chunks to the next valid one and lists every
truncation, CRC failure and gap in ``header["reader"]["problems"]``.
"""
from __future__ import annotations

import collections
import errno
import json
import logging
import math
import os
import stat
import struct
import threading
import time
import zlib
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from quadadrc.files import NotRegularFile, file_kind, read_regular_file
from quadadrc.runtime.ratelimit import RateLimitedLog

__all__ = [
    "MAGIC", "FLIGHT_FIELDS", "SIM_COLUMNS", "FlightLogWriter", "FlightLog", "read_flight_log",
    "flight_log_signals", "flight_log_table", "write_flight_log_tables", "field_names",
    "MAX_FIELDS", "MAX_CHUNK_BYTES", "MAX_EVENT_BYTES", "encode_header", "encode_chunk",
]

MAGIC = b"QAFLOG\x00\x01"
FORMAT = "quadadrc-flightlog"
VERSION = 1
_TAG_DATA = b"QAD1"
_TAG_EVENT = b"QAE1"
_TAG_END = b"QAZ1"
_TAGS = (_TAG_DATA, _TAG_EVENT, _TAG_END)
_CHUNK = struct.Struct("<4sII")
_HEADER_PREFIX = struct.Struct("<II")
MAX_FLUSH_INTERVAL_S = 0.1
MAX_FIELDS = 4096                #: most record fields a header may declare
MAX_CHUNK_BYTES = 1 << 20        #: largest chunk payload written or accepted (1 MiB)
MAX_EVENT_BYTES = 64 * 1024      #: larger events are written shortened

_log = logging.getLogger(__name__)


def _f(name: str, unit: str, doc: str) -> dict:
    return {"name": name, "unit": unit, "doc": doc}


#: The runtime's standard record: name (unit in the suffix), unit, meaning. ``seq`` is
#: added by the writer in front of any schema.
FLIGHT_FIELDS: tuple[dict, ...] = (
    _f("t_s", "s", "monotonic time of the iteration"),
    _f("pose_t_s", "s", "receive time of the pose sample used (NaN: none yet)"),
    _f("pose_fresh", "1", "1 when a new pose sample arrived this iteration"),
    *(_f(f"pose_{a}_m", "m", f"measured {a}") for a in "xyz"),
    *(_f(f"pose_{a}_rad", "rad", f"measured {a}") for a in ("psi", "theta", "phi")),
    *(_f(f"ref_{a}_m", "m", f"reference {a}*") for a in "xyz"),
    *(_f(f"ref_v{a}_mps", "m/s", f"reference velocity {a}") for a in "xyz"),
    *(_f(f"ref_a{a}_mps2", "m/s^2", f"reference acceleration {a}") for a in "xyz"),
    _f("ref_psi_rad", "rad", "yaw reference ψ*"),
    *(_f(f"est_{a}_m", "m", f"observer position {a}") for a in "xyz"),
    *(_f(f"est_v{a}_mps", "m/s", f"observer velocity {a}") for a in "xyz"),
    *(_f(f"est_xi_{a}_mps2", "m/s^2", f"observer lumped disturbance ξ̂{a}") for a in "xyz"),
    *(_f(f"u_{a}_mps2", "m/s^2", f"auxiliary input u{a}") for a in "xyz"),
    _f("setpoint_roll_rad", "rad", "roll φ* sent"),
    _f("setpoint_pitch_rad", "rad", "pitch θ* sent"),
    _f("setpoint_yaw_rate_radps", "rad/s", "yaw rate r* sent"),
    _f("setpoint_thrust_n", "N", "thrust F sent"),
    *(_f(f"rc_us_{i}", "us", f"MSP_SET_RAW_RC channel {i} (AETR, then AUX1…)") for i in range(8)),
    _f("period_s", "s", "time since the previous iteration"),
    _f("latency_s", "s", "pose receive → setpoint written"),
    _f("compute_s", "s", "controller + supervisor compute time"),
    _f("state_code", "1", "FlightState code (quadadrc.runtime.safety.STATE_CODES)"),
    _f("arm", "1", "ARM asserted"),
    _f("use_controller", "1", "1: outer-loop setpoint sent; 0: supervisor override"),
)

#: Flight-log field → simulator column (:data:`quadadrc.core.SIGNALS`) for the same quantity.
SIM_COLUMNS: dict[str, str] = {
    "pose_x_m": "x_m", "pose_y_m": "y_m", "pose_z_m": "z_m",
    "pose_psi_rad": "psi_rad", "pose_theta_rad": "theta_rad", "pose_phi_rad": "phi_rad",
    "ref_x_m": "x_ref_m", "ref_y_m": "y_ref_m", "ref_z_m": "z_ref_m",
    "ref_vx_mps": "vx_ref_mps", "ref_vy_mps": "vy_ref_mps", "ref_vz_mps": "vz_ref_mps",
    "ref_ax_mps2": "ax_ref_mps2", "ref_ay_mps2": "ay_ref_mps2", "ref_az_mps2": "az_ref_mps2",
    "ref_psi_rad": "psi_ref_rad", "setpoint_pitch_rad": "theta_ref_rad", "setpoint_roll_rad": "phi_ref_rad",
    "setpoint_thrust_n": "thrust_n",
    "est_x_m": "x_hat_m", "est_y_m": "y_hat_m", "est_z_m": "z_hat_m",
    "est_vx_mps": "vx_hat_mps", "est_vy_mps": "vy_hat_mps", "est_vz_mps": "vz_hat_mps",
    "est_xi_x_mps2": "xi_x_hat_mps2", "est_xi_y_mps2": "xi_y_hat_mps2", "est_xi_z_mps2": "xi_z_hat_mps2",
}


def _normalise_fields(fields: Iterable[Any]) -> list[dict]:
    out, seen = [{"name": "seq", "unit": "1", "doc": "record counter (0, 1, 2 …), written by the logger"}], {"seq"}
    for f in fields:
        if isinstance(f, str):
            d = {"name": f, "unit": "", "doc": ""}
        elif isinstance(f, Mapping):
            d = {"name": str(f["name"]), "unit": str(f.get("unit", "")), "doc": str(f.get("doc", ""))}
        else:
            name, unit = f[0], f[1] if len(f) > 1 else ""
            d = {"name": str(name), "unit": str(unit), "doc": str(f[2]) if len(f) > 2 else ""}
        if not d["name"].isidentifier():
            raise ValueError(f"field name {d['name']!r} must be an identifier")
        if d["name"] in seen:
            raise ValueError(f"field {d['name']!r} given twice (note: 'seq' is added by the logger)")
        seen.add(d["name"])
        out.append(d)
    return out


def field_names(fields: Iterable[Any] = FLIGHT_FIELDS) -> list[str]:
    """Names of a schema's record fields, ``seq`` first."""
    return [f["name"] for f in _normalise_fields(fields)]


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    if hasattr(o, "__dataclass_fields__"):
        import dataclasses
        return dataclasses.asdict(o)
    if hasattr(o, "value") and hasattr(o, "name"):  # enums
        return o.value
    return repr(o)


def _dumps(obj: Any) -> bytes:
    # NaN/inf are not JSON: write them as null
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, Mapping):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    return json.dumps(clean(json.loads(json.dumps(obj, default=_json_default))),
                      ensure_ascii=False, allow_nan=False).encode("utf-8", "backslashreplace")


def encode_header(blob: bytes) -> bytes:
    """Magic, length, CRC-32 and the header's JSON bytes: the start of every log."""
    return MAGIC + _HEADER_PREFIX.pack(len(blob), zlib.crc32(blob)) + blob


def encode_chunk(tag: bytes, payload: bytes) -> bytes:
    """One chunk: tag, payload length, CRC-32 of the payload, payload."""
    return _CHUNK.pack(tag, len(payload), zlib.crc32(payload)) + payload


def _safe_text(value: Any, limit: int = 10_000) -> str:
    try:
        text = value if isinstance(value, str) else repr(value)
    except Exception:  # noqa: BLE001 - an object whose repr raises
        text = f"<unprintable {type(value).__name__}>"
    return text[:limit]


def _open_log_file(path: Path, overwrite: bool) -> int:
    """Open ``path`` to append a new log: a regular file only (never blocks on a FIFO)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except (OSError, ValueError) as exc:
        raise OSError(getattr(exc, "errno", None) or errno.EINVAL, f"cannot create flight log {path}: {exc}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OSError(errno.EINVAL, f"cannot create flight log {path}: it is {file_kind(st.st_mode)}, "
                                    "not a regular file")
    if st is not None and not overwrite:
        raise FileExistsError(errno.EEXIST, f"flight log {path} exists (pass overwrite=True to replace it)")
    flags = (os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC
             | (os.O_TRUNC if overwrite else os.O_EXCL))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot create flight log {path}: {exc.strerror or exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise OSError(errno.EINVAL, f"cannot create flight log {path}: it is {file_kind(mode)}, not a regular file")
    os.set_blocking(fd, True)
    return fd


class FlightLogWriter:
    """Append-only, crash-safe flight log that never raises into the loop once open.

    Parameters
    ----------
    path : path-like
        File to create (an existing file is an error unless ``overwrite``); missing parent
        directories are created. A directory, FIFO, device or unwritable location raises
        :class:`OSError` with a one-line message here, before flight.
    fields : sequence, optional
        Schema: field dicts (name, unit, doc), (name, unit) pairs or names; default
        :data:`FLIGHT_FIELDS`. ``seq`` is prepended. At most :data:`MAX_FIELDS`.
    config : mapping, optional
        The run's configuration, echoed in the header.
    flush_interval_s : float
        Longest time (on ``clock``) a record waits in memory; 0 < value ≤ 0.1 s.
    clock : callable
        Monotonic clock for the flush decision (default :func:`time.monotonic`).
    max_batch : int
        Records kept in memory before a flush regardless of time (one chunk of at most
        :data:`MAX_CHUNK_BYTES`).
    overwrite : bool
        Replace an existing regular file.
    thread : bool
        Hand each batch to a writer thread that does the ``os.write`` (default), so a
        file-system stall never stalls the loop; False writes from the caller's thread.
    max_queue_bytes : int
        Bound of the batches waiting for the writer thread. When the disk stalls longer
        than that holds (8 MiB ≈ 70 s at 200 Hz of :data:`FLIGHT_FIELDS`), the *oldest*
        waiting batches are dropped and counted in :attr:`rows_dropped` /
        :attr:`events_dropped`; memory stays below twice this bound (the queue plus the
        batch being written). The reader reports the gap in the record counter.
    close_timeout_s : float
        Longest wait in :meth:`close` for the writer thread; if the disk is still stalled
        the thread keeps the file and closes it when its write returns.

    Notes
    -----
    :meth:`append`, :meth:`append_named`, :meth:`event`, :meth:`transition`,
    :meth:`flush` and :meth:`close` never raise (``KeyboardInterrupt`` aside). A malformed
    row (wrong length, non-numbers) is logged with NaN where unusable and counted in
    :attr:`bad_rows`; an event whose data cannot be serialised is logged without it
    (:attr:`bad_events`), one over :data:`MAX_EVENT_BYTES` is logged shortened
    (:attr:`events_truncated`). A failed write (ENOSPC, EIO …) is counted in
    :attr:`write_errors`, its rows in :attr:`rows_lost`, the file is cut back to its
    last complete chunk, and later batches are tried again. Warnings go to ``logging``
    at most once a second per kind. :attr:`stats` gathers every counter.
    """

    def __init__(self, path: str | os.PathLike, fields: Sequence[Any] = FLIGHT_FIELDS,
                 config: Mapping[str, Any] | None = None, flush_interval_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic, max_batch: int = 256,
                 overwrite: bool = False, thread: bool = True, max_queue_bytes: int = 8 << 20,
                 close_timeout_s: float = 2.0):
        if not (0 < flush_interval_s <= MAX_FLUSH_INTERVAL_S):
            raise ValueError(f"flush_interval_s = {flush_interval_s!r}: must be in (0, {MAX_FLUSH_INTERVAL_S}] s")
        self.path = Path(path)
        self.fields = _normalise_fields(fields)
        if len(self.fields) > MAX_FIELDS:
            raise ValueError(f"{len(self.fields)} fields: at most {MAX_FIELDS}")
        self.names = [f["name"] for f in self.fields]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.n_fields = len(self.fields)
        self._rec = struct.Struct(f"<{self.n_fields}d")
        self.record_size = self._rec.size
        if not (1 <= max_batch <= MAX_CHUNK_BYTES // self.record_size):
            raise ValueError(f"max_batch must be in [1, {MAX_CHUNK_BYTES // self.record_size}] for this schema")
        self.flush_interval_s = float(flush_interval_s)
        self.clock = clock
        self.max_batch = int(max_batch)
        self.max_queue_bytes = int(max_queue_bytes)
        self.close_timeout_s = float(close_timeout_s)
        self._buf = bytearray(_CHUNK.size + self.max_batch * self.record_size)
        self._n = 0
        self.seq = 0
        self._init_counters()
        self._nan_row = [math.nan] * self.n_fields
        self._warn = RateLimitedLog(_log)
        header = {
            "format": FORMAT, "version": VERSION, "fields": self.fields, "record_size": self.record_size,
            "flush_interval_s": self.flush_interval_s,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "config": config if config is not None else {},
        }
        try:
            blob = _dumps(header)
        except (TypeError, ValueError, RecursionError) as exc:
            raise ValueError(f"flight log {self.path}: the config cannot be written as JSON ({exc})") from None
        if len(blob) > MAX_CHUNK_BYTES:
            raise ValueError(f"the header's config is {len(blob)} bytes of JSON (at most {MAX_CHUNK_BYTES})")
        self._fd = _open_log_file(self.path, overwrite)
        self._write_header(encode_header(blob))
        self._last_flush = self.clock()
        self._queue: collections.deque = collections.deque()
        self._queue_bytes = 0
        self._cv = threading.Condition()
        self._stop = False
        self._closed = False
        self._thread = None
        if thread:
            self._thread = threading.Thread(target=self._writer, name=f"flightlog:{self.path.name}", daemon=True)
            self._thread.start()

    def _init_counters(self) -> None:
        # caller's thread
        self.bad_rows = 0             # rows with the wrong length or non-numbers (logged, NaN-padded)
        self.rows_dropped = 0         # rows dropped from a full queue (disk stalled)
        self.events_dropped = 0
        self.rows_after_close = 0     # append() after close()
        self.events_after_close = 0
        self.bad_events = 0           # event data not serialisable: logged without it
        self.events_truncated = 0     # event over MAX_EVENT_BYTES: logged shortened
        self.internal_errors = 0      # anything else caught at the API boundary
        # writer's thread (the caller's when thread=False)
        self.records_written = 0
        self.events_written = 0
        self.flushes = 0
        self.write_errors = 0         # failed writes (ENOSPC, EIO …) and a removed file
        self.rows_lost_io = 0         # rows in failed writes
        self.events_lost_io = 0
        self.file_removed = False     # the file was unlinked while open (writes go nowhere)
        self.close_timed_out = False
        self.events_submitted = 0
        self.last_error: str | None = None
        self._good_size = 0

    def _write_header(self, data: bytes) -> None:
        try:
            self._write(data)
            os.fsync(self._fd)
        except OSError as exc:
            os.close(self._fd)
            self._fd = None
            try:
                os.unlink(self.path)
            except OSError:
                pass
            raise type(exc)(exc.errno, f"cannot write flight log {self.path}: {exc.strerror or exc}") from None
        self._good_size = len(data)

    # --- counters

    @property
    def rows_lost(self) -> int:
        """Rows given to :meth:`append` that will never reach the file."""
        return self.rows_lost_io + self.rows_dropped + self.rows_after_close

    @property
    def events_lost(self) -> int:
        """Events given to :meth:`event` that will never reach the file."""
        return self.events_lost_io + self.events_dropped + self.events_after_close

    @property
    def ok(self) -> bool:
        """True when everything given was written (malformed rows count as written)."""
        return (self.write_errors == 0 and self.rows_lost == 0 and self.events_lost == 0
                and self.internal_errors == 0 and not self.close_timed_out)

    @property
    def stats(self) -> dict[str, Any]:
        """Every counter, for the end-of-run report."""
        keys = ("records_written", "events_written", "rows_lost", "rows_lost_io", "rows_dropped",
                "rows_after_close", "events_lost", "events_lost_io", "events_dropped", "events_after_close",
                "bad_rows", "bad_events", "events_truncated", "write_errors", "internal_errors", "flushes",
                "file_removed", "close_timed_out", "last_error")
        return {k: getattr(self, k) for k in keys} | {"ok": self.ok}

    def _note_error(self, key: str, exc: BaseException, what: str) -> None:
        self.last_error = f"{what}: {type(exc).__name__}: {_safe_text(exc, 300)}"
        self._warn.log(logging.WARNING, key, "flight log %s: %s", self.path, self.last_error)

    # --- writing

    def _write(self, data: bytes | memoryview) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _write_batch(self, items: list) -> None:
        """Write queued chunks with one ``os.write``; on failure cut the file back to its
        last complete chunk and count the loss. Never raises."""
        rows = sum(n for _, n, _ in items)
        events = sum(e for _, _, e in items)
        data = b"".join(d for d, _, _ in items)
        try:
            self._write(data)
        except Exception as exc:  # noqa: BLE001 - OSError mostly; nothing may reach the loop
            self.write_errors += 1
            self.rows_lost_io += rows
            self.events_lost_io += events
            self._note_error("write", exc, f"write failed, {self.rows_lost_io} rows lost so far")
            self._rewind()
            return
        self._good_size += len(data)
        self.records_written += rows
        self.events_written += events
        self.flushes += len(items)
        self._check_removed()

    def _rewind(self) -> None:
        try:
            os.ftruncate(self._fd, self._good_size)
        except Exception as exc:  # noqa: BLE001
            self._note_error("truncate", exc, "cannot cut a partial write back (the reader skips it)")
            try:
                self._good_size = os.fstat(self._fd).st_size   # the partial chunk stays: never cut past it
            except OSError:
                pass

    def _check_removed(self) -> None:
        if self.file_removed:
            return
        try:
            removed = os.fstat(self._fd).st_nlink == 0
        except OSError:
            return
        if removed:
            self.file_removed = True
            self.write_errors += 1
            self.last_error = "the flight log file was removed while open"
            self._warn.log(logging.WARNING, "removed", "flight log %s: %s", self.path, self.last_error)

    def _submit(self, data: bytes, records: int = 0, events: int = 0) -> None:
        if self._thread is None:
            self._write_batch([(data, records, events)])
            return
        dropped = False
        with self._cv:
            self._queue.append((data, records, events))
            self._queue_bytes += len(data)
            while self._queue_bytes > self.max_queue_bytes and len(self._queue) > 1:
                old, n, e = self._queue.popleft()
                self._queue_bytes -= len(old)
                self.rows_dropped += n
                self.events_dropped += e
                dropped = True
            self._cv.notify()
        if dropped:
            self._warn.log(logging.WARNING, "queue", "flight log %s: the disk is not keeping up; %d oldest rows dropped so far",
                       self.path, self.rows_dropped)

    def _writer(self) -> None:
        try:
            while True:
                with self._cv:
                    while not self._queue and not self._stop:
                        self._cv.wait()
                    if not self._queue:
                        return
                    items = list(self._queue)
                    self._queue.clear()
                    self._queue_bytes = 0
                self._write_batch(items)
        finally:
            self._finish()

    def _finish(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        try:
            os.close(fd)
        except OSError:
            pass

    def append(self, values: Sequence[float]) -> None:
        """Log one iteration: ``values`` in schema order *without* ``seq`` (n_fields − 1 floats).

        Never raises: a row of the wrong length or with non-numbers is logged with NaN
        where unusable and counted in :attr:`bad_rows`; NaN and infinities are values.
        """
        if self._closed:
            self.rows_after_close += 1
            return
        try:
            self._pack(_CHUNK.size + self._n * self.record_size, values)
            self.seq += 1
            self._n += 1
            if self._n >= self.max_batch or self.clock() - self._last_flush >= self.flush_interval_s:
                self.flush()
        except Exception as exc:  # noqa: BLE001 - e.g. a clock that raises
            self.internal_errors += 1
            self._note_error("append", exc, "append failed")

    def _pack(self, off: int, values: Any) -> None:
        try:
            self._rec.pack_into(self._buf, off, float(self.seq), *values)
            return
        except Exception:  # noqa: BLE001 - wrong length, str, None, objects …
            pass
        self.bad_rows += 1
        self._warn.log(logging.WARNING, "row", "flight log %s: malformed row %d logged with NaN (%d so far)", self.path, self.seq,
                   self.bad_rows)
        self._rec.pack_into(self._buf, off, float(self.seq), *self._coerce(values))

    def _coerce(self, values: Any) -> list[float]:
        try:
            items = list(values)
        except Exception:  # noqa: BLE001
            items = []
        out = []
        for i in range(self.n_fields - 1):
            try:
                out.append(float(items[i]))
            except Exception:  # noqa: BLE001 - IndexError, TypeError, OverflowError, a raising __float__
                out.append(math.nan)
        return out

    def append_named(self, values: Mapping[str, float]) -> None:
        """Log one iteration given by field name; missing fields are NaN, unknown names ignored."""
        row = self._nan_row[1:].copy()
        try:
            idx = self.index
            for k, v in values.items():
                i = idx.get(k) if isinstance(k, str) else None
                if i is not None and i > 0:
                    row[i - 1] = v
        except Exception as exc:  # noqa: BLE001 - not a mapping
            self.bad_rows += 1
            self._note_error("row", exc, "append_named given a non-mapping")
        self.append(row)

    def flush(self) -> None:
        """Hand the in-memory batch to the writer now (one ``os.write``). Never raises."""
        try:
            self._last_flush = self.clock()
        except Exception as exc:  # noqa: BLE001
            self.internal_errors += 1
            self._note_error("clock", exc, "clock failed")
        if self._n == 0:
            return
        n, self._n = self._n, 0
        try:
            size = n * self.record_size
            payload = memoryview(self._buf)[_CHUNK.size:_CHUNK.size + size]
            _CHUNK.pack_into(self._buf, 0, _TAG_DATA, size, zlib.crc32(payload))
            self._submit(bytes(memoryview(self._buf)[:_CHUNK.size + size]), n)
        except Exception as exc:  # noqa: BLE001 - MemoryError and the like
            self.internal_errors += 1
            self.rows_lost_io += n
            self._note_error("flush", exc, "flush failed")

    def event(self, t_s: float, kind: str, message: str, **data: Any) -> None:
        """Write an event now (after flushing pending records, so order is kept). Never raises.

        Parameters
        ----------
        t_s : float
            Monotonic time of the event.
        kind : str
            ``"transition"``, ``"error"``, ``"note"`` …
        message : str
            Human-readable reason.
        **data
            Extra JSON-serialisable fields (e.g. ``from_state``, ``to_state``); data that
            cannot be serialised is replaced by ``data_error``, an event over
            :data:`MAX_EVENT_BYTES` keeps only ``t_s``, ``kind``, the message's start and
            ``data_truncated_bytes``.
        """
        if self._closed:
            self.events_after_close += 1
            return
        self.flush()
        try:
            payload = self._event_payload(t_s, kind, message, data)
            self._submit(encode_chunk(_TAG_EVENT, payload), 0, 1)
            self.events_submitted += 1
        except Exception as exc:  # noqa: BLE001
            self.internal_errors += 1
            self.events_lost_io += 1
            self._note_error("event", exc, "event lost")

    def _event_payload(self, t_s: Any, kind: Any, message: Any, data: Mapping[str, Any]) -> bytes:
        try:
            t = float(t_s)
        except Exception:  # noqa: BLE001
            t = math.nan
        base = {"t_s": t, "kind": _safe_text(kind, 200), "message": _safe_text(message, 100_000), "seq": self.seq}
        try:
            payload = _dumps({**base, **data})
        except Exception as exc:  # noqa: BLE001 - circular, too deep, a raising model_dump / repr …
            self.bad_events += 1
            self._note_error("event-data", exc, f"event {base['kind']!r} logged without its data")
            payload = _dumps({**base, "data_error": _safe_text(f"{type(exc).__name__}: {exc}", 500)})
        if len(payload) > MAX_EVENT_BYTES:
            self.events_truncated += 1
            self._warn.log(logging.WARNING, "event-size", "flight log %s: event %r of %d bytes shortened", self.path, base["kind"],
                       len(payload))
            payload = _dumps({**base, "message": base["message"][:1000], "data_truncated_bytes": len(payload)})
        return payload

    def transition(self, event: Any) -> None:
        """Log a :class:`quadadrc.runtime.safety.SafetyEvent` as a ``"transition"`` event."""
        try:
            t_s, reason = event.t_s, event.reason
            states = {"from_state": event.from_state.value, "to_state": event.to_state.value}
        except Exception as exc:  # noqa: BLE001 - not a SafetyEvent
            self.bad_events += 1
            self._note_error("event-data", exc, "transition is not a SafetyEvent")
            t_s, reason, states = math.nan, _safe_text(event, 1000), {}
        self.event(t_s, "transition", reason, **states)

    def close(self) -> None:
        """Flush, fsync and close (idempotent). Never raises; waits at most ``close_timeout_s``."""
        if self._closed:
            return
        self.flush()
        self._write_end_marker()
        self._closed = True
        if self._thread is None:
            self._finish()
            return
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(self.close_timeout_s)
        if self._thread.is_alive():
            self.close_timed_out = True
            self._warn.log(logging.WARNING, "close", "flight log %s: the disk did not return within %.1f s; the writer thread "
                       "closes the file when it does", self.path, self.close_timeout_s)
        self._thread = None

    def _write_end_marker(self) -> None:
        """The ``QAZ1`` chunk: what the loop gave and what it knows was lost (the reader
        compares; a log without it was never closed)."""
        try:
            payload = _dumps({"rows": self.seq, "events": self.events_submitted, "rows_dropped": self.rows_dropped,
                              "rows_lost_io": self.rows_lost_io, "bad_rows": self.bad_rows,
                              "write_errors": self.write_errors, "last_error": self.last_error})
            self._submit(encode_chunk(_TAG_END, payload))
        except Exception as exc:  # noqa: BLE001
            self.internal_errors += 1
            self._note_error("close", exc, "end-of-log marker not written")

    def __enter__(self) -> "FlightLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            if not getattr(self, "_closed", True):
                self.close()
        except Exception:  # noqa: BLE001
            pass


# --------------------------------------------------------------------------- reading

class FlightLog(NamedTuple):
    """What :func:`read_flight_log` returns (unpacks as ``header, records, events``).

    ``header["reader"]`` holds ``problems`` (one line each: truncation, chunks failing
    their CRC with index and byte offset, gaps in the record counter, skipped chunks;
    empty for an intact file), ``complete`` (no problems), ``records``, ``events``,
    ``chunks`` (good ones), ``bad_chunks``, ``discarded_bytes`` (bytes outside good
    chunks), ``rows_missing`` (gaps in ``seq``), ``rows_skipped`` (rows of CRC-valid
    chunks that were out of order), ``closed`` and ``writer_end`` (the end-of-log marker
    :meth:`FlightLogWriter.close` writes: without it the log was never closed, which is
    listed as a problem, since a cut at a chunk boundary is otherwise invisible) and
    ``file_bytes``.
    """

    header: dict
    records: np.ndarray
    events: list


class FlightLogError(ValueError):
    """The file cannot be read as a flight log at all (one line: the file and why).

    Raised for: a missing or unreadable path; a directory, FIFO, device or socket; an
    empty file; bad magic; a header that is truncated, fails its CRC, is not UTF-8 JSON,
    is not an object, or has a wrong format/version, missing or mistyped fields, more
    than :data:`MAX_FIELDS` fields, duplicate or non-identifier names, no leading ``seq``
    or a ``record_size`` that does not match the fields. Everything after a good header
    is read as far as it can be and its problems listed in ``header["reader"]``.
    """


__all__.append("FlightLogError")


def _read_regular_file(path: str | os.PathLike) -> bytes:
    """The bytes of a regular file, opened without blocking (a FIFO is refused, not opened)."""
    try:
        return read_regular_file(path)
    except NotRegularFile as exc:
        raise FlightLogError(f"{path}: is {exc.kind}, not a flight log file") from None
    except (OSError, ValueError, TypeError) as exc:
        raise FlightLogError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None


def _parse_header(data: bytes, path: Any) -> tuple[dict, int]:
    if not data:
        raise FlightLogError(f"{path}: empty file (0 bytes), not a flight log")
    if data[:len(MAGIC)] != MAGIC:
        raise FlightLogError(f"{path}: not a quadadrc flight log (starts with {data[:8]!r})")
    pos = len(MAGIC) + _HEADER_PREFIX.size
    if len(data) < pos:
        raise FlightLogError(f"{path}: header truncated ({len(data)} bytes in the file)")
    hlen, hcrc = _HEADER_PREFIX.unpack_from(data, len(MAGIC))
    if hlen > len(data) - pos:
        raise FlightLogError(f"{path}: header truncated ({len(data) - pos} of {hlen} bytes)")
    blob = data[pos:pos + hlen]
    if zlib.crc32(blob) != hcrc:
        raise FlightLogError(f"{path}: header fails its CRC (corrupt)")
    try:
        header = json.loads(blob.decode("utf-8"))
    except UnicodeDecodeError:
        raise FlightLogError(f"{path}: header is not UTF-8") from None
    except (ValueError, RecursionError):
        raise FlightLogError(f"{path}: header is not JSON") from None
    if not isinstance(header, dict):
        raise FlightLogError(f"{path}: header is a JSON {type(header).__name__}, not an object")
    return header, pos + hlen


def _header_names(header: dict, path: Any) -> list[str]:
    """The record field names of a header, after checking every field the reader uses."""
    def bad(msg: str) -> FlightLogError:
        return FlightLogError(f"{path}: header {msg}")

    if header.get("format") != FORMAT:
        raise bad(f"format {_safe_text(header.get('format'), 60)} is not {FORMAT!r}")
    if type(header.get("version")) is not int or header["version"] != VERSION:
        raise bad(f"version {_safe_text(header.get('version'), 60)} is not supported (this reader: {VERSION})")
    fields = header.get("fields")
    if not isinstance(fields, list) or not fields:
        raise bad("'fields' is not a non-empty list")
    if len(fields) > MAX_FIELDS:
        raise bad(f"lists {len(fields)} fields (at most {MAX_FIELDS})")
    names = []
    for i, f in enumerate(fields):
        if not isinstance(f, dict) or not isinstance(f.get("name"), str) or not f["name"].isidentifier():
            raise bad(f"field {i} has no identifier 'name' ({_safe_text(f, 60)})")
        if any(k in f and not isinstance(f[k], str) for k in ("unit", "doc")):
            raise bad(f"field {f['name']!r} has a non-string unit or doc")
        names.append(f["name"])
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise bad(f"names field {dup!r} twice")
    if names[0] != "seq":
        raise bad(f"first field is {names[0]!r}, not 'seq'")
    rsize = header.get("record_size")
    if type(rsize) is not int or rsize != 8 * len(names):
        raise bad(f"record_size {_safe_text(rsize, 60)} does not match {len(names)} float64 fields")
    if not isinstance(header.get("config", {}), dict):
        raise bad("'config' is not an object")
    return names


def read_flight_log(path: str | os.PathLike) -> FlightLog:
    """Read a flight log written by :class:`FlightLogWriter`, as far as it can be read.

    A damaged chunk (truncated, failing its CRC, unknown tag, absurd length) is skipped
    to the next chunk that passes its CRC, so one bad byte costs one chunk, not the rest
    of the flight; every such skip, a truncated tail and every gap or repeat in the
    record counter is listed in ``header["reader"]["problems"]``. A FIFO or device is
    refused without being opened for blocking reads; memory is a few times the file size.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    FlightLog
        ``(header, records, events)``: the header dict (with ``reader`` statistics and
        problems, see :class:`FlightLog`), a NumPy structured array with one float64
        field per schema field (``seq`` first, strictly increasing), and the list of
        event dicts in file order.

    Raises
    ------
    FlightLogError
        Only this, and only when there is no usable header (see :class:`FlightLogError`).
    """
    data = _read_regular_file(path)
    header, pos = _parse_header(data, path)
    names = _header_names(header, path)
    scan = _ChunkScan(data, np.dtype([(n, "<f8") for n in names]))
    scan.run(pos)
    header["reader"] = scan.report()
    return FlightLog(header, scan.records(), scan.events)


class _ChunkScan:
    """The chunk loop of :func:`read_flight_log`: validates, resynchronises, reports."""

    def __init__(self, data: bytes, dtype: np.dtype):
        self.data, self.view, self.dtype, self.rsize = data, memoryview(data), dtype, dtype.itemsize
        self.pieces: list[np.ndarray] = []
        self.events: list[dict] = []
        self.problems: list[str] = []
        self.expected_seq = 0
        self.end: dict | None = None
        self.good = self.bad = self.discarded = self.rows_missing = self.rows_skipped = 0
        # resynchronising checks candidate CRCs: bound that work by the file size
        self.crc_budget = 16 * len(data) + MAX_CHUNK_BYTES

    def run(self, pos: int) -> None:
        index, end = 0, len(self.data)
        while pos < end:
            found = self.chunk_at(pos)
            if isinstance(found, str):
                self.bad += 1
                nxt = self.resync(pos + 1)
                if nxt is None:
                    self.discarded += end - pos
                    what = "truncated" if found.startswith(("partial", "runs past")) else "unreadable"
                    self.problems.append(f"chunk {index} at byte {pos}: {found}; the last {end - pos} bytes are "
                                         f"{what} (no valid chunk after it)")
                    break
                self.discarded += nxt - pos
                self.problems.append(f"chunk {index} at byte {pos}: {found}; {nxt - pos} bytes skipped to the "
                                     f"next valid chunk")
                pos, index = nxt, index + 1
                continue
            tag, n = found
            body = self.view[pos + _CHUNK.size:pos + _CHUNK.size + n]
            if self.end is not None:
                self.problems.append(f"chunk {index} at byte {pos} follows the end-of-log marker")
            take = {_TAG_DATA: self.take_records, _TAG_EVENT: self.take_event, _TAG_END: self.take_end}[tag]
            take(body, index, pos)
            pos, index = pos + _CHUNK.size + n, index + 1
        self.check_end()

    def chunk_at(self, pos: int) -> tuple[bytes, int] | str:
        """``(tag, length)`` of a valid chunk at ``pos``, else why not."""
        if len(self.data) - pos < _CHUNK.size:
            return f"partial chunk header ({len(self.data) - pos} of {_CHUNK.size} bytes)"
        tag, n, crc = _CHUNK.unpack_from(self.data, pos)
        if tag not in _TAGS:
            return f"unknown chunk tag {tag!r}"
        if n > MAX_CHUNK_BYTES:
            return f"chunk length {n} exceeds {MAX_CHUNK_BYTES}"
        start = pos + _CHUNK.size
        if start + n > len(self.data):
            return f"runs past the end of the file ({len(self.data) - start} of {n} bytes)"
        if tag == _TAG_DATA and n % self.rsize:
            return f"data length {n} is not a multiple of the record size {self.rsize}"
        if tag == _TAG_DATA and n and not _is_counter(struct.unpack_from("<d", self.data, start)[0]):
            return "data chunk does not start with a record counter"
        if tag != _TAG_DATA and n and self.data[start] != ord("{"):
            return "event chunk does not start with a JSON object"
        self.crc_budget -= n
        if zlib.crc32(self.view[start:start + n]) != crc:
            return f"{tag.decode()} chunk fails its CRC"
        return tag, n

    def resync(self, pos: int) -> int | None:
        """Offset of the next valid chunk at or after ``pos`` (None: none, or budget spent)."""
        while self.crc_budget > 0:
            hits = [i for i in (self.data.find(t, pos) for t in _TAGS) if i >= 0]
            if not hits:
                return None
            pos = min(hits)
            if isinstance(self.chunk_at(pos), tuple):
                return pos
            pos += 1
        self.problems.append("gave up searching for valid chunks (too much damage)")
        return None

    def take_records(self, body: memoryview, index: int, pos: int) -> None:
        self.good += 1
        arr = np.frombuffer(body, dtype=self.dtype)
        if not len(arr):
            return
        seq = arr["seq"]
        first, last = int(seq[0]), seq[-1]
        where = f"chunk {index} at byte {pos}"
        if len(arr) > 1 and not np.all(np.diff(seq) == 1):
            self._skip_rows(len(arr), f"{where}: record counter not consecutive inside the chunk")
        elif first < self.expected_seq:
            self._skip_rows(len(arr), f"{where}: records {first}–{int(last)} repeat or precede records already "
                                      "read (duplicated or reordered chunk)")
        else:
            if first > self.expected_seq:
                self.rows_missing += first - self.expected_seq
                self.problems.append(f"records {self.expected_seq}–{first - 1} missing before {where} "
                                     f"({first - self.expected_seq} rows)")
            self.pieces.append(arr)
            self.expected_seq = int(last) + 1

    def _skip_rows(self, n: int, why: str) -> None:
        self.rows_skipped += n
        self.problems.append(f"{why}; its {n} rows skipped")

    def take_event(self, body: memoryview, index: int, pos: int) -> None:
        self.good += 1
        try:
            ev = json.loads(bytes(body).decode("utf-8"))
        except (ValueError, RecursionError):
            ev = None
        if not isinstance(ev, dict):
            self.problems.append(f"event chunk {index} at byte {pos} is not a UTF-8 JSON object; skipped")
            return
        seq = ev.get("seq")
        if type(seq) is int and seq != self.expected_seq:
            self.problems.append(f"event chunk {index} at byte {pos} is out of place (written after record "
                                 f"{seq - 1}, read after record {self.expected_seq - 1})")
        self.events.append(ev)

    def take_end(self, body: memoryview, index: int, pos: int) -> None:
        self.good += 1
        try:
            end = json.loads(bytes(body).decode("utf-8"))
        except (ValueError, RecursionError):
            end = None
        if not isinstance(end, dict):
            self.problems.append(f"end-of-log chunk {index} at byte {pos} is not a UTF-8 JSON object")
            end = {}
        self.end = end

    def check_end(self) -> None:
        """Compare the end-of-log marker with what was read."""
        if self.end is None:
            self.problems.append("no end-of-log marker: the writer never closed the file (killed, power cut, "
                                 "or the file was cut at a chunk boundary); the end of the flight may be missing")
            return
        events = self.end.get("events")
        if type(events) is int and events != len(self.events):
            self.problems.append(f"the writer wrote {events} events, {len(self.events)} were read")
        rows = self.end.get("rows")
        if type(rows) is not int or type(events) is not int:
            self.problems.append("the end-of-log marker lacks its row or event count")
        elif rows > self.expected_seq:
            self.rows_missing += rows - self.expected_seq
            self.problems.append(f"records {self.expected_seq}–{rows - 1} missing at the end "
                                 f"({rows - self.expected_seq} rows the writer was given)")
        for key, what in (("rows_dropped", "dropped from its full queue (disk stalled)"),
                          ("rows_lost_io", "lost to write errors"), ("write_errors", "write errors")):
            n = self.end.get(key)
            if type(n) is int and n > 0:
                self.problems.append(f"the writer reports {n} {'rows ' if key != 'write_errors' else ''}{what}"
                                     + (f" (last: {_safe_text(self.end.get('last_error'), 200)})"
                                        if key == "write_errors" else ""))

    def records(self) -> np.ndarray:
        return np.concatenate(self.pieces) if self.pieces else np.zeros(0, dtype=self.dtype)

    def report(self) -> dict:
        return {"discarded_bytes": self.discarded, "records": int(sum(len(p) for p in self.pieces)),
                "events": len(self.events), "chunks": self.good, "bad_chunks": self.bad,
                "rows_missing": self.rows_missing, "rows_skipped": self.rows_skipped,
                "closed": self.end is not None, "writer_end": self.end,
                "problems": self.problems, "complete": not self.problems, "file_bytes": len(self.data)}


def _is_counter(value: float) -> bool:
    return math.isfinite(value) and 0 <= value < 2 ** 53 and value == int(value)


# --------------------------------------------------------------------------- conversion

def flight_log_signals(log: FlightLog | str | os.PathLike) -> dict[str, np.ndarray]:
    """Columns of a flight log under the simulator's names where the quantity is the same
    (:data:`SIM_COLUMNS`); every other field keeps its own name. ``t_s`` is kept."""
    if not isinstance(log, FlightLog):
        log = read_flight_log(log)
    rec = log.records
    return {SIM_COLUMNS.get(n, n): np.array(rec[n], dtype=np.float64) for n in rec.dtype.names}


def flight_log_table(log: FlightLog | str | os.PathLike):
    """A :class:`pyarrow.Table` of :func:`flight_log_signals` (float64 columns) plus a
    ``state`` string column decoded from ``state_code``."""
    import pyarrow as pa

    from quadadrc.outputs import signals_table
    from quadadrc.runtime.safety import state_from_code

    sig = flight_log_signals(log)
    table = signals_table(sig)
    if "state_code" in sig:
        names = [getattr(state_from_code(c), "value", "") if math.isfinite(c) else "" for c in sig["state_code"]]
        table = table.append_column("state", pa.array(names, type=pa.string()))
    return table


def write_flight_log_tables(log: FlightLog | str | os.PathLike, out_dir: str | os.PathLike,
                            force: bool = False) -> dict[str, Path]:
    """Write ``timeseries.parquet``, ``timeseries.csv`` (as the simulator does, via
    :func:`quadadrc.outputs.write_timeseries`), ``events.json`` and ``header.json``.

    The directory is checked before the log is read
    (:func:`quadadrc.runtime.logtools.check_output_dir`: existing files need ``force``);
    the files are written in a temporary directory inside it, fsynced and renamed into
    place one by one, so each is the complete old or the complete new one.

    Returns
    -------
    dict of str to pathlib.Path
        ``parquet``, ``csv``, ``events``, ``header``.
    """
    import shutil
    import tempfile

    from quadadrc.outputs import json_safe, write_timeseries
    from quadadrc.files import atomic_file
    from quadadrc.runtime.logtools import check_output_dir

    names = {"parquet": "timeseries.parquet", "csv": "timeseries.csv", "events": "events.json",
             "header": "header.json"}
    out = check_output_dir(out_dir, names.values(), () if isinstance(log, FlightLog) else (log,), force)
    if not isinstance(log, FlightLog):
        log = read_flight_log(log)
    table = flight_log_table(log)
    texts = {"events": log.events, "header": log.header}
    staging = Path(tempfile.mkdtemp(prefix=".tables-", dir=out))
    try:
        write_timeseries(table, staging)
        for key in ("events", "header"):
            (staging / names[key]).write_text(json.dumps(json_safe(texts[key]), indent=2, ensure_ascii=False) + "\n",
                                              encoding="utf-8", errors="backslashreplace")
        for name in names.values():
            with atomic_file(out / name) as tmp:
                os.replace(staging / name, tmp)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {key: out / name for key, name in names.items()}
