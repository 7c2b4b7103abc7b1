"""Pose sources for the real-time loop: one interface, four implementations.

Every source has a non-blocking :meth:`PoseSource.poll` that returns the *newest* sample
that arrived since the previous call (older unread samples are skipped — the loop only
wants the latest) or ``None`` when nothing new arrived; :meth:`PoseSource.close`
releases its resources. ``poll() is not None`` is the outer loop's *fresh* flag.

Every source is a boundary: malformed input (a datagram, a mocap frame, a file) becomes a
rejected sample — counted in :attr:`PoseSource.stats` (``dropped``, and per reason in
``reasons``) and logged at most once a second — never an exception into the loop. A
source that stopped working for good (closed socket, dead mocap reader) reports
``healthy = False``.

* :class:`MotionCaptureSource` — the PyPI ``motioncapture`` package (VICON, OptiTrack,
  Qualisys, VRPN, mock …), read in a background thread so the loop never blocks.
* :class:`UdpPoseSource` — datagrams from a custom stream (formats below).
* :class:`ReplayPoseSource` — recorded poses (our flight logs, CSV, parquet) in real
  time or as fast as the caller's clock moves, with dropouts, latency and jitter
  injected from a seeded RNG.
* :class:`SimPoseSource` — software in the loop: the C rigid-body plant flown by the C
  Betaflight-like angle-mode loop from the RC channels the flight controller received.

Conventions (:mod:`quadadrc.runtime.types`): world z up, body FLU, Euler ZYX
η = (ψ, θ, φ) in radians; quaternions (w, x, y, z) body → world. Quaternion → Euler goes
through the core (``qa_quat_to_eta``), the one implementation. ``Pose.frame`` and
``Pose.source_time_s`` carry the source's own frame counter and timestamp, and are
``None`` when the source has none.

UDP datagram formats
--------------------
A :class:`UdpPoseSource` reads one configured format (LAB.toml ``pose.format``); a
datagram of another form is rejected, never reinterpreted. Every datagram is at most
:data:`UDP_POSE_MAX_BYTES` bytes.

``"qap1"`` — binary, 72 bytes, little-endian (``struct`` ``"<4sIdddddddd"``), built by
:func:`pack_udp_pose`::

    magic  4s   b"QAP1"
    frame  u32  sender's frame counter
    t      f64  sender's timestamp (s; any epoch, used for latency estimates only)
    x y z  3×f64  position (m), world frame z up
    qw qx qy qz  4×f64  attitude quaternion body (FLU) → world

``"doubles"`` — 56 bytes, 7 little-endian f64 (t, x, y, z, ψ, θ, φ); no frame counter
(``frame`` is None). It has no magic and no checksum: any 56 bytes whose values are
finite and within range pass, so prefer ``"qap1"``.

``"json"`` — a UTF-8 object, ``{"frame": 12, "t": 3.25, "pos": [x, y, z], "quat": [w, x,
y, z]}`` or with ``"euler": [psi, theta, phi]`` instead of ``"quat"``. Schema: ``pos``
exactly 3 numbers; exactly one of ``quat`` (4 numbers) or ``euler`` (3); optional
``frame`` (integer 0 … 2³² − 1; None when absent) and ``t`` (number; None when absent);
no other key, no key twice; booleans are not numbers; ``NaN``/``Infinity`` literals,
numbers that overflow a double and integers over 20 digits are rejected; at most 8
``[``/``{`` in the datagram (a pose needs 3).

``"auto"`` — the library's old sniffing, for ad-hoc use only: 72 bytes starting
``QAP1`` → qap1, else 56 bytes → doubles, else JSON. It is ambiguous (a 56-byte JSON
text is read as doubles), so a lab configuration should name its format.

Every format: positions and Euler angles within ±:data:`POSE_MAX_ABS` (m, rad), ``t``
within ±:data:`POSE_MAX_ABS_TIME_S`, all finite; a quaternion's norm within
:data:`QUAT_NORM_TOLERANCE` of 1 (a float32 sender is ~1e-7 off, a JSON sender printing
3 decimals ~1e-3; a zero, garbage or Euler-angles-as-quaternion vector is far off), then
normalised.
"""
from __future__ import annotations

import abc
import collections
import csv
import errno
import json
import logging
import math
import socket
import stat
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from quadadrc._core import ffi, lib
from quadadrc.core import check, fill_struct
from quadadrc.runtime.ratelimit import RateLimitedLog
from quadadrc.runtime.types import Pose

__all__ = [
    "PoseSource", "PoseSourceStats", "MotionCaptureSource", "UdpPoseSource", "ReplayPoseSource",
    "SimPoseSource", "SimTruth", "sim_stick_map", "pack_udp_pose", "parse_udp_pose", "quat_to_euler", "euler_to_quat",
    "PoseParseError", "UDP_POSE_MAGIC", "UDP_POSE_FORMAT", "UDP_POSE_FORMATS", "UDP_POSE_MAX_BYTES",
    "REJECT_REASONS", "POSE_MAX_ABS", "POSE_MAX_ABS_TIME_S", "QUAT_NORM_TOLERANCE",
]

log = logging.getLogger(__name__)

UDP_POSE_MAGIC = b"QAP1"
UDP_POSE_FORMAT = "<4sIdddddddd"
UDP_POSE_FORMATS = ("qap1", "doubles", "json", "auto")
UDP_POSE_MAX_BYTES = 2048        # a JSON pose is ~150 bytes; the binary ones 56 and 72
POSE_MAX_ABS = 1e6               # m, rad: no lab produces more; keeps products of poses finite
POSE_MAX_ABS_TIME_S = 1e12       # s: any epoch in seconds (Unix time is ~1.8e9)
QUAT_NORM_TOLERANCE = 0.01
REJECT_REASONS = (
    "type",          # not bytes
    "size",          # wrong length for the format, or over UDP_POSE_MAX_BYTES
    "magic",         # qap1 without b"QAP1"
    "encoding",      # JSON not UTF-8
    "json",          # JSON syntax, too deep, NaN/Infinity literal, oversized integer
    "schema",        # wrong keys, types or lengths
    "nonfinite",     # a NaN or infinite number
    "range",         # a number outside its range
    "quat_norm",     # quaternion norm not within QUAT_NORM_TOLERANCE of 1
    "missing_body",  # motion capture: the rigid body is not in the frame
    "frame",         # motion capture: a frame object without the expected attributes
)
_UDP_POSE = struct.Struct(UDP_POSE_FORMAT)
_UDP_DOUBLES = struct.Struct("<7d")
_RECV_BYTES = 4096               # > UDP_POSE_MAX_BYTES: a longer datagram shows as too long
_JSON_MAX_CONTAINERS = 8
_JSON_MAX_INT_DIGITS = 20
_JSON_KEYS = frozenset(("pos", "quat", "euler", "frame", "t"))
_U32_MAX = 0xFFFFFFFF
_NAN3 = (math.nan, math.nan, math.nan)


