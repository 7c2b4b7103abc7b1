"""MspSetpointSink against the fake flight controller over a pty pair and loopback TCP."""
import os
import socket
import time

import pytest

from quadadrc.msp import commands as msp
from quadadrc.msp.fake_fc import FakeFlightController
from quadadrc.msp.transport import FdTransport, TcpTransport
from quadadrc.runtime.sink import BOX_PERMANENT_ID_MSP_OVERRIDE, MspSetpointSink
from quadadrc.runtime.types import AttitudeSetpoint
from quadadrc.sticks import StickMap


def wait_for(cond, timeout_s=2.0, what="condition", step=None):
    deadline = time.monotonic() + timeout_s
    while not cond():
        if step is not None:
            step()
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        time.sleep(0.002)


def pty_pair():
    a, b = os.openpty()
    return FdTransport(a, name="pty sink"), FdTransport(b, name="pty fc")


def tcp_pair():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    client = TcpTransport("127.0.0.1", srv.getsockname()[1])
    conn, _ = srv.accept()
    srv.close()
    return client, TcpTransport.from_socket(conn)


@pytest.fixture(params=["pty", "tcp"])
def link(request):
    sink_t, fc_t = pty_pair() if request.param == "pty" else tcp_pair()
    fc = FakeFlightController(fc_t)
    fc.start(poll_interval_s=0.001)
    yield sink_t, fc
    fc.stop()
    sink_t.close()
    fc_t.close()


CALIBRATION = {"angle_limit_deg": 45.0, "hover": {"us": 1420, "thrust_n": 0.45 * 9.81}}


def test_arming_sequence_setpoints_byte_exact_and_telemetry(link):
    sink_t, fc = link
    sm = StickMap.from_calibration(CALIBRATION)
    sink = MspSetpointSink(sink_t, sm, telemetry_rate_hz=200.0)
    info = sink.setup(timeout_s=2.0)
    assert info["box_ids"] == (0, 1)
    # Given the stream starts disarmed at minimum throttle ...
    for _ in range(5):
        sink.send(None, arm=False)
        time.sleep(0.005)
    wait_for(lambda: fc.rc_channels_us[:6] == (1500, 1500, 1000, 1500, 1000, 2000), what="idle frame")
    assert not fc.armed
    # ... when ARM is asserted with throttle low, the FC arms and the sink reads it back
    wait_for(lambda: fc.armed, step=lambda: (sink.send(None, arm=True), time.sleep(0.003)), what="FC armed")
    wait_for(lambda: sink.fc_armed is True, step=lambda: (sink.send(None, arm=True), time.sleep(0.003)),
             what="MSP_STATUS armed")
    assert sink.angle_active is True
    # then a commanded setpoint arrives byte-exact as the stick map's µs
    sp = AttitudeSetpoint(roll_rad=0.12, pitch_rad=-0.07, yaw_rate_rad_s=0.4, thrust_n=4.6)
    expected = (*sm.to_rc(sp), 2000, 2000, 1000, 1000)
    frame = sink.send(sp, arm=True)
    assert frame.channels_us == expected
    payload = msp.pack_set_raw_rc(expected)
    wait_for(lambda: any(r.frame.payload == payload for r in fc.received_frames(msp.MSP_SET_RAW_RC)),
             what="setpoint frame at the FC")
    assert fc.armed
    # telemetry: attitude and RC read back and parsed
    fc.set_attitude(3.5, -2.0, 270.0)
    wait_for(lambda: sink.telemetry.attitude is not None and sink.telemetry.attitude.yaw_deg == 270.0,
             step=lambda: (sink.send(sp, arm=True), time.sleep(0.003)), what="MSP_ATTITUDE")
    assert sink.telemetry.attitude.roll_deg == 3.5
    wait_for(lambda: sink.telemetry.rc_us == expected, step=lambda: (sink.send(sp, arm=True), time.sleep(0.003)),
             what="MSP_RC read-back")
    assert sink.link_ok() and sink.reply_age_s() < 0.2
    assert sink.stats.error_replies == 0 and sink.stats.bad_payloads == 0
    # disarm: ARM low frames and MSP_SET_ARMING_DISABLED
    sink.send_disarm()
    wait_for(lambda: not fc.armed, what="FC disarmed")
    wait_for(lambda: fc.received_frames(msp.MSP_SET_ARMING_DISABLED)[-1].frame.payload == b"\x01\x00",
             what="MSP_SET_ARMING_DISABLED(1)")
    assert fc.rc_channels_us[4] == 1000 and fc.rc_channels_us[2] == 1000


