"""MspClient + transports against the FakeFlightController (pty, TCP, UDP).

Wall-time tests stay under ~3 s each and use loose bounds: the machine may
be loaded.
"""

from __future__ import annotations

import os
import socket
import statistics
import time
from collections.abc import Iterator

import pytest

from quadadrc.msp import commands as msp
from quadadrc.msp.codec import Decoder, Frame, encode_v1
from quadadrc.msp.fake_fc import FakeFlightController, msp_rc_order
from quadadrc.msp.transport import (
    FdTransport,
    MspClient,
    MspErrorResponse,
    TcpTransport,
    UdpTransport,
)

LOW, MID, HIGH = 1000, 1500, 2000


def sticks(throttle: int = LOW, aux1: int = LOW, aux2: int = LOW) -> list[int]:
    """AETR + 4 AUX channels."""
    return [MID, MID, throttle, MID, aux1, aux2, LOW, LOW]


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, seconds: float) -> None:
        self.now_s += seconds


@pytest.fixture
def pty_pair() -> Iterator[tuple[FdTransport, FdTransport]]:
    master_fd, slave_fd = os.openpty()
    client_side = FdTransport(master_fd, name="pty master")
    fc_side = FdTransport(slave_fd, name="pty slave")
    yield client_side, fc_side
    client_side.close()
    fc_side.close()


@pytest.fixture
def threaded_fc(pty_pair) -> Iterator[tuple[MspClient, FakeFlightController]]:
    client_side, fc_side = pty_pair
    fc = FakeFlightController(fc_side)
    fc.start()
    yield MspClient(client_side), fc
    fc.stop()


def exchange(client: MspClient, fc: FakeFlightController, cmd: int, payload: bytes = b"") -> Frame:
    """Stepped request/response: send, let the FC serve, collect the reply."""
    client.send(cmd, payload)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        fc.service()
        for frame in client.poll():
            if frame.cmd == cmd:
                return frame
        client.transport.wait_readable(0.005)
    raise AssertionError(f"no reply to {msp.command_name(cmd)}")


def status_of(client: MspClient, fc: FakeFlightController) -> msp.Status:
    return msp.unpack_status(exchange(client, fc, msp.MSP_STATUS).payload)


def send_rc(client: MspClient, fc: FakeFlightController, channels: list[int]) -> None:
    reply = exchange(client, fc, msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc(channels))
    assert reply == Frame(1, ">", msp.MSP_SET_RAW_RC)  # empty ack, like Betaflight


# ------------------------------------------------------------------ handshake


def test_handshake_over_pty(threaded_fc) -> None:
    client, _ = threaded_fc
    api = msp.unpack_api_version(client.request(msp.MSP_API_VERSION, timeout_s=2.0).payload)
    assert api == msp.ApiVersion(0, 1, 46)
    variant = msp.unpack_fc_variant(client.request(msp.MSP_FC_VARIANT, timeout_s=2.0).payload)
    assert variant == "BTFL"
    assert msp.unpack_fc_version(client.request(msp.MSP_FC_VERSION, timeout_s=2.0).payload) == (4, 5, 1)
    assert msp.unpack_boxids(client.request(msp.MSP_BOXIDS, timeout_s=2.0).payload)[0] == msp.BOX_PERMANENT_ID_ARM
    status = msp.unpack_status(client.request(msp.MSP_STATUS, timeout_s=2.0).payload)
    assert not status.armed
    assert "RX_FAILSAFE" in status.arming_disable_names()


def test_v2_request_gets_a_v2_reply(threaded_fc) -> None:
    client, _ = threaded_fc
    reply = client.request(msp.MSP_API_VERSION, timeout_s=2.0, version=2)
    assert reply.version == 2
    assert msp.unpack_api_version(reply.payload).api_minor == 46


def test_unknown_command_gets_an_error_frame(threaded_fc) -> None:
    client, _ = threaded_fc
    with pytest.raises(MspErrorResponse, match=r"MSP_250 \(250\) with an MSP error frame"):
        client.request(250, timeout_s=2.0)
    frame = client.request(250, timeout_s=2.0, raise_on_error=False)
    assert frame == Frame(1, "!", 250)


