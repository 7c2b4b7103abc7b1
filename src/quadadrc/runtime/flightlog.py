"""Crash-safe flight logs: one fixed-width float64 record per loop iteration, plus events.

File layout (little-endian, one file)::

    magic      8 bytes   b"QAFLOG\\x00\\x01"
    header     u32 length, u32 CRC-32, JSON (UTF-8): format, version, fields (name, unit,
               doc), record_size, flush_interval_s, created_utc, config (the run's echo)
    chunks     repeated:  4-byte tag, u32 payload length, u32 CRC-32 of payload, payload
               tag b"QAD1": payload = n records × record_size bytes (float64 fields in
                            header order; field 0 is always ``seq``, the record counter)
               tag b"QAE1": payload = one event as JSON (t_s, kind, message, data)

Records are batched in memory and written with one ``os.write`` per batch, at least
every ``flush_interval_s`` (default 50 ms, at most 100 ms) of loop time, and before every
event; the kernel keeps written bytes when the process is killed (``kill -9``), so a kill
at any moment loses at most the unflushed batch. There is no ``fsync`` per batch (a power
cut may lose more; :meth:`FlightLogWriter.close` fsyncs).

:func:`read_flight_log` stops at the first chunk that is incomplete or fails its CRC
(a truncated tail), and reports the discarded byte count in ``header["reader"]``.
"""
from __future__ import annotations

import collections
import json
import math
import os
import struct
import threading
import time
import zlib
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

__all__ = [
    "MAGIC", "FLIGHT_FIELDS", "SIM_COLUMNS", "FlightLogWriter", "FlightLog", "read_flight_log",
    "flight_log_signals", "flight_log_table", "write_flight_log_tables", "field_names",
]

MAGIC = b"QAFLOG\x00\x01"
FORMAT = "quadadrc-flightlog"
VERSION = 1
_TAG_DATA = b"QAD1"
_TAG_EVENT = b"QAE1"
_CHUNK = struct.Struct("<4sII")
_HEADER_PREFIX = struct.Struct("<II")
MAX_FLUSH_INTERVAL_S = 0.1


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
                      ensure_ascii=False, allow_nan=False).encode("utf-8")


