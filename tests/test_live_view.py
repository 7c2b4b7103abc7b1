"""The live view (`fly --live`, `simulate --live`): a WebSocket client on loopback speaks
Foxglove's protocol to the SDK's server during a flight; the loop never waits for it."""
from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from quadadrc.export.live import LiveServer, LiveView, LiveViewError, stream_runs  # noqa: E402
from quadadrc.runtime.flightlog import read_flight_log  # noqa: E402
from quadadrc.runtime.loop import EXIT_ERROR, EXIT_OK, RUNTIME_FIELDS  # noqa: E402
from quadadrc.runtime.types import FlightState  # noqa: E402
from test_runtime_loop import VClock, build  # noqa: E402

EXPECTED = {"/tf": "foxglove.FrameTransforms", "/drone/pose": "foxglove.PoseInFrame",
            "/reference/pose": "foxglove.PoseInFrame", "/reference/path": "foxglove.PosesInFrame",
            "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log", "/setpoint": "quadadrc.setpoint",
            "/estimate": "quadadrc.estimate", "/disturbance": "quadadrc.disturbance", "/rc": "quadadrc.rc",
            "/timing": "quadadrc.timing", "/state": "quadadrc.state"}
NAMES = [f["name"] for f in RUNTIME_FIELDS]
#: p99 |period error| of the real-time 200 Hz loop with a stalled client connected: half
#: the period (generous: the shared test machine; measured well below 1 ms).
REAL_TIME_P99_BOUND_S = 0.0025


class Client:
    """A Foxglove WebSocket client in its own thread: subscribes to every advertised
    channel; ``stall_s`` > 0 stops reading (blocking its event loop) after the first
    message, so the server's socket and backlog fill up."""

    def __init__(self, url: str, stall_s: float = 0.0, run_s: float = 30.0):
        self.url, self.stall_s, self.run_s = url, stall_s, run_s
        self.channels: dict[int, dict] = {}
        self.messages: list[tuple[float, str, bytes]] = []
        self.connected = threading.Event()
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self):
        async with websockets.connect(self.url, subprotocols=["foxglove.sdk.v1"]) as ws:
            t0 = time.monotonic()
            while not self.stop.is_set() and time.monotonic() - t0 < self.run_s:
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return             # the server stopped
                if isinstance(msg, str):
                    op = json.loads(msg)
                    if op["op"] == "serverInfo":
                        self.connected.set()
                    elif op["op"] == "advertise":
                        new = [c for c in op["channels"] if c["id"] not in self.channels]
                        self.channels.update({c["id"]: c for c in new})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
                        if {c["topic"] for c in self.channels.values()} >= set(EXPECTED) - {"/reference/path"}:
                            self.subscribed.set()
                elif msg[0] == 1:      # message data: opcode, subscription id u32, log time u64, payload
                    sub, log_ns = struct.unpack_from("<IQ", msg, 1)
                    self.messages.append((time.monotonic(), self.channels[sub]["topic"], msg[13:]))
                    if self.stall_s and len(self.messages) == 1:
                        time.sleep(self.stall_s)   # a slow viewer: nothing read for stall_s

    def topics(self) -> dict[str, str]:
        return {c["topic"]: c["schemaName"] for c in self.channels.values()}


def stalled_client(url: str, stall_s: float, results) -> None:
    """In another process, as Foxglove would be: subscribe to everything, read 20
    messages, then read nothing for ``stall_s`` (the library's incoming queue fills at 16
    messages and it stops reading the socket, so the server's send buffer fills)."""
    from websockets.sync.client import connect

    with connect(url, subprotocols=["foxglove.sdk.v1"], max_queue=16) as ws:
        seen, n = set(), 0
        while n < 20:
            msg = ws.recv(timeout=10.0)
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in seen]
                    seen |= {c["id"] for c in new}
                    ws.send(json.dumps({"op": "subscribe",
                                        "subscriptions": [{"id": c["id"], "channelId": c["id"]} for c in new]}))
            elif msg[0] == 1:
                n += 1
        results.put(n)
        time.sleep(stall_s)