def test_attitude_from_settable_state(threaded_fc) -> None:
    client, fc = threaded_fc
    fc.set_attitude(12.3, -4.5, 270.0)
    attitude = msp.unpack_attitude(client.request(msp.MSP_ATTITUDE, timeout_s=2.0).payload)
    assert attitude == msp.Attitude(12.3, -4.5, 270.0)


def test_request_timeout_names_command_and_transport(pty_pair) -> None:
    client_side, _ = pty_pair  # nobody serves the other end
    client = MspClient(client_side)
    started = time.monotonic()
    with pytest.raises(TimeoutError, match=r"no reply to MSP_STATUS \(101\) within 0.05 s on <FdTransport pty master>"):
        client.request(msp.MSP_STATUS, timeout_s=0.05)
    assert time.monotonic() - started < 1.0


# -------------------------------------------------------------- 200 Hz stream


def stream_set_raw_rc(client: MspClient, channels: list[int], duration_s: float, rate_hz: float = 200.0) -> int:
    """Send SET_RAW_RC on a fixed schedule, polling replies; returns frames sent."""
    period_s = 1.0 / rate_hz
    start = time.monotonic()
    sent = 0
    payload = msp.pack_set_raw_rc(channels)
    while True:
        next_tick = start + sent * period_s
        now = time.monotonic()
        if next_tick - start >= duration_s:
            break
        if now < next_tick:
            time.sleep(next_tick - now)
        client.send(msp.MSP_SET_RAW_RC, payload)
        sent += 1
        client.poll()
    return sent


def test_stream_200hz_and_read_rc_back(threaded_fc) -> None:
    client, fc = threaded_fc
    channels = [1400, 1600, 1100, 1500, 1000, 1900, 1234, 1777]
    sent = stream_set_raw_rc(client, channels, duration_s=0.5)
    rc = msp.unpack_rc(client.request(msp.MSP_RC, timeout_s=2.0).payload)
    assert rc == msp_rc_order(channels)  # Betaflight's order: roll, pitch, yaw, throttle

    times = fc.receive_times_s(msp.MSP_SET_RAW_RC)
    assert len(times) == sent  # nothing lost on an idle pty
    assert sent >= 80  # ~100 expected at 200 Hz; the loop may oversleep
    intervals = [b - a for a, b in zip(times, times[1:])]
    assert 0.003 < statistics.median(intervals) < 0.008
    rate_hz = (len(times) - 1) / (times[-1] - times[0])
    assert 150.0 < rate_hz < 260.0
    assert client.transport.stats.frames_dropped == 0


# -------------------------------------------------------- arming (stepped)


@pytest.fixture
def stepped(pty_pair) -> tuple[MspClient, FakeFlightController, FakeClock]:
    client_side, fc_side = pty_pair
    clock = FakeClock()
    fc = FakeFlightController(fc_side, clock=clock)
    return MspClient(client_side), fc, clock


def test_arms_and_disarms_with_aux1(stepped) -> None:
    client, fc, clock = stepped
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_flags == msp.ARMING_DISABLED_RX_FAILSAFE

    send_rc(client, fc, sticks(throttle=LOW, aux1=LOW))
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_flags == 0

    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=LOW, aux1=HIGH))
    status = status_of(client, fc)
    assert status.armed and fc.armed

    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=1600, aux1=HIGH))
    assert status_of(client, fc).armed  # throttle up while armed is fine

    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=1600, aux1=LOW))
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_names() == ["THROTTLE"]


def test_arm_switch_on_while_blocked_must_be_cycled(stepped) -> None:
    client, fc, clock = stepped
    send_rc(client, fc, sticks(throttle=LOW, aux1=LOW))
    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=1300, aux1=HIGH))  # throttle not low
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_names() == ["THROTTLE", "ARM_SWITCH"]
    assert status.arm_switch_blocking

    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=LOW, aux1=HIGH))  # throttle fixed, switch still on
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_names() == ["ARM_SWITCH"]

    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=LOW, aux1=LOW))
    assert status_of(client, fc).arming_disable_flags == 0
    clock.advance(0.005)
    send_rc(client, fc, sticks(throttle=LOW, aux1=HIGH))
    assert status_of(client, fc).armed