class FlightLogWriter:
    """Append-only, crash-safe flight log.

    Parameters
    ----------
    path : path-like
        File to create (an existing file is an error unless ``overwrite``).
    fields : sequence, optional
        Schema: field dicts (name, unit, doc), (name, unit) pairs or names; default
        :data:`FLIGHT_FIELDS`. ``seq`` is prepended.
    config : mapping, optional
        The run's configuration, echoed in the header.
    flush_interval_s : float
        Longest time (on ``clock``) a record waits in memory; 0 < value ≤ 0.1 s.
    clock : callable
        Monotonic clock for the flush decision (default :func:`time.monotonic`).
    max_batch : int
        Records kept in memory before a flush regardless of time.
    overwrite : bool
        Replace an existing file.
    thread : bool
        Hand each batch to a writer thread that does the ``os.write`` (default), so a
        file-system stall (a few ms are seen on overlay/journalled file systems) never
        stalls the loop; False writes from the caller's thread.

    Notes
    -----
    :meth:`append` costs one ``struct.pack_into`` and, every ``flush_interval_s``, a copy
    of the batch handed to the writer (or one ``os.write``). Use it as a context manager
    or call :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike, fields: Sequence[Any] = FLIGHT_FIELDS,
                 config: Mapping[str, Any] | None = None, flush_interval_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic, max_batch: int = 256,
                 overwrite: bool = False, thread: bool = True):
        if not (0 < flush_interval_s <= MAX_FLUSH_INTERVAL_S):
            raise ValueError(f"flush_interval_s = {flush_interval_s!r}: must be in (0, {MAX_FLUSH_INTERVAL_S}] s")
        if max_batch < 1:
            raise ValueError("max_batch must be >= 1")
        self.path = Path(path)
        self.fields = _normalise_fields(fields)
        self.names = [f["name"] for f in self.fields]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.n_fields = len(self.fields)
        self._rec = struct.Struct(f"<{self.n_fields}d")
        self.record_size = self._rec.size
        self.flush_interval_s = float(flush_interval_s)
        self.clock = clock
        self.max_batch = int(max_batch)
        self._buf = bytearray(_CHUNK.size + self.max_batch * self.record_size)
        self._n = 0
        self.seq = 0
        self.records_written = 0
        self.flushes = 0
        self.write_errors = 0
        self.last_error: str | None = None
        self._nan_row = [math.nan] * self.n_fields
        header = {
            "format": FORMAT, "version": VERSION, "fields": self.fields, "record_size": self.record_size,
            "flush_interval_s": self.flush_interval_s,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "config": config if config is not None else {},
        }
        blob = _dumps(header)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (os.O_TRUNC if overwrite else os.O_EXCL)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, flags, 0o644)
        self._write(MAGIC + _HEADER_PREFIX.pack(len(blob), zlib.crc32(blob)) + blob)
        os.fsync(self._fd)
        self._last_flush = self.clock()
        self._queue: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = None
        if thread:
            self._thread = threading.Thread(target=self._writer, name=f"flightlog:{self.path.name}", daemon=True)
            self._thread.start()

    # --- writing

    def _write(self, data: bytes | memoryview) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _submit(self, data: bytes, records: int = 0) -> None:
        if self._thread is None:
            try:
                self._write(data)
                self.records_written += records
                self.flushes += 1
            except OSError as exc:
                self.write_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
            return
        with self._cv:
            self._queue.append((data, records))
            self._cv.notify()

    def _writer(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait()
                if not self._queue:
                    return
                items = list(self._queue)
                self._queue.clear()
            try:
                self._write(b"".join(d for d, _ in items))
                self.records_written += sum(n for _, n in items)
                self.flushes += len(items)
            except OSError as exc:
                self.write_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def append(self, values: Sequence[float]) -> None:
        """Log one iteration: ``values`` in schema order *without* ``seq`` (n_fields − 1 floats).

        Never raises for bad values (non-numbers become NaN); I/O errors are counted in
        :attr:`write_errors` and kept in :attr:`last_error`.
        """
        off = _CHUNK.size + self._n * self.record_size
        try:
            self._rec.pack_into(self._buf, off, float(self.seq), *values)
        except (struct.error, TypeError, ValueError):
            row = [float(self.seq)] + self._coerce(values)
            self._rec.pack_into(self._buf, off, *row)
        self.seq += 1
        self._n += 1
        if self._n >= self.max_batch or self.clock() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def _coerce(self, values: Any) -> list[float]:
        out = []
        try:
            seq = list(values)
        except TypeError:
            seq = []
        for i in range(self.n_fields - 1):
            try:
                out.append(float(seq[i]))
            except (IndexError, TypeError, ValueError):
                out.append(math.nan)
        return out

    def append_named(self, values: Mapping[str, float]) -> None:
        """Log one iteration given by field name; missing fields are NaN, unknown names ignored."""
        row = self._nan_row[1:].copy()
        idx = self.index
        for k, v in values.items():
            i = idx.get(k)
            if i is not None and i > 0:
                row[i - 1] = v
        self.append(row)

    def flush(self) -> None:
        """Write the in-memory batch now (one ``os.write``)."""
        self._last_flush = self.clock()
        if self._n == 0:
            return
        size = self._n * self.record_size
        payload = memoryview(self._buf)[_CHUNK.size:_CHUNK.size + size]
        _CHUNK.pack_into(self._buf, 0, _TAG_DATA, size, zlib.crc32(payload))
        self._submit(bytes(memoryview(self._buf)[:_CHUNK.size + size]), self._n)
        self._n = 0

    def event(self, t_s: float, kind: str, message: str, **data: Any) -> None:
        """Write an event now (after flushing pending records, so order is kept).

        Parameters
        ----------
        t_s : float
            Monotonic time of the event.
        kind : str
            ``"transition"``, ``"error"``, ``"note"`` …
        message : str
            Human-readable reason.
        **data
            Extra JSON-serialisable fields (e.g. ``from_state``, ``to_state``).
        """
        self.flush()
        try:
            payload = _dumps({"t_s": t_s, "kind": kind, "message": message, "seq": self.seq, **data})
            self._submit(_CHUNK.pack(_TAG_EVENT, len(payload), zlib.crc32(payload)) + payload)
        except (TypeError, ValueError) as exc:
            self.write_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"

    def transition(self, event: Any) -> None:
        """Log a :class:`quadadrc.runtime.safety.SafetyEvent` as a ``"transition"`` event."""
        self.event(event.t_s, "transition", event.reason, from_state=event.from_state.value,
                   to_state=event.to_state.value)

    def close(self) -> None:
        """Flush, fsync and close (idempotent)."""
        if self._fd is None:
            return
        self.flush()
        if self._thread is not None:
            with self._cv:
                self._stop = True
                self._cv.notify()
            self._thread.join()
            self._thread = None
        try:
            os.fsync(self._fd)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "FlightLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            if getattr(self, "_fd", None) is not None:
                self.close()
        except Exception:  # noqa: BLE001
            pass


# --------------------------------------------------------------------------- reading

class FlightLog(NamedTuple):
    """What :func:`read_flight_log` returns (unpacks as ``header, records, events``).

    ``header["reader"]`` holds ``discarded_bytes`` (bytes after the last good chunk),
    ``records``, ``events``, ``chunks`` and ``problems`` (why reading stopped, if it did).
    """

    header: dict
    records: np.ndarray
    events: list


class FlightLogError(ValueError):
    """The file is not a flight log (bad magic or header)."""


__all__.append("FlightLogError")


def read_flight_log(path: str | os.PathLike) -> FlightLog:
    """Read a flight log written by :class:`FlightLogWriter`, tolerating a truncated tail.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    FlightLog
        ``(header, records, events)``: the header dict (with ``reader`` statistics),
        a NumPy structured array with one float64 field per schema field (``seq``
        first), and the list of event dicts in file order.

    Raises
    ------
    FlightLogError
        Bad magic, or a header that is truncated or fails its CRC.
    """
    data = Path(path).read_bytes()
    if data[:len(MAGIC)] != MAGIC:
        raise FlightLogError(f"{path}: not a quadadrc flight log (magic {data[:8]!r})")
    pos = len(MAGIC)
    if len(data) < pos + _HEADER_PREFIX.size:
        raise FlightLogError(f"{path}: header truncated")
    hlen, hcrc = _HEADER_PREFIX.unpack_from(data, pos)
    pos += _HEADER_PREFIX.size
    blob = data[pos:pos + hlen]
    if len(blob) != hlen or zlib.crc32(blob) != hcrc:
        raise FlightLogError(f"{path}: header truncated or corrupt")
    header = json.loads(blob.decode("utf-8"))
    pos += hlen
    names = [f["name"] for f in header["fields"]]
    dtype = np.dtype([(n, "<f8") for n in names])
    rsize = int(header["record_size"])
    if dtype.itemsize != rsize:
        raise FlightLogError(f"{path}: record_size {rsize} does not match {len(names)} float64 fields")
    pieces, events, problems, chunks = [], [], [], 0
    expected_seq = 0
    while pos < len(data):
        if len(data) - pos < _CHUNK.size:
            problems.append(f"partial chunk header at byte {pos}")
            break
        tag, n, crc = _CHUNK.unpack_from(data, pos)
        body = data[pos + _CHUNK.size:pos + _CHUNK.size + n]
        if tag not in (_TAG_DATA, _TAG_EVENT):
            problems.append(f"unknown chunk tag {tag!r} at byte {pos}")
            break
        if len(body) != n:
            problems.append(f"truncated {tag.decode()} chunk at byte {pos} ({len(body)} of {n} bytes)")
            break
        if zlib.crc32(body) != crc:
            problems.append(f"CRC mismatch in {tag.decode()} chunk at byte {pos}")
            break
        if tag == _TAG_DATA:
            if n % rsize:
                problems.append(f"data chunk at byte {pos}: {n} bytes is not a multiple of {rsize}")
                break
            arr = np.frombuffer(body, dtype=dtype)
            seq = arr["seq"]
            if len(seq) and (seq[0] != expected_seq or np.any(np.diff(seq) != 1)):
                problems.append(f"record counter jumps in data chunk at byte {pos} (expected {expected_seq})")
                break
            expected_seq += len(arr)
            pieces.append(arr)
        else:
            try:
                events.append(json.loads(body.decode("utf-8")))
            except (UnicodeDecodeError, json.JSONDecodeError):
                problems.append(f"event chunk at byte {pos} is not JSON")
                break
        pos += _CHUNK.size + n
        chunks += 1
    records = np.concatenate(pieces) if pieces else np.zeros(0, dtype=dtype)
    header["reader"] = {"discarded_bytes": len(data) - pos, "records": int(len(records)),
                        "events": len(events), "chunks": chunks, "problems": problems,
                        "file_bytes": len(data)}
    return FlightLog(header, records, events)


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


def write_flight_log_tables(log: FlightLog | str | os.PathLike, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``timeseries.parquet``, ``timeseries.csv`` (as the simulator does, via
    :func:`quadadrc.outputs.write_timeseries`), ``events.json`` and ``header.json``.

    Returns
    -------
    dict of str to pathlib.Path
        ``parquet``, ``csv``, ``events``, ``header``.
    """
    from quadadrc.outputs import json_safe, write_timeseries

    if not isinstance(log, FlightLog):
        log = read_flight_log(log)
    out = Path(out_dir)
    pq_path, csv_path = write_timeseries(flight_log_table(log), out)
    ev = out / "events.json"
    ev.write_text(json.dumps(json_safe(log.events), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    hd = out / "header.json"
    hd.write_text(json.dumps(json_safe(log.header), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    return {"parquet": pq_path, "csv": csv_path, "events": ev, "header": hd}
