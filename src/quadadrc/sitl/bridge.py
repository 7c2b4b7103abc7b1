"""Flight-dynamics bridge between Betaflight SITL and our rigid-body plant.

Run it inside SITL's network namespace (``SitlProcess.popen``)::

    python -m quadadrc.sitl.bridge --pose-port 9100 --truth truth.csv [--cut-file F]

Every tick (``--rate``, default 500 Hz, drift-free on the monotonic clock):

1. read the newest motor packet SITL sent to UDP 127.0.0.1:9002 (4 floats,
   ``(µs − 1000)/1000`` in the order m2, m3, m4, m1: Betaflight motors 2 FR, 3 RL,
   4 FL, 1 RR) and reorder it to our QUADX order (0 RR, 1 FR, 2 RL, 3 FL);
2. advance the C rigid body (``qa_rigid_step``, RK4, sub-steps of at most 1 ms) by the
   wall time since the previous tick with those commands (command c in [0, 1] →
   ω = ω_min + (ω_max − ω_min) c). The ground is the plane z = 0: the body cannot go
   below it and rests level and still there (as in ``SimPoseSource``);
3. send SITL the 18-double state to UDP 9003, stamped ``n · FDM_TIMESTAMP_STEP_S``
   (keeps the firmware clock on wall time, docs/betaflight-sitl.md §5), converted
   from our frames (body FLU, world x, y, z up) to the firmware's (body FRD, world
   NED with N = x, E = −y, D = −z): gyro (p, −q, −r); quaternion (w, x, −y, −z) (the
   conjugation by a half turn about x); accelerometer the negated FLU specific force
   ((0, 0, −9.80665) at rest); velocity and position (x, −y, −z);
4. every ``1 / --pose-hz`` s capture the true pose as motion capture for the fly loop
   (``quadadrc.runtime.pose`` binary ``QAP1`` datagram, FLU/z-up, to
   ``--pose-host:--pose-port``), unless the stream is cut; it leaves at once, or after
   the injected latency (below).

Injected pose latency (``--pose-latency S --pose-jitter J --pose-seed N``,
:class:`PoseDelayLine`): each captured pose is held and sent ``S + u`` seconds after the
state it describes, ``u`` uniform in [−J, +J] from a seeded RNG (bounded: "30 ± 5 ms"
means every sample is 25–35 ms old when it leaves). The datagram keeps the capture time
as its timestamp (the ``t`` field), so the runtime's pose-age measurement
(receive − source time) sees the injected latency. Order is preserved: a sample never
leaves before the one captured before it (departure = max(its own, the previous one's)),
as on one wire or one UDP path between a motion-capture PC and the flight PC; reordered
datagrams would be refused by the runtime as not newer (counted as dropped, not as
latency). The loop wakes for a departure that falls between its ticks, so the latency is
not quantised to the tick.

Cutting the pose stream (failsafe tests): it stops for good once the file
``--cut-file`` exists, or ``--cut-after-airborne S`` seconds after the body first rose
above ``--airborne-height`` (default 0.5 m). The time of the cut is written to the
truth log's header line and to stderr.

``--truth FILE`` writes the true state as CSV at ``--truth-hz`` (line-buffered):
``t,x,y,z,vx,vy,vz,psi,theta,phi,m0,m1,m2,m3,pose_sent`` (t on the monotonic clock,
which every process on the machine shares).

Plant parameters: ``qa_rigid_params_default`` with ``--set field=value`` overrides
(e.g. ``--set motor_tau_s=0.02``); ``--yaw-deg`` is the heading the body starts with
(take-off heading; the firmware takes the attitude as sent). ``--motor-port`` /
``--sitl-port`` move the UDP ports (tests of the bridge without SITL). SIGTERM / SIGINT
end the bridge cleanly.
"""
from __future__ import annotations

import argparse
import collections
import math
import random
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from quadadrc.sitl.packets import (
    FDM_TIMESTAMP_STEP_S,
    MOTOR_PACKET_SIZE,
    SITL_PWM_UDP_PORT,
    SITL_STATE_UDP_PORT,
    STANDARD_GRAVITY_M_S2,
    pack_fdm_state,
    unpack_motor_packet,
)

__all__ = ["Plant", "PoseDelayLine", "frd_ned_state", "sitl_to_quadx", "main", "TRUTH_COLUMNS"]

TRUTH_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "psi", "theta", "phi", "m0", "m1", "m2", "m3",
                 "pose_sent")
_MAX_SUBSTEP_S = 0.001
_MAX_CATCH_UP_S = 0.05


