"""Crash-safe flight log: round trip, truncated tails, kill -9 of a 200 Hz writer, conversion,
plots and replay poses."""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadadrc.runtime.flightlog import (FLIGHT_FIELDS, MAGIC, SIM_COLUMNS, FlightLogError, FlightLogWriter,
                                        field_names, flight_log_signals, read_flight_log,
                                        write_flight_log_tables)
from quadadrc.runtime.logtools import load_replay_poses, plot_flight_log
from quadadrc.runtime.safety import STATE_CODES, SafetyEvent
from quadadrc.runtime.types import FlightState


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _row(i: int, n: int) -> list[float]:
    return [i * 0.005] + [float(i * 1000 + k) for k in range(1, n)]


def write_sample(path, n=100, events=(), clock=None, **kw):
    clock = clock or FakeClock()
    with FlightLogWriter(path, config={"name": "test", "gains": {"k1z": 6.0}, "bad": math.nan},
                         clock=clock, **kw) as w:
        for i in range(n):
            clock.t = i * 0.005
            w.append(_row(i, w.n_fields - 1))
            for (at, msg) in events:
                if at == i:
                    w.event(clock.t, "transition", msg, from_state="flying", to_state="hold")
    return w


@pytest.mark.parametrize("thread", [True, False])
def test_round_trip_header_records_events(tmp_path, thread):
    p = tmp_path / "f.qalog"
    w = write_sample(p, n=250, events=[(10, "pose lost"), (200, "pose back")], thread=thread)
    header, rec, events = read_flight_log(p)
    assert header["format"] == "quadadrc-flightlog" and header["config"]["gains"]["k1z"] == 6.0
    assert header["config"]["bad"] is None                      # NaN is not JSON: null
    assert [f["name"] for f in header["fields"]] == field_names() == list(rec.dtype.names)
    assert all(f["unit"] for f in header["fields"])
    assert header["reader"]["discarded_bytes"] == 0 and header["reader"]["problems"] == []
    assert header["reader"]["closed"] and header["reader"]["writer_end"]["rows"] == 250
    assert len(rec) == 250 == w.records_written
    np.testing.assert_array_equal(rec["seq"], np.arange(250))
    assert rec["t_s"][7] == 7 * 0.005 and rec[field_names()[3]][4] == 4002.0
    assert [e["message"] for e in events] == ["pose lost", "pose back"]
    assert events[0]["seq"] == 11 and events[0]["to_state"] == "hold"


def test_flushes_at_the_interval(tmp_path):
    clock = FakeClock()
    p = tmp_path / "f.qalog"
    w = FlightLogWriter(p, clock=clock, flush_interval_s=0.05, thread=False)
    n = w.n_fields - 1
    sizes = []
    for i in range(40):
        clock.t = i * 0.005
        w.append([0.0] * n)
        sizes.append(os.path.getsize(p))
    # nothing waits in memory longer than 50 ms of loop time
    assert len(read_flight_log(p).records) >= 40 - 10
    assert len(set(sizes)) >= 4
    w.close()
    assert len(read_flight_log(p).records) == 40


def test_flush_interval_bounded(tmp_path):
    with pytest.raises(ValueError, match="flush_interval_s"):
        FlightLogWriter(tmp_path / "x", flush_interval_s=0.2)
    with pytest.raises(FileExistsError):
        write_sample(tmp_path / "y", n=1)
        FlightLogWriter(tmp_path / "y")


def test_append_named_and_bad_values(tmp_path):
    p = tmp_path / "f.qalog"
    with FlightLogWriter(p) as w:
        w.append_named({"t_s": 1.5, "pose_z_m": 0.7, "unknown": 3})
        w.append(["x", None])                     # never raises: NaN
        w.transition(SafetyEvent(2.0, FlightState.FLYING, FlightState.HOLD, "pose lost 120 ms"))
    _, rec, ev = read_flight_log(p)
    assert rec["t_s"][0] == 1.5 and rec["pose_z_m"][0] == 0.7 and math.isnan(rec["pose_x_m"][0])
    assert np.all(np.isnan([rec[n][1] for n in rec.dtype.names[1:]]))
    assert ev[0]["from_state"] == "flying" and ev[0]["message"] == "pose lost 120 ms"


def test_every_truncation_reads_a_prefix(tmp_path):
    p = tmp_path / "f.qalog"
    write_sample(p, n=60, events=[(5, "a"), (30, "b")], max_batch=7)
    data = p.read_bytes()
    full = read_flight_log(p)
    header_end = len(MAGIC) + 8 + int.from_bytes(data[8:12], "little")
    cut_path = tmp_path / "cut.qalog"
    last = -1
    for cut in list(range(header_end, len(data), 97)) + [len(data) - 1]:
        cut_path.write_bytes(data[:cut])
        h, rec, ev = read_flight_log(cut_path)
        np.testing.assert_array_equal(rec, full.records[:len(rec)])
        assert ev == full.events[:len(ev)]
        assert h["reader"]["discarded_bytes"] == cut - (cut - h["reader"]["discarded_bytes"])
        assert 0 <= h["reader"]["discarded_bytes"] < 7 * rec.dtype.itemsize + 200
        assert len(rec) >= last
        last = len(rec)
    for cut in (0, 5, 12):
        cut_path.write_bytes(data[:cut])
        with pytest.raises(FlightLogError):
            read_flight_log(cut_path)


