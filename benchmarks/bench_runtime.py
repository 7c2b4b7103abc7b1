"""Real-time loop benchmark: the fly loop against the fake flight controller on loopback.

The fake FC runs in its own process behind TCP on 127.0.0.1 (as Betaflight SITL's UART
would), a second process streams poses over UDP at 200 Hz stamped with its
``time.monotonic()`` (CLOCK_MONOTONIC is system-wide on Linux), and this process runs
the real loop: UdpPoseSource → SafetySupervisor → OuterLoop → StickMap →
MspSetpointSink → FlightLogWriter. The drone "sits" at a fixed pose, so the supervisor
arms, flies (the controller runs every iteration) and, after ``--seconds``, lands and
disarms. Figures come from the flight log's FLYING rows:

* period error: |actual period − nominal| (scheduler);
* compute latency: tick wake → MSP_SET_RAW_RC written (pose poll, telemetry parse,
  supervisor, reference, outer loop, stick map, MSP encode + write);
* pose-to-setpoint latency: the sender's timestamp → setpoint written, on iterations
  with a fresh pose (includes UDP transit and the wait for the next tick: ≈ U(0, T)).

Targets at 200 Hz (issue 5): p99 period error < 0.5 ms, p99 compute latency < 0.2 ms.
Each rate runs with the scheduler's default 0.3 ms spin and with a 1 ms spin: on a VM an
idle vCPU wakes slowly and cold, which shows as compute time at 200 Hz.

    .venv/bin/python benchmarks/bench_runtime.py [--seconds 10] [--rates 200 1000]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _fc_process(port_q, stop_ev):
    from quadadrc.msp.fake_fc import FakeFlightController
    from quadadrc.msp.transport import TcpTransport

    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port_q.put(srv.getsockname()[1])
    conn, _ = srv.accept()
    fc = FakeFlightController(TcpTransport.from_socket(conn))
    while not stop_ev.is_set():
        try:
            fc.service()
        except (OSError, ValueError):
            break
        fc.transport.wait_readable(0.05)
    conn.close()


def _pose_process(port, rate_hz, stop_ev):
    from quadadrc.runtime.pose import pack_udp_pose

    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    k = 0
    while not stop_ev.is_set():
        k += 1
        target = t0 + k * period
        while (now := time.monotonic()) < target:
            time.sleep(min(target - now, 0.001))
        tx.sendto(pack_udp_pose(k, time.monotonic(), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)), ("127.0.0.1", port))


def run_one(rate_hz: float, seconds: float, workdir: Path, busy_wait_s: float = 3e-4) -> dict:
    from quadadrc.core import Reference
    from quadadrc.msp.transport import TcpTransport
    from quadadrc.runtime.flightlog import FlightLogWriter, read_flight_log
    from quadadrc.runtime.loop import RUNTIME_FIELDS, FlyLoop, default_outer_params
    from quadadrc.runtime.pose import UdpPoseSource
    from quadadrc.runtime.safety import STATE_CODES, SafetyLimits, SafetySupervisor
    from quadadrc.runtime.scheduler import PeriodicScheduler
    from quadadrc.runtime.sink import MspSetpointSink
    from quadadrc.runtime.types import FlightState
    from quadadrc.sticks import StickMap

    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    port_q = ctx.Queue()
    fc_proc = ctx.Process(target=_fc_process, args=(port_q, stop), daemon=True)
    fc_proc.start()
    fc_port = port_q.get(timeout=20)
    source = UdpPoseSource(0)
    pose_proc = ctx.Process(target=_pose_process, args=(source.address[1], 200.0, stop), daemon=True)
    pose_proc.start()
    try:
        sm = StickMap()
        sink = MspSetpointSink(TcpTransport("127.0.0.1", fc_port), sm, telemetry_rate_hz=min(30.0, rate_hz))
        sink.setup(5.0)
        params = default_outer_params()
        params["period_s"] = 1.0 / rate_hz
        limits = SafetyLimits(pose_timeout_s=0.1, hover_thrust_n=0.45 * 9.81)
        log_path = workdir / f"bench-{int(rate_hz)}hz.qalog"
        log = FlightLogWriter(log_path, RUNTIME_FIELDS, overwrite=True)
        loop = FlyLoop(source, sink, params, Reference([{"kind": "hold", "p0": [0.0, 0.0, 0.0]}]),
                       SafetySupervisor(limits), log=log,
                       scheduler=PeriodicScheduler(params["period_s"], log_every_s=None,
                                                    busy_wait_s=busy_wait_s))
        time.sleep(0.3)  # let the pose stream start
        res = loop.run(duration_s=seconds, max_s=seconds + 10.0)
        sink.close()
    finally:
        stop.set()
        source.close()
        for p in (fc_proc, pose_proc):
            p.join(2.0)
            if p.is_alive():
                p.terminate()
    _, rec, _ = read_flight_log(log_path)
    fl = rec[rec["state_code"] == STATE_CODES[FlightState.FLYING]]
    pe = np.abs(fl["period_error_s"][np.isfinite(fl["period_error_s"])])
    comp = fl["compute_s"]
    fresh = fl[fl["pose_accepted"] == 1.0]
    p2s = (fresh["t_s"] + fresh["compute_s"]) - fresh["pose_source_t_s"]
    q = lambda a, p: float(np.percentile(a, p)) * 1e3 if len(a) else float("nan")  # noqa: E731
    return {"rate_hz": rate_hz, "iterations": len(fl), "late": res.timing.late, "reanchors": res.timing.reanchors,
            "period_err_p50_ms": q(pe, 50), "period_err_p99_ms": q(pe, 99), "period_err_max_ms": q(pe, 100),
            "compute_p50_ms": q(comp, 50), "compute_p99_ms": q(comp, 99), "compute_max_ms": q(comp, 100),
            "pose_to_setpoint_p50_ms": q(p2s, 50), "pose_to_setpoint_p99_ms": q(p2s, 99),
            "end": f"{res.final_state.value}: {res.reason}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="flight time per rate (s)")
    ap.add_argument("--rates", type=float, nargs="+", default=[200.0, 1000.0])
    ap.add_argument("--busy-wait-ms", type=float, nargs="+", default=[0.3, 1.0],
                    help="scheduler spin before each deadline; each value is one run per rate")
    args = ap.parse_args(argv)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs; fake FC on TCP loopback (own process), "
          f"poses on UDP at 200 Hz (own process)")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [run_one(r, args.seconds, Path(tmp), bw * 1e-3) | {"busy_ms": bw}
                for bw in args.busy_wait_ms for r in args.rates]
    hdr = ("rate", "spin", "iters", "late", "|period err| p50/p99/max ms", "compute p50/p99/max ms",
           "pose→setpoint p50/p99 ms")
    print(f"{hdr[0]:>6} {hdr[1]:>5} {hdr[2]:>6} {hdr[3]:>5}  {hdr[4]:<28} {hdr[5]:<24} {hdr[6]}")
    for r in rows:
        print(f"{r['rate_hz']:>6.0f} {r['busy_ms']:>5.1f} {r['iterations']:>6d} {r['late']:>5d}  "
              f"{r['period_err_p50_ms']:.3f} / {r['period_err_p99_ms']:.3f} / {r['period_err_max_ms']:.3f}{'':<8} "
              f"{r['compute_p50_ms']:.3f} / {r['compute_p99_ms']:.3f} / {r['compute_max_ms']:.3f}{'':<4} "
              f"{r['pose_to_setpoint_p50_ms']:.3f} / {r['pose_to_setpoint_p99_ms']:.3f}")
    for r200 in (r for r in rows if r["rate_hz"] == 200.0):
        ok_pe = r200["period_err_p99_ms"] < 0.5
        ok_c = r200["compute_p99_ms"] < 0.2
        print(f"targets at 200 Hz, spin {r200['busy_ms']:.1f} ms: p99 period error < 0.5 ms: {'met' if ok_pe else 'MISSED'}; "
              f"p99 compute latency < 0.2 ms: {'met' if ok_c else 'MISSED'}")
    for r in rows:
        print(f"  {r['rate_hz']:.0f} Hz, spin {r['busy_ms']:.1f} ms ended {r['end']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