def fly_virtual(tmp_path, live=None, pace_s=0.0, duration_s=2.0):
    """A virtual-time flight (deterministic); ``pace_s`` of real sleep per period lets a
    client watch it."""
    clk = VClock()
    holder = {}

    def sleep(dt):
        clk.t += dt
        holder["fc"].service()
        if pace_s:
            time.sleep(pace_s)

    loop, fc, _, _ = build(tmp_path, clk, fc_thread=False, sleep=sleep, live=live)
    holder["fc"] = fc
    result = loop.run(duration_s=duration_s, max_s=20.0, handle_signals=False)
    fc.service()
    return loop, result


def test_client_sees_the_channels_and_receives_messages_during_a_flight_the_view_does_not_change(tmp_path):
    live = LiveView(port=0).start(NAMES)
    try:
        client = Client(live.url)
        assert client.connected.wait(5.0), "no serverInfo from the live server"
        t_start = time.monotonic()
        loop, result = fly_virtual(tmp_path / "a", live=live, pace_s=0.001)
        t_end = time.monotonic()
        time.sleep(0.3)
        stats = live.close()
        client.stop.set()
        client.thread.join(5.0)
    finally:
        live.close()
    assert result.exit_code == EXIT_OK and result.final_state is FlightState.DISARMED, result.reason
    assert client.topics().items() >= {k: v for k, v in EXPECTED.items()}.items()
    during = [m for m in client.messages if t_start <= m[0] <= t_end]
    by_topic = {}
    for _, topic, payload in during:
        by_topic.setdefault(topic, []).append(payload)
    assert set(by_topic) >= {"/tf", "/drone/pose", "/setpoint", "/timing", "/state"}
    assert len(by_topic["/setpoint"]) > 100
    setpoints = [json.loads(p) for p in by_topic["/setpoint"]]
    header, rec, events = read_flight_log(tmp_path / "a" / "flight.qalog")
    logged = dict(zip(rec["t_s"].tolist(), rec["setpoint_thrust_n"].tolist()))
    assert all(s["thrust_n"] == logged[s["t_s"]] for s in setpoints)        # the same numbers as the log
    transitions = [m for m in client.messages if m[1] == "/log"]
    assert any(b"preflight \xe2\x86\x92 arming" in p for _, _, p in transitions)
    assert stats["offered"] == result.iterations and stats["dropped"] == 0 and stats["errors"] == 0
    # the same flight without the view: the log is the same record for record
    _, alone = fly_virtual(tmp_path / "b")
    _, rec_b, _ = read_flight_log(tmp_path / "b" / "flight.qalog")
    assert alone.iterations == result.iterations
    assert np.array_equal(rec.view(np.float64), rec_b.view(np.float64), equal_nan=True)
    assert alone.timing == result.timing and result.timing.period_error_p99_s < 1e-12   # virtual time: exact


def test_a_stopped_viewer_process_never_blocks_the_loop_rows_are_dropped_and_counted(tmp_path, caplog):
    live = LiveView(port=0, queue_bytes=16384).start(NAMES)
    os.kill(live.pid, signal.SIGSTOP)          # the server process stops reading: the queue fills
    try:
        loop, result = fly_virtual(tmp_path / "a", live=live)
    finally:
        os.kill(live.pid, signal.SIGCONT)
    stats = live.close()
    assert result.exit_code == EXIT_OK and result.final_state is FlightState.DISARMED, result.reason
    assert stats["offered"] == result.iterations
    assert 0 < stats["dropped"] < result.iterations
    assert stats["sent"] + stats["dropped"] == result.iterations      # every row either queued whole or counted
    assert "rows dropped" in caplog.text
    assert "live" not in loop.fault_counts
    # and the flight is the one flown without a view
    _, alone = fly_virtual(tmp_path / "b")
    a = read_flight_log(tmp_path / "a" / "flight.qalog").records
    b = read_flight_log(tmp_path / "b" / "flight.qalog").records
    assert np.array_equal(a.view(np.float64), b.view(np.float64), equal_nan=True)