def test_stream_stop_disarms_after_rx_timeout(stepped) -> None:
    client, fc, clock = stepped
    send_rc(client, fc, sticks(aux1=LOW))
    clock.advance(0.005)
    send_rc(client, fc, sticks(aux1=HIGH))
    assert status_of(client, fc).armed

    clock.advance(0.19)  # still within the 200 ms timeout
    assert status_of(client, fc).armed
    clock.advance(0.02)  # 210 ms since the last SET_RAW_RC
    status = status_of(client, fc)
    assert not status.armed
    assert "RX_FAILSAFE" in status.arming_disable_names()

    # The link comes back with ARM still on: Betaflight refuses until cycled.
    send_rc(client, fc, sticks(aux1=HIGH))
    status = status_of(client, fc)
    assert not status.armed
    assert status.arming_disable_names() == ["BAD_RX_RECOVERY", "ARM_SWITCH"]
    clock.advance(0.005)
    send_rc(client, fc, sticks(aux1=LOW))
    clock.advance(0.005)
    send_rc(client, fc, sticks(aux1=HIGH))
    assert status_of(client, fc).armed


def test_first_frame_with_arm_on_does_not_arm(stepped) -> None:
    client, fc, _ = stepped
    send_rc(client, fc, sticks(aux1=HIGH))
    status = status_of(client, fc)
    assert not status.armed
    assert "BAD_RX_RECOVERY" in status.arming_disable_names()


def test_msp_set_arming_disabled(stepped) -> None:
    client, fc, clock = stepped
    send_rc(client, fc, sticks(aux1=LOW))
    clock.advance(0.005)
    send_rc(client, fc, sticks(aux1=HIGH))
    assert status_of(client, fc).armed
    ack = exchange(client, fc, msp.MSP_SET_ARMING_DISABLED, msp.pack_set_arming_disabled(True))
    assert ack == Frame(1, ">", msp.MSP_SET_ARMING_DISABLED)
    status = status_of(client, fc)
    assert not status.armed
    assert "MSP" in status.arming_disable_names()


def test_angle_mode_box_follows_aux2(stepped) -> None:
    client, fc, _ = stepped
    send_rc(client, fc, sticks(aux2=HIGH))
    assert status_of(client, fc).box_active(1)
    send_rc(client, fc, sticks(aux2=LOW))
    assert not status_of(client, fc).box_active(1)


def test_status_ex_layout(stepped) -> None:
    client, fc, _ = stepped
    status = msp.unpack_status(exchange(client, fc, msp.MSP_STATUS_EX).payload, extended=True)
    assert status.pid_profile_count == 4
    assert status.arming_disable_flags == msp.ARMING_DISABLED_RX_FAILSAFE


# ------------------------------------------------ arming (wall clock, thread)


def test_stream_stop_disarms_in_real_time(threaded_fc) -> None:
    client, fc = threaded_fc
    stream_set_raw_rc(client, sticks(aux1=LOW), duration_s=0.1)
    stream_set_raw_rc(client, sticks(aux1=HIGH), duration_s=0.1)
    assert msp.unpack_status(client.request(msp.MSP_STATUS, timeout_s=2.0).payload).armed
    stopped = time.monotonic()
    # Poll STATUS until it reports disarmed; it must happen after ~200 ms.
    while True:
        status = msp.unpack_status(client.request(msp.MSP_STATUS, timeout_s=2.0).payload)
        elapsed = time.monotonic() - stopped
        if not status.armed:
            break
        assert elapsed < 1.5, "still armed long after the stream stopped"
        time.sleep(0.02)
    last_rc = fc.receive_times_s(msp.MSP_SET_RAW_RC)[-1]
    assert time.monotonic() - last_rc >= 0.2
    assert "RX_FAILSAFE" in status.arming_disable_names()


# -------------------------------------------------------------- TCP and UDP


