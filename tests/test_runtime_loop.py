"""The whole fly loop against the fake flight controller with the simulator as pose source.

The fake FC only records and arms; the simulator flies the C rigid body from the RC
channels the fake FC received, through the C Betaflight-like angle loop.
"""
import os
import signal
import threading
import time

import numpy as np

from quadadrc.core import Reference
from quadadrc.msp import commands as msp
from quadadrc.msp.fake_fc import FakeFlightController
from quadadrc.msp.transport import FdTransport
from quadadrc.runtime.flightlog import FlightLogWriter, read_flight_log
from quadadrc.runtime.loop import (EXIT_ERROR, EXIT_KILLED, EXIT_OK, RUNTIME_FIELDS, FlyLoop,
                                   default_outer_params)
from quadadrc.runtime.replay import run_replay
from quadadrc.runtime.pose import SimPoseSource, sim_stick_map
from quadadrc.runtime.safety import STATE_CODES, SafetyLimits, SafetySupervisor
from quadadrc.runtime.scheduler import PeriodicScheduler
from quadadrc.runtime.sink import MspSetpointSink
from quadadrc.runtime.types import FlightState

TAKEOFF = [{"kind": "poly", "p0": [0, 0, 0], "p1": [0, 0, 1.0], "duration": 1.5},
           {"kind": "hold", "t_begin": 1.5, "p0": [0, 0, 1.0]}]


class VClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def build(tmp_path, clock, *, fc_thread, sleep=None, pose_wrapper=None, limits=None, live=None):
    a, b = os.openpty()
    fc = FakeFlightController(FdTransport(b), clock=clock)
    sm = sim_stick_map()
    sim = SimPoseSource(lambda: fc.rc_channels_us, armed_input=lambda: fc.armed, stick_map=sm, clock=clock)
    source = pose_wrapper(sim) if pose_wrapper else sim
    sink = MspSetpointSink(FdTransport(a), sm, clock=clock)
    if fc_thread:
        fc.start(0.001)
        sink.setup(2.0)
    sched = PeriodicScheduler(0.005, clock=clock, **({} if sleep is None else {"sleep": sleep, "busy_wait_s": 0}))
    log = FlightLogWriter(tmp_path / "flight.qalog", RUNTIME_FIELDS, clock=clock,
                          config={"outer_params": default_outer_params()})
    loop = FlyLoop(source, sink, default_outer_params(), Reference(TAKEOFF),
                   SafetySupervisor(limits or SafetyLimits(), clock), log=log, scheduler=sched, clock=clock,
                   live=live)
    return loop, fc, sim, sm


def test_takeoff_hover_then_ctrl_c_disarms_real_time(tmp_path):
    """Real time, 200 Hz: arm, take off to 1 m, hold within 10 cm; SIGINT → the fake FC
    sees ARM-low frames and MSP_SET_ARMING_DISABLED and disarms; the log is complete."""
    loop, fc, sim, sm = build(tmp_path, time.monotonic, fc_thread=True)
    kill_at = {}
    ran = threading.Event()

    def ctrl_c():
        if ran.is_set():   # the loop is over: a SIGINT now would hit pytest itself
            return
        kill_at["t"] = time.monotonic()
        os.kill(os.getpid(), signal.SIGINT)

    def arm_timer():  # Ctrl-C 3.5 s after take-off (or give up after 8 s)
        t0 = time.monotonic()
        while loop.t_takeoff_s is None and time.monotonic() - t0 < 8.0:
            time.sleep(0.01)
        if loop.t_takeoff_s is not None:
            time.sleep(max(0.0, loop.t_takeoff_s + 3.5 - time.monotonic()))
        ctrl_c()

    timer = threading.Thread(target=arm_timer, daemon=True)
    timer.start()
    try:
        # longer than the timer's latest Ctrl-C (8 + 3.5 s): the flight ends by the signal
        result = loop.run(max_s=14.0)
    finally:
        ran.set()
        timer.join(2.0)
        time.sleep(0.05)
        fc.stop()
    print("\nreal-time loop:", result.timing.describe(),
          f"latency p50 {result.latency_p50_s * 1e3:.3f} p99 {result.latency_p99_s * 1e3:.3f} ms")
    assert result.exit_code == EXIT_KILLED, result.reason
    assert result.final_state is FlightState.KILLED and "SIGINT" in result.reason
    assert not fc.armed
    # disarm frames observed by the fake FC after the Ctrl-C
    after = [r for r in fc.received_frames(msp.MSP_SET_RAW_RC) if r.receive_time_s >= kill_at["t"]]
    assert after and msp.unpack_set_raw_rc(after[-1].frame.payload)[4] == 1000
    assert msp.unpack_set_raw_rc(after[-1].frame.payload)[2] == 1000
    assert fc.received_frames(msp.MSP_SET_ARMING_DISABLED)
    first_disarm = min(r.receive_time_s for r in after if msp.unpack_set_raw_rc(r.frame.payload)[4] == 1000)
    assert first_disarm - kill_at["t"] < 0.1
    # the flight, from the log
    header, rec, events = read_flight_log(tmp_path / "flight.qalog")
    assert header["reader"]["problems"] == []
    flying = rec[rec["state_code"] == STATE_CODES[FlightState.FLYING]]
    t = flying["t_s"] - loop.t_takeoff_s
    hold = flying[(t > 2.5)]
    assert len(hold) > 100, "too few hover samples (machine overloaded?)"
    err = np.sqrt(hold["pose_x_m"] ** 2 + hold["pose_y_m"] ** 2 + (hold["pose_z_m"] - 1.0) ** 2)
    print(f"hover error after 2.5 s: max {err.max() * 100:.2f} cm, rms {np.sqrt(np.mean(err ** 2)) * 100:.2f} cm")
    assert err.max() < 0.10
    assert abs(sim.truth.position_m[2] - 1.0) < 0.5 or sim.truth.position_m[2] < 1.0  # falling after disarm
    # the logged µs are the stick map of the logged setpoint
    r = flying[-1]
    from quadadrc.runtime.types import AttitudeSetpoint
    sp = AttitudeSetpoint(r["setpoint_roll_rad"], r["setpoint_pitch_rad"], r["setpoint_yaw_rate_radps"],
                          r["setpoint_thrust_n"])
    assert tuple(int(r[f"rc_us_{i}"]) for i in range(4)) == sm.to_rc(sp)
    kinds = [e["kind"] for e in events]
    assert kinds.count("transition") >= 3 and kinds[-1] == "end"
    assert [e["to_state"] for e in events if e["kind"] == "transition"][-1] == "killed"