def test_a_live_view_that_raises_is_a_counted_fault_and_the_flight_lands(tmp_path):
    class Broken:
        def bind(self, index):
            pass

        def offer(self, t_s, row):
            raise ConnectionError("viewer gone")

        def offer_event(self, *a):
            raise ConnectionError("viewer gone")

    loop, result = fly_virtual(tmp_path, live=Broken())
    assert result.final_state is FlightState.DISARMED and "landed" in result.reason
    assert result.exit_code == EXIT_ERROR and loop.fault_counts["live"] >= result.iterations
    _, _, events = read_flight_log(tmp_path / "flight.qalog")
    assert any(e["kind"] == "fault" and "live: ConnectionError: viewer gone" in e["message"] for e in events)


def test_real_time_loop_keeps_its_period_with_a_stalled_client(tmp_path):
    import multiprocessing

    mp = multiprocessing.get_context("spawn")
    live = LiveView(port=0).start(NAMES)
    fc = None
    results = mp.Queue()
    client = mp.Process(target=stalled_client, args=(live.url, 30.0, results), daemon=True)
    client.start()
    try:
        loop, fc, _, _ = build(tmp_path, time.monotonic, fc_thread=True, live=live)
        result = loop.run(duration_s=2.0, max_s=8.0, handle_signals=False)
        stats = live.close()
        received = results.get(timeout=5.0)
    finally:
        if fc is not None:
            fc.stop()
        live.close()
        client.kill()
        client.join(5.0)
    print("\nreal-time loop with a stalled live client:", result.timing.describe(), "| live:", stats)
    assert result.final_state is FlightState.DISARMED, result.reason
    assert received == 20, "the client received nothing before it stalled"
    assert result.timing.period_error_p99_s < REAL_TIME_P99_BOUND_S
    assert stats["offered"] == result.iterations and stats["errors"] == 0


def test_busy_port_is_one_line_before_anything_runs():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(LiveViewError) as exc:
            LiveView(port=port).start(NAMES)
    assert f"127.0.0.1:{port}" in str(exc.value) and "\n" not in str(exc.value)


def test_simulate_live_streams_the_runs_at_real_time_pace(tmp_path):
    from quadadrc.cli import main
    from test_export_mcap import ROOT

    out = tmp_path / "sim"
    assert main(["simulate", str(ROOT / "scenarios/paper-sim.toml"), "--controller", "adrc", "--set",
                 "run.duration_s=2", "--set", "run.transient_s=0.5", "--out", str(out), "--quiet"]) == 0
    live = LiveServer(port=0)
    slept = []
    now = [0.0]

    def sleep(dt):
        slept.append(dt)
        now[0] += dt

    try:
        sent = stream_runs(out, live, sleep=sleep, clock=lambda: now[0])
    finally:
        live.close()
    assert sent == 101                                   # 2 s at 50 rows/s, both ends
    assert sum(slept) == pytest.approx(2.0) and max(slept) == pytest.approx(0.02)
    counts = live.publishers["adrc"].counts
    assert counts["/adrc/drone/pose"] == counts["/adrc/setpoint"] == counts["/adrc/tf"] == 101


def test_the_server_process_outlives_ctrl_c_and_ends_when_the_loop_closes_it():
    live = LiveView(port=0).start(NAMES)
    try:
        os.kill(live.pid, signal.SIGINT)       # Ctrl-C reaches the whole process group
        os.kill(live.pid, signal.SIGHUP)       # so does a dropped SSH session
        time.sleep(0.3)
        live.bind({n: i for i, n in enumerate(NAMES)})
        live.offer(1.0, [float("nan")] * len(NAMES))
        pid = live.pid
        stats = live.close()
    finally:
        live.close()
    assert stats["sent"] == 1 and stats["dropped"] == 0
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