def quat_to_euler(q_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles (ψ, θ, φ) of a quaternion (w, x, y, z), via the core.

    A zero or non-finite quaternion gives NaNs (the supervisor rejects the sample).
    """
    q = ffi.new("qa_real[4]", [float(v) for v in q_wxyz])
    if not all(math.isfinite(v) for v in q) or not any(q):
        return _NAN3
    eta = ffi.new("qa_real[3]")
    if lib.qa_quat_to_eta(q, eta) != lib.QA_OK:
        return _NAN3
    return (eta[0], eta[1], eta[2])


def euler_to_quat(eta: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of ZYX Euler angles (ψ, θ, φ), via the core."""
    e = ffi.new("qa_real[3]", [float(v) for v in eta])
    q = ffi.new("qa_real[4]")
    check(lib.qa_eta_to_quat(e, q), "euler_to_quat")
    return (q[0], q[1], q[2], q[3])


@dataclass
class PoseSourceStats:
    """Counters a source keeps.

    Attributes
    ----------
    received : int
        Samples that arrived (or were produced) and were accepted.
    delivered : int
        Samples returned by ``poll``.
    skipped : int
        Samples superseded by a newer one before a ``poll``.
    dropped : int
        Samples lost (injected dropouts, rejected datagrams or mocap frames).
    reasons : collections.Counter
        Rejected samples per reason, every one of :data:`REJECT_REASONS` present from the
        start (so another thread can iterate it while the reader counts); sums to the
        rejected part of ``dropped`` (a replay's injected dropouts have no reason).
    errors : int
        Failures of the transport itself (socket errors, exceptions from the mocap driver).
    """

    received: int = 0
    delivered: int = 0
    skipped: int = 0
    dropped: int = 0
    reasons: collections.Counter = field(default_factory=lambda: collections.Counter(dict.fromkeys(REJECT_REASONS, 0)))
    errors: int = 0


class PoseSource(abc.ABC):
    """Interface of every pose source."""

    stats: PoseSourceStats

    @abc.abstractmethod
    def poll(self) -> Pose | None:
        """The newest sample that arrived since the last call, or None; never blocks."""

    @property
    def healthy(self) -> bool:
        """The source can still deliver samples (False: closed socket, dead reader thread)."""
        return True

    def close(self) -> None:
        """Release resources (threads, sockets); idempotent."""

    def __enter__(self) -> PoseSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------- validation


class PoseParseError(ValueError):
    """Input that is not a pose; :attr:`reason` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _checked(values: Sequence[float], what: str, limit: float) -> tuple[float, ...]:
    """``values`` as floats, each finite and within ±limit."""
    out = tuple(float(v) for v in values)
    for v in out:
        if not math.isfinite(v):
            raise PoseParseError("nonfinite", f"{what} {out} is not finite")
        if abs(v) > limit:
            raise PoseParseError("range", f"{what} {out} exceeds ±{limit:g}")
    return out


def _quat_euler(q_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles of a near-unit quaternion, normalised first; else PoseParseError."""
    q = _checked(q_wxyz, "quaternion", 2.0)
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise PoseParseError("quat_norm", f"quaternion {q} has norm {norm:.6g}, not 1 ± {QUAT_NORM_TOLERANCE}")
    eta = quat_to_euler([v / norm for v in q])
    if not all(math.isfinite(v) for v in eta):
        raise PoseParseError("nonfinite", f"quaternion {q} has no Euler angles")
    return eta


def _pose_time(t: float) -> float:
    return _checked((t,), "t", POSE_MAX_ABS_TIME_S)[0]


# ------------------------------------------------------------------ motion capture


class _LatestSlot:
    """A one-sample mailbox between a reader thread and the loop."""

    def __init__(self, stats: PoseSourceStats):
        self._lock = threading.Lock()
        self._pose: Pose | None = None
        self._stats = stats

    def put(self, pose: Pose) -> None:
        with self._lock:
            if self._pose is not None:
                self._stats.skipped += 1
            self._pose = pose
            self._stats.received += 1

    def take(self) -> Pose | None:
        with self._lock:
            pose, self._pose = self._pose, None
            if pose is not None:
                self._stats.delivered += 1
        return pose


class MotionCaptureSource(PoseSource):
    """Poses of one rigid body from the PyPI ``motioncapture`` package.

    A background thread calls ``waitForNextFrame()`` (which releases the GIL) and puts
    the body's pose in a one-sample mailbox; :meth:`poll` takes it. The rigid body must
    be defined in the mocap software with its axes FLU (x forward, y left, z up) in a
    z-up world frame.

    A bad frame (body missing, non-finite or out-of-range position, a rotation that is
    not a unit quaternion, objects without the expected attributes) is a rejected
    sample; an exception from ``waitForNextFrame`` is counted in ``stats.errors`` and
    retried after ``retry_delay_s``. Only ``max_consecutive_errors`` driver exceptions in
    a row stop the reader; then :attr:`alive` and :attr:`healthy` are False and
    :attr:`error` holds the last exception.

    The ``motioncapture`` bindings (1.1) expose neither a frame number nor a frame time,
    so ``Pose.frame`` and ``Pose.source_time_s`` are None; :attr:`frames_read` counts the
    frames the driver returned.

    Parameters
    ----------
    system : str
        ``motioncapture.connect`` type: ``"vicon"``, ``"optitrack"``, ``"qualisys"``,
        ``"vrpn"``, ``"mock"`` …
    body : str
        Rigid-body name.
    hostname : str, optional
        Mocap server address.
    options : mapping, optional
        Further ``connect`` configuration (strings), e.g. ``{"port": "22222"}``, or for
        ``mock`` ``{"rigid_bodies": "cf(0,0,1,1,0,0,0)", "frequency": "200"}``.
    clock : callable, optional
        Monotonic clock stamped on each sample (``Pose.t_s``).
    module : module, optional
        The ``motioncapture`` module (injectable for tests; imported lazily otherwise).
    max_consecutive_errors : int, optional
        Driver exceptions in a row that stop the reader.
    retry_delay_s : float, optional
        Pause after a driver exception.

    Raises
    ------
    ImportError
        When ``motioncapture`` is not installed: ``pip install quadadrc[mocap]``.
    """

    def __init__(self, system: str, body: str, hostname: str = "localhost", *,
                 options: Mapping[str, Any] | None = None, clock: Callable[[], float] = time.monotonic,
                 module: Any = None, max_consecutive_errors: int = 20, retry_delay_s: float = 0.01):
        if module is None:
            try:
                import motioncapture as module  # type: ignore[import-not-found]
            except ImportError as error:
                raise ImportError(
                    "MotionCaptureSource needs the optional 'motioncapture' package: "
                    "pip install quadadrc[mocap]  (or pip install motioncapture)") from error
        if int(max_consecutive_errors) < 1 or not retry_delay_s >= 0:
            raise ValueError("max_consecutive_errors must be >= 1 and retry_delay_s >= 0")
        cfg = {"hostname": str(hostname)}
        cfg.update({str(k): str(v) for k, v in (options or {}).items()})
        self.system, self.body, self.clock = system, body, clock
        self.max_consecutive_errors, self.retry_delay_s = int(max_consecutive_errors), float(retry_delay_s)
        self.stats = PoseSourceStats()
        self.frames_read = 0
        self.error: BaseException | None = None
        self._warn = RateLimitedLog(log, prefix=f"motion capture {system} body {body!r}")
        self._slot = _LatestSlot(self.stats)
        self._mc = module.connect(system, cfg)
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"mocap-{system}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        in_a_row = 0
        while not self._stop.is_set():
            try:
                self._mc.waitForNextFrame()
            except Exception as error:  # a driver failure: transient until it persists
                in_a_row += 1
                self.stats.errors += 1
                if in_a_row >= self.max_consecutive_errors:
                    self.error = error
                    log.error("motion capture reader stopped after %d driver errors in a row: %r", in_a_row, error)
                    return
                self._warn.warning("waitForNextFrame failed (%d in a row): %r", in_a_row, error)
                self._stop.wait(self.retry_delay_s)
                continue
            except BaseException as error:  # SystemExit and the like: stop, report through .error
                self.error = error
                log.error("motion capture reader stopped: %r", error)
                return
            in_a_row = 0
            self.frames_read += 1
            try:
                pose = self._frame_pose()
            except Exception as error:
                reason = error.reason if isinstance(error, PoseParseError) else "frame"
                self.stats.dropped += 1
                self.stats.reasons[reason] += 1
                self._warn.warning("frame rejected (%s): %s", reason, error)
                continue
            self._slot.put(pose)

    def _frame_pose(self) -> Pose:
        """The body's pose in the driver's current frame, or PoseParseError."""
        bodies = self._mc.rigidBodies
        rb = bodies.get(self.body)
        if rb is None:
            raise PoseParseError("missing_body", f"no rigid body {self.body!r} in the frame")
        pos = np.asarray(rb.position, dtype=float)
        if pos.shape != (3,):
            raise PoseParseError("schema", f"position has shape {pos.shape}, not (3,)")
        r = rb.rotation
        eta = _quat_euler((r.w, r.x, r.y, r.z))
        return Pose(self.clock(), _checked(pos, "position", POSE_MAX_ABS), eta, None, None)

    @property
    def alive(self) -> bool:
        """The reader thread is running."""
        return self._thread.is_alive()

    @property
    def healthy(self) -> bool:
        return not self._closed and self._thread.is_alive() and self.error is None

    def poll(self) -> Pose | None:
        return self._slot.take()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(0.5)
        close = getattr(self._mc, "close", None)
        if callable(close):
            try:
                close()
            except Exception as error:  # closing is best effort
                log.warning("motion capture close failed: %r", error)


# ---------------------------------------------------------------------------- UDP


def pack_udp_pose(frame: int, t_s: float, pos_m: Sequence[float], quat_wxyz: Sequence[float]) -> bytes:
    """The ``"qap1"`` datagram (module docstring) for one pose."""
    return _UDP_POSE.pack(UDP_POSE_MAGIC, int(frame) & 0xFFFFFFFF, float(t_s), *map(float, pos_m),
                          *map(float, quat_wxyz))


def _parse_qap1(data: bytes, t_s: float) -> Pose:
    if len(data) != _UDP_POSE.size:
        raise PoseParseError("size", f"{len(data)} bytes, qap1 has {_UDP_POSE.size}")
    magic, frame, t, x, y, z, qw, qx, qy, qz = _UDP_POSE.unpack(data)
    if magic != UDP_POSE_MAGIC:
        raise PoseParseError("magic", f"magic {magic!r}, not {UDP_POSE_MAGIC!r}")
    return Pose(t_s, _checked((x, y, z), "pos", POSE_MAX_ABS), _quat_euler((qw, qx, qy, qz)), frame, _pose_time(t))


def _parse_doubles(data: bytes, t_s: float) -> Pose:
    if len(data) != _UDP_DOUBLES.size:
        raise PoseParseError("size", f"{len(data)} bytes, doubles has {_UDP_DOUBLES.size}")
    t, x, y, z, psi, theta, phi = _UDP_DOUBLES.unpack(data)
    return Pose(t_s, _checked((x, y, z), "pos", POSE_MAX_ABS), _checked((psi, theta, phi), "euler", POSE_MAX_ABS),
                None, _pose_time(t))


def _json_object(pairs: list[tuple[str, Any]]) -> dict:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        raise PoseParseError("schema", "a key appears twice")
    return obj


def _json_constant(name: str) -> float:
    raise PoseParseError("nonfinite", f"JSON literal {name}")


def _json_int(text: str) -> int:
    if len(text.lstrip("-")) > _JSON_MAX_INT_DIGITS:
        raise PoseParseError("json", f"integer of {len(text)} digits")
    return int(text)


def _json_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise PoseParseError("nonfinite", f"number {text[:40]} overflows a double")
    return value


def _json_numbers(obj: dict, key: str, n: int) -> list[float]:
    values = obj[key]
    if type(values) is not list or len(values) != n:
        raise PoseParseError("schema", f"{key!r} must be a list of {n} numbers")
    if not all(type(v) in (int, float) for v in values):  # bool is not a number here
        raise PoseParseError("schema", f"{key!r} must hold numbers only")
    return [float(v) for v in values]


def _parse_json(data: bytes, t_s: float) -> Pose:
    if data.count(b"[") + data.count(b"{") > _JSON_MAX_CONTAINERS:
        raise PoseParseError("json", f"more than {_JSON_MAX_CONTAINERS} arrays or objects")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise PoseParseError("encoding", f"not UTF-8 ({error.reason} at byte {error.start})") from None
    try:
        obj = json.loads(text, object_pairs_hook=_json_object, parse_constant=_json_constant,
                         parse_int=_json_int, parse_float=_json_float)
    except PoseParseError:
        raise
    except (ValueError, RecursionError, TypeError, OverflowError) as error:
        raise PoseParseError("json", str(error)[:120]) from None
    if type(obj) is not dict:
        raise PoseParseError("schema", f"a JSON {type(obj).__name__}, not an object")
    unknown = set(obj) - _JSON_KEYS
    if unknown:
        raise PoseParseError("schema", f"unknown keys {sorted(unknown)[:4]}")
    if "pos" not in obj or ("quat" in obj) == ("euler" in obj):
        raise PoseParseError("schema", "needs 'pos' and exactly one of 'quat' or 'euler'")
    pos = _checked(_json_numbers(obj, "pos", 3), "pos", POSE_MAX_ABS)
    if "quat" in obj:
        eta = _quat_euler(_json_numbers(obj, "quat", 4))
    else:
        eta = _checked(_json_numbers(obj, "euler", 3), "euler", POSE_MAX_ABS)
    frame = t = None
    if "frame" in obj:  # null is not a frame counter either
        frame = obj["frame"]
        if type(frame) is not int:
            raise PoseParseError("schema", "'frame' must be an integer")
        if not 0 <= frame <= _U32_MAX:
            raise PoseParseError("range", f"frame {frame} outside 0 … 2**32 - 1")
    if "t" in obj:
        if type(obj["t"]) not in (int, float):
            raise PoseParseError("schema", "'t' must be a number")
        t = _pose_time(obj["t"])
    return Pose(t_s, pos, eta, frame, t)


_PARSERS = {"qap1": _parse_qap1, "doubles": _parse_doubles, "json": _parse_json}


def parse_udp_pose(data: bytes, t_s: float, *, format: str = "qap1") -> Pose:
    """Decode a pose datagram of the given format (module docstring) received at ``t_s``.

    Parameters
    ----------
    data : bytes
        The datagram.
    t_s : float
        Receive time, stored as ``Pose.t_s``.
    format : {"qap1", "doubles", "json", "auto"}, optional
        The one format accepted (``"auto"``: the ambiguous sniffing, see the module docstring).

    Raises
    ------
    PoseParseError
        (a ValueError) For any datagram that is not a valid pose of ``format``; its
        ``reason`` is one of :data:`REJECT_REASONS`. No other exception leaves for any
        bytes.
    ValueError
        An unknown ``format``.
    """
    parser = _PARSERS.get(format)
    if parser is None and format != "auto":
        raise ValueError(f"pose format must be one of {', '.join(UDP_POSE_FORMATS)}, got {format!r}")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise PoseParseError("type", f"a {type(data).__name__}, not bytes")
    data = bytes(data)
    if len(data) > UDP_POSE_MAX_BYTES:
        raise PoseParseError("size", f"{len(data)} bytes, more than {UDP_POSE_MAX_BYTES}")
    if parser is None:
        if len(data) == _UDP_POSE.size and data[:4] == UDP_POSE_MAGIC:
            parser = _parse_qap1
        elif len(data) == _UDP_DOUBLES.size:
            parser = _parse_doubles
        else:
            parser = _parse_json
    return parser(data, t_s)


class UdpPoseSource(PoseSource):
    """Poses from UDP datagrams of one format (module docstring), non-blocking socket.

    A datagram that is not a valid pose of ``format`` (or is longer than
    :data:`UDP_POSE_MAX_BYTES`) is dropped and counted per reason in
    ``stats.reasons``; socket errors are counted in ``stats.errors``. Both are logged at
    most once a second. A socket that failed for good (closed under us, or
    ``max_consecutive_errors`` receive errors in a row) makes :attr:`healthy` False and
    :attr:`error` holds the last one. :meth:`poll` never raises.

    Parameters
    ----------
    port : int
        Local UDP port (0: any; see :attr:`address`).
    host : str, optional
        Local address to bind (default ``"127.0.0.1"``; ``""`` for all IPv4 interfaces;
        an address with ``:`` such as ``"::1"`` or ``"::"`` binds IPv6).
    format : {"qap1", "doubles", "json", "auto"}, optional
        The datagram format accepted (LAB.toml ``pose.format``).
    clock : callable, optional
        Monotonic clock stamped on each sample.
    max_datagrams_per_poll : int, optional
        Datagrams read in one poll at most (a flood cannot stall the loop; the rest are
        read by the next poll).
    max_consecutive_errors : int, optional
        Receive errors in a row after which the source reports unhealthy.

    Raises
    ------
    ValueError
        An unknown format or a port outside 0 … 65535.
    OSError
        The address cannot be bound (in use, not local, unknown family).
    """

    def __init__(self, port: int = 0, host: str = "127.0.0.1", *, format: str = "qap1",
                 clock: Callable[[], float] = time.monotonic, max_datagrams_per_poll: int = 256,
                 max_consecutive_errors: int = 10):
        if format not in UDP_POSE_FORMATS:
            raise ValueError(f"UdpPoseSource format must be one of {', '.join(UDP_POSE_FORMATS)}, got {format!r}")
        if type(port) is not int or not 0 <= port <= 65535:
            raise ValueError(f"UdpPoseSource port must be an integer in 0 … 65535, got {port!r}")
        self.format = format
        self.clock = clock
        self.max_datagrams_per_poll = int(max_datagrams_per_poll)
        self.max_consecutive_errors = int(max_consecutive_errors)
        self.stats = PoseSourceStats()
        self.error: OSError | None = None
        self._errors_in_a_row = 0
        self._failed = False
        self._closed = False
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError as error:
            sock.close()
            raise OSError(error.errno, f"UDP pose source cannot bind {host!r} port {port}: "
                                       f"{error.strerror or error}") from None
        sock.setblocking(False)
        self._sock = sock
        self._warn = RateLimitedLog(log, prefix=f"UDP pose source {host}:{self.address[1]}")

    @property
    def address(self) -> tuple[str, int]:
        """Bound (host, port)."""
        return self._sock.getsockname()[:2]

    @property
    def healthy(self) -> bool:
        return not self._closed and not self._failed and self._errors_in_a_row < self.max_consecutive_errors

    def _socket_error(self, error: OSError) -> None:
        self.stats.errors += 1
        self.error = error
        self._errors_in_a_row += 1
        if error.errno in (errno.EBADF, errno.ENOTSOCK) or self._sock.fileno() < 0:
            self._failed = True
        self._warn.warning("receive failed (%d in a row): %r", self._errors_in_a_row, error)

    def poll(self) -> Pose | None:
        newest = None
        if self._closed or self._failed:
            return None
        for _ in range(self.max_datagrams_per_poll):
            try:
                data, sender = self._sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as error:
                self._socket_error(error)
                break
            self._errors_in_a_row = 0
            try:
                pose = parse_udp_pose(data, self.clock(), format=self.format)
            except ValueError as error:  # PoseParseError: its reason is one of REJECT_REASONS
                reason = getattr(error, "reason", "schema")
                self.stats.dropped += 1
                self.stats.reasons[reason] += 1
                self._warn.warning("rejected a %d-byte datagram from %s (%s)", len(data), sender, error)
                continue
            self.stats.received += 1
            if newest is not None:
                self.stats.skipped += 1
            newest = pose
        if newest is not None:
            self.stats.delivered += 1
        return newest

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()


# ------------------------------------------------------------------------- replay

_POSE_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad")
_COLUMN_ALIASES = {
    "t_s": ("t_s", "t", "time", "time_s", "pose_t_s"),
    "x_m": ("x_m", "x", "pose_x_m", "pos_x"),
    "y_m": ("y_m", "y", "pose_y_m", "pos_y"),
    "z_m": ("z_m", "z", "pose_z_m", "pos_z"),
    "psi_rad": ("psi_rad", "psi", "yaw", "yaw_rad", "pose_psi_rad"),
    "theta_rad": ("theta_rad", "theta", "pitch", "pitch_rad", "pose_theta_rad"),
    "phi_rad": ("phi_rad", "phi", "roll", "roll_rad", "pose_phi_rad"),
}
_FRESH_COLUMN = "pose_fresh"


def _float_column(values: Any, where: str, name: str) -> np.ndarray:
    try:
        col = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: column {name!r} is not numeric ({error})") from None
    if col.ndim != 1:
        raise ValueError(f"{where}: column {name!r} is not one-dimensional (shape {col.shape})")
    return col


def _check_times(t: np.ndarray, where: str, name: str) -> None:
    """Finite, strictly increasing sample times, else a ValueError naming the row."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{where}: column {name!r}, row {bad[0]}: time {t[bad[0]]} is not finite")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = back[0] + 1
        raise ValueError(f"{where}: column {name!r}, row {i}: time {t[i]!r} does not increase "
                         f"(row {i - 1}: {t[i - 1]!r})")


def _pick_columns(columns: Mapping[str, Any], where: str, fresh_key: str | None = None,
                  all_names: Sequence[str] | None = None) -> np.ndarray:
    """The (n, 7) sample array of a table, its rows filtered by a fresh-pose column
    (``all_names``: the table's column names, for the message when one is missing)."""
    out, names = [], []
    for name in _POSE_COLUMNS:
        alias = next((a for a in _COLUMN_ALIASES[name] if a in columns), None)
        if alias is None:
            listed = ", ".join(map(str, list(columns if all_names is None else all_names)[:30]))
            raise ValueError(f"{where}: no column for {name} (tried {', '.join(_COLUMN_ALIASES[name])}); "
                             f"columns: {listed}")
        out.append(_float_column(columns[alias], where, alias))
        names.append(alias)
    lengths = {len(c) for c in out}
    if len(lengths) != 1:
        raise ValueError(f"{where}: pose columns have different lengths "
                         f"({', '.join(f'{n}: {len(c)}' for n, c in zip(names, out))})")
    arr = np.column_stack(out)
    if fresh_key and fresh_key in columns:
        fresh = _float_column(columns[fresh_key], where, fresh_key)
        if len(fresh) != arr.shape[0]:
            raise ValueError(f"{where}: column {fresh_key!r} has {len(fresh)} rows, the pose columns {arr.shape[0]}")
        arr = arr[np.nan_to_num(fresh, nan=0.0) != 0.0]
    if arr.shape[0] == 0:
        raise ValueError(f"{where}: no pose rows")
    _check_times(arr[:, 0], where, names[0])
    return arr


def _regular_file(path: str | Path) -> Path:
    """``path`` if it names a regular file (not a FIFO, device or directory), else ValueError."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except OSError as error:
        raise ValueError(f"{path}: cannot read ({error.strerror or error})") from None
    if not stat.S_ISREG(mode):
        raise ValueError(f"{path}: not a regular file")
    return p


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"[:200]


def _read_csv_columns(path: str | Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The pose (and fresh) columns of a CSV file with a header row, as floats, and the
    header's names."""
    p = _regular_file(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = [(reader.line_num, row) for row in reader if row]
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ValueError(f"{path}: not a readable CSV file ({_first_line(error)})") from None
    if header is None:
        raise ValueError(f"{path}: empty file (no header row)")
    if not rows:
        raise ValueError(f"{path}: no data rows")
    index: dict[str, int] = {}
    for i, name in enumerate(h.strip() for h in header):
        if name in index:
            raise ValueError(f"{path}: column {name!r} appears twice in the header")
        index[name] = i
    wanted = [next((a for a in _COLUMN_ALIASES[name] if a in index), None) for name in _POSE_COLUMNS]
    wanted = [a for a in wanted if a is not None] + ([_FRESH_COLUMN] if _FRESH_COLUMN in index else [])
    cols = {}
    for name in wanted:
        i = index[name]
        values = np.empty(len(rows))
        for k, (line, row) in enumerate(rows):
            if i >= len(row):
                raise ValueError(f"{path}: line {line}: {len(row)} cells, no value for column {name!r}")
            cell = row[i].strip()
            try:
                values[k] = float(cell) if cell else math.nan
            except ValueError:
                raise ValueError(f"{path}: column {name!r}, line {line}: not a number: {cell[:40]!r}") from None
        cols[name] = values
    return cols, list(index)


class ReplayPoseSource(PoseSource):
    """Recorded poses replayed on a clock, with injected dropouts, latency and jitter.

    Sample i (recorded at ``t_i``) *arrives* at
    ``start + (t_i − t_0) / speed + latency_s + jitter_i`` with ``jitter_i`` drawn
    |N(0, jitter_s²)| from a seeded RNG; arrivals are made non-decreasing (jitter never
    reorders samples, as on a serial or UDP link). Each sample is lost with probability
    ``dropout_prob``, and every sample recorded inside a ``blackouts`` window
    ``(t_start, t_end)`` (relative to ``t_0``) is lost too. :meth:`poll` returns the
    newest sample that arrived by ``clock()``, stamped ``t_s`` = its arrival time and
    ``source_time_s`` = its recorded time on the same clock, so
    ``t_s − source_time_s`` is the injected latency.

    Real time: the default clock (``time.monotonic``). As fast as possible: pass a clock
    the caller advances (e.g. the replay loop's virtual time).

    Loaders (:meth:`from_csv`, :meth:`from_parquet`, :meth:`from_flight_log`,
    :meth:`from_table`, :meth:`from_file`) turn any malformed input (missing or
    non-numeric column, non-finite or non-increasing time, empty table, a path that is
    not a regular file) into a one-line ValueError naming the file and the column.
    Non-finite pose values are replayed as recorded (the supervisor rejects them).
    ``Pose.frame`` is the sample's row index in the (filtered) recording.

    Parameters
    ----------
    samples : array-like, shape (n, 7)
        Rows (t_s, x, y, z, ψ, θ, φ) with finite, strictly increasing t_s.
    clock : callable, optional
        The clock arrivals are measured on.
    start_s : float, optional
        Clock time at which sample 0 is recorded (default: the clock at the first poll).
    speed : float, optional
        Replay speed factor (1 = as recorded).
    latency_s, jitter_s : float, optional
        Constant delay and the standard deviation of the extra half-normal delay.
    dropout_prob : float, optional
        Probability in [0, 1) that a dropout starts at a sample.
    dropout_burst_s : float, optional
        Each dropout loses every sample recorded within this long of its start (0: one
        sample).
    blackouts : sequence of (float, float), optional
        Windows (relative recorded time) in which every sample is lost.
    seed : int, optional
        RNG seed (``numpy.random.default_rng``).
    loop : bool, optional
        Not supported; a replay ends after its last sample (see :attr:`exhausted`).
    """

    def __init__(self, samples: Any, *, clock: Callable[[], float] = time.monotonic,
                 start_s: float | None = None, speed: float = 1.0, latency_s: float = 0.0,
                 jitter_s: float = 0.0, dropout_prob: float = 0.0,
                 dropout_burst_s: float = 0.0, blackouts: Sequence[tuple[float, float]] = (),
                 seed: int = 0):
        try:
            arr = np.asarray(samples, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"samples must be an (n, 7) array of numbers ({_first_line(error)})") from None
        if arr.ndim != 2 or arr.shape[1] != 7 or arr.shape[0] == 0:
            raise ValueError(f"samples must be an (n, 7) array (t, x, y, z, psi, theta, phi), got {arr.shape}")
        _check_times(arr[:, 0], "samples", "t")
        if not 0.0 <= dropout_prob < 1.0:
            raise ValueError(f"dropout_prob must be in [0, 1), got {dropout_prob}")
        if latency_s < 0 or jitter_s < 0 or speed <= 0:
            raise ValueError("latency_s and jitter_s must be >= 0 and speed > 0")
        self.samples = arr
        self.clock = clock
        self.speed = float(speed)
        self.latency_s, self.jitter_s = float(latency_s), float(jitter_s)
        self.dropout_prob = float(dropout_prob)
        self.seed = seed
        rng = np.random.default_rng(seed)
        n = arr.shape[0]
        rel = (arr[:, 0] - arr[0, 0]) / self.speed
        jitter = np.abs(rng.normal(0.0, self.jitter_s, n)) if self.jitter_s > 0 else np.zeros(n)
        self._rel_record = rel
        self._rel_arrival = np.maximum.accumulate(rel + self.latency_s + jitter)
        dropped = rng.random(n) < self.dropout_prob
        t_rel_rec = arr[:, 0] - arr[0, 0]
        if dropout_burst_s > 0 and dropped.any():
            starts = t_rel_rec[dropped]
            ends = np.searchsorted(t_rel_rec, starts + dropout_burst_s, side="left")
            for i0, i1 in zip(np.flatnonzero(dropped), ends):
                dropped[i0:i1] = True
        for a, b in blackouts:
            dropped |= (t_rel_rec >= a) & (t_rel_rec < b)
        self.dropped_mask = dropped
        self.stats = PoseSourceStats(dropped=0)
        self._start = start_s
        self._i = 0

    # -------------------------------------------------------------- loaders

    @classmethod
    def from_table(cls, columns: Mapping[str, Any], **kw: Any) -> ReplayPoseSource:
        """From named columns (aliases accepted: ``t``/``time``, ``x``, ``psi``/``yaw`` …).

        If the table has a ``pose_fresh`` column (our flight logs), only the rows where it
        is non-zero are replayed.
        """
        return cls(_pick_columns(columns, "pose table", _FRESH_COLUMN), **kw)

    @classmethod
    def from_csv(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """From a UTF-8 CSV file with a header row (columns as in :meth:`from_table`; other
        columns may hold anything; an empty pose cell is NaN)."""
        cols, names = _read_csv_columns(path)
        return cls(_pick_columns(cols, str(path), _FRESH_COLUMN, names), **kw)

    @classmethod
    def from_parquet(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """From a parquet file (pyarrow), columns as in :meth:`from_table`."""
        import pyarrow.parquet as pq

        p = _regular_file(path)
        try:
            table = pq.read_table(p)
            cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
        except Exception as error:  # pyarrow raises its own types for corrupt files
            raise ValueError(f"{path}: not a readable parquet file ({_first_line(error)})") from None
        return cls(_pick_columns(cols, str(path), _FRESH_COLUMN), **kw)

    @classmethod
    def from_file(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """By suffix: ``.csv``, ``.parquet``; anything else is read as a flight log."""
        suffix = Path(path).suffix.lower()
        if suffix == ".csv":
            return cls.from_csv(path, **kw)
        if suffix in (".parquet", ".pq"):
            return cls.from_parquet(path, **kw)
        return cls.from_flight_log(path, **kw)

    @classmethod
    def from_flight_log(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """From one of our flight logs (:func:`quadadrc.runtime.flightlog.read_flight_log`).

        Rows with a fresh pose (``pose_fresh``) are replayed at their receive times
        (``pose_t_s``).
        """
        from quadadrc.runtime.flightlog import read_flight_log

        p = _regular_file(path)
        try:
            rec = read_flight_log(p).records
            cols = {name: rec[name] for name in rec.dtype.names}
        except Exception as error:  # a FlightLogError names the file already
            detail = str(error) if str(path) in str(error) else f"{path}: {_first_line(error)}"
            raise ValueError(detail.splitlines()[0]) from None
        if "pose_t_s" in cols:
            cols["t_s"] = cols["pose_t_s"]
        return cls(_pick_columns(cols, str(path), _FRESH_COLUMN), **kw)

    # ------------------------------------------------------------------ run

    @property
    def exhausted(self) -> bool:
        """Every sample has arrived (or was dropped)."""
        return self._i >= self.samples.shape[0]

    @property
    def duration_s(self) -> float:
        """Replay time from sample 0 to the last arrival."""
        return float(self._rel_arrival[-1])

    def poll(self) -> Pose | None:
        now = self.clock()
        if self._start is None:
            self._start = now
        rel_now = now - self._start
        n = self.samples.shape[0]
        i = self._i
        newest = -1
        while i < n and self._rel_arrival[i] <= rel_now:
            if self.dropped_mask[i]:
                self.stats.dropped += 1
            else:
                self.stats.received += 1
                if newest >= 0:
                    self.stats.skipped += 1
                newest = i
            i += 1
        self._i = i
        if newest < 0:
            return None
        self.stats.delivered += 1
        row = self.samples[newest]
        return Pose(self._start + float(self._rel_arrival[newest]), (row[1], row[2], row[3]),
                    (row[4], row[5], row[6]), newest, self._start + float(self._rel_record[newest]))


# ------------------------------------------------------------------- simulator


@dataclass(frozen=True)
class SimTruth:
    """The simulator's true state at the last step (for tests and logs)."""

    t_s: float
    position_m: tuple
    velocity_m_s: tuple
    euler_rad: tuple
    motor: tuple
    armed: bool


class SimPoseSource(PoseSource):
    """Software in the loop: the C rigid body flown by the C Betaflight-like angle loop.

    On each :meth:`poll` the plant is advanced from its last time to ``clock()`` in fixed
    steps of the inner loop (``1 / bf.loop_hz``): RC channels (AETR µs, read from
    ``rc_input``) → ``qa_bf_step`` (angle mode, rate PIDs, QUADX mixer) → motor commands →
    ``qa_rigid_step``. While ``armed_input()`` is False the motors are stopped (command
    0 → ω_min) and the inner loop is reset. The ground is a plane at z = 0: the body
    cannot go below it and rests level there (a contact model the C plant lacks; the
    flight-experiment stepper will replace this). Motion capture samples the true pose
    at ``mocap_rate_hz`` with ``latency_s`` delay and Gaussian noise from a seeded RNG.

    Parameters
    ----------
    rc_input : callable
        Returns the RC channels the flight controller has now (sequence of µs, AETR
        then AUX), or an empty sequence before the first frame; e.g.
        ``lambda: fake_fc.rc_channels_us``.
    armed_input : callable, optional
        Returns whether the flight controller is armed (default: always armed).
    stick_map : StickMap, optional
        How the flight controller reads the sticks (copied into the inner loop); must be
        the one the sender uses. Default: the core's default map.
    clock : callable, optional
        The clock the simulation follows (real time, or a virtual clock).
    start_s : float, optional
        Clock time of simulation time 0 (default: the clock at construction).
    position_m : sequence of 3 float, optional
        Initial position (on the ground by default).
    yaw_rad : float, optional
        Initial heading.
    rigid : mapping, optional
        Overrides of ``qa_rigid_params`` fields (defaults ``qa_rigid_params_default``).
    bf : mapping, optional
        Overrides of ``qa_bf_params`` fields (``sticks`` comes from ``stick_map``);
        default ``qa_bf_params_default`` (4 kHz PID loop, ~4 µs per step from Python).
    mocap_rate_hz, latency_s, pos_noise_m, ang_noise_rad : float, optional
        Motion-capture model.
    seed : int, optional
        Noise RNG seed.
    max_catch_up_s : float, optional
        Longest span simulated in one poll (a stalled caller skips, not freezes).
    """

    def __init__(self, rc_input: Callable[[], Sequence[float]], *,
                 armed_input: Callable[[], bool] | None = None, stick_map: Any = None,
                 clock: Callable[[], float] = time.monotonic, start_s: float | None = None,
                 position_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 rigid: Mapping[str, Any] | None = None, bf: Mapping[str, Any] | None = None,
                 mocap_rate_hz: float = 200.0, latency_s: float = 0.0, pos_noise_m: float = 0.0,
                 ang_noise_rad: float = 0.0, seed: int = 0, max_catch_up_s: float = 0.1):
        from quadadrc.sticks import StickMap

        self.rc_input = rc_input
        self.armed_input = armed_input or (lambda: True)
        self.stick_map = stick_map if stick_map is not None else StickMap()
        self.clock = clock
        self.stats = PoseSourceStats()
        self._rp = ffi.new("qa_rigid_params *")
        check(lib.qa_rigid_params_default(self._rp), "rigid defaults")
        if rigid:
            fill_struct(self._rp, rigid, "rigid")
        check(lib.qa_rigid_params_init(self._rp), "SimPoseSource rigid parameters")
        self._bp = ffi.new("qa_bf_params *")
        lib.qa_bf_params_default(self._bp)
        if bf:
            fill_struct(self._bp, bf, "bf")
        self._bp.sticks = self.stick_map.cdata[0]
        self._bf = ffi.new("qa_bf *")
        check(lib.qa_bf_init(self._bf, self._bp), "SimPoseSource inner-loop parameters")
        self.dt_s = float(lib.qa_bf_dt(self._bf))
        self._s = ffi.new("qa_rigid_state *")
        check(lib.qa_rigid_state_init(self._rp, self._s, ffi.new("qa_real[3]", list(map(float, position_m))),
                                      float(yaw_rad)), "SimPoseSource initial state")
        self._rc = ffi.new("qa_rc_channels *")
        self._meas = ffi.new("qa_bf_measurement *")
        self._out = ffi.new("qa_bf_output *")
        self._motor = ffi.new("qa_real[4]")
        self._eta = ffi.new("qa_real[3]")
        self._was_armed = False
        self.mocap_period_s = 1.0 / float(mocap_rate_hz)
        self.latency_s = float(latency_s)
        self.pos_noise_m, self.ang_noise_rad = float(pos_noise_m), float(ang_noise_rad)
        self._rng = np.random.default_rng(seed)
        self.max_catch_up_s = float(max_catch_up_s)
        self._start = clock() if start_s is None else float(start_s)
        self.t_sim_s = 0.0
        self._next_capture_s = 0.0
        self._frame = 0
        self._in_flight: collections.deque[Pose] = collections.deque()
        self.steps = 0

    # ---------------------------------------------------------------- state

    @property
    def truth(self) -> SimTruth:
        """True state now."""
        s = self._s
        lib.qa_quat_to_eta(s.quat, self._eta)
        return SimTruth(self._start + self.t_sim_s, tuple(s.pos_m), tuple(s.vel_m_s), tuple(self._eta),
                        tuple(self._motor), self._was_armed)

    def _step_once(self, armed: bool) -> None:
        s = self._s
        if armed:
            ch = self.rc_input()
            rc = self._rc
            if len(ch) >= 4:
                rc.roll_us, rc.pitch_us, rc.throttle_us, rc.yaw_us = ch[0], ch[1], ch[2], ch[3]
            else:
                rc.roll_us = rc.pitch_us = rc.yaw_us = self._bp.sticks.us_mid
                rc.throttle_us = self._bp.sticks.us_min
            lib.qa_quat_to_eta(s.quat, self._eta)
            m = self._meas
            m.roll_rad, m.pitch_rad = self._eta[2], self._eta[1]
            for i in range(3):
                m.gyro_rad_s[i] = s.rates_rad_s[i]
            lib.qa_bf_step(self._bf, rc, m, self._out)
            for i in range(4):
                self._motor[i] = self._out.motor[i]
        else:
            for i in range(4):
                self._motor[i] = 0.0
        status = lib.qa_rigid_step(self._rp, s, self._motor, ffi.NULL, self.dt_s, lib.QA_RIGID_RK4)
        if status != lib.QA_OK:
            raise RuntimeError(f"simulated plant failed (core status {status})")
        lib.qa_rigid_ground_contact(s, 0.0, 1)  # ground contact: rest level on z = 0
        self.t_sim_s += self.dt_s
        self.steps += 1

    def _capture(self) -> None:
        s = self._s
        lib.qa_quat_to_eta(s.quat, self._eta)
        pos = tuple(s.pos_m)
        eta = tuple(self._eta)
        if self.pos_noise_m > 0:
            pos = tuple(p + n for p, n in zip(pos, self._rng.normal(0.0, self.pos_noise_m, 3)))
        if self.ang_noise_rad > 0:
            eta = tuple(a + n for a, n in zip(eta, self._rng.normal(0.0, self.ang_noise_rad, 3)))
        t_cap = self._start + self.t_sim_s
        self._frame += 1
        self._in_flight.append(Pose(t_cap + self.latency_s, pos, eta, self._frame, t_cap))

    def advance_to(self, now_s: float) -> None:
        """Simulate up to clock time ``now_s`` (bounded by ``max_catch_up_s``)."""
        target = now_s - self._start
        if target - self.t_sim_s > self.max_catch_up_s:
            self.t_sim_s = target - self.max_catch_up_s  # the caller stalled: skip ahead
            self._next_capture_s = max(self._next_capture_s, self.t_sim_s)
        armed = bool(self.armed_input())
        if armed and not self._was_armed:
            lib.qa_bf_reset(self._bf)
        self._was_armed = armed
        while self.t_sim_s + self.dt_s <= target + 1e-12:
            self._step_once(armed)
            if self.t_sim_s + 1e-12 >= self._next_capture_s:
                self._capture()
                self._next_capture_s += self.mocap_period_s

    def poll(self) -> Pose | None:
        now = self.clock()
        self.advance_to(now)
        newest = None
        while self._in_flight and self._in_flight[0].t_s <= now + 1e-12:
            if newest is not None:
                self.stats.skipped += 1
            newest = self._in_flight.popleft()
            self.stats.received += 1
        if newest is not None:
            self.stats.delivered += 1
        return newest


def sim_stick_map(calibration: Mapping[str, Any] | None = None, *, rigid: Mapping[str, Any] | None = None,
                  bf: Mapping[str, Any] | None = None) -> Any:
    """A :class:`~quadadrc.sticks.StickMap` whose thrust map is exact for the simulated drone.

    ``calibration`` sets the other stick-map fields (rates, angle limit …); the thrust
    curve then comes from the plant and mixer through the core's
    ``qa_flight_thrust_map_from_plant`` (the in-silico thrust-stand identification,
    static: motor lag ignored). Pass the same ``rigid`` / ``bf`` overrides as the
    :class:`SimPoseSource`.
    """
    from quadadrc.sticks import StickMap

    base = StickMap.from_calibration(calibration)
    rp = ffi.new("qa_rigid_params *")
    check(lib.qa_rigid_params_default(rp), "rigid defaults")
    if rigid:
        fill_struct(rp, rigid, "rigid")
    check(lib.qa_rigid_params_init(rp), "rigid parameters")
    bp = ffi.new("qa_bf_params *")
    lib.qa_bf_params_default(bp)
    if bf:
        fill_struct(bp, bf, "bf")
    m = ffi.new("qa_stick_map *")
    m[0] = base.cdata[0]
    check(lib.qa_flight_thrust_map_from_plant(rp, bp, m), "qa_flight_thrust_map_from_plant")
    return StickMap(m)