def fly_virtual(tmp_path, duration_s):
    """A flight in virtual time against the fake FC (serviced at every sleep), logged to
    ``tmp_path / "flight.qalog"``; returns (loop, fc, result)."""
    clk = VClock()
    holder = {}

    def sleep(dt):
        clk.t += dt
        holder["fc"].service()

    loop, fc, _, _ = build(tmp_path, clk, fc_thread=False, sleep=sleep)
    holder["fc"] = fc
    result = loop.run(duration_s=duration_s, max_s=20.0, handle_signals=False)
    fc.service()                            # read the final disarm frames
    return loop, fc, result


def test_virtual_time_flight_lands_and_replay_reproduces_the_setpoints(tmp_path):
    """Virtual time (deterministic, faster than real time): take off, hover, land on
    duration_s, disarm; then `replay` re-runs the controller on the logged poses and
    reproduces every logged setpoint."""
    loop, fc, result = fly_virtual(tmp_path, 4.0)
    assert result.exit_code == EXIT_OK, result.reason
    assert result.final_state is FlightState.DISARMED and "landed" in result.reason
    assert not fc.armed
    header, rec, events = read_flight_log(tmp_path / "flight.qalog")
    states = [e["to_state"] for e in events if e["kind"] == "transition"]
    assert states == ["arming", "flying", "descend", "disarmed"]
    fl = rec[rec["state_code"] == STATE_CODES[FlightState.FLYING]]
    hold = fl[fl["t_s"] - loop.t_takeoff_s > 2.5]
    assert np.max(np.abs(hold["pose_z_m"] - 1.0)) < 0.05
    assert run_replay(tmp_path / "flight.qalog", out_path=tmp_path / "replay.qalog", quiet=True) == 0
    assert read_flight_log(tmp_path / "replay.qalog").records.size > 0


def test_pose_loss_goes_to_hold_then_descends_and_disarms(tmp_path):
    """Pose stream cut mid-flight (virtual time): HOLD after 100 ms, DESCEND, DISARMED."""
    clk = VClock()
    holder = {}

    def sleep(dt):
        clk.t += dt
        holder["fc"].service()

    class Cut:
        def __init__(self, src):
            self.src, self.cut_after = src, None

        def poll(self):
            p = self.src.poll()
            if loop_ref["loop"].t_takeoff_s is not None and clk.t - loop_ref["loop"].t_takeoff_s > 2.5:
                return None
            return p

        def close(self):
            pass

    loop_ref = {}
    loop, fc, sim, _ = build(tmp_path, clk, fc_thread=False, sleep=sleep, pose_wrapper=Cut)
    loop_ref["loop"] = loop
    holder["fc"] = fc
    result = loop.run(max_s=30.0, handle_signals=False)
    fc.service()
    assert result.final_state is FlightState.DISARMED
    reasons = [(e.to_state, e.reason) for e in result.events]
    assert [s for s, _ in reasons] == [FlightState.ARMING, FlightState.FLYING, FlightState.HOLD,
                                       FlightState.DESCEND, FlightState.DISARMED]
    assert not fc.armed
    assert sim.truth.position_m[2] < 0.3     # came down rather than fell from 1 m at once