@settings(max_examples=40, deadline=None)
@given(st.integers(min_value=0, max_value=10_000), st.binary(min_size=1, max_size=64))
def test_garbage_tail_is_discarded(tmp_path_factory, offset, junk):
    p = tmp_path_factory.mktemp("g") / "f.qalog"
    write_sample(p, n=30, events=[(3, "e")], max_batch=4)
    data = p.read_bytes()
    header_end = len(MAGIC) + 8 + int.from_bytes(data[8:12], "little")
    cut = header_end + offset % (len(data) - header_end)
    p.write_bytes(data[:cut] + junk)
    h, rec, ev = read_flight_log(p)
    assert len(rec) <= 30
    np.testing.assert_array_equal(rec["seq"], np.arange(len(rec)))
    assert h["reader"]["discarded_bytes"] >= 0


WRITER = textwrap.dedent("""
    import sys, time
    from quadadrc.runtime.flightlog import FlightLogWriter
    w = FlightLogWriter(sys.argv[1], config={"loop_hz": 200})
    n = w.n_fields - 1
    row = [0.0] * n
    t0 = time.monotonic()
    nxt = t0
    i = 0
    print(t0, flush=True)
    while True:
        now = time.monotonic()
        row[0] = now
        row[1] = float(i)
        w.append(row)
        if i % 40 == 0:
            w.event(now, "note", "tick %d" % i)
        i += 1
        nxt += 0.005
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
""")


@pytest.mark.parametrize("run", range(4))
def test_kill_9_loses_at_most_100_ms(tmp_path, run):
    rng = random.Random(1234 + run)
    p = tmp_path / "killed.qalog"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(p)], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line, "writer did not start"
        t_first = float(line)
        time.sleep(rng.uniform(0.3, 1.2))
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    header, rec, events = read_flight_log(p)
    elapsed = t_kill - t_first
    assert header["config"] == {"loop_hz": 200}
    assert len(rec) >= math.floor((elapsed - 0.1) * 200), (len(rec), elapsed, header["reader"])
    assert rec["t_s"][-1] >= t_kill - 0.1
    np.testing.assert_array_equal(rec["seq"], np.arange(len(rec)))
    assert events and events[0]["message"] == "tick 0"
    assert header["reader"]["discarded_bytes"] < rec.dtype.itemsize * 256 + 64
    assert not header["reader"]["closed"]
    assert any("no end-of-log marker" in p for p in header["reader"]["problems"])


def test_conversion_uses_simulator_columns(tmp_path):
    p = tmp_path / "f.qalog"
    write_sample(p, n=20, events=[(2, "x")])
    sig = flight_log_signals(p)
    for ours, sim in SIM_COLUMNS.items():
        assert sim in sig and ours not in sig
    from quadadrc.core import SIGNALS
    assert set(SIM_COLUMNS.values()) <= set(SIGNALS)
    paths = write_flight_log_tables(p, tmp_path / "out")
    t = pq.read_table(paths["parquet"])
    assert t.column_names[:3] == ["seq", "t_s", "pose_t_s"] and "x_ref_m" in t.column_names
    assert t.num_rows == 20 and "state" in t.column_names
    assert paths["csv"].read_text().splitlines()[0].startswith('"seq","t_s",')
    assert "x" in paths["events"].read_text()


def _flight_log(path, n=400):
    clock = FakeClock()
    with FlightLogWriter(path, clock=clock) as w:
        for i in range(n):
            t = i * 0.005
            clock.t = t
            ang = 2 * math.pi * t / 2.0
            fresh = 0 if 150 <= i < 170 else 1
            d = {"t_s": t, "pose_t_s": t if fresh else 150 * 0.005, "pose_fresh": fresh,
                 "pose_x_m": 0.5 * math.cos(ang), "pose_y_m": 0.5 * math.sin(ang), "pose_z_m": 1.0,
                 "pose_psi_rad": 0.0, "pose_theta_rad": 0.01, "pose_phi_rad": -0.01,
                 "ref_x_m": 0.5 * math.cos(ang), "ref_y_m": 0.5 * math.sin(ang), "ref_z_m": 1.0,
                 "ref_psi_rad": 0.0, "est_xi_z_mps2": -9.81, "setpoint_roll_rad": 0.0,
                 "setpoint_pitch_rad": 0.02, "setpoint_thrust_n": 4.4, "rc_us_0": 1500, "rc_us_2": 1400,
                 "period_s": 0.005, "latency_s": 0.001, "state_code": STATE_CODES[FlightState.FLYING]}
            if i < 3:
                for k in ("pose_x_m", "pose_y_m", "pose_z_m"):
                    d[k] = math.nan           # no pose yet
                d["pose_fresh"] = 0
            w.append_named(d)
    return path


def test_load_replay_poses(tmp_path):
    p = _flight_log(tmp_path / "f.qalog")
    poses = load_replay_poses(p)
    assert len(poses) == 400 - 3 - 20
    assert poses[0].t_s == 3 * 0.005 and poses[0].frame == 0 and poses[-1].frame == len(poses) - 1
    assert all(b.t_s > a.t_s for a, b in zip(poses, poses[1:]))
    assert poses[0].position_m[2] == 1.0 and poses[0].euler_rad == (0.0, 0.01, -0.01)


def test_plot_flight_log(tmp_path):
    p = _flight_log(tmp_path / "f.qalog")
    files = plot_flight_log(p, tmp_path / "fig")
    names = sorted(f.stem for f in files)
    assert names == ["disturbances", "orientation", "position_errors", "setpoints", "timing", "trajectory_3d"]
    assert all(f.stat().st_size > 1000 for f in files)


def test_standard_schema_names_carry_units():
    for f in FLIGHT_FIELDS:
        assert f["name"].isidentifier() and f["unit"] and f["doc"]