def sitl_to_quadx(packet: Sequence[float]) -> tuple[float, float, float, float]:
    """SITL's motor packet (m2, m3, m4, m1) → our QUADX order (0 RR = m1, 1 FR = m2,
    2 RL = m3, 3 FL = m4)."""
    m2, m3, m4, m1 = packet
    return (m1, m2, m3, m4)


def frd_ned_state(pos: Sequence[float], vel: Sequence[float], quat: Sequence[float],
                  rates: Sequence[float], specific_force_flu: Sequence[float]) -> dict:
    """Our FLU / z-up state → the firmware's FRD / NED fields of ``pack_fdm_state``."""
    w, x, y, z = quat
    p, q, r = rates
    fx, fy, fz = specific_force_flu
    return {
        "gyro_rad_s": (p, -q, -r),
        "accel_m_s2": (-fx, -fy, -fz),
        "quat_wxyz": (w, x, -y, -z),
        "velocity_m_s": (vel[0], -vel[1], -vel[2]),
        "position_m": (pos[0], -pos[1], -pos[2]),
    }


class PoseDelayLine:
    """Holds pose datagrams for an injected latency (module docstring).

    Parameters
    ----------
    latency_s : float
        Mean delay from capture to departure, s (>= 0).
    jitter_s : float
        Half-width of the uniform jitter, s (0 <= jitter_s <= latency_s).
    seed : int
        Seed of the jitter's RNG (one seed, one sequence of delays).

    ``push(t_capture, data)`` queues a datagram; ``due(now)`` returns those whose
    departure time has come, in capture order; ``next_departure_s`` is the earliest
    pending one (None: empty). ``delays`` (capture → departure) of every datagram pushed
    are kept for the bridge's summary.
    """

    def __init__(self, latency_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0):
        latency_s, jitter_s = float(latency_s), float(jitter_s)
        if not (math.isfinite(latency_s) and latency_s >= 0):
            raise ValueError(f"pose latency must be a finite number >= 0 s, got {latency_s!r}")
        if not (math.isfinite(jitter_s) and 0 <= jitter_s <= latency_s):
            raise ValueError(f"pose jitter must be within 0 … latency ({latency_s:g} s), got {jitter_s!r}")
        self.latency_s, self.jitter_s = latency_s, jitter_s
        self._rng = random.Random(seed)
        self._queue: collections.deque = collections.deque()
        self._last_departure = -math.inf
        self.delays: list[float] = []

    def push(self, t_capture_s: float, data: bytes) -> float:
        """Queue ``data`` captured at ``t_capture_s``; returns its departure time."""
        u = self._rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s > 0 else 0.0
        depart = max(t_capture_s + self.latency_s + u, self._last_departure)   # order kept
        self._last_departure = depart
        self._queue.append((depart, data))
        self.delays.append(depart - t_capture_s)
        return depart

    @property
    def next_departure_s(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def due(self, now_s: float) -> list[bytes]:
        """Datagrams whose departure time is at or before ``now_s``, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= now_s:
            out.append(self._queue.popleft()[1])
        return out

    def clear(self) -> int:
        """Drop what is pending (the stream was cut); returns how many."""
        n = len(self._queue)
        self._queue.clear()
        return n


class Plant:
    """The C rigid body (``qa_rigid_*``) with a ground plane at z = 0.

    Parameters
    ----------
    rigid : mapping, optional
        ``qa_rigid_params`` overrides.
    position_m : 3 floats
        Start position (on the ground).
    """

    def __init__(self, rigid: Mapping[str, Any] | None = None, position_m: Sequence[float] = (0.0, 0.0, 0.0),
                 yaw_rad: float = 0.0):
        from quadadrc._core import ffi, lib
        from quadadrc.core import check, fill_struct

        self.ffi, self.lib = ffi, lib
        self.p = ffi.new("qa_rigid_params *")
        check(lib.qa_rigid_params_default(self.p), "rigid defaults")
        if rigid:
            fill_struct(self.p, dict(rigid), "rigid")
        check(lib.qa_rigid_params_init(self.p), "bridge rigid parameters")
        self.s = ffi.new("qa_rigid_state *")
        check(lib.qa_rigid_state_init(self.p, self.s, ffi.new("qa_real[3]", [float(v) for v in position_m]),
                                      float(yaw_rad)), "bridge initial state")
        self.cmd = ffi.new("qa_real[4]")
        self.out = ffi.new("qa_rigid_outputs *")
        self.eta = ffi.new("qa_real[3]")
        self.on_ground = self.s.pos_m[2] <= 0.0
        self.t_s = 0.0

    def set_commands(self, cmd: Sequence[float]) -> None:
        for i in range(4):
            c = float(cmd[i])
            self.cmd[i] = c if math.isfinite(c) else 0.0

    def step(self, dt: float) -> None:
        """Advance by ``dt`` (sub-steps of at most 1 ms, RK4), then apply the ground."""
        lib, s = self.lib, self.s
        n = max(1, int(math.ceil(dt / _MAX_SUBSTEP_S - 1e-9)))
        h = dt / n
        for _ in range(n):
            st = lib.qa_rigid_step(self.p, s, self.cmd, self.ffi.NULL, h, lib.QA_RIGID_RK4)
            if st != lib.QA_OK:
                raise RuntimeError(f"rigid body step failed (core status {st})")
            self._ground()
        self.t_s += dt

    def _ground(self) -> None:
        # the core's ground plane at z = 0, resting level (yaw kept)
        self.on_ground = bool(self.lib.qa_rigid_ground_contact(self.s, 0.0, 1))

    def specific_force_flu(self) -> tuple[float, float, float]:
        if self.on_ground:
            return (0.0, 0.0, STANDARD_GRAVITY_M_S2)  # the ground holds it: +1 g up
        self.lib.qa_rigid_outputs_eval(self.p, self.s, self.ffi.NULL, self.out)
        return tuple(self.out.specific_force_body)

    def euler(self) -> tuple[float, float, float]:
        self.lib.qa_quat_to_eta(self.s.quat, self.eta)
        return (self.eta[0], self.eta[1], self.eta[2])

    def fdm_fields(self) -> dict:
        s = self.s
        return frd_ned_state(tuple(s.pos_m), tuple(s.vel_m_s), tuple(s.quat), tuple(s.rates_rad_s),
                             self.specific_force_flu())


def _parse_sets(items: Sequence[str]) -> dict:
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set needs FIELD=VALUE, got {item!r}")
        out[key.strip()] = float(value)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m quadadrc.sitl.bridge", description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=500.0, help="state packets per second (default 500)")
    ap.add_argument("--pose-host", default="127.0.0.1")
    ap.add_argument("--pose-port", type=int, default=9100)
    ap.add_argument("--pose-hz", type=float, default=200.0)
    ap.add_argument("--sitl-host", default="127.0.0.1")
    ap.add_argument("--sitl-port", type=int, default=SITL_STATE_UDP_PORT, help="SITL's state port (default 9003)")
    ap.add_argument("--motor-port", type=int, default=SITL_PWM_UDP_PORT,
                    help="local UDP port for SITL's motor packets (default 9002)")
    ap.add_argument("--pose-latency", type=float, default=0.0, metavar="S",
                    help="send each pose S seconds after the state it describes (its timestamp stays the state's)")
    ap.add_argument("--pose-jitter", type=float, default=0.0, metavar="S",
                    help="uniform jitter ± S on that latency (order kept)")
    ap.add_argument("--pose-seed", type=int, default=1, help="seed of the jitter")
    ap.add_argument("--yaw-deg", type=float, default=0.0, help="heading the body starts with (degrees)")
    ap.add_argument("--cut-file", type=Path, default=None, help="stop the pose stream once this file exists")
    ap.add_argument("--cut-after-airborne", type=float, default=None, metavar="S",
                    help="stop the pose stream S seconds after first rising above --airborne-height")
    ap.add_argument("--airborne-height", type=float, default=0.5)
    ap.add_argument("--truth", type=Path, default=None, help="CSV of the true state")
    ap.add_argument("--truth-hz", type=float, default=100.0)
    ap.add_argument("--duration", type=float, default=600.0, help="exit after this long (safety bound)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="FIELD=VALUE",
                    help="qa_rigid_params override (numeric)")
    args = ap.parse_args(argv)
    try:
        delay_line = PoseDelayLine(args.pose_latency, args.pose_jitter, args.pose_seed)
    except ValueError as exc:
        ap.error(str(exc))

    from quadadrc.runtime.pose import pack_udp_pose

    plant = Plant(_parse_sets(args.sets), yaw_rad=math.radians(args.yaw_deg))
    motors = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    motors.bind(("127.0.0.1", args.motor_port))
    motors.setblocking(False)
    state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pose = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl_addr = (args.sitl_host, args.sitl_port)
    pose_addr = (args.pose_host, args.pose_port)

    running = [True]

    def stop(signum, frame):  # noqa: ARG001
        running[0] = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    truth = open(args.truth, "w", buffering=1) if args.truth else None
    if truth:
        truth.write("# quadadrc.sitl.bridge truth log; monotonic clock; rate %g Hz; pose latency %g s "
                    "± %g s (seed %d); start heading %g deg\n"
                    % (args.rate, args.pose_latency, args.pose_jitter, args.pose_seed, args.yaw_deg))
        truth.write(",".join(TRUTH_COLUMNS) + "\n")
    period = 1.0 / args.rate
    pose_period = 1.0 / args.pose_hz
    truth_period = 1.0 / args.truth_hz
    cmd = (0.0, 0.0, 0.0, 0.0)
    n_state = 0
    frame = 0
    cut_at = None
    airborne_at = None
    motor_packets = 0
    t0 = time.monotonic()
    last = t0
    next_tick = t0
    next_pose = t0
    next_truth = t0
    pose_sent = 0
    try:
        while running[0]:
            now = time.monotonic()
            if now - t0 > args.duration:
                break
            # 1. newest motor packet
            while True:
                try:
                    data = motors.recv(64)
                except (BlockingIOError, InterruptedError):
                    break
                if len(data) == MOTOR_PACKET_SIZE:
                    cmd = sitl_to_quadx(unpack_motor_packet(data))
                    motor_packets += 1
            plant.set_commands(cmd)
            # 2. physics over the elapsed wall time
            dt = min(now - last, _MAX_CATCH_UP_S)
            last = now
            if dt > 0:
                plant.step(dt)
            # 3. state to SITL
            n_state += 1
            state.sendto(pack_fdm_state(n_state * FDM_TIMESTAMP_STEP_S, **plant.fdm_fields()), sitl_addr)
            # 4. pose
            z = plant.s.pos_m[2]
            if airborne_at is None and z > args.airborne_height:
                airborne_at = now
            if cut_at is None and (
                    (args.cut_file is not None and args.cut_file.exists())
                    or (args.cut_after_airborne is not None and airborne_at is not None
                        and now - airborne_at >= args.cut_after_airborne)):
                cut_at = now
                delay_line.clear()   # what was captured before the cut and not yet sent is lost too
                msg = f"pose stream cut at t = {now:.3f} (z = {z:.3f} m)"
                print(f"bridge: {msg}", file=sys.stderr, flush=True)
                if truth:
                    truth.write(f"# {msg}\n")
            if now >= next_pose:
                next_pose += pose_period
                if next_pose < now:
                    next_pose = now + pose_period
                if cut_at is None:
                    frame += 1
                    s = plant.s
                    datagram = pack_udp_pose(frame, now, tuple(s.pos_m), tuple(s.quat))
                    if delay_line.latency_s > 0:
                        delay_line.push(now, datagram)
                    else:
                        pose.sendto(datagram, pose_addr)
                    pose_sent = 1
                else:
                    pose_sent = 0
            for datagram in delay_line.due(now):
                pose.sendto(datagram, pose_addr)
            if truth and now >= next_truth:
                next_truth += truth_period
                if next_truth < now:
                    next_truth = now + truth_period
                s = plant.s
                e = plant.euler()
                # the time to the microsecond: the monotonic clock's thousands of seconds
                # leave %.6g 10 ms (too coarse to check a pose's stamp against the truth)
                truth.write(f"{now:.6f}," + ",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in (
                    *s.pos_m, *s.vel_m_s, *e, *cmd, pose_sent)) + "\n")
            next_tick += period
            wake = next_tick
            departure = delay_line.next_departure_s
            while departure is not None and departure < wake:
                # a delayed pose leaves between two ticks: wake for it, send, sleep on
                pause = departure - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                for datagram in delay_line.due(time.monotonic()):
                    pose.sendto(datagram, pose_addr)
                departure = delay_line.next_departure_s
            delay = wake - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_tick = time.monotonic()
    finally:
        lat = ""
        if delay_line.delays:
            d = sorted(delay_line.delays)
            lat = (f", pose delay min/median/max {d[0] * 1e3:.1f}/{d[len(d) // 2] * 1e3:.1f}/{d[-1] * 1e3:.1f} ms")
        print(f"bridge: {n_state} state packets, {motor_packets} motor packets, {frame} poses, "
              f"{time.monotonic() - t0:.1f} s{lat}", file=sys.stderr, flush=True)
        if truth:
            truth.close()
        for sk in (motors, state, pose):
            sk.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
