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
4. every ``1 / --pose-hz`` s publish the true pose as motion capture to the fly loop
   (``quadadrc.runtime.pose`` binary ``QAP1`` datagram, FLU/z-up, to
   ``--pose-host:--pose-port``), unless the stream is cut.

Cutting the pose stream (failsafe tests): it stops for good once the file
``--cut-file`` exists, or ``--cut-after-airborne S`` seconds after the body first rose
above ``--airborne-height`` (default 0.5 m). The time of the cut is written to the
truth log's header line and to stderr.

``--truth FILE`` writes the true state as CSV at ``--truth-hz`` (line-buffered):
``t,x,y,z,vx,vy,vz,psi,theta,phi,m0,m1,m2,m3,pose_sent`` (t on the monotonic clock,
which every process on the machine shares).

Plant parameters: ``qa_rigid_params_default`` with ``--set field=value`` overrides
(e.g. ``--set motor_tau_s=0.02``). SIGTERM / SIGINT end the bridge cleanly.
"""
from __future__ import annotations

import argparse
import math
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

__all__ = ["Plant", "frd_ned_state", "sitl_to_quadx", "main", "TRUTH_COLUMNS"]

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

    from quadadrc.runtime.pose import pack_udp_pose

    plant = Plant(_parse_sets(args.sets))
    motors = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    motors.bind(("127.0.0.1", SITL_PWM_UDP_PORT))
    motors.setblocking(False)
    state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pose = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl_addr = (args.sitl_host, SITL_STATE_UDP_PORT)
    pose_addr = (args.pose_host, args.pose_port)

    running = [True]

    def stop(signum, frame):  # noqa: ARG001
        running[0] = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    truth = open(args.truth, "w", buffering=1) if args.truth else None
    if truth:
        truth.write("# quadadrc.sitl.bridge truth log; monotonic clock; rate %g Hz\n" % args.rate)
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
                    pose.sendto(pack_udp_pose(frame, now, tuple(s.pos_m), tuple(s.quat)), pose_addr)
                    pose_sent = 1
                else:
                    pose_sent = 0
            if truth and now >= next_truth:
                next_truth += truth_period
                if next_truth < now:
                    next_truth = now + truth_period
                s = plant.s
                e = plant.euler()
                truth.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in (
                    now, *s.pos_m, *s.vel_m_s, *e, *cmd, pose_sent)) + "\n")
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_tick = time.monotonic()
    finally:
        print(f"bridge: {n_state} state packets, {motor_packets} motor packets, {frame} poses, "
              f"{time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
        if truth:
            truth.close()
        for sk in (motors, state, pose):
            sk.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
