"""The SITL bridge's injected pose latency, at the packet level (no SITL needed).

``python -m quadadrc.sitl.bridge --pose-latency S --pose-jitter J`` must send each pose
datagram S ± J after the state it describes, keep that state's time as the datagram's
timestamp (so the runtime's pose-age measurement sees the latency), keep the order and
draw the jitter from a seeded RNG.
"""
from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import time

import pytest

from quadadrc.runtime.pose import parse_udp_pose
from quadadrc.sitl.bridge import PoseDelayLine


def test_delay_line_bounds_order_and_seed():
    line = PoseDelayLine(0.030, 0.005, seed=7)
    departures = [line.push(0.005 * k, bytes([k % 256])) for k in range(2000)]
    delays = line.delays
    assert min(delays) >= 0.025 - 1e-12 and max(delays) <= 0.035 + 1e-12
    assert departures == sorted(departures)                      # order kept
    assert statistics.mean(delays) == pytest.approx(0.030, abs=0.0006)
    assert max(delays) - min(delays) > 0.009                     # the jitter is there
    again = PoseDelayLine(0.030, 0.005, seed=7)
    assert [again.push(0.005 * k, b"") for k in range(2000)] == departures   # seeded
    other = PoseDelayLine(0.030, 0.005, seed=8)
    assert [other.push(0.005 * k, b"") for k in range(2000)] != departures


def test_delay_line_releases_in_capture_order_when_due():
    line = PoseDelayLine(0.060, 0.0)
    for k in range(5):
        line.push(0.005 * k, bytes([k]))
    assert line.due(0.0599) == []
    assert line.next_departure_s == pytest.approx(0.060)
    assert line.due(0.0651) == [b"\x00", b"\x01"]
    assert line.due(1.0) == [b"\x02", b"\x03", b"\x04"] and line.next_departure_s is None
    line.push(1.0, b"x")
    assert line.clear() == 1 and line.due(10.0) == []


@pytest.mark.parametrize("bad", [(-0.01, 0.0), (0.01, 0.02), (float("nan"), 0.0), (0.01, -0.001)])
def test_delay_line_refuses_bad_settings(bad):
    with pytest.raises(ValueError):
        PoseDelayLine(*bad)


def _run_bridge(tmp_path, *args: str, duration_s: float = 2.0) -> list[tuple[float, object]]:
    """Run the bridge on free ports (no SITL: its state goes to a socket nobody reads)
    and collect (receive time, pose) of every pose datagram."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # stands in for SITL's state port
    sink.bind(("127.0.0.1", 0))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    motor_port = probe.getsockname()[1]
    probe.close()
    cmd = [sys.executable, "-m", "quadadrc.sitl.bridge", "--pose-port", str(rx.getsockname()[1]),
           "--sitl-port", str(sink.getsockname()[1]), "--motor-port", str(motor_port),
           "--duration", str(duration_s), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    got = []
    try:
        deadline = time.monotonic() + duration_s + 10.0
        while time.monotonic() < deadline:
            try:
                data = rx.recv(256)
            except socket.timeout:
                if proc.poll() is not None:
                    break
                continue
            got.append((time.monotonic(), parse_udp_pose(data, time.monotonic())))
        err = proc.communicate(timeout=10)[1].decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
        rx.close()
        sink.close()
    assert proc.returncode == 0, err
    return got, err


def test_bridge_sends_poses_late_with_their_capture_time(tmp_path):
    got, err = _run_bridge(tmp_path, "--pose-latency", "0.030", "--pose-jitter", "0.005", "--pose-seed", "3")
    assert len(got) > 250, (len(got), err)                       # 200 Hz for 2 s
    frames = [p.frame for _t, p in got]
    assert frames == list(range(frames[0], frames[0] + len(frames))), "lost or reordered datagrams"
    stamps = [p.source_time_s for _t, p in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    ages = sorted(t - p.source_time_s for t, p in got)           # one monotonic clock on the machine
    assert ages[0] >= 0.025 - 1e-4, ages[:5]                     # never early
    assert statistics.median(ages) == pytest.approx(0.030, abs=0.003), statistics.median(ages)
    assert ages[int(0.95 * len(ages))] < 0.035 + 0.004, ages[-10:]   # late only by scheduling
    assert "pose delay min/median/max 25." in err or "pose delay min/median/max" in err, err


def test_bridge_without_latency_sends_at_once(tmp_path):
    got, err = _run_bridge(tmp_path, duration_s=1.0)
    assert len(got) > 120, err
    ages = sorted(t - p.source_time_s for t, p in got)
    assert statistics.median(ages) < 0.002, statistics.median(ages)


def test_bridge_refuses_jitter_beyond_latency(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "quadadrc.sitl.bridge", "--pose-latency", "0.01",
                           "--pose-jitter", "0.02", "--duration", "0.1"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "pose jitter" in proc.stderr, proc.stderr