def test_a_pose_source_exception_is_a_missing_sample_and_the_flight_goes_on(tmp_path):
    """The mocap driver raises once mid-hover: counted, logged with its traceback, the
    flight continues, lands on duration_s and disarms on the ground; exit code 1 says a
    component failed."""
    clk = VClock()
    holder = {}

    def sleep(dt):
        clk.t += dt
        holder["fc"].service()

    class Boom:
        def __init__(self, src):
            self.src, self.n = src, 0

        def poll(self):
            self.n += 1
            if self.n == 600:
                raise RuntimeError("mocap driver crashed")
            return self.src.poll()

        def close(self):
            pass

    loop, fc, sim, _ = build(tmp_path, clk, fc_thread=False, sleep=sleep, pose_wrapper=Boom)
    holder["fc"] = fc
    result = loop.run(duration_s=4.0, max_s=20.0, handle_signals=False)
    fc.service()
    assert result.exit_code == EXIT_ERROR and "landed" in result.reason and "pose source ×1" in result.reason
    assert [e.to_state for e in result.events] == [FlightState.ARMING, FlightState.FLYING, FlightState.DESCEND,
                                                   FlightState.DISARMED]
    assert not fc.armed and sim.truth.position_m[2] < 0.1
    header, rec, events = read_flight_log(tmp_path / "flight.qalog")
    assert header["reader"]["problems"] == []
    faults = [e for e in events if e["kind"] == "fault"]
    assert len(faults) == 1 and "mocap driver crashed" in faults[0]["message"] and "mocap driver crashed" in faults[0]["traceback"]
    assert rec["fault_count"][-1] == 1


def test_run_fly_from_a_lab_config_over_loopback_tcp(tmp_path):
    """LAB.toml (rx_msp, TCP link, AUX from [aux]) → build_fly_loop → the fake FC on
    loopback TCP arms and the simulated drone takes off; max_s ends the run with disarm."""
    import socket as _socket
    from pathlib import Path

    from quadadrc.msp.transport import TcpTransport
    from quadadrc.runtime.labconfig import load_lab_config
    from quadadrc.runtime.loop import build_fly_loop, run_fly

    srv = _socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    fcs = []

    def serve():
        conn, _ = srv.accept()
        fc = FakeFlightController(TcpTransport.from_socket(conn), arm_channel_index=5, angle_channel_index=4)
        fcs.append(fc)
        fc.start(0.001)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    lab = Path(__file__).resolve().parents[1] / "examples" / "lab-sitl.toml"
    cfg = load_lab_config(lab, [f'fc.address="127.0.0.1:{port}"', "aux.arm=2", "aux.angle=1",
                                f'log_dir="{tmp_path}"'], check_files=False)
    holder = {}
    sm = sim_stick_map({"angle_limit_deg": 60.0})
    sim = SimPoseSource(lambda: holder["fc"].rc_channels_us, armed_input=lambda: holder["fc"].armed,
                        stick_map=sm)
    loop = None
    try:
        # the sink connects (and sets up) first; then the FC exists for the sim to read
        from quadadrc.runtime.loop import make_sink
        sink = make_sink(cfg, sm)
        th.join(2.0)
        holder["fc"] = fcs[0]
        loop = build_fly_loop(cfg, pose_source=sim, sink=sink)
        result = loop.run(max_s=2.0)
    finally:
        time.sleep(0.05)
        for fc in fcs:
            fc.stop()
        srv.close()
    assert result.exit_code == EXIT_KILLED and "max_s" in result.reason
    fc = fcs[0]
    assert not fc.armed
    ch = fc.rc_channels_us
    assert ch[5] == 1000 and ch[4] == 2000        # ARM on AUX2 now off, ANGLE on AUX1
    assert any(e.to_state is FlightState.FLYING for e in result.events)
    assert sim.truth.position_m[2] > 0.05          # it took off
    logs = list(Path(tmp_path).glob("lab-sitl-*.qalog"))
    assert len(logs) == 1 and read_flight_log(logs[0]).header["config"]["lab"]["mode"] == "rx_msp"
    assert run_fly(tmp_path / "missing.toml", quiet=True) == 2


def test_a_console_that_stops_reading_never_blocks_the_loop():
    """A handler stuck like a paused pipe: 5,000 warnings from the loop thread return at
    once (bounded queue, the rest dropped and counted), and leaving the context is bounded
    by its drain timeout; the handlers are back afterwards."""
    import logging

    from quadadrc.runtime.loop import console_logging_off_the_loop

    release = threading.Event()

    class Stuck(logging.Handler):
        def __init__(self):
            super().__init__()
            self.lines = []

        def emit(self, record):
            release.wait(5.0)                  # the terminal stopped reading
            self.lines.append(record.getMessage())

    stuck = Stuck()
    root = logging.getLogger()
    root.addHandler(stuck)
    try:
        with console_logging_off_the_loop(max_records=100, drain_timeout_s=0.2) as front:
            t0 = time.monotonic()
            for k in range(5000):
                logging.getLogger("quadadrc.runtime.loop").warning("fault %d", k)
            elapsed = time.monotonic() - t0
            assert front.dropped >= 5000 - 101
        t_exit = time.monotonic() - t0
        assert elapsed < 1.0 and t_exit < elapsed + 1.0
        assert stuck in root.handlers and front not in root.handlers
        release.set()
        time.sleep(0.1)
        assert stuck.lines[0] == "fault 0"    # what was queued still gets written, in order
    finally:
        release.set()
        root.removeHandler(stuck)
