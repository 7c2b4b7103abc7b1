"""Pose sources for the real-time loop: one interface, four implementations.

Every source has a non-blocking :meth:`PoseSource.poll` that returns the *newest* sample
that arrived since the previous call (older unread samples are skipped — the loop only
wants the latest) or ``None`` when nothing new arrived; :meth:`PoseSource.close`
releases its resources. ``poll() is not None`` is the outer loop's *fresh* flag.

* :class:`MotionCaptureSource` — the PyPI ``motioncapture`` package (VICON, OptiTrack,
  Qualisys, VRPN, mock …), read in a background thread so the loop never blocks.
* :class:`UdpPoseSource` — datagrams from a custom stream (binary or JSON, below).
* :class:`ReplayPoseSource` — recorded poses (our flight logs, CSV, parquet) in real
  time or as fast as the caller's clock moves, with dropouts, latency and jitter
  injected from a seeded RNG.
* :class:`SimPoseSource` — software in the loop: the C rigid-body plant flown by the C
  Betaflight-like angle-mode loop from the RC channels the flight controller received.

Conventions (:mod:`quadadrc.runtime.types`): world z up, body FLU, Euler ZYX
η = (ψ, θ, φ) in radians; quaternions (w, x, y, z) body → world. Quaternion → Euler goes
through the core (``qa_quat_to_eta``), the one implementation.

UDP datagram format
-------------------
Binary, 72 bytes, little-endian (``struct`` ``"<4sIdddddddd"``)::

    magic  4s   b"QAP1"
    frame  u32  sender's frame counter
    t      f64  sender's timestamp (s; any epoch, used for latency estimates only)
    x y z  3×f64  position (m), world frame z up
    qw qx qy qz  4×f64  attitude quaternion body (FLU) → world

or ``doubles``: 56 bytes, 7 little-endian f64 (t, x, y, z, ψ, θ, φ) (LAB.toml
``pose.format = "doubles"``), or JSON (UTF-8 object): ``{"frame": 12, "t": 3.25, "pos": [x, y, z],
"quat": [w, x, y, z]}`` or with ``"euler": [psi, theta, phi]`` instead of ``"quat"``.
:func:`pack_udp_pose` builds the binary form.
"""
from __future__ import annotations

import abc
import collections
import csv
import json
import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from quadadrc._core import ffi, lib
from quadadrc.core import check, fill_struct
from quadadrc.runtime.types import Pose

__all__ = [
    "PoseSource", "PoseSourceStats", "MotionCaptureSource", "UdpPoseSource", "ReplayPoseSource",
    "SimPoseSource", "SimTruth", "sim_stick_map", "pack_udp_pose", "parse_udp_pose", "quat_to_euler", "euler_to_quat",
    "UDP_POSE_MAGIC", "UDP_POSE_FORMAT",
]

log = logging.getLogger(__name__)

UDP_POSE_MAGIC = b"QAP1"
UDP_POSE_FORMAT = "<4sIdddddddd"
_UDP_POSE = struct.Struct(UDP_POSE_FORMAT)
_UDP_DOUBLES = struct.Struct("<7d")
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
        Samples that arrived (or were produced).
    delivered : int
        Samples returned by ``poll``.
    skipped : int
        Samples superseded by a newer one before a ``poll``.
    dropped : int
        Samples lost (injected dropouts, malformed datagrams, missing body).
    """

    received: int = 0
    delivered: int = 0
    skipped: int = 0
    dropped: int = 0


class PoseSource(abc.ABC):
    """Interface of every pose source."""

    stats: PoseSourceStats

    @abc.abstractmethod
    def poll(self) -> Pose | None:
        """The newest sample that arrived since the last call, or None; never blocks."""

    def close(self) -> None:
        """Release resources (threads, sockets); idempotent."""

    def __enter__(self) -> PoseSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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

    Raises
    ------
    ImportError
        When ``motioncapture`` is not installed: ``pip install quadadrc[mocap]``.
    """

    def __init__(self, system: str, body: str, hostname: str = "localhost", *,
                 options: Mapping[str, Any] | None = None, clock: Callable[[], float] = time.monotonic,
                 module: Any = None):
        if module is None:
            try:
                import motioncapture as module  # type: ignore[import-not-found]
            except ImportError as error:
                raise ImportError(
                    "MotionCaptureSource needs the optional 'motioncapture' package: "
                    "pip install quadadrc[mocap]  (or pip install motioncapture)") from error
        cfg = {"hostname": str(hostname)}
        cfg.update({str(k): str(v) for k, v in (options or {}).items()})
        self.system, self.body, self.clock = system, body, clock
        self.stats = PoseSourceStats()
        self._slot = _LatestSlot(self.stats)
        self._mc = module.connect(system, cfg)
        self._stop = threading.Event()
        self._frame = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"mocap-{system}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._mc.waitForNextFrame()
                now = self.clock()
                self._frame += 1
                bodies = self._mc.rigidBodies
                rb = bodies.get(self.body) if hasattr(bodies, "get") else None
                if rb is None:
                    self.stats.dropped += 1
                    continue
                pos = tuple(float(v) for v in rb.position)
                r = rb.rotation
                eta = quat_to_euler((r.w, r.x, r.y, r.z))
                source_time = getattr(self._mc, "time", None)
                self._slot.put(Pose(now, pos, eta, self._frame,
                                    float(source_time) if isinstance(source_time, (int, float)) else None))
        except BaseException as error:  # reported through .error; the loop sees no poses
            self.error = error
            log.error("motion capture reader stopped: %r", error)

    @property
    def alive(self) -> bool:
        """The reader thread is running."""
        return self._thread.is_alive()

    def poll(self) -> Pose | None:
        return self._slot.take()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(0.5)
        close = getattr(self._mc, "close", None)
        if callable(close):
            close()


