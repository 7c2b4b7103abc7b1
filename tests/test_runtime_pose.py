"""Pose sources: replay injection statistics, UDP over loopback, mocap via a fake module,
the simulator source, quaternion conversion through the core."""
import collections
import json
import math
import socket
import sys
import time
import types

import numpy as np
import pytest

from quadadrc.runtime.pose import (MotionCaptureSource, ReplayPoseSource, SimPoseSource, UdpPoseSource,
                                   euler_to_quat, pack_udp_pose, parse_udp_pose, quat_to_euler, sim_stick_map)
from quadadrc.runtime.types import Pose


class VClock:
    def __init__(self, t=50.0):
        self.t = t

    def __call__(self):
        return self.t


def recorded(n=20000, rate=200.0):
    t = np.arange(n) / rate
    return np.column_stack([t, np.sin(t), np.cos(t), 1 + 0 * t, 0.1 * t, 0 * t, 0 * t])


@pytest.mark.parametrize("eta", [(0.3, -0.2, 0.1), (-2.0, 0.4, -0.5), (3.0, 0.0, 0.0)])
def test_quaternion_round_trip_through_the_core(eta):
    assert quat_to_euler(euler_to_quat(eta)) == pytest.approx(eta, abs=1e-12)


def test_bad_quaternion_gives_nan_not_an_exception():
    assert all(math.isnan(v) for v in quat_to_euler((0, 0, 0, 0)))
    assert all(math.isnan(v) for v in quat_to_euler((math.nan, 0, 0, 1)))


def test_replay_dropout_latency_jitter_statistics_with_fixed_seed():
    """Given 20000 samples at 200 Hz with p = 0.1 dropouts, 20 ms latency and 3 ms jitter,
    when polled once per sample period, the statistics match the injection."""
    clk = VClock()
    src = ReplayPoseSource(recorded(), clock=clk, start_s=clk.t, latency_s=0.02, jitter_s=0.003,
                           dropout_prob=0.1, seed=7)
    lat, frames = [], []
    while not src.exhausted:
        clk.t += 0.005
        p = src.poll()
        if p is not None:
            lat.append(p.t_s - p.source_time_s)
            frames.append(p.frame)
    n = 20000
    st = src.stats
    assert st.dropped + st.received == n
    assert st.dropped / n == pytest.approx(0.1, abs=0.01)
    lat = np.array(lat)
    assert lat.min() >= 0.02 - 1e-12
    # half-normal jitter: mean σ√(2/π) ≈ 2.39 ms (monotone arrivals shift it a little up)
    assert np.mean(lat) - 0.02 == pytest.approx(0.003 * math.sqrt(2 / math.pi), rel=0.25)
    assert np.all(np.diff(frames) > 0)               # newest only, never reordered
    # the same seed gives the same run
    src2 = ReplayPoseSource(recorded(), clock=VClock(), start_s=50.0, latency_s=0.02, jitter_s=0.003,
                            dropout_prob=0.1, seed=7)
    assert np.array_equal(src.dropped_mask, src2.dropped_mask)


def test_replay_dropout_bursts():
    src = ReplayPoseSource(recorded(20000), clock=VClock(), dropout_prob=0.01, dropout_burst_s=0.05, seed=2)
    d = src.dropped_mask.astype(int)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, d, 0])))[::2]    # lengths of dropped runs
    assert np.median(runs) >= 10                                     # 50 ms at 200 Hz
    assert 0.05 < d.mean() < 0.15                                    # ≈ 1 - exp(-0.01·10)


def test_udp_doubles_format():
    import struct
    p = parse_udp_pose(struct.pack("<7d", 1.0, 1, 2, 3, 0.1, 0.2, 0.3), 5.0, format="doubles")
    assert p.position_m == (1.0, 2.0, 3.0) and p.euler_rad == (0.1, 0.2, 0.3) and p.source_time_s == 1.0
    assert p.frame is None                              # doubles carry no frame counter