def test_fake_fc_over_loopback_tcp() -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    client = MspClient(TcpTransport("127.0.0.1", port))
    accepted, _ = listener.accept()
    listener.close()
    fc = FakeFlightController(TcpTransport.from_socket(accepted))
    with fc:
        fc.start()
        assert msp.unpack_fc_variant(client.request(msp.MSP_FC_VARIANT, timeout_s=2.0).payload) == "BTFL"
        channels = [1450, 1550, 1000, 1500, 1000, 1000]
        stream_set_raw_rc(client, channels, duration_s=0.1)
        assert msp.unpack_rc(client.request(msp.MSP_RC, timeout_s=2.0).payload) == msp_rc_order(channels)
    client.close()
    fc.transport.close()
    assert client.transport.closed


def _free_udp_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    return port


def test_fake_fc_over_loopback_udp() -> None:
    client_port = _free_udp_port()
    fc_transport = UdpTransport("127.0.0.1", client_port, local_host="127.0.0.1")
    client_transport = UdpTransport(
        "127.0.0.1", fc_transport.local_address[1], local_port=client_port, local_host="127.0.0.1"
    )
    client = MspClient(client_transport)
    fc = FakeFlightController(fc_transport)
    with fc:
        fc.start()
        api = msp.unpack_api_version(client.request(msp.MSP_API_VERSION, timeout_s=2.0).payload)
        assert api.api_major == 1
        stream_set_raw_rc(client, sticks(aux1=LOW), duration_s=0.05)
        assert msp.unpack_rc(client.request(msp.MSP_RC, timeout_s=2.0).payload) == msp_rc_order(sticks(aux1=LOW))
    client.close()
    fc_transport.close()


def test_serial_transport_over_a_pty() -> None:
    pytest.importorskip("serial")
    from quadadrc.msp.transport import SerialTransport

    master_fd, slave_fd = os.openpty()
    slave_path = os.ttyname(slave_fd)
    fc = FakeFlightController(FdTransport(master_fd, name="pty master"))
    client = MspClient(SerialTransport(slave_path, baudrate=115200))
    os.close(slave_fd)  # pyserial holds its own descriptor now
    with fc:
        fc.start()
        assert msp.unpack_fc_variant(client.request(msp.MSP_FC_VARIANT, timeout_s=2.0).payload) == "BTFL"
    client.close()
    fc.transport.close()


# --------------------------------------------------- non-blocking write path


def test_full_os_buffer_drops_oldest_setpoints_and_never_blocks() -> None:
    read_fd, write_fd = os.pipe()
    sender = FdTransport(read_fd, write_fd=write_fd, max_queued_bytes=256, name="pipe")
    frames_written = []
    slowest_write_s = 0.0
    for index in range(6000):  # far more than a 64 KiB pipe holds
        frame = encode_v1(msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc([1000 + index % 1000] * 8))
        started = time.perf_counter()
        sender.write(frame)
        slowest_write_s = max(slowest_write_s, time.perf_counter() - started)
        frames_written.append(frame)
        assert sender.queued_bytes <= 256 + len(frame)
    assert slowest_write_s < 0.05
    assert sender.stats.frames_dropped > 0
    assert sender.stats.bytes_dropped == sender.stats.frames_dropped * len(frames_written[0])

    # Drain the pipe: every byte decodes into whole frames, oldest-first, and
    # the newest setpoint arrives last.
    decoder = Decoder()
    received: list[Frame] = []
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        try:
            chunk = os.read(read_fd, 65536)
        except BlockingIOError:
            chunk = b""
        received += decoder.feed(chunk)
        sender.flush()
        if not chunk and sender.queued_bytes == 0:
            break
    assert decoder.stats.crc_errors == 0
    assert decoder.stats.bytes_dropped == 0
    assert len(received) + sender.stats.frames_dropped == len(frames_written)
    assert received[-1].encode() == frames_written[-1]
    sender.close()


def test_non_droppable_messages_survive_a_full_queue() -> None:
    read_fd, write_fd = os.pipe()
    sender = FdTransport(read_fd, write_fd=write_fd, max_queued_bytes=64, name="pipe")
    setpoint = encode_v1(msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc([1500] * 8))
    while sender.stats.write_would_block == 0:
        sender.write(setpoint)
    request = encode_v1(msp.MSP_STATUS)
    sender.write(request, droppable=False)
    for _ in range(50):
        sender.write(setpoint)
    assert any(message.data == request for message in sender._queue)
    sender.close()