def test_rc_frames_follow_the_stick_map_for_many_setpoints():
    sm = StickMap.from_calibration(CALIBRATION)
    sink_t, fc_t = pty_pair()
    sink = MspSetpointSink(sink_t, sm, telemetry_rate_hz=0)
    try:
        cases = [AttitudeSetpoint(r, p, y, f) for r in (-0.5, 0.0, 0.33) for p in (-0.2, 0.05)
                 for y in (-1.0, 0.7) for f in (0.0, 4.41, 30.0)]
        for sp in cases:
            sink.send(sp, arm=True)
        from quadadrc.msp.codec import Decoder
        frames = []
        dec = Decoder()
        wait_for(lambda: (frames.extend(dec.feed(fc_t.read_available())), len(frames) >= len(cases))[1],
                 what="all frames")
        for sp, f in zip(cases, frames):
            assert msp.unpack_set_raw_rc(f.payload) == (*sm.to_rc(sp), 2000, 2000, 1000, 1000)
    finally:
        sink_t.close(); fc_t.close()


class OverrideFc(FakeFlightController):
    """Betaflight with MSP OVERRIDE on the pilot's switch (active) and the pilot armed."""

    BOX_PERMANENT_IDS = (msp.BOX_PERMANENT_ID_ARM, msp.BOX_PERMANENT_ID_ANGLE, BOX_PERMANENT_ID_MSP_OVERRIDE)

    def _status_payload(self, now, extended):
        return msp.pack_status(flight_mode_flags=0b111, arming_disable_flag_count=27, arming_disable_flags=0,
                               extended=extended)


def test_override_mode_sends_only_overridden_channels_and_reads_override_active():
    sm = StickMap.from_calibration(CALIBRATION)
    sink_t, fc_t = pty_pair()
    fc = OverrideFc(fc_t)
    fc.start(0.001)
    try:
        sink = MspSetpointSink(sink_t, sm, mode="msp_override", telemetry_rate_hz=100.0)
        info = sink.setup(2.0)
        assert info["box_ids"] == (0, 1, 50)
        assert not fc.received_frames(msp.MSP_SET_ARMING_DISABLED)   # the pilot's radio is in charge
        sp = AttitudeSetpoint(0.05, 0.02, 0.0, 4.0)
        wait_for(lambda: sink.override_active is True, step=lambda: (sink.send(sp, arm=True), time.sleep(0.003)),
                 what="override active in MSP_STATUS")
        assert sink.fc_armed is True
        assert fc.rc_channels_us == sm.to_rc(sp)                     # 4 channels: AETR only
        sink.send_disarm()
        wait_for(lambda: fc.received_frames(msp.MSP_SET_ARMING_DISABLED), what="arming disabled")
        assert fc.rc_channels_us == (1500, 1500, 1000, 1500)
    finally:
        fc.stop(); sink_t.close(); fc_t.close()
    sink = MspSetpointSink(FdTransport(os.openpty()[0]), sm, mode="msp_override", override_angle=True,
                           arm_channel=4, angle_channel=6)
    assert sink.channels_for(None, True) == (1500, 1500, 1000, 1500, 1000, 1000, 2000)
    with pytest.raises(ValueError, match="AUX"):
        MspSetpointSink(FdTransport(os.openpty()[0]), sm, arm_channel=2)


def test_a_stalled_link_never_blocks_and_drops_oldest():
    """Given an FC that stops reading, 2000 sends return at once and the queue stays bounded."""
    sm = StickMap()
    sink_t, fc_t = pty_pair()
    try:
        sink = MspSetpointSink(sink_t, sm, telemetry_rate_hz=50.0, link_timeout_s=0.1)
        worst = 0.0
        for _ in range(2000):
            t0 = time.perf_counter()
            sink.send(AttitudeSetpoint(0.0, 0.0, 0.0, 3.0), arm=True)
            worst = max(worst, time.perf_counter() - t0)
        assert sink_t.stats.frames_dropped > 0
        assert sink_t.queued_bytes <= sink_t.max_queued_bytes + 64
        assert worst < 0.05          # generous; typically ~20 µs
        time.sleep(0.15)
        assert not sink.link_ok()    # no replies: link unhealthy
    finally:
        sink_t.close(); fc_t.close()


def test_setup_timeout_names_the_command():
    sink_t, fc_t = pty_pair()
    try:
        sink = MspSetpointSink(sink_t, StickMap())
        with pytest.raises(TimeoutError, match="MSP_API_VERSION"):
            sink.setup(timeout_s=0.05)
    finally:
        sink_t.close(); fc_t.close()