def test_replay_blackout_window_and_newest_only():
    clk = VClock(0.0)
    src = ReplayPoseSource(recorded(400), clock=clk, start_s=0.0, blackouts=[(0.5, 1.0)])
    clk.t = 0.499
    p = src.poll()
    assert p.frame == 99 and src.stats.skipped == 99     # 100 arrived, newest returned
    clk.t = 0.9
    assert src.poll() is None                             # inside the blackout
    clk.t = 1.0
    assert src.poll().frame == 200
    assert src.stats.dropped == 100


def test_replay_from_csv_and_parquet(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = recorded(50)
    path = tmp_path / "poses.csv"
    with open(path, "w") as fh:
        fh.write("time,x,y,z,yaw,pitch,roll,label\n")
        for r in data:
            fh.write(",".join(f"{v:.17g}" for v in r) + ",a\n")
    src = ReplayPoseSource.from_csv(path, clock=VClock(100.0), start_s=0.0)
    p = src.poll()
    assert p.frame == 49 and p.position_m == pytest.approx(tuple(data[49, 1:4]))
    names = ["t_s", "x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad"]
    pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(names)}), tmp_path / "p.parquet")
    src = ReplayPoseSource.from_file(tmp_path / "p.parquet", clock=VClock(100.0), start_s=0.0)
    assert src.poll().euler_rad == pytest.approx(tuple(data[49, 4:7]))
    with pytest.raises(ValueError, match="no column for z_m"):
        ReplayPoseSource.from_table({"t": [0], "x": [0], "y": [0]})


def test_replay_from_flight_log_uses_fresh_rows(tmp_path):
    from quadadrc.runtime.flightlog import FlightLogWriter

    with FlightLogWriter(tmp_path / "f.qalog") as w:
        for k in range(10):
            w.append_named({"t_s": k * 0.005, "pose_t_s": k * 0.005, "pose_fresh": float(k % 2),
                            "pose_x_m": k, "pose_y_m": 0, "pose_z_m": 1, "pose_psi_rad": 0,
                            "pose_theta_rad": 0, "pose_phi_rad": 0})
    src = ReplayPoseSource.from_flight_log(tmp_path / "f.qalog", clock=VClock(10.0), start_s=0.0)
    assert src.samples.shape[0] == 5
    assert src.poll().position_m[0] == 9


def test_udp_source_over_loopback_binary():
    src = UdpPoseSource(0, format="qap1")
    host, port = src.address
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert src.poll() is None
        q = euler_to_quat((0.5, 0.1, -0.2))
        for k in range(3):
            tx.sendto(pack_udp_pose(k, 10.0 + k, (1.0, 2.0, 3.0 + k), q), (host, port))
        tx.sendto(b"garbage", (host, port))
        deadline = time.monotonic() + 2.0
        got = None
        while got is None or got.frame < 2:
            p = src.poll()
            got = p or got
            assert time.monotonic() < deadline, "no UDP datagram within 2 s"
            time.sleep(0.001)
        assert got.position_m == (1.0, 2.0, 5.0) and got.source_time_s == 12.0
        assert got.euler_rad == pytest.approx((0.5, 0.1, -0.2))
        # the garbage datagram arrives after the binary ones
        deadline = time.monotonic() + 1.0
        while src.stats.dropped < 1 and time.monotonic() < deadline:
            src.poll(); time.sleep(0.001)
        assert src.stats.dropped == 1 and src.stats.reasons == collections.Counter(size=1)
    finally:
        tx.close()
        src.close()
    with pytest.raises(ValueError):
        parse_udp_pose(b"{}", 0.0, format="json")


def test_udp_source_over_loopback_json():
    src = UdpPoseSource(0, format="json")
    host, port = src.address
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(json.dumps({"frame": 9, "t": 1.5, "pos": [0, 0, 1], "euler": [0.1, 0, 0]}).encode(),
                  (host, port))
        deadline = time.monotonic() + 2.0
        while (p := src.poll()) is None:
            assert time.monotonic() < deadline
            time.sleep(0.001)
        assert p.frame == 9 and p.euler_rad == (0.1, 0.0, 0.0) and p.source_time_s == 1.5
    finally:
        tx.close()
        src.close()