# ---------------------------------------------------------------------------- UDP


def pack_udp_pose(frame: int, t_s: float, pos_m: Sequence[float], quat_wxyz: Sequence[float]) -> bytes:
    """The binary datagram (module docstring) for one pose."""
    return _UDP_POSE.pack(UDP_POSE_MAGIC, int(frame) & 0xFFFFFFFF, float(t_s), *map(float, pos_m),
                          *map(float, quat_wxyz))


def parse_udp_pose(data: bytes, t_s: float) -> Pose:
    """Decode a binary or JSON pose datagram received at ``t_s``.

    Raises
    ------
    ValueError
        On a datagram of neither form.
    """
    if len(data) == _UDP_POSE.size and data[:4] == UDP_POSE_MAGIC:
        _, frame, t, x, y, z, qw, qx, qy, qz = _UDP_POSE.unpack(data)
        return Pose(t_s, (x, y, z), quat_to_euler((qw, qx, qy, qz)), frame, t)
    if len(data) == _UDP_DOUBLES.size:
        t, x, y, z, psi, theta, phi = _UDP_DOUBLES.unpack(data)
        return Pose(t_s, (x, y, z), (psi, theta, phi), 0, t)
    try:
        obj = json.loads(data.decode("utf-8"))
        pos = tuple(float(v) for v in obj["pos"])
        if "quat" in obj:
            eta = quat_to_euler([float(v) for v in obj["quat"]])
        else:
            eta = tuple(float(v) for v in obj["euler"])
        if len(pos) != 3 or len(eta) != 3:
            raise ValueError("pos and euler need 3 values, quat 4")
        t = obj.get("t")
        return Pose(t_s, pos, eta, int(obj.get("frame", 0)), None if t is None else float(t))
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"not a pose datagram ({len(data)} bytes): {error}") from None


class UdpPoseSource(PoseSource):
    """Poses from UDP datagrams (format in the module docstring), non-blocking socket.

    Parameters
    ----------
    port : int
        Local UDP port (0: any; see :attr:`address`).
    host : str, optional
        Local address to bind (default ``"127.0.0.1"``; ``""`` for all interfaces).
    clock : callable, optional
        Monotonic clock stamped on each sample.
    """

    def __init__(self, port: int = 0, host: str = "127.0.0.1", *, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self.stats = PoseSourceStats()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self._closed = False

    @property
    def address(self) -> tuple[str, int]:
        """Bound (host, port)."""
        return self._sock.getsockname()[:2]

    def poll(self) -> Pose | None:
        newest = None
        while not self._closed:
            try:
                data = self._sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            try:
                pose = parse_udp_pose(data, self.clock())
            except ValueError:
                self.stats.dropped += 1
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


def _pick_columns(columns: Mapping[str, Any], fresh_key: str | None = None) -> np.ndarray:
    out = []
    for name in _POSE_COLUMNS:
        for alias in _COLUMN_ALIASES[name]:
            if alias in columns:
                out.append(np.asarray(columns[alias], dtype=float))
                break
        else:
            raise ValueError(f"pose table has no column for {name} (tried {', '.join(_COLUMN_ALIASES[name])}); "
                             f"columns: {', '.join(map(str, columns))}")
    arr = np.column_stack(out)
    if fresh_key and fresh_key in columns:
        arr = arr[np.asarray(columns[fresh_key], dtype=bool)]
    return arr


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

    Parameters
    ----------
    samples : array-like, shape (n, 7)
        Rows (t_s, x, y, z, ψ, θ, φ) with increasing t_s.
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
        arr = np.asarray(samples, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 7 or arr.shape[0] == 0:
            raise ValueError(f"samples must be an (n, 7) array (t, x, y, z, psi, theta, phi), got {arr.shape}")
        if np.any(np.diff(arr[:, 0]) < 0):
            raise ValueError("sample times must be non-decreasing")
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

        If the table has a boolean ``pose_fresh`` column (our flight logs), only the
        rows with a fresh pose are replayed.
        """
        return cls(_pick_columns(columns, "pose_fresh"), **kw)

    @classmethod
    def from_csv(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """From a CSV file with a header row (columns as in :meth:`from_table`)."""
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            raise ValueError(f"{path}: no rows")
        cols = {k: [float(r[k]) if r[k] not in ("", None) else math.nan for r in rows] for k in rows[0]
                if k is not None and _is_numeric_column(rows, k)}
        return cls.from_table(cols, **kw)

    @classmethod
    def from_parquet(cls, path: str | Path, **kw: Any) -> ReplayPoseSource:
        """From a parquet file (pyarrow), columns as in :meth:`from_table`."""
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        return cls.from_table({name: table.column(name).to_numpy(zero_copy_only=False)
                               for name in table.column_names}, **kw)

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

        rec = read_flight_log(path).records
        cols = {name: rec[name] for name in rec.dtype.names}
        if "pose_t_s" in cols:
            cols["t_s"] = cols["pose_t_s"]
        return cls.from_table(cols, **kw)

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


def _is_numeric_column(rows: list[dict], key: str) -> bool:
    try:
        float(rows[0][key])
        return True
    except (TypeError, ValueError):
        return False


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