def test_motion_capture_source_with_a_fake_module():
    """The reader thread turns motioncapture's frames into poses (API: connect(type, cfg),
    waitForNextFrame(), rigidBodies[name].position / .rotation.w/x/y/z)."""
    q = euler_to_quat((0.2, 0.0, 0.0))

    class Rot:
        w, x, y, z = q

    class Body:
        position = np.array([0.5, -0.5, 1.0])
        rotation = Rot()

    class Mocap:
        def __init__(self, kind, cfg):
            self.kind, self.cfg = kind, cfg
            self.rigidBodies = {"drone": Body()}

        def waitForNextFrame(self):
            time.sleep(0.005)

    fake = types.SimpleNamespace(connect=lambda kind, cfg: Mocap(kind, cfg))
    src = MotionCaptureSource("mock", "drone", "10.0.0.1", options={"frequency": 200}, module=fake)
    try:
        assert src._mc.cfg == {"hostname": "10.0.0.1", "frequency": "200"}
        deadline = time.monotonic() + 2.0
        while (p := src.poll()) is None:
            assert time.monotonic() < deadline, "no mocap frame within 2 s"
            time.sleep(0.002)
        assert p.position_m == (0.5, -0.5, 1.0) and p.euler_rad == pytest.approx((0.2, 0.0, 0.0))
        assert p.frame is None and p.source_time_s is None   # the bindings expose neither
        assert src.alive and src.healthy and src.frames_read >= 1
    finally:
        src.close()


def test_motion_capture_missing_package_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "motioncapture", None)
    with pytest.raises(ImportError, match=r"pip install quadadrc\[mocap\]"):
        MotionCaptureSource("vicon", "drone")


def test_sim_source_hover_throttle_holds_and_motors_stop_when_disarmed():
    """Throttle at the stick map's hover value keeps the simulated drone nearly still;
    disarmed it stays on the ground."""
    clk = VClock(0.0)
    sm = sim_stick_map()
    hover_us = round(sm.thrust_to_us(0.45 * 9.81))
    channels = [1500, 1500, 1000, 1500, 1000, 2000]
    armed = [False]
    src = SimPoseSource(lambda: channels, armed_input=lambda: armed[0], stick_map=sm, clock=clk,
                        position_m=(0, 0, 0), mocap_rate_hz=200)
    for _ in range(100):
        clk.t += 0.005
        p = src.poll()
    assert p.position_m[2] == 0.0 and p.frame == 101   # captures at 0, 5, …, 500 ms
    armed[0] = True
    channels[2] = hover_us + 40          # climb
    for _ in range(200):
        clk.t += 0.005
        src.poll()
    z1 = src.truth.position_m[2]
    assert z1 > 0.2
    channels[2] = hover_us
    v0 = src.truth.velocity_m_s[2]
    for _ in range(100):
        clk.t += 0.005
        p = src.poll()
    # near-hover throttle: vertical speed changes by less than 0.3 m/s in 0.5 s (motor lag, rounding)
    assert abs(src.truth.velocity_m_s[2] - v0) < 0.3
    assert p.source_time_s == pytest.approx(clk.t, abs=0.006)


def test_sim_source_latency_and_noise():
    clk = VClock(0.0)
    src = SimPoseSource(lambda: (), armed_input=lambda: False, clock=clk, position_m=(1, 2, 0),
                        latency_s=0.02, pos_noise_m=0.001, seed=3)
    clk.t = 0.015
    assert src.poll() is None                  # first capture (t = 0) arrives at 20 ms
    clk.t = 0.1
    p = src.poll()
    assert p.t_s - p.source_time_s == pytest.approx(0.02)
    assert p.position_m[0] == pytest.approx(1.0, abs=0.01) and p.position_m[0] != 1.0
